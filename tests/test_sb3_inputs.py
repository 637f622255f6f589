"""What a learned baseline trains on: the per-episode draws of :class:`Conditions`, the step
direction of :class:`RandomStep` and the layout of :class:`History` (newest first).

Each test pins the ranges and the layout exactly enough that shifting a bound by one (an
exclusive ``integers(low, high)``), halving an angle range or reversing a buffer's roll fails
it. Every draw comes from a seeded generator.
"""

from __future__ import annotations

from itertools import pairwise
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from scipy import stats

pytest.importorskip("stable_baselines3")

import uvs_gym
from agents.sb3 import HistoryObservation, HistorySpec, RandomStep, make_env
from agents.sb3.conditions import (
    Conditions,
    RandomConditions,
    default_conditions,
    env_settings,
    outside,
)
from agents.sb3.history import History
from uvs_gym.trajectories import REFERENCES

MICRO = "uvs_gym/MicroPosition-v0"
TRAJECTORY = "uvs_gym/MicroTrajectory-v0"
PA10 = "uvs_gym/PA10ShapeAlign-v0"
PA10_TRAJECTORY = "uvs_gym/PA10Trajectory-v0"
N_DRAWS = 2000
# every drawn argument, with ranges wide enough that the zoom change is rarely clipped
WIDE = Conditions(
    noise_px=(0.1, 0.6),
    latency_frames=(0, 3),
    dropout_prob=(0.05, 0.3),
    dropout_share=0.3,
    zoom=(0.01, 100.0),
    zoom_change_prob=0.3,
    zoom_change_s=(0.3, 3.0),
    zoom_change_ratio=(0.5, 4.0),  # not symmetric in log: dividing by it would show
    trajectory=("square", "circle", "sine"),
    n_p=(0.4, 7.0),
    fixed={"terminate_on_success": False},
)


def _draws(conditions: Conditions, n: int = N_DRAWS, seed: int = 0) -> list[dict[str, Any]]:
    rng = np.random.default_rng(seed)
    return [conditions.draw(rng) for _ in range(n)]


def _assert_spans(values: Any, low: float, high: float, name: str) -> None:
    """Every value in [low, high], and both ends reached within 3 % of the range."""
    v = np.asarray(values, dtype=np.float64)
    tol = 0.03 * (high - low)
    assert np.all((v >= low) & (v <= high)), f"{name} outside [{low}, {high}]"
    assert v.min() < low + tol and v.max() > high - tol, f"{name} spans {v.min()}-{v.max()}"


def _assert_log_uniform(values: Any, low: float, high: float, name: str) -> None:
    """Log-uniform on [low, high]: the ends reached in log scale, and a KS test of the logs
    against the uniform law (a linear-uniform draw on these ranges fails it by far)."""
    logs = np.log(np.asarray(values, dtype=np.float64))
    _assert_spans(logs, np.log(low), np.log(high), name)
    fit = stats.kstest(logs, stats.uniform(np.log(low), np.log(high) - np.log(low)).cdf)
    assert fit.pvalue > 1e-3, f"{name} is not log-uniform (KS p = {fit.pvalue:.2g})"


def _share_near(flags: Any, p: float, name: str) -> None:
    """The share of True in ``flags`` within 4 binomial standard deviations of ``p``."""
    f = np.asarray(flags, dtype=bool)
    sd = np.sqrt(p * (1 - p) / f.size)
    assert abs(f.mean() - p) < 4 * sd, f"{name}: share {f.mean():.3f}, expected {p}"


# -- Conditions.draw ----------------------------------------------------------------------
@pytest.mark.parametrize(
    ("bounds", "expected"), [((0, 3), {0, 1, 2, 3}), ((2, 2), {2}), ((1, 2), {1, 2})]
)
def test_drawn_latencies_cover_every_integer_of_the_range_uniformly(
    bounds: tuple[int, int], expected: set[int]
) -> None:
    latencies = [d["latency_frames"] for d in _draws(Conditions(latency_frames=bounds))]
    assert all(isinstance(v, int) for v in latencies)
    assert set(latencies) == expected
    for value in expected if len(expected) > 1 else ():
        _share_near(np.equal(latencies, value), 1 / len(expected), f"latency {value}")


