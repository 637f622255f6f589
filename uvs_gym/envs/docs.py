"""What the env docstrings share, written once: the argument and info-key rows, the views and
the paragraphs that more than one ID has.

An env class's docstring is its own text with ``$name`` placeholders, which :func:`documented`
fills in, so ``help(env)`` still shows every table in full (the layout of Gymnasium's MuJoCo
envs, e.g. ``reacher_v5``). The arguments table is built from the constructor's signatures:
a row for each keyword argument, its default taken from the code.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable, Mapping
from string import Template
from typing import Any, NamedTuple, TypeVar


class Row(NamedTuple):
    """One table row: an argument (name, type, description) or an info key (name, type, meaning)."""

    name: str
    type: str
    text: str


def _by_name(*rows: Row) -> dict[str, Row]:
    return {row.name: row for row in rows}


# Every keyword argument of every ID, described once: the common ones (ServoEnv's), then the
# IDs' own. The defaults are not here: they come from the signatures.
ARGUMENTS: dict[str, Row] = _by_name(
    Row("features", "str", '"model" or "pixels" (notes)'),
    Row("noise_px", "float", "std of model features' noise, px"),
    Row("latency_frames", "int", "frames the features arrive late"),
    Row("reward_type", "str", '"dense" or "sparse" (Rewards)'),
    Row("success_px", "float", "success bound on the true error, px"),
    Row("terminate_on_success", "bool", "end the episode on success"),
    Row("render_mode", "str or None", '"human", "rgb_array", "depth_array"'),
    Row("render_camera", "str", 'view: "sensor" or "scene" (notes)'),
    Row("render_overlay", "bool", "draw s, s* and the goal on the view"),
    Row("render_size", "(int, int)", "(W, H) of the scene view, px"),
    Row("calibration_error", "float", "relative error of `calibration`"),
    Row("dropout_prob", "float", "chance a frame's measurement drops"),
    Row("image_size", "(int, int)", "sensor (W, H) in px, each 64-4096"),
    Row("K", "3x3 or None", "intrinsics; None: the thesis's K"),
    Row("camera_bump", "3 numbers", "mid-episode camera move (notes)"),
    Row("distractors", "int", "look-alike plates in view, 0-4"),
    Row("trajectory", "str or array", "name, (N, 2) px, ReferencePath (or its dict)"),
    Row("n_p", "float", "target advance per frame, px (> 0)"),
    Row("reference_size", "float or None", "size of a named reference, px"),
    Row("zoom", "float", "initial zoom, 0.75-11.25X"),
    Row("zoom_schedule", "list or None", "zoom changes, [(time_s, zoom), ...]"),
    Row("step_px", "float, pair", "goal offset from the start, px"),
)

# Every info key, described once: those of every ID (``COMMON_INFO_KEYS``), then the tasks'.
# ``error_m``'s row ends with each ID's own words on where the metres are measured.
_COMMON_INFO = (
    Row("is_success", "bool", "the true error `true_error_px` is below `success_px`"),
    Row("error_px", "float", "the observed error, norm(achieved_goal - desired_goal), px"),
    Row("true_error_px", "float", "the noise-free error of the current state, px (inf once lost)"),
    Row("error_m", "float", "`true_error_px`"),
    Row("features_valid", "bool", "the observed frame was measured: neither dropped nor lost"),
    Row(
        "features_lost", "bool", "the features left the view or could not be measured (terminates)"
    ),
    Row("time_s", "float", "simulated time, s"),
    Row("action_clipped", "bool", "the action was outside the action space and was clipped"),
)
COMMON_INFO_KEYS = tuple(row.name for row in _COMMON_INFO)
INFO_KEYS: dict[str, Row] = _by_name(
    *_COMMON_INFO,
    Row("on_trajectory", "bool", "the target moves along the reference: a frame of the lap"),
    Row("zoom", "float", "the microscope's current zoom, X"),
)

ACTION_CHECKS = """\
An action out of bounds is clipped and flagged (``info["action_clipped"]``); a non-finite one,
or one of the wrong shape, raises ValueError."""

# Paragraphs that more than one docstring has, by placeholder name.
PARAGRAPHS: dict[str, str] = {
    "action_checks": ACTION_CHECKS,
    "goal_layout": """\
A ``Dict`` in the goal-conditioned layout: ``observation``, ``achieved_goal`` and
``desired_goal`` (``compute_reward`` takes the last two).""",
    "rewards": """\
With e = norm(achieved_goal - desired_goal) in px, the observed error
(``info["error_px"]``):

