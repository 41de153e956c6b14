"""Opening and closing a Zenoh session from asyncio, and carrying Zenoh's callbacks
into the event loop.

Zenoh's Python API is synchronous and calls back on its own threads.  Here:

- :class:`ZenohSettings` is the one place a session is configured (endpoints,
  lease, scouting, an optional Zenoh config file for TLS and authentication);
- :func:`open_session` and :func:`close_session` run the blocking calls in a
  thread, each bounded in wall-clock time;
- :func:`to_loop` wraps a function of the loop so that a Zenoh thread may call
  it: the call is queued with ``loop.call_soon_threadsafe`` (the only thing done
  on Zenoh's thread), and dropped once the loop has closed.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Annotated, Literal, Self, TypeVar

import zenoh
from pydantic import BaseModel, ConfigDict, Field, model_validator

from .. import clock
from ..errors import CommandingSensorsError

__all__ = [
    "DEFAULT_ENDPOINT",
    "RemoteError",
    "ZenohSettings",
    "close_session",
    "open_session",
    "to_loop",
]

logger = logging.getLogger("commanding_sensors.remote")

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
"""Where a server listens and a remote client connects unless told otherwise."""

_LOOPBACK_HOSTS = ("127.0.0.1", "localhost", "[::1]")

T = TypeVar("T")


class RemoteError(CommandingSensorsError, RuntimeError):
    """A remote call that could not be made: no session, no server answering."""


class ZenohSettings(BaseModel):
    """How a Zenoh session is opened (both ends need the same ``lease``).

    ``listen``/``connect``: Zenoh endpoints (``tcp/HOST:PORT``, ``tls/...``).  A
    listening endpoint off the loopback interface is refused unless
    ``any_interface`` is set: a robot is not offered to a network by default.
    ``lease``: seconds after which a silent peer (frozen, unplugged) is declared
    gone (Zenoh's ``transport/link/tx/lease``).  ``multicast`` and ``gossip``:
    Zenoh's scouting, off: a server and its clients form a star of explicit
    links (clients need not know each other).  ``config_file``: a Zenoh JSON5
    configuration read first (TLS certificates, user and password, access
    control); the fields here are applied over it.
    """

    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)

    mode: Literal["peer", "client"] = "peer"
    listen: tuple[str, ...] = ()
    connect: tuple[str, ...] = ()
    lease: Annotated[float, Field(gt=0.0, le=3600.0)] = 1.0
    multicast: bool = False
    gossip: bool = False
    any_interface: bool = False
    config_file: Path | None = None
    open_timeout: Annotated[float, Field(gt=0.0)] = 10.0

    @model_validator(mode="after")
    def _loopback_unless_told(self) -> Self:
        if not self.any_interface:
            for endpoint in self.listen:
                host = endpoint.partition("/")[2].rpartition(":")[0]
                if host not in _LOOPBACK_HOSTS:
                    raise ValueError(
                        f"listen: {endpoint!r} is not on the loopback interface; "
                        "set any_interface (--any-interface) to offer the robot to a network"
                    )
        return self

    def config(self) -> zenoh.Config:
        """The Zenoh configuration these settings describe."""
        config = (
            zenoh.Config.from_file(str(self.config_file))
            if self.config_file is not None
            else zenoh.Config()
        )
        config.insert_json5("mode", json.dumps(self.mode))
        config.insert_json5("scouting/multicast/enabled", json.dumps(self.multicast))
        config.insert_json5("scouting/gossip/enabled", json.dumps(self.gossip))
        config.insert_json5("listen/endpoints", json.dumps(list(self.listen)))
        config.insert_json5("connect/endpoints", json.dumps(list(self.connect)))
        config.insert_json5("transport/link/tx/lease", json.dumps(round(self.lease * 1000)))
        return config


async def _bounded_call(call: Callable[[], T], limit: float) -> T:
    """``call()`` in a thread, waited for at most ``limit`` wall-clock seconds
    (``TimeoutError`` then; the call goes on in its thread).

    On a virtual-time loop the wait is in the loop's thread: a loop timer would
    come due at once (the virtual clock does not wait for threads), and the
    clock standing still while Zenoh works is what virtual time means."""
    if clock.is_virtual():
        outcome: list[T | BaseException] = []

        def run() -> None:
            try:
                outcome.append(call())
            except BaseException as error:
                outcome.append(error)

        thread = threading.Thread(target=run, name="zenoh-call", daemon=True)
        thread.start()
        thread.join(limit)
        if not outcome:
            raise TimeoutError
        if isinstance(outcome[0], BaseException):
            raise outcome[0]
        return outcome[0]
    running = asyncio.ensure_future(asyncio.to_thread(call))
    async with asyncio.timeout(limit):
        return await asyncio.shield(running)


async def open_session(settings: ZenohSettings) -> zenoh.Session:
    """A new Zenoh session, opened in a thread within ``settings.open_timeout``;
    :class:`RemoteError` if Zenoh refuses the configuration or takes too long."""
    try:
        config = settings.config()
        return await _bounded_call(lambda: zenoh.open(config), settings.open_timeout)
    except TimeoutError:
        raise RemoteError(
            f"Zenoh did not open a session within {settings.open_timeout:g} s"
        ) from None
    except zenoh.ZError as error:
        raise RemoteError(f"Zenoh could not open a session: {error}") from None


CLOSE_TIMEOUT = 5.0
"""Seconds :func:`close_session` waits for Zenoh (it goes on closing after that)."""


async def close_session(session: zenoh.Session) -> None:
    """Close ``session`` in a thread, waiting at most :data:`CLOSE_TIMEOUT`."""
    try:
        await _bounded_call(session.close, CLOSE_TIMEOUT)
    except TimeoutError:
        logger.warning("the Zenoh session did not close within %g s", CLOSE_TIMEOUT)
    except zenoh.ZError as error:
        logger.warning("closing the Zenoh session: %s", error)


def to_loop(
    loop: asyncio.AbstractEventLoop, function: Callable[[T], object]
) -> Callable[[T], None]:
    """``function`` made callable from a Zenoh thread: each call is queued on
    ``loop`` (and dropped once the loop has closed)."""

    def queued(arg: T) -> None:
        with contextlib.suppress(RuntimeError):  # the loop has closed
            loop.call_soon_threadsafe(function, arg)

    return queued


def undeclare(*entities: object) -> None:
    """Undeclare Zenoh entities (subscribers, queryables, tokens, publishers),
    whatever state their session is in."""
    for entity in entities:
        method = getattr(entity, "undeclare", None)
        if method is not None:
            with contextlib.suppress(zenoh.ZError):
                method()
