"""The study's tables (Markdown, also printed), with our numbers beside the thesis's."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from agents.factory import THESIS_KEEPS
from agents.study.plan import DEFAULT
from agents.study.stats import ALPHA, holm, mcnemar, mean_interval, paired_test, success_interval
from agents.study.tables import TABLES
from uvs_gym.metrics import TRACKING_SUCCESS_PX

Row = dict[str, Any]
MEDIANS = ("final_true_error_px", "settling_time_s", "probing_time_s")  # medians over seeds


def _f(value: Any, digits: int = 2, scale: float = 1.0) -> str:
    if value is None:
        return "-"
    return f"{value * scale:.{digits}f}"


def _cell(row: Row, field: str, digits: int = 2, scale: float = 1.0) -> str:
    """The row's value with its 95 % interval over seeds, ``v [lo, hi]`` (``stats.mean_interval``:
    Student t for a mean, order statistics for a median)."""
    text = _f(row.get(field), digits, scale)
    values = (row.get("per_seed") or {}).get(field)
    interval = None if values is None else mean_interval(values, median=field in MEDIANS)
    if interval is None or text == "-":
        return text
    return f"{text} [{_f(interval[0], digits, scale)}, {_f(interval[1], digits, scale)}]"


def _thesis(row: Row, field: str, scale: float = 1.0) -> str:
    entry = row.get("thesis") or {}
    value = entry.get(field)
    if value is None:
        return "-"
    return ("< " if entry.get("bound") else "") + _f(value, 2, scale)


def _table(header: list[str], lines: list[list[str]]) -> str:
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(line) + " |" for line in lines]
    return "\n".join(out)


def _rows(rows: list[Row], task: str, condition: str | None = "default") -> list[Row]:
    return [
        r for r in rows if r["task"] == task and (condition is None or r["condition"] == condition)
    ]


def _ok(row: Row) -> str:
    """The success rate with its Wilson 95 % interval over seeds."""
    text = f"{100 * row['success_rate']:.0f} %"
    interval = success_interval((row.get("per_seed") or {}).get("success", []))
    if interval is not None:
        text += f" [{100 * interval[0]:.0f}, {100 * interval[1]:.0f}]"
    return text + (" (failed)" if row["failures"] else "")


def _laps(row: Row) -> str:
    """How many of a trajectory row's episodes completed the lap with the feature in view,
    ``k/n`` ("-" for a summary written before it was recorded)."""
    laps = (row.get("per_seed") or {}).get("lap_completed")
    return "-" if laps is None else f"{sum(bool(x) for x in laps)}/{len(laps)}"


def _align_table(rows: list[Row], task: str, thesis: bool) -> str:
    """Final error, last-second accuracy and success of an alignment task's rows."""
    lines = [
        [
            r["agent"],
            _cell(r, "final_true_error_px"),
            _f(r["final_true_error_p95_px"]),
            _f(r["final_true_error_m"], 2, 1e3),
            _cell(r, "accuracy_px"),
            _ok(r),
        ]
        + ([_thesis(r, "accuracy")] if thesis else [])
        for r in _rows(rows, task)
    ]
    header = [
        "agent",
        "final error px (median)",
        "p95 px",
        "final error mm",
        "last-second accuracy px",
        "success",
    ]
    return _table(header + (["thesis final error px"] if thesis else []), lines)


def shape_align_table(rows: list[Row]) -> str:
    return _align_table(rows, "shape-align", thesis=True)


def shape_align_6d_table(rows: list[Row]) -> str:
    return _align_table(rows, "shape-align-6d", thesis=False)


def recognition_table(rows: list[Row]) -> str:
    """Alignment among look-alikes, and how often the vision took the tool plate's features."""
    lines = [
        [
            r["condition"],
            r["agent"],
            _cell(r, "right_features_rate", 1, 100),
            _ok(r),
            _cell(r, "final_true_error_px"),
            _f(r["final_true_error_p95_px"]),
        ]
        for r in _rows(rows, "recognition", None)
    ]
    return _table(
        [
            "look-alikes in view",
            "agent",
            "frames with the right plate %",
            "success",
            "final px (median)",
            "final px (p95)",
        ],
        lines,
    )


def _reference(r: Row) -> str:
    """The name of a trajectory row's reference (custom ones are waypoints in ``env_kwargs``)."""
    return str(r.get("reference") or r["env_kwargs"]["trajectory"])