def test_drawn_noise_and_dropouts_span_their_ranges_in_their_share_of_episodes() -> None:
    draws = _draws(WIDE)
    _assert_spans([d["noise_px"] for d in draws], 0.1, 0.6, "noise_px")
    _share_near([d["noise_px"] < 0.35 for d in draws], 0.5, "noise_px below the middle")
    dropout = np.array([d["dropout_prob"] for d in draws])
    dropped = dropout > 0.0
    _share_near(dropped, 0.3, "episodes with dropouts")
    _assert_spans(dropout[dropped], 0.05, 0.3, "dropout_prob")
    assert all(isinstance(d["dropout_prob"], float) for d in draws)
    for share, expected in ((0.0, False), (1.0, True)):
        always = _draws(Conditions(dropout_prob=(0.1, 0.2), dropout_share=share), 200)
        assert all((d["dropout_prob"] > 0.0) is expected for d in always)


def test_drawn_trajectories_and_speeds_cover_the_names_and_the_log_range() -> None:
    draws = _draws(WIDE)
    names = [d["trajectory"] for d in draws]
    assert set(names) == set(WIDE.trajectory or ())
    for name in set(names):
        _share_near(np.equal(names, name), 1 / 3, f"trajectory {name}")
    _assert_log_uniform([d["n_p"] for d in draws], 0.4, 7.0, "n_p")


def test_drawn_zoom_and_its_change_span_their_ranges_and_the_change_stays_in_the_zoom_range() -> (
    None
):
    draws = _draws(WIDE)
    zooms = np.array([d["zoom"] for d in draws])
    _assert_log_uniform(zooms, 0.01, 100.0, "zoom")
    changed = np.array(["zoom_schedule" in d for d in draws])
    _share_near(changed, 0.3, "episodes with a zoom change")
    schedules = [d["zoom_schedule"] for d in draws if "zoom_schedule" in d]
    assert all(len(s) == 1 for s in schedules)
    at = np.array([s[0][0] for s in schedules])
    new = np.array([s[0][1] for s in schedules])
    _assert_spans(at, 0.3, 3.0, "zoom change time")
    ratio = new / zooms[changed]
    inside = (new > 0.01) & (new < 100.0)  # not clipped at the zoom range
    assert inside.mean() > 0.9
    _assert_log_uniform(ratio[inside], 0.5, 4.0, "zoom change ratio")

    # on the study's zoom range the change is clipped into it, at both ends
    study = Conditions(zoom=(0.9, 4.5), zoom_change_prob=1.0, zoom_change_ratio=(0.25, 4.0))
    new = np.array([d["zoom_schedule"][0][1] for d in _draws(study)])
    assert np.all((new >= 0.9) & (new <= 4.5))
    assert np.any(new == 0.9) and np.any(new == 4.5)
    assert not any("zoom_schedule" in d for d in _draws(Conditions(zoom=(0.9, 4.5)), 200))


def test_draw_returns_the_fixed_kwargs_and_draws_only_what_is_not_none() -> None:
    rng = np.random.default_rng(5)
    keys = {"terminate_on_success", *WIDE.drawn()}
    draws = [WIDE.draw(rng) for _ in range(50)]
    assert all(set(d) | {"zoom_schedule"} == keys for d in draws)  # the schedule: some
    assert all(d["terminate_on_success"] is False for d in draws)
    assert WIDE.fixed == {"terminate_on_success": False}  # not written into
    assert set(WIDE.drawn()) == {
        "noise_px",
        "latency_frames",
        "dropout_prob",
        "trajectory",
        "n_p",
        "zoom",
        "zoom_schedule",
    }
    none = Conditions(noise_px=None, latency_frames=None, dropout_prob=None, fixed={"a": 1})
    assert none.drawn() == [] and none.draw(rng) == {"a": 1}
    assert Conditions(zoom=(1.0, 2.0)).drawn()[-1] == "zoom"
    # the same seed, the same episodes
    assert _draws(WIDE, 20, seed=9) == _draws(WIDE, 20, seed=9) != _draws(WIDE, 20, seed=10)


def test_conditions_round_trip_through_the_model_metadata() -> None:
    meta = WIDE.to_meta()
    assert meta["latency_frames"] == [0, 3] and meta["trajectory"] == ["square", "circle", "sine"]
    assert Conditions.from_meta(meta) == WIDE


