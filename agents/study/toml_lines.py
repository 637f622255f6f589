"""Where each value of a TOML document starts: the line numbers ``tomllib`` does not give.

:func:`value_lines` maps every key path of a document, as its ``tomllib.loads`` result is
indexed (``("run", 4, "conditions", 0, "name")``), to the 1-based line of that key, or of the
start of that array element. It reads the layout only: the text must be valid TOML, which
``tomllib`` checks first.
"""

from __future__ import annotations

import re

Path = tuple[str | int, ...]
_BARE = re.compile(r"[A-Za-z0-9_-]+")
_SCALAR_END = re.compile(r"[,\]}\s#]")


class _Scanner:
    def __init__(self, text: str) -> None:
        self.text = text
        self.i = 0
        self.lines: dict[Path, int] = {}

    @property
    def line(self) -> int:
        return self.text.count("\n", 0, self.i) + 1

    def peek(self, n: int = 1) -> str:
        return self.text[self.i : self.i + n]

    def skip(self, newlines: bool) -> None:
        """Past blanks, comments and (``newlines``) line ends."""
        blanks = " \t\r\n" if newlines else " \t"
        while self.i < len(self.text):
            if self.text[self.i] in blanks:
                self.i += 1
            elif self.text[self.i] == "#":
                end = self.text.find("\n", self.i)
                self.i = len(self.text) if end < 0 else end
            else:
                return

    def mark(self, path: Path) -> None:
        self.lines.setdefault(path, self.line)

    def string(self) -> str:
        """A quoted string or key at ``i``, its text (escapes kept: keys rarely have them)."""
        for quote in ('"""', "'''", '"', "'"):
            if self.peek(len(quote)) == quote:
                break
        start = self.i + len(quote)
        end = start
        while True:
            end = self.text.index(quote, end)
            escapes = len(self.text[start:end]) - len(self.text[start:end].rstrip("\\"))
            if quote[0] == "'" or escapes % 2 == 0:
                break
            end += 1
        while len(quote) == 3 and self.text[end + 3 : end + 4] == quote[0]:  # """a"""" ends later
            end += 1
        self.i = end + len(quote)
        return self.text[start:end]

    def key(self) -> list[str]:
        """A dotted key at ``i``, its parts; ``i`` after it."""
        parts = []
        while True:
            self.skip(newlines=False)
            if self.peek() in "\"'":
                parts.append(self.string())
            else:
                match = _BARE.match(self.text, self.i)
                assert match, f"no key at line {self.line}"
                parts.append(match.group())
                self.i = match.end()
            self.skip(newlines=False)
            if self.peek() != ".":
                return parts
            self.i += 1

    def value(self, path: Path) -> None:
        self.skip(newlines=False)
        if self.peek() == "[":
            self.i += 1
            index = 0
            while True:
                self.skip(newlines=True)
                if self.peek() == "]":
                    self.i += 1
                    return
                self.mark((*path, index))
                self.value((*path, index))
                self.skip(newlines=True)
                if self.peek() == ",":
                    self.i += 1
                    index += 1
        elif self.peek() == "{":
            self.i += 1
            while True:
                self.skip(newlines=True)
                if self.peek() == "}":
                    self.i += 1
                    return
                self.pair(path)
                self.skip(newlines=True)
                if self.peek() == ",":
                    self.i += 1
        elif self.peek() in "\"'":
            self.string()
        else:
            match = _SCALAR_END.search(self.text, self.i)
            self.i = match.start() if match else len(self.text)

    def pair(self, table: Path) -> None:
        """``key = value`` at ``i``, in ``table``."""
        start = self.line
        keys = self.key()
        for end in range(1, len(keys) + 1):  # a dotted key makes its tables
            self.lines.setdefault((*table, *keys[:end]), start)
        path = (*table, *keys)
        self.skip(newlines=False)
        assert self.peek() == "=", f"no '=' at line {self.line}"
        self.i += 1
        self.value(path)

    def document(self) -> dict[Path, int]:
        table: Path = ()
        arrays: dict[Path, int] = {}  # an array of tables (indexed path) -> its length
        while True:
            self.skip(newlines=True)
            if self.i >= len(self.text):
                return self.lines
            if self.peek() != "[":
                self.pair(table)
                continue
            many = self.peek(2) == "[["
            self.i += 2 if many else 1
            keys = self.key()
            self.i = self.text.index("]]" if many else "]", self.i) + (2 if many else 1)
            resolved: Path = ()
            for k, key in enumerate(keys):
                resolved = (*resolved, key)
                if resolved in arrays and (k < len(keys) - 1 or not many):
                    resolved = (*resolved, arrays[resolved] - 1)
                self.mark(resolved)  # a header makes the tables it names
            if many:
                arrays[resolved] = arrays.get(resolved, 0) + 1
                resolved = (*resolved, arrays[resolved] - 1)
                self.mark(resolved)
            table = resolved


def value_lines(text: str) -> dict[Path, int]:
    """The 1-based line of every key and array element of the valid TOML ``text``."""
    return _Scanner(text).document()


def line_of(lines: dict[Path, int], path: Path) -> int:
    """The line of ``path``, or of its longest prefix that has one (1: the document)."""
    for end in range(len(path), 0, -1):
        if path[:end] in lines:
            return lines[path[:end]]
    return 1


def dotted(path: Path) -> str:
    """``("run", 4, "conditions", 0)`` as ``run[4].conditions[0]``."""
    out = ""
    for part in path:
        out += f"[{part}]" if isinstance(part, int) else f".{part}" if out else str(part)
    return out