def pa10_trajectory_table(rows: list[Row]) -> str:
    lines = []
    for r in _rows(rows, "pa10-trajectory"):
        alt = (r.get("thesis") or {}).get("alt") or {}
        lines.append(
            [
                _reference(r),
                r["agent"],
                _cell(r, "accuracy_px"),
                _cell(r, "precision_px"),
                _cell(r, "accuracy_m", 2, 100),
                _cell(r, "precision_m", 2, 100),
                _thesis(r, "accuracy"),
                _thesis(r, "precision"),
                _f(alt.get("accuracy")),
                _f(alt.get("precision")),
                _ok(r),
                _laps(r),
            ]
        )
    return _table(
        [
            "reference",
            "agent",
            "acc px",
            "prec px",
            "acc cm",
            "prec cm",
            "thesis acc px",
            "thesis prec px",
            "thesis acc cm",
            "thesis prec cm",
            "success",
            "lap completed",
        ],
        lines,
    )


def micro_position_table(rows: list[Row]) -> str:
    lines = [
        [
            _f(r["env_kwargs"]["zoom"], 0) + "X",
            r["agent"],
            _cell(r, "settling_time_s"),
            _f(r.get("probing_time_s")),
            _cell(r, "accuracy_m", 2, 1e6),
            _cell(r, "precision_m", 2, 1e6),
            _cell(r, "final_true_error_px"),
            _ok(r),
            _thesis(r, "settling_time_s"),
            _thesis(r, "accuracy"),
            _thesis(r, "precision"),
        ]
        for r in _rows(rows, "micro-position")
    ]
    return _table(
        [
            "zoom",
            "agent",
            "t_s s (from the step)",
            "probing s",
            "acc um",
            "prec um",
            "final px",
            "settled <1 px",
            "thesis t_s s",
            "thesis acc um",
            "thesis prec um",
        ],
        lines,
    )


def micro_trajectory_table(rows: list[Row]) -> str:
    lines = [
        [
            _f(r["env_kwargs"]["zoom"], 0) + "X",
            _reference(r),
            r["agent"],
            _cell(r, "accuracy_m", 2, 1e6),
            _cell(r, "precision_m", 2, 1e6),
            _cell(r, "accuracy_px"),
            _thesis(r, "accuracy"),
            _thesis(r, "precision"),
            _ok(r),
            _laps(r),
        ]
        for r in _rows(rows, "micro-trajectory")
    ]
    return _table(
        [
            "zoom",
            "reference",
            "agent",
            "acc um",
            "prec um",
            "acc px",
            "thesis acc um",
            "thesis prec um",
            "success",
            "lap completed",
        ],
        lines,
    )


def _change_table(rows: list[Row], task: str, change: str) -> str:
    """Re-settling after a change of the set-up mid-episode (a zoom change, a camera bump)."""
    lines = [
        [
            r["agent"],
            _ok(r),
            _cell(r, "settling_time_s"),
            _cell(r, "final_true_error_px"),
            _f(r["final_true_error_p95_px"]),
        ]
        for r in _rows(rows, task, None)
    ]
    return _table(
        [
            "agent",
            "settles again < 1 px",
            f"re-settling time s (after the {change})",
            "final px (median)",
            "final px (p95)",
        ],
        lines,
    )


def zoom_change_table(rows: list[Row]) -> str:
    return _change_table(rows, "zoom-change", "change")


def camera_bump_table(rows: list[Row]) -> str:
    return _change_table(rows, "camera-bump", "bump")


def robustness_table(rows: list[Row]) -> str:
    lines = [
        [
            r["env_id"].split("/")[-1],
            r["condition"],
            r["agent"],
            _ok(r),
            _cell(r, "final_true_error_px"),
            _f(r["final_true_error_p95_px"]),
        ]
        for r in _rows(rows, "robustness", None)
    ]
    return _table(
        ["task", "condition", "agent", "success", "median final px", "p95 final px"], lines
    )


def speed_table(rows: list[Row]) -> str:
    lines = [
        [
            r["condition"],
            r["agent"],
            _cell(r, "accuracy_px"),
            _cell(r, "precision_px"),
            _cell(r, "accuracy_m", 2, 100),
            _ok(r),
            _laps(r),
        ]
        for r in _rows(rows, "speed", None)
    ]
    header = ["target speed", "agent", "acc px", "prec px", "acc cm", "success", "lap completed"]
    return _table(header, lines)


@dataclass(frozen=True)
class Claim:
    """One finding before Holm's correction: the p-values of its tests, and its wording once
    their Holm-adjusted values are known."""

    pvalues: tuple[float, ...]
    words: Callable[[tuple[float, ...]], str]
    pairs: int  # the seeds its tests pair


