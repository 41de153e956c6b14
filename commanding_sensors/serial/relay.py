"""A fault-injecting relay: a "cable" between a port and a new pseudo-terminal
(or a TCP port it listens on) that corrupts, drops, delays or cuts bytes at given
rates, seeded.

::

    driver <-> relay.path (a new pty, or tcp://HOST:PORT) <-> relay <-> upstream <-> emulator

The upstream is a pyserial URL, a device path or ``tcp://HOST:PORT``; with
``listen=(HOST, PORT)`` the host's side is a TCP server (one host at a time: a new
connection replaces the last) instead of a pty.

Each direction draws from its own random generator, seeded from ``seed``, and
makes the same number of draws for every byte, so *which* bytes are hit depends
only on the seed and the byte's position in its direction, not on timing.

Rates are per byte.  ``corrupt``: xor the byte with a random non-zero value.
``drop``: lose it.  ``delay``: deliver it ``delay_time`` seconds late (the bytes behind it
wait for it: order is kept).  ``cut``: lose it and every byte in
both directions for ``cut_time`` seconds.  :meth:`FaultyRelay.cut` and
:meth:`~FaultyRelay.restore` cut the line by hand.

``python -m commanding_sensors.serial.relay UPSTREAM --corrupt 0.01`` runs one and
prints the new port's path (``--listen HOST:PORT`` for TCP).
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import logging
import random
import signal
import sys
from collections import deque
from dataclasses import dataclass, field
from types import TracebackType
from typing import Annotated, Self

from pydantic import BaseModel, ConfigDict, Field

from .link import Link, PseudoTerminal, open_link

log = logging.getLogger(__name__)

Rate = Annotated[float, Field(ge=0.0, le=1.0)]


class Faults(BaseModel):
    """Per-byte fault rates and the durations of delays and cuts (seconds)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    corrupt: Rate = 0.0
    drop: Rate = 0.0
    delay: Rate = 0.0
    delay_time: Annotated[float, Field(ge=0.0)] = 0.2
    cut: Rate = 0.0
    cut_time: Annotated[float, Field(ge=0.0)] = 0.5


@dataclass
class DirectionStats:
    forwarded: int = 0
    corrupted: int = 0
    dropped: int = 0
    delayed: int = 0
    cut: int = 0


@dataclass
class RelayStats:
    to_robot: DirectionStats = field(default_factory=DirectionStats)
    """From the new pty (the driver's side) to the upstream port."""
    to_host: DirectionStats = field(default_factory=DirectionStats)
    """From the upstream port back to the driver."""


class _Direction:
    def __init__(self, relay: FaultyRelay, rng: random.Random, stats: DirectionStats) -> None:
        self.relay = relay
        self.rng = rng
        self.stats = stats
        self.faults = Faults()
        self.out: Link | None = None
        self._held: deque[tuple[float, bytes]] = deque()  # (release time, bytes), in order
        self._last = 0.0  # release time of the last byte held
        self._timer: asyncio.TimerHandle | None = None

    def push(self, data: bytes) -> None:
        relay, rng, stats, f = self.relay, self.rng, self.stats, self.faults
        now = asyncio.get_running_loop().time()
        chunk, at = bytearray(), now
        for byte in data:
            # Always five draws a byte: what is hit depends on the position only.
            r_cut, r_drop, r_corrupt, r_delay = (rng.random() for _ in range(4))
            mask = rng.randrange(1, 256)
            if relay.is_cut(now) or r_cut < f.cut:
                if not relay.is_cut(now):
                    relay.cut(f.cut_time)
                stats.cut += 1
                continue
            if r_drop < f.drop:
                stats.dropped += 1
                continue
            if r_corrupt < f.corrupt:
                byte ^= mask
                stats.corrupted += 1
            release = max(now, self._last)
            if r_delay < f.delay:
                release = max(release, now + f.delay_time)
                stats.delayed += 1
            if release != at and chunk:
                self._held.append((at, bytes(chunk)))
                chunk.clear()
            chunk.append(byte)
            at = self._last = release
        if chunk:
            self._held.append((at, bytes(chunk)))
        self._release()

    def _release(self) -> None:
        self._timer = None
        loop = asyncio.get_running_loop()
        now = loop.time()
        while self._held and self._held[0][0] <= now:
            _, data = self._held.popleft()
            if self.out is not None:
                self.stats.forwarded += len(data)
                self.out.write(data)
        if self._held and self._timer is None:
            self._timer = loop.call_at(self._held[0][0], self._release)

    def close(self) -> None:
        if self._timer is not None:
            self._timer.cancel()


