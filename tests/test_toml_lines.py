"""agents.study.toml_lines: the line of every key and array element of a TOML document."""

from __future__ import annotations

import re
import tomllib
from collections.abc import Iterator
from typing import Any

import tomli_w
from hypothesis import given, settings
from hypothesis import strategies as st

from agents.study.toml_lines import Path, dotted, line_of, value_lines

DOC = '''\
# a comment [[run]]
name = "a [b], {c} # d"
"quoted key" = 'x'
dotted.key = 1
text = """
many "lines" ]
"""
raw = \'\'\'no \\escape\'\'\'
escaped = "a \\\\"
nums = [
  1,
  2, # a comment, ]
  [3, 4],
]

[[run]]
task = "one"
conditions = [
  { name = "p", env_kwargs = { noise_px = 1.0 } },
  { name = "q" },
]

[run.quick]
max_episode_steps = 3

[[run]]
task = "two"

[[run.conditions]]
name = "r"

[[run.conditions]]
name = "s"

[tool.sub]
k = 1
'''


def _paths(value: Any, path: Path = ()) -> Iterator[Path]:
    if path:
        yield path
    if isinstance(value, (dict, list)):
        for key, item in value.items() if isinstance(value, dict) else enumerate(value):
            yield from _paths(item, (*path, key))


def test_every_value_of_the_document_has_its_line() -> None:
    lines = value_lines(DOC)
    assert set(_paths(tomllib.loads(DOC))) <= set(lines)
    text = DOC.splitlines()
    expect = {
        ("name",): 2,
        ("quoted key",): 3,
        ("dotted", "key"): 4,
        ("text",): 5,
        ("raw",): 8,
        ("escaped",): 9,
        ("nums", 1): 12,
        ("nums", 2): 13,
        ("nums", 2, 1): 13,
        ("run", 0): 16,
        ("run", 0, "conditions", 0, "env_kwargs", "noise_px"): 19,
        ("run", 0, "conditions", 1, "name"): 20,
        ("run", 0, "quick", "max_episode_steps"): 24,
        ("run", 1, "task"): 27,
        ("run", 1, "conditions", 0): 29,
        ("run", 1, "conditions", 1, "name"): 33,
        ("tool",): 35,
        ("tool", "sub", "k"): 36,
    }
    assert {path: lines[path] for path in expect} == expect
    assert text[lines[("run", 1, "conditions", 1, "name")] - 1] == 'name = "s"'


def test_a_missing_path_takes_its_nearest_ancestors_line() -> None:
    lines = value_lines(DOC)
    assert line_of(lines, ("run", 1, "conditions", 0, "nothing")) == 29
    assert line_of(lines, ("nowhere",)) == 1


def test_a_path_reads_as_in_the_document() -> None:
    assert dotted(("run", 4, "conditions", 0, "name")) == "run[4].conditions[0].name"
    assert dotted(()) == ""


_TEXT = st.text(alphabet="ab \"\\'[]{}#,.=\n\t", max_size=6)
_SCALARS = st.one_of(_TEXT, st.integers(-9, 9), st.booleans(), st.floats(-9, 9, allow_nan=False))
_KEYS = st.text(alphabet="ab_-. #", min_size=1, max_size=3)
_DOCS = st.dictionaries(
    _KEYS,
    st.recursive(
        _SCALARS,
        lambda inner: st.lists(inner, max_size=3) | st.dictionaries(_KEYS, inner, max_size=3),
        max_leaves=8,
    ),
    min_size=1,
    max_size=4,
)
_STARTS = {str: "\"'", bool: "tf", list: "[", dict: "{["}  # [[table]] too


@settings(max_examples=300, deadline=None, derandomize=True)
@given(_DOCS)
def test_each_key_and_element_of_any_document_is_on_its_line(doc: dict[str, Any]) -> None:
    """Documents tomli-w writes, one array element a line: each key's line holds the key, each
    element's line starts with the element (its quote, bracket, brace or first character)."""
    text = tomli_w.dumps(doc, multiline_strings=True, indent=2)
    assert tomllib.loads(text) == doc
    lines, rows = value_lines(text), text.splitlines()
    for path in _paths(doc):
        row, last = rows[lines[path] - 1], path[-1]
        if isinstance(last, str):
            bare = re.search(rf"(^|[\s.{{,\[]){re.escape(last)}\s*[=.\]]", row)
            assert bare or f'"{last}"' in row, (text, path)
            continue
        value: Any = doc
        for part in path:
            value = value[part]
        start = _STARTS.get(type(value), "-0123456789")
        assert row.strip()[0] in start, (text, path, row)
