"""The loop delay the probe measures (``agents.latency``): on a synthetic plant with a lagging
servo, whatever the agent was told; and closed loop on an env whose latency it was told
wrong."""

from __future__ import annotations

import warnings
from collections import deque

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces

import agents
from agents import GaussNewtonAgent, RLSEstimator
from agents.controllers import MAX_GAP
from agents.latency import (
    DELAY_LR,
    MAX_DELAY,
    DelayMeter,
    LatencyWarning,
    fit_delay,
    fit_jacobian,
    fit_noise,
)
from agents.probing import Probe
from agents.runner import run_episode
from agents.study.plan import Run
from agents.study.summary import episode_metrics

T = 1 / 30
# px / rad: the probe's first moves shift the features 5-8 px, as on the PA10 (4-7 px)
J_TRUE = 3.0 * np.array([[300.0, -80, 40], [60, 250, -30], [-90, 20, 280], [5, 0, 9]])
SPACE = spaces.Box(-1.0, 1.0, (3,), np.float64)


class LaggedPlant:
    """s_k = J theta_{k-d} + noise; the servo follows the command with a first-order lag (a
    2-frame move shows 30, 72, 89, 96 % of itself in the next frames), the encoders read the
    pose now. As in the envs, the camera's latency line starts full of one measurement of the
    start, so the first d + 1 frames repeat it."""

    def __init__(self, delay: int, sigma: float, seed: int) -> None:
        self.rng = np.random.default_rng(seed)
        self.sigma = sigma
        self.q, self.v = np.zeros(3), np.zeros(3)
        self.line: deque[np.ndarray] = deque([self._measure()] * (delay + 1), delay + 1)

    def _measure(self) -> np.ndarray:
        return J_TRUE @ self.q + 100.0 + self.rng.normal(0.0, self.sigma, 4)

    def observe(self) -> dict[str, np.ndarray]:
        s = self.line[0].copy()
        return {"observation": self.q.copy(), "achieved_goal": s, "desired_goal": np.zeros(4)}

    def step(self, u: np.ndarray) -> None:
        self.v = self.v + 0.6 * (u - self.v)
        self.q = self.q + self.v * T
        self.line.append(self._measure())


def _probe(delay: int, told: int | None, seed: int, sigma: float = 0.3) -> GaussNewtonAgent:
    """An agent told ``told`` (None: nothing; settle 3 frames either way) run on the plant until
    its probe hands over to the estimator."""
    agent = GaussNewtonAgent(
        RLSEstimator(), action_space=SPACE, feature_delay=told, settle_frames=3, dt=T
    )
    plant = LaggedPlant(delay, sigma, seed)
    obs = plant.observe()
    agent.reset(obs)
    for _ in range(100):
        plant.step(agent.act(obs))
        obs = plant.observe()
        if agent._state.started:
            return agent
    raise AssertionError("the probe did not end in 100 frames")


@pytest.mark.parametrize("told", [1, None])
@pytest.mark.parametrize("delay", [0, 1, 2, 3, 4, 5])
def test_the_probe_measures_the_plants_delay(delay: int, told: int | None) -> None:
    """Told one frame, or nothing: the probe's moves give the plant's delay (0 to 5 frames,
    beyond what a 3-frame settle covers), which becomes the episode's delay, with a warning
    naming both where the agent was told another. A probe whose assumed delay was refuted
    takes its J0 from every probe frame paired by the measured delay: the plant's within 25 %
    (at 0.3 px noise on moves of a few px)."""
    for seed in range(3):
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            agent = _probe(delay, told, seed)
        state = agent._state
        assert state.delay == delay, (seed, state.memory["probe"].meter.fit)
        assert state.q_hist.maxlen == delay + MAX_GAP + 1  # as if told: the secants' history
        said = [str(w.message) for w in caught if issubclass(w.category, LatencyWarning)]
        if told is None or told == delay:
            assert said == []
        else:
            assert said == [
                f"the probe measured a loop delay of {delay} frames; the agent was told {told} "
                f"(feature_delay, the profile's latency_frames): this episode uses {delay}"
            ]
        probe = state.memory["probe"]
        assert (probe.jacobian is not None) == (told is None or delay != told)  # re-read
        if probe.jacobian is not None:
            error = np.linalg.norm(agent.estimator.J - J_TRUE) / np.linalg.norm(J_TRUE)
            assert error < 0.25, (seed, error)


