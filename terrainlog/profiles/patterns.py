"""The regular expressions of profiles (file patterns, instance and name patterns), matched
by RE2: time linear in the name, whatever the pattern.

Python's `re` backtracks: `(?P<run>(a|a)*)\\.csv` or ten `.*` in a row take exponential or
polynomial time on a long file name, and a backreference cannot be matched without
backtracking at all. A profile's pattern is compiled by RE2 (google-re2), which has neither
problem; the syntax it lacks (backreferences, lookaround, possessive repetition) is refused
when the profile is checked, naming the pattern. Patterns are at most MAX_PATTERN characters
and names longer than MAX_NAME characters match nothing, so memory and time stay bounded too.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from typing import Any, Protocol

import re2  # type: ignore[import-untyped]

__all__ = ["MAX_NAME", "MAX_PATTERN", "Match", "Pattern", "PatternError", "compile_pattern"]

MAX_PATTERN = 1000  # characters of a pattern
MAX_NAME = 4096  # characters of a name matched against one (file names are at most 255 bytes)
_MAX_MEM = 8 << 20  # bytes of RE2's compiled program and its caches per pattern

_OPTIONS = re2.Options()
_OPTIONS.log_errors = False  # the error is raised, not also printed to stderr
_OPTIONS.max_mem = _MAX_MEM


class PatternError(ValueError):
    """A pattern that RE2 cannot compile, or one over the size bound."""


class Match(Protocol):
    def __getitem__(self, group: str | int) -> str | None: ...

    def groupdict(self) -> dict[str, str | None]: ...


class Pattern:
    """A compiled profile pattern: `pattern`, `groupindex`, `fullmatch` and `search` as in
    `re.Pattern`, matched in linear time."""

    __slots__ = ("_regex", "groupindex", "pattern")

    def __init__(self, pattern: str, regex: Any) -> None:
        self.pattern = pattern
        self._regex = regex
        # in the order the groups appear, as re gives them (log names list them that way)
        self.groupindex: Mapping[str, int] = dict(
            sorted(regex.groupindex.items(), key=lambda item: item[1])
        )

    def fullmatch(self, text: str) -> Match | None:
        if len(text) > MAX_NAME:
            return None
        return self._regex.fullmatch(text)  # type: ignore[no-any-return]

    def search(self, text: str) -> Match | None:
        if len(text) > MAX_NAME:
            return None
        return self._regex.search(text)  # type: ignore[no-any-return]

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Pattern) and other.pattern == self.pattern

    def __hash__(self) -> int:
        return hash(self.pattern)

    def __repr__(self) -> str:
        return f"Pattern({self.pattern!r})"

    def __reduce__(self) -> tuple[Any, tuple[str]]:  # profiles travel to worker processes
        return compile_pattern, (self.pattern,)


_UNSUPPORTED = (
    (re.compile(r"\(\?P=|\\[1-9]|\\g<"), "a backreference"),
    (re.compile(r"\(\?<?[=!]"), "a lookahead or lookbehind"),
    (re.compile(r"\(\?>|[*+?}]\+"), "an atomic group or possessive repetition"),
)


def compile_pattern(pattern: str) -> Pattern:
    """The pattern compiled by RE2; PatternError says what is wrong in words."""
    if len(pattern) > MAX_PATTERN:
        raise PatternError(f"longer than {MAX_PATTERN} characters")
    try:
        regex = re2.compile(pattern, _OPTIONS)
    except re2.error as exc:
        detail = exc.args[0].decode() if exc.args and isinstance(exc.args[0], bytes) else exc
        for shape, name in _UNSUPPORTED:
            if shape.search(pattern):
                raise PatternError(
                    f"uses {name}, which the pattern engine (RE2: matching in time linear in "
                    f"the name) does not have: {detail}"
                ) from None
        raise PatternError(f"not a valid regular expression (RE2 syntax): {detail}") from None
    return Pattern(pattern, regex)