- ``reward_type="dense"`` (default): -e;
- ``reward_type="sparse"``: -1 until e is below ``success_px``, 0 once it is.

``env.unwrapped.compute_reward(achieved_goal, desired_goal, info)`` gives the same, also on
batches (for hindsight relabelling).""",
    # -- the PA10 cell
    "pa10_camera": """\
The camera is 320x240 at 30 Hz, fx = fy = 1000 px, principal point (160, 120), with
``p_cam = R p_robot + t`` for the thesis's R and t = (0, 1, 2) m; the plate is about 1.88 m
away, so 1 px is about 1.9 mm on it. ``image_size`` and ``K`` change the sensor
(Arguments). One step is one camera frame (``dt`` = 1/30 s).""",
    "pa10_xz_actions": f"""\
``Box(-v_max, v_max, (3,), float32)``: velocity commands of the actuated joints, bounded by
the PA10-7C's speed limits. Each joint is a velocity servo (a first-order lag, saturation at
the joint's speed and torque limits).
{ACTION_CHECKS}

| Num | Action                                  | Min   | Max  | Joint | Unit  |
|-----|-----------------------------------------|-------|------|-------|-------|
| 0   | angular velocity of joint 2 (shoulder)  | -1    | 1    | S2    | rad/s |
| 1   | angular velocity of joint 4 (elbow)     | -2    | 2    | E1    | rad/s |
| 2   | angular velocity of joint 6 (wrist)     | -2 pi | 2 pi | W1    | rad/s |""",
    "pa10_pixels": """\
