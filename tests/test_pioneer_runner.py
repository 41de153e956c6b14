"""``--robot pioneer:...`` on every runner: the spec parses, and a bad one names the
option."""

from __future__ import annotations

import pytest

from commanding_sensors.tooling.runner import parse_robot


@pytest.mark.parametrize(
    ("spec", "expected"),
    [
        ("pioneer:/dev/ttyUSB0", ("pioneer", "/dev/ttyUSB0", 9600)),
        ("pioneer:/dev/ttyUSB0@115200", ("pioneer", "/dev/ttyUSB0", 115200)),
        ("pioneer:tcp://127.0.0.1:8101", ("pioneer", "tcp://127.0.0.1:8101", 9600)),
    ],
)
def test_pioneer_specs_parse(spec: str, expected: tuple[str, str | None, int]) -> None:
    assert parse_robot(spec) == expected


@pytest.mark.parametrize("spec", ["pioneer:", "pioneer:/dev/x@fast", "pioneers:/dev/x"])
def test_bad_pioneer_specs_name_the_option(spec: str) -> None:
    with pytest.raises(ValueError, match="--robot"):
        parse_robot(spec)