def _p(p: float, adjusted: float) -> str:
    return f"p = {p:.3g}, Holm {adjusted:.3g}"


def _per_seed(a: Row, b: Row, field: str) -> tuple[list[Any], list[Any]]:
    """Two rows' per-seed ``field``, paired seed by seed (ValueError if their seeds differ)."""
    if a.get("seeds") != b.get("seeds"):
        raise ValueError(
            f"{a['agent']} and {b['agent']} ran on different seeds "
            f"({a.get('seeds')} and {b.get('seeds')}): they cannot be paired"
        )
    return a["per_seed"][field], b["per_seed"][field]


def claims(rows: list[Row]) -> list[Claim]:
    """The findings' tests, in the findings' order: Gauss-Newton against optimal on the
    micro tasks, then the learned baseline against the best classical agent."""
    return micro_claims(rows) + learned_claims(rows)


def findings(rows: list[Row]) -> list[str]:
    """Every finding worded with its p-values, Holm-adjusted over all of this report's tests
    (``stats.holm``): a difference is claimed only where the adjusted p is at most 0.05."""
    found = claims(rows)
    adjusted = holm([p for c in found for p in c.pvalues])
    out = []
    for c in found:
        out.append(c.words(tuple(adjusted[: len(c.pvalues)])))
        adjusted = adjusted[len(c.pvalues) :]
    return out


def findings_note(rows: list[Row]) -> str:
    """How the findings are tested, and whether their seeds can decide them at all."""
    found = claims(rows)
    tests = sum(len(c.pvalues) for c in found)
    note = (
        "Each finding pairs the two agents seed by seed (same seeds, same episodes but for the "
        "agent): p is the exact two-sided sign-flip permutation test of the mean paired "
        "difference, or exact McNemar for success, and Holm's step-down adjusts it over the "
        f"report's {tests} tests; a difference is claimed only where the adjusted p is at most "
        f"{ALPHA:g}."
    )
    pairs = min((c.pairs for c in found), default=0)
    smallest = min(1.0, 2.0 / 2**pairs)  # the most extreme of the 2^n sign assignments
    if found and smallest * tests > ALPHA:
        note += (
            f" With {pairs} seeds the smallest possible p is {smallest:.3g}, and Holm needs "
            f"{ALPHA / tests:.3g}: these findings are not decided by this run (more seeds "
            "could decide them); 'no significant difference' here is not evidence of none."
        )
    return note


def micro_claims(rows: list[Row]) -> list[Claim]:
    """The thesis's qualitative finding on the micro tasks, tested on our numbers:
    Gauss-Newton better on linear motions (positioning, square), optimal on nonlinear ones."""
    out = []
    for zoom in (1.0, 4.0):

        def row(task: str, agent: str, path: str | None, zoom: float = zoom) -> Row | None:
            for r in rows:
                kw = r["env_kwargs"]
                if (
                    (r["task"], r["agent"], r["condition"]) == (task, agent, "default")
                    and kw.get("zoom") == zoom
                    and kw.get("trajectory") == path
                ):
                    return r
            return None

        for label, task, path, linear in (
            ("positioning", "micro-position", None, True),
            ("square", "micro-trajectory", "square", True),
            ("circle", "micro-trajectory", "circle", False),
            ("sine", "micro-trajectory", "sine", False),
        ):
            gn, opt = row(task, "rls-gauss-newton", path), row(task, "rls-optimal", path)
            if gn is None or opt is None or gn["accuracy_m"] is None or opt["accuracy_m"] is None:
                continue
            out.append(_compare(f"{zoom:.0f}X {label}", gn, opt, linear))
    return out


def _compare(label: str, gn: Row, opt: Row, linear: bool) -> Claim:
    """Gauss-Newton vs optimal accuracy on the same seeds (exact sign-flip test)."""
    um = 1e6
    test = paired_test(*_per_seed(gn, opt, "accuracy_m"))
    numbers = f"{gn['accuracy_m'] * um:.2f} vs {opt['accuracy_m'] * um:.2f} um, Gauss-Newton vs "
    numbers += f"optimal; paired difference {test.difference * um:+.2f} um over {test.n} seeds"
    expected = "Gauss-Newton" if linear else "optimal"

    def words(adjusted: tuple[float, ...]) -> str:
        stat = _p(test.p, adjusted[0])
        if adjusted[0] > ALPHA:
            return (
                f"{label}: no significant difference ({numbers}; {stat}); the thesis found "
                f"{expected} better."
            )
        better = "Gauss-Newton" if test.difference < 0 else "optimal"
        verdict = "as in the thesis" if better == expected else "unlike the thesis"
        return f"{label}: {better} is more accurate ({numbers}; {stat}) - {verdict}."

    return Claim((test.p,), words, test.n)