Features are bounded by -0.5 to 1.5 times the image size (-160 to 480 in x and -120 to 360
in y at 320x240). Pixels are OpenCV's: x right, y down, centres at integers.""",
    "pa10_xz_encoders": """\
``observation``: ``Box((3,), float64)``, the joint encoders, bounded by the joint limits
(+-94, +-137 and +-165 deg) plus 5%, as MuJoCo's joint limits are soft.

| Num | Observation      | Min   | Max  | Joint | Unit |
|-----|------------------|-------|------|-------|------|
| 0   | angle of joint 2 | -1.72 | 1.72 | S2    | rad  |
| 1   | angle of joint 4 | -2.51 | 2.51 | E1    | rad  |
| 2   | angle of joint 6 | -3.02 | 3.02 | W1    | rad  |""",
    "pa10_camera_note": """\
- ``image_size`` and ``K`` set the sensor; the default K is the thesis's scaled to the size,
  ``diag(W / 320, H / 240, 1) K``: the same field of view. K must have zero skew and its
  principal point in the image. Features, spaces, calibration, rendering and any named
  reference all follow.""",
    "camera_bump_note": """\
- ``camera_bump=(time_s, rotation_deg, translation_m)``: at ``time_s`` (> 0) the camera
  turns about its optical axis by ``rotation_deg`` (within +-90, from its x axis towards its
  y axis) and shifts along its x axis by ``translation_m`` (within +-0.2 m); model features
  and rendering follow it, ``calibration`` keeps the old pose (nobody recalibrates). Each
  reset puts the camera back.""",
    "distractors_note": """\
- ``distractors`` (0-4): look-alike plates (the same colour and size, other concavity
  layouts) fixed in view, kept 6 px off the start and the goal; pixel mode picks the taught
  plate among them by its canonical curve (thesis 4.3.2, ``uvs_gym.vision.match_shape``).""",
    "pa10_calibration_note": """\
- ``calibration_error`` (>= 0): at each reset, ``env.unwrapped.calibration`` (the coarse
  calibration handed to model-based agents) has fx, fy, the depth, |t| and the robot
  Jacobian's translational rows each scaled by 1 +/- the error (random signs).""",
    # -- the microassembly workstation
    "stage_actions": f"""\
``Box(-1.5e-3, 1.5e-3, (2,), float32)``: velocity commands of the x and y stages (z is
held). Each axis is a velocity servo (a lag, saturation at its speed and force limits).
{ACTION_CHECKS}

| Num | Action                 | Min     | Max    | Axis | Unit |
|-----|------------------------|---------|--------|------|------|
| 0   | velocity of the x axis | -1.5e-3 | 1.5e-3 | X    | m/s  |
| 1   | velocity of the y axis | -1.5e-3 | 1.5e-3 | Y    | m/s  |""",
    "stage_encoders": """\
``observation``: ``Box((2,), float64)``, the encoder readings in 50 nm steps, bounded by the
+-7.5 mm travel plus 5%.

| Num | Observation             | Min       | Max      | Axis | Unit |
|-----|-------------------------|-----------|----------|------|------|
| 0   | position of the x stage | -7.875e-3 | 7.875e-3 | X    | m    |
| 1   | position of the y stage | -7.875e-3 | 7.875e-3 | Y    | m    |""",
    "micro_pixels": """\
Features are bounded by -0.5 to 1.5 times the image size (-320 to 960 in x and -240 to 720
in y at 640x480). Pixels are OpenCV's: x right, y down, centres at integers.""",
    "zoom_schedule_note": """\
- ``zoom_schedule``: ``[(time_s, zoom), ...]`` (or a (k, 2) array) with increasing times
  > 0 s and zooms in range; each zoom holds from its time on.""",
    "micro_image_size_note": """\
- ``image_size``: the sensor's (W, H) in px over the same 4 mm wide field at 1X (a pixel is
  6.18 um x 640 / W at 1X). Below 640 px wide at 1X the 50 px window sees little of the tip
  and pixel-mode tracking is coarser: 0.46 px rms at 320x240 against 0.19 px at 640x480.""",
    "micro_features_note": """\
- ``features="model"`` projects the tip through the true camera and adds Gaussian noise of
  std ``noise_px`` (any finite value >= 0), clipped to the sensor (-0.5 to W - 0.5 px,
  likewise in y), so ``achieved_goal`` stays in the observation space. ``"pixels"`` tracks
  the tip on the rendered image with a 50x50 window (searching +-30 px per frame) started on
  it at reset; a zoom change rescales the tracker's template by the zoom ratio. ``noise_px``
  has no effect there.""",
    "micro_calibration_note": """\
- ``calibration_error`` (>= 0): at each reset, ``env.unwrapped.calibration`` (the coarse
  calibration handed to model-based agents) has fx, fy, the depth, |t|, the pixel size and
  the robot Jacobian's translational rows scaled by 1 +/- the error (random signs).""",
    # -- the trajectory IDs
    "own_reference": """\
- one's own: (N, 2) waypoints in px (finite, at least 2 points), a polyline closed when its
  first and last points coincide (``uvs_gym.trajectories.polyline``), or a
  ``uvs_gym.trajectories.ReferencePath``.""",
    "midway_target_table": """\
| Num | Observation                    | Unit |
|-----|--------------------------------|------|
| 0   | x of the current midway target | px   |
| 1   | y of the current midway target | px   |""",
    "lap_truncation": """\
After the 1 s lead-in and one lap of the reference, ceil(length / ``n_p``) frames (to its
end for an open one such as the sine); there is no registered step limit.""",
    "reference_size_note": """\
- ``reference_size`` sizes the named references only (the square's side, the circle's
  radius or the sine's amplitude; None: the defaults above); with waypoints it raises
  ValueError (scale the waypoints instead).""",
    # -- every ID: the notes on the common arguments that read the same for all
    "common_notes": """\
- ``latency_frames`` (an integer >= 0): ``achieved_goal`` is the measurement of that many
  frames ago.
- ``dropout_prob`` in [0, 1): the chance that a frame's measurement is dropped; the last
  valid features are held and ``info["features_valid"]`` is False, but the features are not
  lost and the episode goes on.
- Views are options of ``render`` only (the features never see them; in pixel mode they
  come from the raw ``camera_image()``). ``render_camera="sensor"`` is the image the
  features come from, at ``image_size``; with ``render_overlay`` the measured features s are
  drawn as green dots, the goal s* as red crosses and a shape's bitangents as blue lines, on
  a copy. ``"scene"`` is a third-person view of the arm or stage, the camera or microscope
  and the plate or gripper and, with ``render_overlay``, the goal as red spheres on the
  features' plane, at ``render_size``. ``render_mode="human"`` shows the view in a window at
  every reset and step (RuntimeError at construction where no window can open);
  ``"depth_array"`` gives the chosen camera's depth in m (no overlay).
- An argument of the wrong type raises TypeError, one out of range ValueError, both naming
  it; numpy scalars count as the Python numbers they hold. An unknown argument raises
  ValueError listing the valid ones.
- ``env.spec.to_json()`` works whatever the arguments: ``env.spec.kwargs`` holds them in JSON
  forms that the env takes as the same arguments (arrays and tuples as lists, a
  ``ReferencePath`` as its ``to_dict()``), so ``gym.make(EnvSpec.from_json(text))`` makes the
  same env.
- Copies are fresh envs, not snapshots: ``copy.deepcopy(env)`` and a ``pickle`` round trip
  (Gymnasium's ``EzPickle``, as in its MuJoCo envs) build a new env from the same arguments,
  keeping ``spec``. Taken mid-episode, the copy is at time 0, its ``step`` raises
  RuntimeError until ``reset``, and ``reset(seed=s)`` gives what a new env gives. To branch
  an episode, replay its seed and actions in a new env (they decide the episode).""",
}

