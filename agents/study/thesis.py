"""The thesis's reported numbers, as data with their sources (thesis chapter 5).

Each entry: accuracy (mean error norm), precision (its standard deviation), settling time
where reported, and the unit; ``source`` names the table or section. The shape-alignment
results are bounds ("less than"), marked ``bound``.
"""

from __future__ import annotations

from typing import Any

Entry = dict[str, Any]


def _entry(
    unit: str,
    source: str,
    accuracy: float | None = None,
    precision: float | None = None,
    settling_time_s: float | None = None,
    **extra: Any,
) -> Entry:
    return {
        "accuracy": accuracy,
        "precision": precision,
        "settling_time_s": settling_time_s,
        "unit": unit,
        "source": source,
        **extra,
    }


# (section, agent, key) -> entry; key: trajectory name, zoom, or None
THESIS: dict[tuple[str, str, Any], Entry] = {
    # 5.1.1: final alignment error norms (calibrated < 1 px, RLS-GN < 1.5 px = about 5 mm)
    ("shape-align", "ibvs", None): _entry(
        "px", "thesis 5.1.1 A (Fig. 5.5)", accuracy=1.0, bound=True
    ),
    ("shape-align", "rls-gauss-newton", None): _entry(
        "px", "thesis 5.1.1 B-C (Fig. 5.9)", accuracy=1.5, bound=True
    ),
    # Table 5.1: PA10 trajectory tracking, dynamic Gauss-Newton with RLS
    ("pa10-trajectory", "rls-gauss-newton", "square"): _entry(
        "px", "thesis Table 5.1", 11.23, 6.22, alt={"accuracy": 3.7, "precision": 2.0, "unit": "cm"}
    ),
    ("pa10-trajectory", "rls-gauss-newton", "circle"): _entry(
        "px", "thesis Table 5.1", 7.65, 2.48, alt={"accuracy": 2.6, "precision": 0.8, "unit": "cm"}
    ),
    ("pa10-trajectory", "rls-gauss-newton", "sine"): _entry(
        "px", "thesis Table 5.1", 8.11, 3.55, alt={"accuracy": 2.7, "precision": 1.2, "unit": "cm"}
    ),
    # Tables 5.3 (dynamic Gauss-Newton) and 5.4 (optimal): micropositioning, 50 px steps
    ("micro-position", "rls-gauss-newton", 1.0): _entry("um", "thesis Table 5.3", 4.37, 1.32, 1.6),
    ("micro-position", "rls-gauss-newton", 4.0): _entry("um", "thesis Table 5.3", 2.81, 1.44, 3.0),
    ("micro-position", "rls-optimal", 1.0): _entry("um", "thesis Table 5.4", 8.60, 3.65, 1.6),
    ("micro-position", "rls-optimal", 4.0): _entry("um", "thesis Table 5.4", 4.74, 1.92, 1.6),
}

# Tables 5.5 (dynamic Gauss-Newton) and 5.6 (optimal): micro trajectory following, um
_MICRO_TRAJ = {
    ("rls-gauss-newton", 1.0): {
        "square": (3.78, 3.43),
        "circle": (24.87, 4.62),
        "sine": (11.36, 5.87),
    },
    ("rls-gauss-newton", 4.0): {
        "square": (1.45, 1.45),
        "circle": (6.08, 2.95),
        "sine": (2.86, 1.85),
    },
    ("rls-optimal", 1.0): {"square": (8.65, 2.70), "circle": (21.05, 2.90), "sine": (6.14, 2.74)},
    ("rls-optimal", 4.0): {"square": (1.64, 1.12), "circle": (3.30, 1.17), "sine": (1.17, 0.57)},
}
for (_agent, _zoom), _by_path in _MICRO_TRAJ.items():
    _table = "5.5" if _agent == "rls-gauss-newton" else "5.6"
    for _path, (_acc, _prec) in _by_path.items():
        THESIS[("micro-trajectory", _agent, (_zoom, _path))] = _entry(
            "um", f"thesis Table {_table}", _acc, _prec
        )


def thesis_entry(section: str, agent: str, key: Any) -> Entry | None:
    """The thesis's numbers for a study row, or None where the thesis reports none (a
    ``-thesis`` variant of a law is compared with the same numbers as the law)."""
    return THESIS.get((section, agent.removesuffix("-thesis"), key))