def learned_claims(rows: list[Row]) -> list[Claim]:
    """The learned baseline against the classical agent with the smallest median final
    error on the same task (chosen on these seeds): the paired final errors (sign-flip) and
    the paired successes (exact McNemar)."""
    out = []
    for label, task in (("shape alignment", "shape-align"), ("1X positioning", "micro-position")):
        same = [r for r in _rows(rows, task) if r["env_kwargs"].get("zoom", 1.0) == 1.0]
        learned = [r for r in same if r["agent"] == "sb3"]
        classical = [r for r in same if r["agent"] != "sb3" and r.get("final_true_error_px")]
        if not learned or not classical or learned[0]["final_true_error_px"] is None:
            continue
        out.append(_learned(label, learned[0], min(classical, key=_final)))
    return out


def _final(row: Row) -> float:
    return float(row["final_true_error_px"])


def _learned(label: str, sb3: Row, best: Row) -> Claim:
    final = paired_test(*_per_seed(sb3, best, "final_true_error_px"))
    success = mcnemar(*_per_seed(sb3, best, "success"))
    agent = best["agent"]

    def words(adjusted: tuple[float, ...]) -> str:
        if adjusted[0] > ALPHA:
            ends = "no significant difference in the final error"
        else:
            side = "farther from" if final.difference > 0 else "closer to"
            ends = f"the learned baseline ends {side} the goal"
        if adjusted[1] > ALPHA:
            rate = "no significant difference in success"
        else:
            more = "the learned baseline" if sb3["success_rate"] > best["success_rate"] else agent
            rate = f"{more} succeeds more often"
        return (
            f"{label}: the learned baseline ends {_final(sb3):.2f} px off the goal (median; "
            f"within 1 px at the end in {_ok(sb3)} of the episodes), {agent} "
            f"{_final(best):.2f} px ({_ok(best)}); {ends} ({_p(final.p, adjusted[0])}), "
            f"{rate} (exact McNemar {_p(success, adjusted[1])})."
        )

    return Claim((final.p, success), words, final.n)


MAKERS: dict[str, Callable[[list[Row]], str]] = {
    "shape-align": shape_align_table,
    "pa10-trajectory": pa10_trajectory_table,
    "micro-position": micro_position_table,
    "micro-trajectory": micro_trajectory_table,
    "zoom-change": zoom_change_table,
    "camera-bump": camera_bump_table,
    "shape-align-6d": shape_align_6d_table,
    "recognition": recognition_table,
    "robustness": robustness_table,
    "speed": speed_table,
}
# (task, title, table maker) of the study's own tables (agents.study.tables), in report order
SECTIONS = tuple((task, table.title, MAKERS[task]) for task, table in TABLES.items())


def _setting(row: Row, varying: list[str]) -> str:
    """The env kwargs that tell a row from the others of its task (a reference by name)."""
    named = {**row["env_kwargs"], "trajectory": _reference(row)} if row.get("reference") else {}
    values = {**row["env_kwargs"], **named}
    return ", ".join(f"{k}={values[k]}" for k in varying if k in values) or "-"


def task_table(rows: list[Row], task: str) -> str:
    """A task of a user's plan, with no table of its own: one line per (env, setting: the
    env kwargs that vary within a condition, condition, agent), the statistics of its
    episode kind, and the thesis column."""
    mine = _rows(rows, task, None)
    keys = dict.fromkeys(k for r in mine for k in r["env_kwargs"])
    conditions = {r["condition"] for r in mine}

    def varies(k: str) -> bool:  # within one condition (the condition column names the rest)
        return any(
            len({repr(r["env_kwargs"].get(k)) for r in mine if r["condition"] == c}) > 1
            for c in conditions
        )

    varying = [k for k in keys if varies(k)]
    positioning = any(r["kind"] == "position" or r["settling_time_s"] is not None for r in mine)
    tracking = any(r["kind"] == "trajectory" for r in mine)
    lines = [
        [
            r["env_id"],
            *([_setting(r, varying)] if varying else []),
            r["condition"],
            r["agent"],
            _ok(r),
            *([_laps(r)] if tracking else []),
            _cell(r, "final_true_error_px"),
            _f(r["final_true_error_p95_px"]),
            _cell(r, "accuracy_px"),
            _cell(r, "precision_px"),
            *([_cell(r, "settling_time_s")] if positioning else []),
            _thesis(r, "accuracy"),
        ]
        for r in mine
    ]
    header = ["env", *(["setting"] if varying else []), "condition", "agent", "success"]
    header += ["lap completed"] if tracking else []
    header += ["final px (median)"]
    header += ["p95 final px", "acc px", "prec px"]
    header += ["t_s s", "thesis acc"] if positioning else ["thesis acc"]
    return _table(header, lines)


