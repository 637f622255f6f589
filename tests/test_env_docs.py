"""The env docstrings are built from one table (``uvs_gym.envs.docs``): each ID's has every
common row once, a row for each of its own keyword arguments and no other, the defaults the
env really has and the info keys it really returns."""

from __future__ import annotations

import ast
import inspect
import re
from collections import Counter
from pathlib import Path
from typing import Any

import gymnasium as gym
import pytest

import uvs_gym
from tests.conftest import INFO_KEYS
from tests.test_common import DOC_SECTIONS
from uvs_gym.envs import docs
from uvs_gym.envs.base import COMMON_KWARGS, ServoEnv

API_MD = Path(__file__).resolve().parents[1] / "docs" / "api.md"


def _class(env_id: str) -> type[ServoEnv]:
    cls = gym.envs.registration.load_env_creator(str(gym.spec(env_id).entry_point))
    assert isinstance(cls, type) and issubclass(cls, ServoEnv)
    return cls


def _own(cls: type) -> list[str]:
    """The keyword arguments of the class's own ``__init__`` (ServoEnv's are the common ones)."""
    params = inspect.signature(cls.__init__).parameters
    return [p for p in params if p not in ("self", "kwargs")]


def _rows(text: str, start: str, end: str) -> list[list[str]]:
    """The cells of every table row naming something (``| `name` | ...``) between two
    headings."""
    section = text[text.index(start) : text.index(end, text.index(start))]
    return [
        [cell.strip() for cell in line.strip().strip("|").split("|")]
        for line in section.splitlines()
        if line.lstrip().startswith("| `")
    ]


def _name(cell: str) -> str:
    return cell.strip("`")


@pytest.mark.parametrize("env_id", uvs_gym.ENV_IDS)
def test_each_doc_has_its_own_rows_then_every_common_row_once(env_id: str) -> None:
    cls = _class(env_id)
    doc = cls.__doc__ or ""
    rows = _rows(doc, "## Arguments", "## Info Keys")
    names = [_name(row[0]) for row in rows]
    # no argument missing, no row without an argument, none twice, own ones first
    assert names == [*_own(cls), *COMMON_KWARGS], env_id
    for name, kind, _, text in rows:
        assert (kind, text) == docs.ARGUMENTS[_name(name)][1:], (env_id, name)
    for name in COMMON_KWARGS:  # once in the whole docstring: the table's row
        assert doc.count(f"| `{name}` ") == 1, (env_id, name)
    assert "$" not in doc, env_id  # every placeholder filled
    at = [doc.index(s) for s in DOC_SECTIONS]
    assert at == sorted(at), env_id


@pytest.mark.parametrize("env_id", uvs_gym.ENV_IDS)
def test_documented_defaults_and_info_keys_are_the_envs(env_id: str) -> None:
    cls = _class(env_id)
    doc = cls.__doc__ or ""
    defaults: dict[str, Any] = {
        _name(row[0]): ast.literal_eval(row[2].strip("`"))
        for row in _rows(doc, "## Arguments", "## Info Keys")
    }
    signature = inspect.signature(cls.__init__).parameters
    for name in _own(cls):
        assert defaults[name] == signature[name].default, (env_id, name)
    env = gym.make(env_id)  # the common ones as the built env holds them
    _, info = env.reset(seed=0)
    for name in COMMON_KWARGS:
        assert defaults[name] == getattr(env.unwrapped, name), (env_id, name)
    keys = [_name(row[0]) for row in _rows(doc, "## Info Keys", "## Version History")]
    assert sorted(keys) == sorted(info) and len(set(keys)) == len(keys), env_id
    for row in _rows(doc, "## Info Keys", "## Version History"):
        assert row[2].startswith(docs.INFO_KEYS[_name(row[0])].text), (env_id, row)
    env.close()


def test_the_base_doc_has_the_common_rows_and_keys() -> None:
    doc = ServoEnv.__doc__ or ""
    assert [_name(r[0]) for r in _rows(doc, "| Parameter", "| Key ")] == list(COMMON_KWARGS)
    assert [_name(r[0]) for r in _rows(doc, "| Key ", "Each ID adds")] == list(
        docs.COMMON_INFO_KEYS
    )
    assert set(docs.COMMON_INFO_KEYS) == INFO_KEYS


def test_every_row_belongs_to_some_id() -> None:
    """No stale row: each argument row is an argument, each info row a key, of some ID."""
    arguments = {a for env_id in uvs_gym.ENV_IDS for a in _own(_class(env_id))}
    assert set(docs.ARGUMENTS) == arguments | set(COMMON_KWARGS)
    keys = set()
    for env_id in uvs_gym.ENV_IDS:
        env = gym.make(env_id)
        keys |= set(env.reset(seed=0)[1])
        env.close()
    assert set(docs.INFO_KEYS) == keys


def test_the_reference_lists_every_argument_once() -> None:
    """docs/api.md's argument tables (every ID's, then per ID) name each argument once."""
    names = Counter(
        _name(row[0]) for row in _rows(API_MD.read_text(), "### Arguments", "### Reset")
    )
    assert set(names) == set(docs.ARGUMENTS) and set(names.values()) == {1}


def test_a_doc_that_does_not_match_its_class_is_refused_naming_it() -> None:
    class Painted(ServoEnv):
        """$arguments"""

        def __init__(self, colour: str = "red", **kwargs: Any) -> None:
            raise AssertionError("never built")

    with pytest.raises(
        KeyError,
        match=re.escape("Painted: defaults [] are no arguments; arguments ['colour'] have no row"),
    ):
        docs.documented()(Painted)
    with pytest.raises(KeyError, match=re.escape("Painted: defaults ['colour_px']")):
        docs.documented(defaults={"colour_px": 1.0})(Painted)

    class Typo(ServoEnv):
        """## Rewards
        $reward
        """

    with pytest.raises(KeyError, match=re.escape("Typo's docstring: no paragraph $reward")):
        docs.documented()(Typo)
    with pytest.raises(KeyError, match=re.escape("Typo: info keys ['colour']")):
        docs.documented(info_keys=("colour",))(Typo)