def test_conditions_accept_closed_ranges_and_refuse_bad_ones_by_name() -> None:
    edges = Conditions(noise_px=(0.3, 0.3), latency_frames=(2, 2), dropout_share=1.0)
    assert {d["noise_px"] for d in _draws(edges, 20)} == {0.3}
    Conditions(noise_px=(0.0, 0.0), dropout_share=0.0, zoom=(2.0, 2.0), zoom_change_prob=1.0)
    bad: list[tuple[dict[str, Any], str]] = [
        ({"noise_px": (0.5, 0.2)}, "noise_px"),
        ({"noise_px": (-0.1, 0.2)}, "noise_px"),
        ({"noise_px": (0.1,)}, "noise_px"),
        ({"dropout_prob": (0.3, 0.1)}, "dropout_prob"),
        ({"zoom": (2.0, 1.0)}, "zoom"),
        ({"n_p": (-1.0, 2.0)}, "n_p"),
        ({"zoom_change_s": (3.0, 0.3)}, "zoom_change_s"),
        # the log-uniform ranges need low > 0
        ({"zoom": (0.0, 2.0)}, "zoom"),
        ({"n_p": (0.0, 7.0)}, "n_p"),
        ({"zoom_change_ratio": (0.0, 4.0)}, "zoom_change_ratio"),
        ({"zoom_change_ratio": (4.0, 0.25)}, "zoom_change_ratio"),
        ({"latency_frames": (3, 1)}, "latency_frames"),
        ({"latency_frames": (-1, 2)}, "latency_frames"),
        ({"dropout_share": 1.5}, "dropout_share"),
        ({"dropout_share": -0.1}, "dropout_share"),
        ({"zoom_change_prob": 1.01}, "zoom_change_prob"),
        ({"fixed": {"noise_px": 0.2}}, r"\['noise_px'\].*fix"),
    ]
    for kwargs, match in bad:
        with pytest.raises(ValueError, match=match):
            Conditions(**kwargs)
    Conditions(noise_px=None, fixed={"noise_px": 0.2})  # fixed and not drawn: fine


@pytest.mark.parametrize(
    ("env_id", "expected"),
    [
        (MICRO, {"zoom": (0.9, 4.5), "zoom_change_prob": 0.5, "zoom_change_ratio": (0.25, 4.0)}),
        (
            TRAJECTORY,
            {
                "trajectory": tuple(REFERENCES),
                "n_p": (0.4, 7.0),
                "zoom": (0.9, 4.5),
                "zoom_change_prob": 0.3,
                "zoom_change_ratio": (1 / 1.5, 1.5),
            },
        ),
        (PA10_TRAJECTORY, {"trajectory": tuple(REFERENCES), "n_p": (0.4, 7.0)}),
        (PA10, {}),
    ],
)
def test_default_conditions_are_the_studys_per_task_and_never_draw_a_fixed_argument(
    env_id: str, expected: dict[str, Any]
) -> None:
    study = {"noise_px": (0.0, 0.6), "latency_frames": (0, 3), "dropout_prob": (0.0, 0.3)}
    assert default_conditions(env_id) == Conditions(**{**study, **expected})
    for name in Conditions().drawn() + [n for n in ("trajectory", "n_p") if n in expected]:
        fixed = default_conditions(env_id, {name: 0.1})
        assert getattr(fixed, name) is None and name not in fixed.drawn()
        assert fixed.fixed == {name: 0.1}
    if "zoom" in expected:
        for name in ("zoom", "zoom_schedule"):
            fixed = default_conditions(env_id, {name: 2.0 if name == "zoom" else [(1.0, 2.0)]})
            assert fixed.zoom is None and fixed.zoom_change_prob == 0.0
            assert not {"zoom", "zoom_schedule"} & set(fixed.drawn())
            assert fixed.trajectory == expected.get("trajectory")


