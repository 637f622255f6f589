"""Agents for the uvs_gym envs, all behind one policy interface (:class:`agents.base.Agent`).

They see observations (and the actions they sent) only; the model-based one (IBVS) also reads
the env's ``uvs_gym.Calibration``. Thesis chapter 3:

- :class:`Agent`: ``reset(obs, info)``, ``act(obs, info)`` and SB3's ``predict`` (single or
  batched observations, one internal state per env), so ``evaluate_policy`` runs any agent;
- Jacobian estimators :class:`RLSEstimator` (eq. 3.54-3.55), :class:`BroydenEstimator`
  (eq. 3.50), :class:`KalmanEstimator` (Qian & Su), initial Jacobian by probing (5.2.1), and
  beyond the thesis :class:`ScrewEstimator` (``agents.screw``: a rigid plate's points moved by
  joint screws and an unknown pinhole, fitted online);
- controllers :class:`GaussNewtonAgent` (eq. 3.39), :class:`OptimalAgent` (eq. 3.42) and the
  calibrated :class:`IBVSAgent` (eq. 3.26);
- the learned baseline :class:`SB3Agent` (``agents.sb3``: a trained Stable-Baselines3 policy
  under the same interface; shipped models in ``agents/baselines``; imported on first use, so
  ``import agents`` does not load torch);
- :func:`make` builds one by name (:data:`AGENT_NAMES`, recipes in ``agents.factory.REGISTRY``)
  with defaults from the env's ``uvs_gym.ServoingProfile`` (never from ``env.spec``);
  ``STUDY_AGENTS`` are those the comparison study runs by default (the ``-thesis`` variants,
  the thesis's laws as printed, run beside their law on the trajectory tables);
- agents from outside the project: :func:`register` (``factory(env, **params) -> Agent``),
  the entry-point group ``uvs_gym.agents`` of installed packages, and ``"module:callable"``
  names; :func:`agent_names` lists every name, :func:`check_agent` checks an agent's first
  action.
"""

from typing import TYPE_CHECKING, Any

from agents.base import Agent
from agents.controllers import GaussNewtonAgent, OptimalAgent
from agents.estimators import BroydenEstimator, KalmanEstimator, RLSEstimator, probe_jacobian
from agents.factory import (
    AGENT_NAMES,
    CLASSICAL_AGENTS,
    PLATE_ONLY,
    STUDY_AGENTS,
    THESIS_VARIANTS,
    agent_names,
    check_agent,
    make,
    register,
)
from agents.ibvs import IBVSAgent
from agents.screw import ScrewEstimator

if TYPE_CHECKING:
    from agents.sb3 import SB3Agent

__all__ = [
    "AGENT_NAMES",
    "CLASSICAL_AGENTS",
    "PLATE_ONLY",
    "STUDY_AGENTS",
    "THESIS_VARIANTS",
    "Agent",
    "BroydenEstimator",
    "GaussNewtonAgent",
    "IBVSAgent",
    "KalmanEstimator",
    "OptimalAgent",
    "RLSEstimator",
    "SB3Agent",
    "ScrewEstimator",
    "agent_names",
    "check_agent",
    "make",
    "probe_jacobian",
    "register",
]


def __getattr__(name: str) -> Any:
    """``agents.SB3Agent`` loads SB3 and torch only when it is first asked for."""
    if name == "SB3Agent":
        from agents.sb3 import SB3Agent

        return SB3Agent
    raise AttributeError(f"module 'agents' has no attribute {name!r}")
