"""Test-wide settings.

The server's tests run on the virtual-time loop (``commanding_sensors.clock``):
their sleeps and timeouts are exact and take no wall-clock time, so they hold on a
busy machine.  Tests of real I/O (the serial link, the emulator) keep asyncio's
default loop.
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable, Mapping

import pytest

from commanding_sensors.clock import VirtualEventLoop

VIRTUAL_TIME_MODULES = {
    "test_server",
    "test_server_properties",
    "test_server_safety",
    "test_streams",
}


def pytest_asyncio_loop_factories(
    config: pytest.Config, item: pytest.Item
) -> Mapping[str, Callable[[], asyncio.AbstractEventLoop]]:
    module = getattr(item, "module", None)
    if module is not None and module.__name__.rpartition(".")[2] in VIRTUAL_TIME_MODULES:
        return {"virtual": VirtualEventLoop}
    return {"real": asyncio.new_event_loop}  # (the hook must name a loop for every test)