class FaultyRelay:
    """Relays bytes between ``upstream`` (a pyserial URL or device path: the robot's
    side) and a new pseudo-terminal (:attr:`path`: the host's side), with
    :class:`Faults`.  Setting :attr:`faults` sets both directions;
    :attr:`to_robot` and :attr:`to_host` set one each, at any time.
    ``listen``: serve the host's side on this TCP ``(host, port)`` (port 0: any free
    one; :attr:`path` is then ``tcp://host:port``) instead of a new pty.
    Use as ``async with FaultyRelay(port) as relay:``."""

    def __init__(
        self,
        upstream: str,
        faults: Faults | None = None,
        *,
        seed: int = 0,
        baudrate: int = 9600,
        listen: tuple[str, int] | None = None,
    ) -> None:
        self.upstream = upstream
        self.baudrate = baudrate
        self.stats = RelayStats()
        self.listen = listen
        self.pty: PseudoTerminal | None = PseudoTerminal() if listen is None else None
        self.path = self.pty.path if self.pty is not None else ""
        """Where the host connects: the pty's path, or ``tcp://host:port`` once entered."""
        self._server: asyncio.Server | None = None
        self._cut_until = 0.0
        self._up = _Direction(self, random.Random(seed * 2), self.stats.to_robot)
        self._down = _Direction(self, random.Random(seed * 2 + 1), self.stats.to_host)
        self.faults = faults or Faults()
        self._links: list[Link] = []
        self.lost = asyncio.Event()
        """Set when the upstream port is lost (the relay does not reopen it)."""

    @property
    def faults(self) -> Faults:
        """The faults of both directions (those towards the robot, if they differ)."""
        return self._up.faults

    @faults.setter
    def faults(self, faults: Faults) -> None:
        self._up.faults = self._down.faults = faults

    @property
    def to_robot(self) -> Faults:
        return self._up.faults

    @to_robot.setter
    def to_robot(self, faults: Faults) -> None:
        self._up.faults = faults

    @property
    def to_host(self) -> Faults:
        return self._down.faults

    @to_host.setter
    def to_host(self, faults: Faults) -> None:
        self._down.faults = faults

    def is_cut(self, now: float | None = None) -> bool:
        now = asyncio.get_running_loop().time() if now is None else now
        return now < self._cut_until

    def cut(self, duration: float = float("inf")) -> None:
        """Lose every byte, both ways, for ``duration`` seconds (default: until
        :meth:`restore`)."""
        self._cut_until = asyncio.get_running_loop().time() + duration
        log.info("relay: line cut for %g s", duration)

    def restore(self) -> None:
        self._cut_until = 0.0
        log.info("relay: line restored")

    def _lost(self, exc: Exception | None) -> None:
        if not self.lost.is_set():
            log.warning("relay: upstream %s lost (%s)", self.upstream, exc)
            self.lost.set()

    async def __aenter__(self) -> Self:
        upstream = self.upstream
        if upstream.startswith("tcp://"):
            upstream = "socket://" + upstream.removeprefix("tcp://")
        try:
            up = await open_link(upstream, self._down.push, self._lost, baudrate=self.baudrate)
            self._links.append(up)
            self._up.out = up
            if self.pty is not None:
                down = await open_link(self.pty, self._up.push, self._lost)
                self._links.append(down)
                self._down.out = down
            else:
                assert self.listen is not None
                loop = asyncio.get_running_loop()
                self._server = await loop.create_server(lambda: _TcpHost(self), *self.listen)
                host, port = self._server.sockets[0].getsockname()[:2]
                self.path = f"tcp://{host}:{port}"
        except BaseException:
            await self.aclose()
            raise
        return self

    async def __aexit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        await self.aclose()

    async def aclose(self) -> None:
        _TcpHost.drop(self)
        self._up.close()
        self._down.close()
        self._up.out = self._down.out = None
        for link in self._links:
            link.close()
        self._links.clear()
        if self._server is not None:
            self._server.close()
            await self._server.wait_closed()
            self._server = None
        await asyncio.sleep(0)
        if self.pty is not None:
            self.pty.close()