@pytest.mark.parametrize(("delay", "told"), [(2, 1), (3, 1), (4, 1), (2, None), (3, None)])
def test_the_noise_is_measured_past_the_copies_of_the_start(delay: int, told: int | None) -> None:
    """The camera's latency line starts with delay + 1 copies of one measurement: told less,
    the probe's still phase (told + 5 frames) would count them as frames with no noise.
    Frames equal to the one before are no noise sample, so sigma comes out right from the
    frames after them (40 features, 0.5 px: within 20 %)."""
    rng = np.random.default_rng(delay)
    J = rng.normal(scale=300.0, size=(40, 3))
    first = J @ np.zeros(3) + rng.normal(0.0, 0.5, 40)
    line, q = deque([first] * (delay + 1), delay + 1), np.zeros(3)
    probe = Probe(np.full(3, 0.1), delay=told or 0, meter=DelayMeter(told=told))
    while probe.noise_px == 0.0:
        u = probe.step(q, line[0])
        assert u is not None and not np.any(u), "still phase over with no noise measured"
        line.append(J @ q + rng.normal(0.0, 0.5, 40))
    assert probe.noise_px == pytest.approx(0.5, rel=0.2)


def test_a_told_delay_the_probe_confirms_leaves_the_probe_as_it_was() -> None:
    """Told the truth, the probe keeps its schedule and its block reads (no re-read, no J0 of
    the fit), and nothing is said."""
    with warnings.catch_warnings():
        warnings.simplefilter("error", LatencyWarning)
        agent = _probe(2, 2, 0, sigma=0.0)  # noise-free: no block is repeated faster
    probe = agent._state.memory["probe"]
    assert probe.measured == 2 and probe.jacobian is None and probe.finish_at is None
    # 2 + 5 still frames, 3 axes of 2 + 3 frames: the hand-over on frame 22
    assert agent._state.frame == 2 + 5 + 3 * 5


def test_the_fit_dates_the_response_and_refuses_what_it_cannot_explain() -> None:
    """fit_delay on noise-free frames: each delay found exactly, a told one refuted; a told
    delay that fits nearly as well as the best kept; a still robot (nothing to date) and a
    told delay beyond MAX_DELAY handled."""
    rng = np.random.default_rng(4)
    q = np.zeros((40, 2))
    q[10:] += [0.01, 0.0]  # axis 0 steps at frame 10, axis 1 ramps from frame 20
    q[20:, 1] = 0.002 * np.arange(1, 21)
    G = rng.normal(scale=300.0, size=(3, 2))
    frames = np.arange(5, 40)
    for d in range(MAX_DELAY + 1):
        s = (q[np.maximum(frames - d, 0)] - q[0]) @ G.T + 7.0
        assert fit_delay(q, s, frames, None).delay == d
        assert fit_delay(q, s, frames, (d + 1) % (MAX_DELAY + 1)).delay == d
    # features halfway between delays 2 and 3, a little nearer 2: told 3, the fit keeps it
    s = sum(w * (q[np.maximum(frames - d, 0)] - q[0]) for w, d in ((0.52, 2), (0.48, 3))) @ G.T
    assert fit_delay(q, s, frames, None).delay == 2
    near = fit_delay(q, s, frames, 3)
    assert near.delay == 3 and near.best == 2 and 0 < near.lr <= DELAY_LR
    still = fit_delay(np.zeros((40, 2)), rng.normal(size=(35, 3)), frames, 1)
    assert still.delay is None and still.r2 < 1e-9  # nothing moved: inconclusive
    s = (q[np.maximum(frames - 3, 0)] - q[0]) @ G.T
    far = fit_delay(q, s, frames, MAX_DELAY + 4)  # the told delay is fitted too
    assert len(far.rss) == MAX_DELAY + 5 and far.delay == 3
    with pytest.raises(ValueError, match="one feature row per frame"):
        fit_delay(q, s[:-1], frames, None)


def test_a_zoom_change_during_the_probe_is_not_dated_as_motion() -> None:
    """The features scale by 4 on frame 12 (the desired ones at once, the measured ones a
    latency later): the fit reads the frames before the goal changed, and finds the delay."""
    agent = GaussNewtonAgent(
        RLSEstimator(), action_space=SPACE, feature_delay=1, settle_frames=3, dt=T
    )
    plant = LaggedPlant(2, 0.1, 0)
    centre, zoom = np.full(4, 100.0), deque([1.0] * 3, 3)  # zoom of the frame each s shows

    def observe(k: int) -> dict[str, np.ndarray]:
        obs = plant.observe()
        obs["achieved_goal"] = centre + zoom[0] * (obs["achieved_goal"] - centre)
        obs["desired_goal"] = centre + zoom[-1] * (np.full(4, 90.0) - centre)
        return obs

    obs = observe(0)
    agent.reset(obs)
    with pytest.warns(LatencyWarning, match="delay of 2 frames"):
        for k in range(1, 60):
            plant.step(agent.act(obs))
            zoom.append(4.0 if k >= 12 else 1.0)
            obs = observe(k)
            if agent._state.started:
                break
    assert agent._state.delay == 2


