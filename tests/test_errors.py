"""One exception base class for the library, and one formatter of pydantic's
complaints."""

from __future__ import annotations

import importlib
import inspect
import pkgutil

import pytest
from pydantic import BaseModel, Field, ValidationError

import commanding_sensors
from commanding_sensors.errors import CommandingSensorsError, explain, where

# Defined in a module another part of issue 10 rewrites; each to go under the base.
NOT_YET: set[str] = set()


def _library_exceptions() -> list[type[BaseException]]:
    found = []
    for info in pkgutil.walk_packages(commanding_sensors.__path__, "commanding_sensors."):
        if info.name.endswith("__main__"):
            continue
        module = importlib.import_module(info.name)
        for _, value in inspect.getmembers(module, inspect.isclass):
            if issubclass(value, BaseException) and value.__module__ == info.name:
                found.append(value)
    return found


def test_every_exception_of_the_library_is_under_the_one_base() -> None:
    exceptions = _library_exceptions()
    assert len(exceptions) >= 10  # the walk is not vacuous
    outside = sorted(
        f"{e.__module__}.{e.__qualname__}"
        for e in exceptions
        if not issubclass(e, CommandingSensorsError)
    )
    assert set(outside) <= NOT_YET, outside


def test_the_base_keeps_the_builtins_they_always_were() -> None:
    from commanding_sensors import ConfigError, ServerStopped, UnknownClient, WorldError

    assert issubclass(WorldError, ValueError) and issubclass(ConfigError, ValueError)
    assert issubclass(ServerStopped, RuntimeError) and issubclass(UnknownClient, KeyError)


GREATER = "Input should be greater than 0 (got -1)"


class _Door(BaseModel):
    width: float = Field(gt=0)


class _World(BaseModel):
    name: str
    doors: list[_Door]


@pytest.mark.parametrize(
    ("whole_path", "says"),
    [
        (
            True,
            "f.toml: entry doors[1], field doors[1].width: " + GREATER,
        ),
        (False, "f.toml: entry doors, field [1].width: " + GREATER),
    ],
)
def test_a_complaint_names_the_source_the_entry_and_the_field(whole_path: bool, says: str) -> None:
    with pytest.raises(ValidationError) as caught:
        _World.model_validate({"name": "w", "doors": [{"width": 1}, {"width": -1}]})
    assert explain("f.toml", caught.value, whole_path=whole_path) == says


def test_a_missing_top_level_field_has_no_value_to_show() -> None:
    with pytest.raises(ValidationError) as caught:
        _World.model_validate({"doors": []})
    assert explain("f.toml", caught.value, whole_path=True) == "f.toml: field name: Field required"
    assert where(("walls", 0, "points", 1, 1)) == "walls[0].points[1][1]"
    assert where(()) == "(top level)"