def test_random_conditions_builds_each_episode_with_its_draw_deterministically() -> None:
    conditions = Conditions(zoom=(0.9, 4.5), zoom_change_prob=0.5, fixed={"max_episode_steps": 7})

    def episodes(first_seed: int | None, n: int = 6) -> list[tuple[Any, ...]]:
        env = RandomConditions(MICRO, conditions)
        out = []
        for k in range(n):
            obs, _ = env.reset(seed=first_seed if k == 0 else None)
            drawn, built = dict(env.drawn), env_settings(env)
            assert drawn["max_episode_steps"] == 7 and env.spec is not None
            assert all(built[name] == drawn[name] for name in ("noise_px", "latency_frames"))
            assert built["zoom"] == drawn["zoom"] and built["dropout_prob"] == drawn["dropout_prob"]
            assert built["zoom_schedule"] == [list(z) for z in drawn.get("zoom_schedule", [])]
            out.append(
                (tuple(sorted((k, str(v)) for k, v in drawn.items())), tuple(obs["achieved_goal"]))
            )
        return out

    a = episodes(3)
    assert a == episodes(3) and a != episodes(4)
    assert len({draw for draw, _ in a}) == len(a)  # a new draw, and a new start, per episode
    assert len({start for _, start in a}) == len(a)
    unseeded = RandomConditions(MICRO, conditions)
    unseeded.env.unwrapped.reset(seed=3)  # the first draws come from the env's generator
    again = RandomConditions(MICRO, conditions)
    again.env.unwrapped.reset(seed=3)
    for e in (unseeded, again):
        e.reset()
    assert unseeded.drawn == again.drawn


def test_random_conditions_keeps_the_fixed_kwargs_options_and_spaces_and_never_repeats() -> None:
    small: dict[str, Any] = {"image_size": (320, 240)}  # changes the feature spaces
    env = RandomConditions(MICRO, Conditions(fixed=small))
    assert env.observation_space == gym.make(MICRO, **small).observation_space
    env.reset(seed=0)  # the first env's spaces are those of every episode
    trajectory = RandomConditions(TRAJECTORY, Conditions(noise_px=None, fixed={"noise_px": 0.0}))
    obs, _ = trajectory.reset(seed=1, options={"start_px": [300.0, 200.0]})
    assert np.linalg.norm(obs["achieved_goal"] - [300.0, 200.0]) < 1.0  # the option took

    class Resized(Conditions):
        def draw(self, rng: np.random.Generator) -> dict[str, Any]:
            return dict(small)

    with pytest.raises(ValueError, match="other spaces than the first env"):
        RandomConditions(MICRO, Resized()).reset(seed=0)
    # no two episodes alike: 70 episodes of one env (nothing drawn: the episode seeds alone
    # tell them apart), 70 envs seeded by their own generator
    one = RandomConditions(MICRO, Conditions(noise_px=None, latency_frames=None, dropout_prob=None))
    noise = Conditions(latency_frames=None, dropout_prob=None)
    starts = [tuple(one.reset(seed=0 if i == 0 else None)[0]["achieved_goal"]) for i in range(70)]
    assert len(set(starts)) == 70
    firsts = set()
    for i in range(70):
        fresh = RandomConditions(MICRO, noise)
        fresh.env.unwrapped.reset(seed=i)
        fresh.reset()
        firsts.add(fresh.drawn["noise_px"])
    assert len(firsts) == 70


def test_env_defaults_and_settings_are_the_public_ones_of_each_task() -> None:
    common_names = set(uvs_gym.env_defaults(PA10)) & set(uvs_gym.env_defaults(MICRO))
    assert set(uvs_gym.env_defaults(MICRO)) - common_names == {
        "zoom",
        "step_px",
        "zoom_schedule",
    }
    assert set(uvs_gym.env_defaults(PA10)) - common_names == {"K", "camera_bump", "distractors"}
    with pytest.raises(ValueError, match="'Pendulum-v1' is not one of"):
        uvs_gym.env_defaults("Pendulum-v1")
    common: dict[str, Any] = {
        "features": "model",
        "noise_px": 0.0,
        "latency_frames": 2,
        "dropout_prob": 0.1,
    }
    kwargs: dict[str, Any] = {**common, "n_p": 3.0, "trajectory": "sine", "zoom": 2.0}
    micro = gym.make(TRAJECTORY, **kwargs, zoom_schedule=[(1.0, 3.0)])
    assert env_settings(micro) == {**kwargs, "zoom_schedule": [[1.0, 3.0]]}
    assert env_settings(gym.make(PA10, **common)) == common
    assert env_settings(gym.make("Pendulum-v1")) == {}  # another env: no settings to compare
    assert uvs_gym.env_defaults(MICRO)["step_px"] == (50.0, 50.0)
    assert uvs_gym.env_defaults(MICRO)["noise_px"] == 0.2