def test_feature_delay_none_needs_the_probe() -> None:
    with pytest.raises(ValueError, match="feature_delay must be an integer >= 0, got None"):
        GaussNewtonAgent(RLSEstimator(), J0=np.eye(3), feature_delay=None)


def _lap(latency: int, seed: int, **told: object) -> float:
    env = gym.make("uvs_gym/MicroTrajectory-v0", latency_frames=latency, trajectory="circle")
    agent = agents.make("rls-gauss-newton", env, **told)
    ep = run_episode(env, agent, seed)
    env.close()
    run = Run(
        "micro-trajectory", "uvs_gym/MicroTrajectory-v0", {}, "rls-gauss-newton", "trajectory"
    )
    metrics = episode_metrics(run, ep)
    assert ep.failed is None and metrics["lap_completed"]
    return float(metrics["accuracy_px"])


def test_an_agent_told_one_frame_on_a_three_frame_camera_tracks_as_if_told_three() -> None:
    """The micro stage's circle at latency 3: told 1 (and the factory's settle for 1), the
    agent measures 3 and tracks the lap within 10 % of the agent told 3 (seeds 0-1); told 1
    and kept at 1 it tracked at 2.7 px against 0.17 px."""
    for seed in (0, 1):
        truth = _lap(3, seed)
        with pytest.warns(LatencyWarning, match="delay of 3 frames; the agent was told 1"):
            told_one = _lap(3, seed, feature_delay=1, settle_frames=3)
        assert told_one <= 1.1 * truth, (seed, told_one, truth)