def check_one_plan(rows: list[Row]) -> None:
    """ValueError when ``rows`` come from different plan files (their ``plan`` hashes)."""
    plans = sorted({r["plan"] for r in rows if r.get("plan")})
    if len(plans) > 1:
        short = ", ".join(p[:12] for p in plans)
        raise ValueError(
            f"the rows come from {len(plans)} different plans ({short}); "
            "report each plan's rows apart"
        )


def tables(rows: list[Row]) -> list[tuple[str, str]]:
    """(title, Markdown table) for every section with rows: the study's own tasks, then
    each other task of the plan in its order. ValueError for rows of different plans."""
    check_one_plan(rows)
    present = list(dict.fromkeys(r["task"] for r in rows))
    known = [task for task, _, _ in SECTIONS]
    out = [(title, make(rows)) for task, title, make in SECTIONS if task in present]
    return out + [(task, task_table(rows, task)) for task in present if task not in known]


def realism(meta: dict[str, Any]) -> str:
    """The header's realism profile, as the run's ``meta`` says it ran."""
    if meta["features"] is None:
        features = "each env's features as the plan's env kwargs set them"
    elif meta["features"] == "model":
        features = (
            "model features (the simulated points projected through the true camera, plus "
            f"Gaussian pixel noise of std {meta['noise_px']:g} px, clipped to the sensor)"
        )
    else:
        features = (
            "pixel features (the rendered sensor image through the vision pipeline: bitangents "
            "of the shape, window tracking of points; no noise is added, the error is the "
            "vision's, so the robustness table's noise rows repeat the noise-free one)"
        )
    varies = (
        "; the robustness table varies noise, dropouts, latency and calibration error row by row"
        if _default_study(meta)
        else "; a plan's conditions vary the env kwargs row by row"
    )
    return (
        f"Simulation, not the thesis's hardware. Realism profile: {features}, latency "
        f"{meta['latency_frames']} frame(s), joint/stage velocity servos with lag and "
        f"saturation, camera 30 Hz (PA10) and 33 Hz (micro){varies}. Seeds: {meta['seeds']}. "
        "Thesis values come from the thesis's tables (source column in summary.json); '-' "
        "where the thesis reports none."
    )


def _default_study(meta: dict[str, Any]) -> bool:
    """Whether the rows are the default study's (or no plan is named)."""
    plan = meta.get("plan")
    return plan is None or plan["sha256"] == DEFAULT.sha256


def quick_note(meta: dict[str, Any]) -> str:
    """What a ``--quick`` run leaves out."""
    left_out = (
        "shorter episodes, the circle reference only with a faster target, two robustness "
        "conditions"
        if _default_study(meta)
        else "the plan's quick values (shorter episodes, fewer references or conditions)"
    )
    return (
        f"**Quick run** (`--quick`, seeds {meta['seeds']}): {left_out}. It checks that "
        "everything runs; its numbers are not the study's."
    )


def plan_note(plan: dict[str, str]) -> str:
    """Which plan file the rows come from."""
    return f"Plan: {plan['name']} (`{plan['path']}`, SHA-256 {plan['sha256'][:12]})."


MEASURES = (
    "Accuracy and precision are the mean and standard deviation of the true error norm "
    "(thesis 5.1.2): over the lap for trajectories, after settling (3 % band) for "
    "positioning, over the last second for alignment; averaged over seeds. A lap is a "
    "success when it is completed with the feature in view and its accuracy is below "
    f"{TRACKING_SUCCESS_PX:g} px, as `uvs_gym.metrics.tracking_success` defines it; "
    "'lap completed' counts the completed laps alone."
)
STATISTICS = (
    "Brackets: 95 % intervals over seeds (`agents.study.stats`): Student t for a mean, the "
    "distribution-free interval between two order statistics for a median ([min, max] "
    "over 5 seeds, which covers 93.75 %; none from fewer), Wilson for a success rate."
)