def test_outside_names_each_setting_beyond_what_the_conditions_trained_over() -> None:
    conditions = default_conditions(TRAJECTORY, {"terminate_on_success": False})
    defaults = uvs_gym.env_defaults(TRAJECTORY)
    inside = {"noise_px": 0.6, "latency_frames": 0, "zoom": 4.5, "trajectory": "sine"}
    assert (
        outside(conditions, {**inside, "n_p": 7.0, "zoom_schedule": [[1.0, 2.0]]}, defaults) == []
    )
    assert outside(conditions, {"features": "model", "terminate_on_success": False}, defaults) == []
    cases = {
        "noise_px": (0.61, "noise_px=0.61 (trained over 0-0.6)"),
        "latency_frames": (4, "latency_frames=4 (trained over 0-3)"),
        "n_p": (0.39, "n_p=0.39 (trained over 0.4-7)"),
        "zoom": (0.8, "zoom=0.8 (trained over 0.9-4.5)"),
        "trajectory": ("star", "trajectory='star' (trained on"),
        "features": ("pixels", "features='pixels' (trained at 'model')"),
        "terminate_on_success": (True, "terminate_on_success=True (trained at False)"),
    }
    for name, (value, phrase) in cases.items():
        (said,) = outside(conditions, {**inside, name: value}, defaults)
        assert said.startswith(phrase), said
    still = Conditions(zoom=(0.9, 4.5))
    (said,) = outside(still, {"zoom_schedule": [[1.0, 2.0]]}, defaults)
    assert "trained without zoom changes" in said
    assert outside(still, {"zoom_schedule": []}, defaults) == []
    scheduled = Conditions(fixed={"zoom_schedule": [(1.0, 2.0)]})
    assert outside(scheduled, {"zoom_schedule": [[1.0, 2.0]]}, defaults) == []
    assert outside(Conditions(), {"unknown_setting": 3}, {}) == []  # nothing to compare with


# -- RandomStep ---------------------------------------------------------------------------
class _Options(gym.Wrapper[Any, Any, Any, Any]):
    """Keeps the reset options it was last given."""

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> Any:
        self.options = options
        return self.env.reset(seed=seed, options=options)


def _random_step() -> RandomStep:
    return RandomStep(_Options(gym.make(MICRO, noise_px=0.0)))


def _step_px(env: RandomStep) -> np.ndarray:
    """The episode's image step, as RandomStep asked for it (the ``step_px`` reset option)."""
    return np.array(env.get_wrapper_attr("options")["step_px"], dtype=np.float64)


def test_random_step_directions_cover_all_four_quadrants_at_the_same_length() -> None:
    env = _random_step()
    length = np.hypot(50.0, 50.0)
    steps = []
    for seed in range(20):
        obs, _ = env.reset(seed=seed)
        step = _step_px(env)
        np.testing.assert_allclose(obs["desired_goal"] - obs["achieved_goal"], step, atol=1e-6)
        steps.append(step)
    xy = np.array(steps)
    np.testing.assert_allclose(np.linalg.norm(xy, axis=1), length, rtol=1e-12)
    quadrants = {(bool(x > 0), bool(y > 0)) for x, y in xy}
    assert quadrants == {(True, True), (True, False), (False, True), (False, False)}
    # seeded, then unseeded resets: the same directions from the same seed, whatever came
    # before (a fresh env against one after 20 episodes), and a new one each time
    again = _random_step()
    for e in (env, again):
        e.reset(seed=21)
    np.testing.assert_array_equal(_step_px(env), _step_px(again))
    for _ in range(3):
        env.reset()
        again.reset()
        np.testing.assert_array_equal(_step_px(env), _step_px(again))
    assert len({tuple(env.reset()[0]["desired_goal"]) for _ in range(3)}) == 3
    with pytest.raises(ValueError, match="step_px"):
        RandomStep(gym.make(PA10))


