"""The thesis's numbers (``agents.study.thesis``) pinned to its tables, and the report's thesis
columns (``agents.study.report``) checked against them."""

from __future__ import annotations

from typing import Any

import pytest

from agents.study.report import (
    micro_position_table,
    micro_trajectory_table,
    pa10_trajectory_table,
    shape_align_table,
)
from agents.study.thesis import THESIS, thesis_entry

GN, OPT = "rls-gauss-newton", "rls-optimal"
# Copied from the thesis, chapter 5, table by table.
SECTION_5_1_1 = {"ibvs": 1.0, GN: 1.5}  # final alignment error "less than", px
TABLE_5_1 = {  # PA10 trajectories: acc px, prec px, acc cm, prec cm
    "square": (11.23, 6.22, 3.7, 2.0),
    "circle": (7.65, 2.48, 2.6, 0.8),
    "sine": (8.11, 3.55, 2.7, 1.2),
}
TABLE_5_3 = {1.0: (1.6, 4.37, 1.32), 4.0: (3.0, 2.81, 1.44)}  # GN micropositioning: t_s, acc, prec
TABLE_5_4 = {1.0: (1.6, 8.60, 3.65), 4.0: (1.6, 4.74, 1.92)}  # optimal micropositioning
TABLE_5_5 = {  # GN micro trajectories, um: (acc, prec) per zoom and path
    1.0: {"square": (3.78, 3.43), "circle": (24.87, 4.62), "sine": (11.36, 5.87)},
    4.0: {"square": (1.45, 1.45), "circle": (6.08, 2.95), "sine": (2.86, 1.85)},
}
TABLE_5_6 = {  # optimal micro trajectories, um
    1.0: {"square": (8.65, 2.70), "circle": (21.05, 2.90), "sine": (6.14, 2.74)},
    4.0: {"square": (1.64, 1.12), "circle": (3.30, 1.17), "sine": (1.17, 0.57)},
}


def _expected() -> dict[tuple[str, str, Any], dict[str, Any]]:
    """(section, agent, key) -> the numbers, unit and table the thesis gives."""
    out: dict[tuple[str, str, Any], dict[str, Any]] = {}
    for agent, bound in SECTION_5_1_1.items():
        out[("shape-align", agent, None)] = {"accuracy": bound, "unit": "px", "bound": True}
    for path, (acc, prec, acc_cm, prec_cm) in TABLE_5_1.items():
        out[("pa10-trajectory", GN, path)] = {
            "accuracy": acc,
            "precision": prec,
            "unit": "px",
            "source": "thesis Table 5.1",
            "alt": {"accuracy": acc_cm, "precision": prec_cm, "unit": "cm"},
        }
    for agent, table, name in ((GN, TABLE_5_3, "5.3"), (OPT, TABLE_5_4, "5.4")):
        for zoom, (t_s, acc, prec) in table.items():
            out[("micro-position", agent, zoom)] = {
                "settling_time_s": t_s,
                "accuracy": acc,
                "precision": prec,
                "unit": "um",
                "source": f"thesis Table {name}",
            }
    for agent, by_zoom, name in ((GN, TABLE_5_5, "5.5"), (OPT, TABLE_5_6, "5.6")):
        for zoom, by_path in by_zoom.items():
            for path, (acc, prec) in by_path.items():
                out[("micro-trajectory", agent, (zoom, path))] = {
                    "accuracy": acc,
                    "precision": prec,
                    "unit": "um",
                    "source": f"thesis Table {name}",
                }
    return out


def test_every_thesis_number_is_the_one_in_its_table() -> None:
    expected = _expected()
    assert set(THESIS) == set(expected)  # nothing missing, nothing extra
    for key, numbers in expected.items():
        entry = thesis_entry(*key)
        assert entry is not None
        for field, value in numbers.items():
            assert entry[field] == value, (key, field)
        assert entry["source"].startswith("thesis "), key
        if key[0] == "shape-align":
            assert "5.1.1" in entry["source"]
    for key in expected:  # a -thesis variant is compared with its law's numbers
        assert thesis_entry(key[0], key[1] + "-thesis", key[2]) == thesis_entry(*key)
    assert thesis_entry("micro-position", "broyden-gauss-newton", 1.0) is None


