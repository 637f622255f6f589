"""The study's own tables: a plan's task of one of these names gets that table, its figures and
the thesis's numbers in the report, so its rows must be episodes of the table's kind with the
env kwargs its columns and figures read. Any other task name gets a table of its own."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class StudyTable:
    """One of the report's own sections: its title, the episode kind of its rows (None: any)
    and the env kwargs every row must set."""

    title: str
    kind: str | None
    needs: tuple[str, ...] = ()


TABLES: dict[str, StudyTable] = {
    "shape-align": StudyTable("Shape alignment (thesis 5.1.1)", "align"),
    "pa10-trajectory": StudyTable(
        "PA10 trajectory following (thesis Table 5.1)", "trajectory", ("trajectory",)
    ),
    "micro-position": StudyTable(
        "Micropositioning, 50 px steps (thesis Tables 5.3 and 5.4)", "position", ("zoom",)
    ),
    "micro-trajectory": StudyTable(
        "Micro trajectory following (thesis Tables 5.5 and 5.6)",
        "trajectory",
        ("zoom", "trajectory"),
    ),
    "zoom-change": StudyTable(
        "Zoom change 1X -> 4X mid-episode (beyond the thesis)", "position", ("zoom",)
    ),
    "camera-bump": StudyTable(
        "PA10 camera bumped 10 deg, 2 cm mid-alignment, calibration not updated (beyond the "
        "thesis)",
        "align",
        ("camera_bump",),
    ),
    "shape-align-6d": StudyTable(
        "Shape alignment in six degrees of freedom, tilted up to 25 deg and turned up to 90 deg "
        "(beyond the thesis)",
        "align",
    ),
    "recognition": StudyTable(
        "Shape alignment among look-alike plates, recognised by their canonical curves (beyond "
        "the thesis)",
        "align",
        ("distractors",),
    ),
    "robustness": StudyTable("Robustness (beyond the thesis)", None),
    "speed": StudyTable(
        "PA10 circle: accuracy against target speed v_mid = n_p x 30 Hz", "trajectory", ("n_p",)
    ),
}