# -- History ------------------------------------------------------------------------------
def _expected_history(
    k: int, units: list[np.ndarray], plain: list[dict[str, np.ndarray]]
) -> np.ndarray:
    """The history after ``len(units)`` steps, from the actions and the observations of a
    plain rollout: the last ``k`` clipped actions, then the last ``k`` encoder, feature and
    goal changes, each block newest first (zeros before the episode's start)."""
    t = len(units)
    newest_first = [t - i for i in range(k)]  # step numbers 1..t; <= 0: before the start

    def block(of: Any) -> np.ndarray:
        return np.concatenate([of(j) if j >= 1 else np.zeros_like(of(1)) for j in newest_first])

    def change(key: str) -> Any:
        return lambda j: plain[j][key] - plain[j - 1][key]

    return np.concatenate(
        [
            block(lambda j: np.clip(units[j - 1], -1.0, 1.0)),
            block(change("observation")),
            block(change("achieved_goal")),
            block(change("desired_goal")),
        ]
    )


@pytest.mark.parametrize("latency", [2, 3])
def test_history_pins_actions_and_their_effect_newest_first_under_latency(latency: int) -> None:
    """k = 4 at 2-3 frames of latency on a moving reference: the wrapped env's vector equals,
    at every step of two episodes, the one built by hand from the same actions on the env
    without the history (rescaled the same way)."""
    k, n_steps = 4, 45  # the reference starts moving after 33 frames
    kwargs = {"latency_frames": latency, "n_p": 3.0, "terminate_on_success": False}
    env = make_env(TRAJECTORY, kwargs, history=HistorySpec(k, changes=True))
    plain_env = make_env(TRAJECTORY, kwargs)
    assert isinstance(env, HistoryObservation) and not isinstance(plain_env, HistoryObservation)
    # the bounds: an action within [-1, 1], a change within the range of what changed
    space: Any = plain_env.observation_space
    box: Any = env.observation_space["observation"]  # type: ignore[index]
    reach, span = (space[key].high - space[key].low for key in ("observation", "achieved_goal"))
    high = np.concatenate([np.ones(2 * k), np.tile(reach, k), np.tile(span, 2 * k)])
    np.testing.assert_array_equal(box.high, [*space["observation"].high, *high])
    np.testing.assert_array_equal(box.low, [*space["observation"].low, *-high])
    rng = np.random.default_rng(11)
    for seed in (4, 5):
        obs, _ = env.reset(seed=seed)
        plain = [plain_env.reset(seed=seed)[0]]
        np.testing.assert_array_equal(
            obs["observation"], [*plain[0]["observation"], *[0.0] * (8 * k)]
        )
        units: list[np.ndarray] = []
        for _ in range(n_steps):
            unit = rng.uniform(-1.3, 1.3, size=2)  # some outside [-1, 1]: clipped in the history
            units.append(unit)
            obs, *_ = env.step(unit)
            plain.append(plain_env.step(unit)[0])
            for key in ("achieved_goal", "desired_goal"):
                np.testing.assert_array_equal(obs[key], plain[-1][key])
            np.testing.assert_array_equal(obs["observation"][:2], plain[-1]["observation"])
            np.testing.assert_allclose(
                obs["observation"][2:], _expected_history(k, units, plain), rtol=0, atol=1e-12
            )
            assert env.observation_space.contains(obs)
        # what was checked moves: distinct rows in every block at the end, the goal included
        blocks = obs["observation"][2:].reshape(4, k, 2)
        for b in blocks:
            assert len({tuple(row) for row in b}) == k and np.all(b != 0.0)


@pytest.mark.parametrize("k", [1, 3])
def test_history_without_changes_holds_the_last_k_actions_newest_first(k: int) -> None:
    spec = HistorySpec(k)
    env = make_env(MICRO, {"latency_frames": 2}, history=spec)
    obs, _ = env.reset(seed=2)
    size = 2 + spec.size(2, 2)
    assert size == 2 + 2 * k and obs["observation"].shape == (size,)
    assert env.observation_space["observation"].shape == (size,)  # type: ignore[index]
    units = [np.array([0.1 * i, -1.5 + 0.2 * i]) for i in range(1, 6)]
    for t, unit in enumerate(units, start=1):
        obs, *_ = env.step(unit)
        past = [
            np.clip(units[t - 1 - i], -1.0, 1.0) if t - i >= 1 else np.zeros(2) for i in range(k)
        ]
        np.testing.assert_array_equal(obs["observation"][2:], np.concatenate(past))
        assert env.observation_space.contains(obs)


