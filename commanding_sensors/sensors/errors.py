"""One exception for bad sensor and client configuration, with messages that name
the entry and the field, raised when the configuration is loaded."""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any

from pydantic import ValidationError

__all__ = ["ConfigError", "explain", "read_toml"]


class ConfigError(ValueError):
    """A decision table, a logical sensor or a threshold is not valid; the message
    names the source, the entry and the field."""


def _where(loc: tuple[int | str, ...]) -> str:
    out = ""
    for part in loc:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out or "(top level)"


def explain(source: str, error: ValidationError) -> ConfigError:
    """A :class:`ConfigError` listing each of pydantic's complaints as
    ``source: entry ..., field ...: message (got value)``."""
    lines = []
    for item in error.errors():
        loc = tuple(item["loc"])
        entry = _where(loc[:1]) if loc else "(top level)"
        got = f" (got {item['input']!r})" if item["type"] != "missing" else ""
        field = f", field {_where(loc[1:])}" if len(loc) > 1 else ""
        lines.append(f"{source}: entry {entry}{field}: {item['msg']}{got}")
    return ConfigError("\n".join(lines))


def read_toml(path: str | Path) -> dict[str, Any]:
    """The contents of a TOML file; an unreadable or invalid file raises
    :class:`ConfigError` naming it."""
    path = Path(path)
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, tomllib.TOMLDecodeError) as error:
        raise ConfigError(f"{path}: {error}") from error