THESIS_LAWS = (
    "The -thesis agents run the thesis's laws as printed: eq. 3.39 (Gauss-Newton, "
    "-Kp J^+ (e_k + h_t de_k/dt)) and eq. 3.42 (optimal), on the RLS of eq. 3.54-3.55 as "
    "printed, at the thesis's gains; no prediction over the latency, no target-jump "
    "detector, no guards on the estimate. What they keep beyond the equations, and why:"
)
THESIS_FAR = 2.0  # a printed law this many times the thesis's own accuracy is named below
_UNITS = {"px": ("accuracy_px", 1.0), "um": ("accuracy_m", 1e6)}  # thesis unit -> our field


def _far_from_thesis(row: Row) -> str | None:
    """``row`` described where its accuracy interval lies wholly above ``THESIS_FAR`` times
    the thesis's own value for the same table cell; None otherwise."""
    entry = row.get("thesis") or {}
    if entry.get("accuracy") is None or entry.get("unit") not in _UNITS or entry.get("bound"):
        return None
    field, scale = _UNITS[entry["unit"]]
    interval = mean_interval((row.get("per_seed") or {}).get(field) or [])
    if row.get(field) is None or interval is None:
        return None
    ours, theirs = row[field] * scale, float(entry["accuracy"])
    if interval[0] * scale <= THESIS_FAR * theirs:
        return None
    where = row["task"]
    if "zoom" in row["env_kwargs"]:
        where += f" {_f(row['env_kwargs']['zoom'], 0)}X"
    if row.get("reference"):
        where += f" {_reference(row)}"
    return (
        f"{row['agent']} on {where}: {ours:.2f} {entry['unit']} against the thesis's "
        f"{theirs:.2f} ({ours / theirs:.1f}x, {entry.get('source', 'thesis')})"
    )


def thesis_laws_note(rows: list[Row]) -> str | None:
    """What the rows' -thesis agents keep beyond the printed equations (``THESIS_KEEPS``),
    and where a printed law is far worse than the thesis's own table: a finding about the
    thesis, whose numbers that law does not reach. None without -thesis rows."""
    agents = [a for a in dict.fromkeys(r["agent"] for r in rows) if a in THESIS_KEEPS]
    if not agents:
        return None
    lines = [THESIS_LAWS]
    for agent in agents:
        lines += [f"- `{agent}`:", *[f"  - {keep}" for keep in THESIS_KEEPS[agent]]]
    far = [d for d in map(_far_from_thesis, [r for r in rows if r["agent"] in agents]) if d]
    if far:
        lines += [
            "",
            f"A finding about the thesis: here the printed laws end more than {THESIS_FAR:g}x "
            "the thesis's own accuracy (the whole 95 % interval above it); as printed, the "
            "law does not reach the thesis's numbers:",
            *[f"- {d}" for d in far],
        ]
    return "\n".join(lines)


def header(meta: dict[str, Any], rows: list[Row] | None = None) -> list[str]:
    """The report's opening paragraphs: the realism profile, what the measures are, how
    the intervals are made, and what the -thesis agents among ``rows`` keep."""
    thesis = thesis_laws_note(rows or [])
    return [realism(meta), MEASURES, STATISTICS, *([thesis] if thesis else [])]


def markdown(rows: list[Row], meta: dict[str, Any], figures: list[tuple[str, str]]) -> str:
    """The whole report: the header, every table, the findings and the figures."""
    lines = [
        "# uvs_gym agent comparison" + (" (quick run)" if meta["quick"] else ""),
        *(["", quick_note(meta)] if meta["quick"] else []),
        *(["", plan_note(meta["plan"])] if meta.get("plan") else []),
    ]
    for paragraph in header(meta, rows):
        lines += ["", paragraph]
    for title, table in tables(rows):
        lines += ["", f"## {title}", "", table]
    found = findings(rows)
    if found:
        lines += ["", "## Findings", "", findings_note(rows), "", *[f"- {f}" for f in found]]
    failed = [(r["agent"], r["task"], m) for r in rows for m in r["failures"]]
    if failed:
        lines += ["", "## Failed episodes", "", *[f"- {a} on {t}: {m}" for a, t, m in failed]]
    if figures:
        lines += ["", "## Figures"]
        for caption, path in figures:
            lines += ["", f"### {caption}", "", f"![{caption}]({path})"]
    return "\n".join(lines) + "\n"