def _ramp(start: int = 1) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Encoders of 30 frames, axis 0 moving from frame ``start`` on, axis 1 never (at an
    offset from 0), and the frames 0-29."""
    q = np.zeros((30, 2)) + [0.3, -0.2]
    q[start:, 0] += 0.01 * np.arange(1, 31 - start)
    return q, q[:, :1] * 0.0, np.arange(30)


def test_the_fit_reports_its_figures_in_every_outcome() -> None:
    """Inconclusive, the told delay kept, or the best taken: the fit gives the candidate with
    the least residual, the residual of every candidate (with its 1e-3 px floor per value),
    the share of variance explained and the likelihood ratio (0 told nothing)."""
    rng = np.random.default_rng(0)
    q, _, frames = _ramp()
    G = np.array([[300.0], [-120.0], [40.0]])
    exact = (q[np.maximum(frames - 2, 0), :1] - q[0, :1]) @ G.T
    slow = np.zeros((30, 1))
    slow[1:, 0] = 1e-4 * np.arange(1, 30)  # a one-frame shift moves the features 0.03 px
    near = (slow[np.maximum(frames - 2, 0)] - slow[0]) @ G.T + rng.normal(0, 0.05, (30, 3))
    still = np.full((30, 3), 5.0)  # the robot moved, the features did not: nothing to date
    cases = [(still, q[:, :1], None, None), (near, slow, 1, 1), (exact, q[:, :1], None, 2)]
    for s, qq, told, expected in cases:
        fit = fit_delay(qq, s, frames, told)
        assert fit.delay == expected
        assert len(fit.rss) == MAX_DELAY + 1 and fit.best == int(np.argmin(fit.rss))
        total = float(np.sum((s - s.mean(axis=0)) ** 2)) + s.size * 1e-6
        assert fit.r2 == pytest.approx(1.0 - fit.rss[fit.best] / total)
        lr = 0.0 if told is None else s.size * np.log(fit.rss[told] / fit.rss[fit.best])
        assert fit.lr == pytest.approx(lr, abs=1e-12)
    assert fit_delay(q[:, :1], exact, frames, None).rss[2] == pytest.approx(exact.size * 1e-6)
    assert fit_delay(q[:, :1], still, frames, None).r2 <= 0.0  # no variance: none explained
    kept = fit_delay(slow, near, frames, 1)
    assert kept.best != 1, "the case must test a told delay kept over a better fit"


def test_the_fit_reads_the_encoders_from_the_first_frame() -> None:
    """Motion from frame 1 on: the fit's Jacobian is exact (the frames before the delay show
    frame 0, nothing later), and an axis that never moved, parked away from 0, has a zero
    column."""
    q, _, frames = _ramp(start=1)
    G = np.array([[300.0, 0.0], [-120.0, 0.0], [40.0, 0.0]])
    for d in (0, 1, 3):
        s = (q[np.maximum(frames - d, 0)] - q[0]) @ G.T + 9.0
        assert fit_delay(q, s, frames, None).delay == d
        np.testing.assert_allclose(fit_jacobian(q, s, frames, d), G, atol=1e-6)


def test_the_fit_refuses_frames_it_cannot_pair() -> None:
    q, s, frames = _ramp()
    s = np.zeros((30, 3))
    for bad_q, bad_s, bad_frames in (
        (q, s[:-1], frames),  # one feature row short
        (q, s[:0], frames[:0]),  # no frame
        (q[:, 0], s, frames),  # encoders not one row per frame
        (q[:29], s, frames),  # the last frame's encoders missing
    ):
        with pytest.raises(ValueError, match="one feature row per frame"):
            fit_delay(bad_q, bad_s, bad_frames, None)
    one = fit_delay(q, s[:1], frames[:1], None)  # one frame is data, if too little to date
    assert one.delay is None


def test_the_meter_pairs_held_frames_with_the_frame_they_show() -> None:
    """A dropped frame holds the last valid features (the first frame shows itself): the fit
    reads only valid frames, and a pair's encoders are those ``delay`` frames before the frame
    its features show (at least frame 0); its feature change is end minus start."""
    meter = DelayMeter(told=1)
    assert meter.decide() is None  # nothing driven yet
    q = [np.array([0.0]), np.array([0.1]), np.array([0.3]), np.array([0.6]), np.array([1.0])]
    s = [np.array([float(k), 2.0 * k]) for k in range(5)]
    for k, valid in enumerate((False, True, True, False, False)):
        meter.observe(q[k], s[k], valid)
        if k == 1:
            meter.moving(0)
    meter.observe(np.array([1.5]), np.array([5.0, 10.0]), True)
    np.testing.assert_array_equal(meter._frames(), [0, 1, 2, 5])
    dq, ds = meter.pair(1, 3, 0)  # frame 3 shows frame 2
    np.testing.assert_allclose(dq, q[2] - q[1])
    np.testing.assert_allclose(ds, s[3] - s[1])
    dq, _ = meter.pair(1, 4, 0)  # frame 4 still shows frame 2
    np.testing.assert_allclose(dq, q[2] - q[1])
    dq, _ = meter.pair(2, 5, 3)  # frames 2 - 3 (before the start: frame 0) and 5 - 3
    np.testing.assert_allclose(dq, q[2] - q[0])


def test_the_meter_judges_against_the_delay_it_was_told() -> None:
    """The meter's decision is fit_delay's with its told delay: on motion too slow to tell
    one frame from another (at 0.05 px noise), the told delay stands over a better fit."""
    rng = np.random.default_rng(0)
    G = np.array([[300.0], [-120.0], [40.0]])
    for told in (1, 3):
        meter = DelayMeter(told=told)
        qs = []
        for k in range(30):
            qk = np.array([1e-4 * max(k - 2, 0)])
            qs.append(qk)
            shown = qs[max(k - 2, 0)]
            meter.observe(qk, (shown @ G.T) + rng.normal(0, 0.05, 3), True)
            if k == 2:
                meter.moving(0)
        assert meter.decide() == told
        assert meter.fit is not None and meter.fit.best != told


@pytest.mark.parametrize(("delay", "told"), [(4, 1), (4, None), (2, None)])
def test_a_delay_measured_anew_takes_sigma_from_every_probe_frame(
    delay: int, told: int | None
) -> None:
    """Told 1 at a 4-frame latency, one pair of still frames is left past the copies of the
    start, told nothing none (sigma 0, and the estimator's excitation threshold with it): the
    probe that measured the delay anew takes sigma from the fit's residual over every probe
    frame, the plant's 0.3 px within 25 % (3 seeds)."""
    for seed in range(3):
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            agent = _probe(delay, told, seed, sigma=0.3)
        assert len(caught) == (told is not None)  # told 1: the LatencyWarning
        probe = agent._state.memory["probe"]
        assert probe.jacobian is not None  # measured anew
        assert agent._state.noise_px == pytest.approx(0.3, rel=0.25), seed


def test_fit_noise_is_the_residual_per_degree_of_freedom() -> None:
    rng = np.random.default_rng(1)
    q, _, frames = _ramp()
    s = (q[np.maximum(frames - 1, 0), :1] - q[0, :1]) @ np.array([[300.0, -80.0]]) + rng.normal(
        0.0, 0.5, (30, 2)
    )
    sigma = fit_noise(q, s, frames, 1)
    coef = np.linalg.lstsq(
        np.column_stack([np.ones(30), q[np.maximum(frames - 1, 0), 0] - q[0, 0]]), s, rcond=None
    )
    assert sigma == pytest.approx(np.sqrt(coef[1].sum() / (2 * (30 - 2))))
    assert fit_noise(q, s[:2], frames[:2], 0) == 0.0  # 2 frames, offset and gain: none left
