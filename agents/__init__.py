"""Agents for the uvs_gym envs, all behind one policy interface (DESIGN.md §3).

They see observations (and the actions they sent) only; model-based ones also read the env's
``uvs_gym.Calibration``. The estimators and controllers of thesis chapter 3 land here next
(issue 5); nothing is exported yet.
"""

__all__: list[str] = []
