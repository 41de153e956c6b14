"""One exception for bad sensor and client configuration, with messages that name
the entry and the field, raised when the configuration is loaded."""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from ..errors import CommandingSensorsError
from ..errors import explain as describe

__all__ = ["ConfigError", "explain", "read_toml"]


class ConfigError(CommandingSensorsError, ValueError):
    """A decision table, a logical sensor or a threshold is not valid; the message
    names the source, the entry and the field."""


def explain(source: str, error: ValidationError) -> ConfigError:
    """A :class:`ConfigError` listing each of pydantic's complaints as
    ``source: entry ..., field ...: message (got value)``."""
    return ConfigError(describe(source, error))


def read_toml(path: str | Path) -> dict[str, Any]:
    """The contents of a TOML file; an unreadable or invalid file raises
    :class:`ConfigError` naming it."""
    path = Path(path)
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, tomllib.TOMLDecodeError) as error:
        raise ConfigError(f"{path}: {error}") from error
