"""The one exception of bad input: :class:`ConfigError`, one line ``FILE: KEY: problem``.

The CLI prints it on stderr and exits with code 2 before anything is written. ``show``
gives a short, bounded repr of any (possibly huge or aliased) YAML value for messages.
"""

from __future__ import annotations

import os
import reprlib
from typing import Any


class ConfigError(Exception):
    """A bad input: one line naming the file, the key and the problem."""

    def __init__(self, file: str | os.PathLike | None, key: str | None, problem: str):
        self.file = _one_line(str(file)) if file is not None else "<input>"
        self.key = _one_line(str(key), 120) if key else "-"
        self.problem = " ".join(str(problem).split())
        super().__init__(str(self))

    def __str__(self) -> str:
        return f"{self.file}: {self.key}: {self.problem}"


def _one_line(s: str, limit: int | None = None) -> str:
    """``s`` with control characters escaped (a key or file name never breaks the line)."""
    if any(ord(c) < 32 or ord(c) == 127 for c in s):
        s = "".join(c.encode("unicode_escape").decode("ascii") if ord(c) < 32 or ord(c) == 127 else c for c in s)
    if limit is not None and len(s) > limit:
        s = s[: limit - 3] + "..."
    return s



_REPR = reprlib.Repr()
_REPR.maxlevel, _REPR.maxlist, _REPR.maxdict, _REPR.maxtuple, _REPR.maxset = 3, 4, 4, 4, 4
_REPR.maxstring, _REPR.maxother, _REPR.maxlong = 40, 40, 40


def show(v: Any) -> str:
    """A short repr: bounded in time and length even for huge or aliased (bomb) data."""
    try:
        s = _REPR.repr(v)
    except Exception:  # a repr that fails must not hide the real problem
        s = f"<{type(v).__name__}>"
    return s if len(s) <= 40 else s[:37] + "..."


