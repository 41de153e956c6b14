"""The library's one exception base class and its one formatter of pydantic's
complaints.

Every exception the library raises on purpose is a :class:`CommandingSensorsError`
(and, where one fits, also the built-in it always was: a :class:`ValueError` for a
bad value, a :class:`RuntimeError` for a bad moment), so ``except
CommandingSensorsError`` catches the library's own failures and nothing else.

:func:`explain` turns a :class:`pydantic.ValidationError` into lines that name the
source, the entry and the field, and the value that was refused.
"""

from __future__ import annotations

from pydantic import ValidationError

__all__ = ["CommandingSensorsError", "explain", "where"]


class CommandingSensorsError(Exception):
    """The base class of every exception the library raises on purpose."""


def where(loc: tuple[int | str, ...]) -> str:
    """A pydantic location as one reads it in a file: ``walls[0].points[1]``."""
    out = ""
    for part in loc:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out or "(top level)"


def explain(source: str, error: ValidationError, *, whole_path: bool = False) -> str:
    """Each of pydantic's complaints, one line each:
    ``source: entry ENTRY, field FIELD: message (got value)``.

    The entry is the location's first part (with its index when it is a list of
    entries and ``whole_path``: ``walls[2]``).  The field is the rest of the
    location, within the entry (``sonars[2]`` of the entry ``LS-FRWD``); with
    ``whole_path`` it is the whole location (``walls[2].points[1]``), and a
    top-level field has no entry at all (``field name``)."""
    lines = []
    for item in error.errors():
        loc = tuple(item["loc"])
        got = f" (got {item['input']!r})" if item["type"] != "missing" else ""
        if whole_path:
            entry = ""
            if len(loc) >= 2:  # walls[2] in a list of entries, start in a table
                entry = where(loc[:2] if isinstance(loc[1], int) else loc[:1])
            head = f"entry {entry}, field {where(loc)}" if entry else f"field {where(loc)}"
        else:
            head = f"entry {where(loc[:1])}" if loc else "entry (top level)"
            head += f", field {where(loc[1:])}" if len(loc) > 1 else ""
        lines.append(f"{source}: {head}: {item['msg']}{got}")
    return "\n".join(lines)