def _row(task: str, agent: str, key: Any) -> dict[str, Any]:
    """A default-condition study row with no results of ours, only the thesis's entry."""
    env: dict[str, Any] = {}
    reference = None
    if task == "pa10-trajectory":
        reference = key
    elif task == "micro-position":
        env["zoom"] = key
    elif task == "micro-trajectory":
        env["zoom"], reference = key
    return {
        "task": task,
        "agent": agent,
        "condition": "default",
        "env_kwargs": env,
        "reference": reference,
        "success_rate": 1.0,
        "failures": [],
        "final_true_error_p95_px": None,
        "final_true_error_m": None,
        "thesis": thesis_entry(task, agent, key),
    }


def _columns(markdown: str) -> list[dict[str, str]]:
    """A Markdown table's lines as {header: cell}."""
    header, _, *lines = markdown.splitlines()
    names = [c.strip() for c in header.strip("|").split("|")]
    return [
        dict(zip(names, (c.strip() for c in line.strip("|").split("|")), strict=True))
        for line in lines
    ]


@pytest.mark.parametrize(
    ("task", "table", "columns"),
    [
        ("shape-align", shape_align_table, {"thesis final error px": "accuracy"}),
        (
            "pa10-trajectory",
            pa10_trajectory_table,
            {
                "thesis acc px": "accuracy",
                "thesis prec px": "precision",
                "thesis acc cm": "alt accuracy",
                "thesis prec cm": "alt precision",
            },
        ),
        (
            "micro-position",
            micro_position_table,
            {
                "thesis t_s s": "settling_time_s",
                "thesis acc um": "accuracy",
                "thesis prec um": "precision",
            },
        ),
        (
            "micro-trajectory",
            micro_trajectory_table,
            {"thesis acc um": "accuracy", "thesis prec um": "precision"},
        ),
    ],
)
def test_the_reports_thesis_columns_show_the_tables_numbers(
    task: str, table: Any, columns: dict[str, str]
) -> None:
    keys = [k for k in _expected() if k[0] == task]
    lines = _columns(table([_row(*k) for k in keys]))
    assert len(lines) == len(keys)
    for key, line in zip(keys, lines, strict=True):
        numbers = _expected()[key]
        for column, field in columns.items():
            value = numbers["alt"][field.split()[1]] if field.startswith("alt") else numbers[field]
            prefix = "< " if numbers.get("bound") else ""
            assert line[column] == f"{prefix}{value:.2f}", (key, column)


def _thesis_row(agent: str, accuracy_px: list[float], reference: str = "circle") -> dict[str, Any]:
    """A PA10 trajectory row with per-seed accuracies and the thesis's Table 5.1 entry."""
    return {
        "task": "pa10-trajectory",
        "agent": agent,
        "env_kwargs": {"trajectory": reference},
        "reference": reference,
        "thesis": thesis_entry("pa10-trajectory", GN, reference),
        "accuracy_px": sum(accuracy_px) / len(accuracy_px),
        "per_seed": {"accuracy_px": accuracy_px},
    }


def test_the_header_lists_what_the_thesis_agents_keep_only_when_they_ran() -> None:
    from agents.factory import THESIS_KEEPS
    from agents.study.report import thesis_laws_note

    assert thesis_laws_note([_thesis_row(GN, [1.0, 1.1, 0.9])]) is None
    note = thesis_laws_note([_thesis_row(GN, [1.0, 1.1]), _thesis_row(f"{GN}-thesis", [8.0, 8.2])])
    assert note is not None and "eq. 3.39" in note and f"`{GN}-thesis`" in note
    assert "rls-optimal-thesis" not in note  # only the agents that ran
    assert all(keep in note for keep in THESIS_KEEPS[f"{GN}-thesis"])


def test_a_printed_law_far_worse_than_the_thesis_is_a_finding_about_the_thesis() -> None:
    from agents.study.report import THESIS_FAR, thesis_laws_note

    circle = 7.65  # Table 5.1, px
    far = _thesis_row(f"{GN}-thesis", [30.7, 31.0, 31.2])  # 4.0x, interval wholly above 2x
    near = _thesis_row(f"{GN}-thesis", [12.0, 14.0, 16.0], "square")  # 1.25x of 11.23
    note = thesis_laws_note([far, near])
    assert note is not None and "finding about the thesis" in note
    assert "circle: 30.97 px against the thesis's 7.65 (4.0x" in note
    assert "square" not in note.split("finding about the thesis")[1]
    # a mean above 2x whose interval reaches below it is not claimed
    spread = [THESIS_FAR * circle - 5.0, THESIS_FAR * circle + 8.0, THESIS_FAR * circle + 9.0]
    assert "finding" not in (thesis_laws_note([_thesis_row(f"{GN}-thesis", spread)]) or "")