def test_history_reset_passes_the_options_on_and_bad_envs_are_refused() -> None:
    kwargs = {"latency_frames": 2}
    env = make_env(TRAJECTORY, kwargs, history=HistorySpec(2, changes=True))
    plain = make_env(TRAJECTORY, kwargs)
    options = {"start_px": [300.0, 200.0]}
    obs, _ = env.reset(seed=4, options=options)
    expected, _ = plain.reset(seed=4, options=options)
    np.testing.assert_array_equal(obs["achieved_goal"], expected["achieved_goal"])
    assert np.linalg.norm(obs["achieved_goal"] - [300.0, 200.0]) < 2.0  # the option took
    with pytest.raises(ValueError, match="a history needs a goal Dict observation"):
        HistoryObservation(gym.make("Pendulum-v1"), HistorySpec(1))


def test_history_changes_are_float64_differences_and_the_observation_keeps_its_dtype() -> None:
    """float32 observations (as SB3 may pass them): each change is the float64 difference of
    the two float32 values, not their float32 difference rounded to 24 bits."""
    h = History(HistorySpec(1, changes=True), 2, 2)

    def obs(q: list[float], s: list[float], g: list[float]) -> dict[str, np.ndarray]:
        keys = ("observation", "achieved_goal", "desired_goal")
        return {key: np.array(v, dtype=np.float32) for key, v in zip(keys, (q, s, g), strict=True)}

    path = [  # float32 values whose float32 differences are rounded
        obs([0.7, 0.1], [0.7, 3.0], [0.3, 0.9]),
        obs([1000.3, 0.2], [1000.3, 5.0], [2000.1, 1.0]),
        obs([0.9, 0.1], [0.1, 3.3], [0.7, 1.1]),
    ]
    h.reset(path[0])
    for before, after in pairwise(path):
        h.push(np.array([0.5, -0.25], dtype=np.float32), after)
        wide = {
            key: after[key].astype(np.float64) - before[key].astype(np.float64) for key in after
        }
        narrow = after["achieved_goal"][0] - before["achieved_goal"][0]  # float32
        assert wide["achieved_goal"][0] != np.float64(narrow)
        np.testing.assert_array_equal(
            h.vector(),
            [0.5, -0.25, *wide["observation"], *wide["achieved_goal"], *wide["desired_goal"]],
        )
    then = path[-1]
    augmented = h.augment(then)
    assert augmented["observation"].dtype == np.float32 and augmented["observation"].shape == (10,)


def test_history_spec_sizes_its_metadata_and_refuses_a_bad_k() -> None:
    assert [HistorySpec(0).size(2, 2), HistorySpec(3).size(2, 4)] == [0, 6]
    assert HistorySpec(3, changes=True).size(2, 4) == 3 * (2 + 2 + 2 * 4)
    assert HistorySpec(1, changes=True).changes  # k = 1 is enough for changes
    for spec in (HistorySpec(), HistorySpec(2), HistorySpec(4, changes=True)):
        assert spec.to_meta() == {"k": spec.k, "changes": spec.changes}
        assert HistorySpec.from_meta({"history": spec.to_meta()}) == spec
    empty: list[dict[str, Any]] = [{}, {"history": None}, {"history": {}}]
    for meta in empty:
        assert HistorySpec.from_meta(meta) == HistorySpec(0, False)
    assert HistorySpec.from_meta({"history": {"k": 2}}) == HistorySpec(2, False)
    for bad in (-1, True, 1.5, "2"):
        with pytest.raises(ValueError, match="history k="):
            HistorySpec(bad)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="changes need k >= 1"):
        HistorySpec(0, changes=True)


@pytest.mark.parametrize("env_id", uvs_gym.ENV_IDS)
def test_env_defaults_are_the_values_a_built_env_has(env_id: str) -> None:
    env = gym.make(env_id)
    try:
        unwrapped = env.unwrapped
        defaults = uvs_gym.env_defaults(env_id)
        for name in ("terminate_on_success", "latency_frames", "noise_px", "dropout_prob"):
            assert getattr(unwrapped, name) == defaults[name], name
    finally:
        env.close()