E = TypeVar("E", bound=type)


def documented(
    *,
    error_m: str = "in m on the features' plane",
    info_keys: tuple[str, ...] = (),
    defaults: Mapping[str, Any] | None = None,
) -> Callable[[E], E]:
    """A class decorator that fills the ``$name`` placeholders of an env class's docstring:

    - ``$arguments``: a row for each keyword argument of the ``__init__`` of the class and of
      its bases (its own first, then the common ones), with the default of the signature or,
      where the class sets another, of ``defaults``;
    - ``$info_keys``: a row for each of ``COMMON_INFO_KEYS``, then of ``info_keys``; the
      ``error_m`` row ends with the words ``error_m`` (where its metres are measured);
    - ``$success_ends``: the termination on success, with ``terminate_on_success``'s default;
    - and each paragraph of :data:`PARAGRAPHS`.

    KeyError naming the class for an argument without a row in :data:`ARGUMENTS`, an unknown
    info key or placeholder, or a ``defaults`` entry that is no argument.
    """

    def fill(cls: E) -> E:
        if cls.__doc__ is None:  # python -OO: no docstrings to fill
            return cls
        arguments = _arguments(cls, dict(defaults or {}))
        unknown = sorted(set(info_keys) - set(INFO_KEYS))
        if unknown:
            raise KeyError(f"{cls.__name__}: info keys {unknown} have no row in docs.INFO_KEYS")
        rows = [INFO_KEYS[k] for k in (*COMMON_INFO_KEYS, *info_keys)]
        rows = [r._replace(text=f"{r.text} {error_m}") if r.name == "error_m" else r for r in rows]
        stops = arguments["terminate_on_success"]
        fills = {
            **PARAGRAPHS,
            "arguments": _table(
                ("Parameter", "Type", "Default", "Description"),
                [
                    (f"`{n}`", ARGUMENTS[n].type, f"`{_literal(v)}`", ARGUMENTS[n].text)
                    for n, v in arguments.items()
                ],
            ),
            "info_keys": "``reset`` and ``step`` return:\n\n"
            + _table(("Key", "Type", "Meaning"), [(f"`{r.name}`", r.type, r.text) for r in rows]),
            "success_ends": f"- Success, if ``terminate_on_success`` (default {stops} here): "
            '``info["is_success"]``.',
        }
        try:
            cls.__doc__ = Template(inspect.cleandoc(cls.__doc__)).substitute(fills)
        except KeyError as missing:
            raise KeyError(f"{cls.__name__}'s docstring: no paragraph ${missing.args[0]}") from None
        return cls

    return fill


def _arguments(cls: type, defaults: dict[str, Any]) -> dict[str, Any]:
    """Keyword argument -> default, over the ``__init__`` of ``cls`` and of its bases in order."""
    found: dict[str, Any] = {}
    for klass in cls.__mro__:
        init = vars(klass).get("__init__")
        if init is None:
            continue
        for name, p in inspect.signature(init).parameters.items():
            if p.default is not inspect.Parameter.empty:
                found.setdefault(name, p.default)
    stray = sorted(set(defaults) - set(found))
    missing = sorted(set(found) - set(ARGUMENTS))
    if stray or missing:
        raise KeyError(
            f"{cls.__name__}: defaults {stray} are no arguments; arguments {missing} have "
            "no row in docs.ARGUMENTS"
        )
    return {**found, **defaults}


def _literal(value: Any) -> str:
    """A default as one writes it: strings in double quotes, anything else its repr."""
    return f'"{value}"' if isinstance(value, str) else repr(value)


def _table(header: tuple[str, ...], rows: list[tuple[str, ...]]) -> str:
    """A Markdown table with its columns padded to their widest cell."""
    widths = [max(len(cell) for cell in column) for column in zip(header, *rows, strict=True)]

    def line(cells: tuple[str, ...]) -> str:
        return "| " + " | ".join(c.ljust(w) for c, w in zip(cells, widths, strict=True)) + " |"

    rule = "|" + "|".join("-" * (w + 2) for w in widths) + "|"
    return "\n".join([line(header), rule, *(line(r) for r in rows)])