class _TcpHost(asyncio.Protocol):
    """The host's side over TCP: the newest connection is the one relayed."""

    def __init__(self, relay: FaultyRelay) -> None:
        self.relay = relay
        self.transport: asyncio.Transport | None = None

    @staticmethod
    def drop(relay: FaultyRelay) -> None:
        """Close the connection ``relay`` relays, if any."""
        current = relay._down.out
        relay._down.out = None
        if isinstance(current, _TcpLink):
            current.close()

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        assert isinstance(transport, asyncio.Transport)
        _TcpHost.drop(self.relay)
        self.transport = transport
        self.relay._down.out = _TcpLink(self, transport)

    def data_received(self, data: bytes) -> None:
        out = self.relay._down.out
        if isinstance(out, _TcpLink) and out.host is self:
            self.relay._up.push(data)

    def connection_lost(self, exc: Exception | None) -> None:
        out = self.relay._down.out
        if isinstance(out, _TcpLink) and out.host is self:
            self.relay._down.out = None


class _TcpLink:
    def __init__(self, host: _TcpHost, transport: asyncio.Transport) -> None:
        self.host = host
        self.transport = transport

    def write(self, data: bytes) -> None:
        if not self.transport.is_closing():
            self.transport.write(data)

    def close(self) -> None:
        self.transport.close()


async def _main(args: argparse.Namespace) -> None:
    faults = Faults(
        corrupt=args.corrupt,
        drop=args.drop,
        delay=args.delay,
        delay_time=args.delay_time,
        cut=args.cut,
        cut_time=args.cut_time,
    )
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop.set)
    listen = None
    if args.listen:
        host, _, port = args.listen.rpartition(":")
        listen = (host or "127.0.0.1", int(port))
    relay = FaultyRelay(
        args.upstream, faults, seed=args.seed, baudrate=args.baudrate, listen=listen
    )
    async with relay:
        print(relay.path, flush=True)
        waiters = [asyncio.ensure_future(stop.wait()), asyncio.ensure_future(relay.lost.wait())]
        await asyncio.wait(waiters, return_when=asyncio.FIRST_COMPLETED)
        for waiter in waiters:
            waiter.cancel()
        log.info("relay: %s", relay.stats)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        prog="python -m commanding_sensors.serial.relay",
        description="Relay a serial port to a new pty with injected faults; print its path.",
    )
    parser.add_argument("upstream", help="pyserial URL, device path or tcp://HOST:PORT to relay")
    parser.add_argument("--listen", help="serve the host's side on TCP HOST:PORT, not a new pty")
    parser.add_argument("--baudrate", type=int, default=9600)
    parser.add_argument("--seed", type=int, default=0)
    for name in ("corrupt", "drop", "delay", "cut"):
        parser.add_argument(f"--{name}", type=float, default=0.0, help="per-byte rate")
    parser.add_argument("--delay-time", type=float, default=0.2)
    parser.add_argument("--cut-time", type=float, default=0.5)
    parser.add_argument("--log-level", default="INFO")
    args = parser.parse_args(argv)
    logging.basicConfig(level=args.log_level.upper(), stream=sys.stderr)
    with contextlib.suppress(KeyboardInterrupt):
        asyncio.run(_main(args))


if __name__ == "__main__":
    main()
