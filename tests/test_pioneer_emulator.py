"""The ARCOS emulator, driven by a small client written from the protocol's facts
alone (``docs/pioneer.md``): raw bytes, its own checksum and SIP parsing, no code of
the driver or of the package's protocol core.  Over a real pseudo-terminal and a
real TCP socket, in real time, the simulator behind it."""

from __future__ import annotations

import asyncio
import struct
from collections.abc import AsyncIterator, Callable
from contextlib import asynccontextmanager

import pytest
import serial_asyncio

from commanding_sensors.description import load_description
from commanding_sensors.pioneer.emulator import serve
from commanding_sensors.robot import Motion
from commanding_sensors.sim import SimulatedRobot, World

WORLD = "examples/worlds/hallway.toml"
P3DX = load_description("p3dx")
WAIT = 10.0
"""Seconds to wait for anything over real I/O (a busy machine is slow)."""


def arcos_checksum(body: bytes) -> int:
    total = 0
    for i in range(0, len(body) - 1, 2):
        total = (total + (body[i] << 8) + body[i + 1]) & 0xFFFF
    if len(body) % 2:
        total ^= body[-1]
    return total


def packet(body: bytes) -> bytes:
    return b"\xfa\xfb" + bytes([len(body) + 2]) + body + arcos_checksum(body).to_bytes(2, "big")


def command(number: int, arg: int | None = None) -> bytes:
    if arg is None:
        return packet(bytes([number]))
    kind = 0x3B if arg >= 0 else 0x1B
    return packet(bytes([number, kind]) + struct.pack("<H", abs(arg)))


class RawClient:
    """Reads whole packets, checks their checksum itself."""

    def __init__(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        self.reader = reader
        self.writer = writer

    def send(self, data: bytes) -> None:
        self.writer.write(data)

    async def packet(self) -> bytes:
        async with asyncio.timeout(WAIT):
            while True:
                await self.reader.readuntil(b"\xfa\xfb")
                count = (await self.reader.readexactly(1))[0]
                rest = await self.reader.readexactly(count)
                body, check = rest[:-2], rest[-2:]
                assert int.from_bytes(check, "big") == arcos_checksum(body)
                return body

    async def reply(self, wanted: int) -> bytes:
        """The next packet of type ``wanted`` (SIPs in between are skipped)."""
        while (body := await self.packet())[0] != wanted:
            pass
        return body

    async def sip(self) -> dict[str, int]:
        while (body := await self.packet())[0] not in (0x32, 0x33):
            pass
        x, _, th, left, right, _, _, control, flags, _, count = struct.unpack_from(
            "<HHhhhBHhHBB", body, 1
        )
        return {
            "type": body[0],
            "x": x & 0x7FFF,
            "th": th,
            "vel": (left + right) // 2,
            "control": control,
            "flags": flags,
            "sonars": count,
        }

    async def sip_where(
        self, key: str, test: Callable[[int], bool], *, pulse: bool = True
    ) -> dict[str, int]:
        """The first SIP whose ``key`` passes ``test``; a PULSE after each SIP
        unless told not to (so the watchdog stays quiet)."""
        async with asyncio.timeout(WAIT):
            while True:
                sip = await self.sip()
                if test(sip[key]):
                    return sip
                if pulse:
                    self.send(command(0))


@asynccontextmanager
async def client(where: str) -> AsyncIterator[RawClient]:
    if where.startswith("tcp://"):
        host, port = where.removeprefix("tcp://").rsplit(":", 1)
        reader, writer = await asyncio.open_connection(host, int(port))
    else:
        reader, writer = await serial_asyncio.open_serial_connection(url=where, baudrate=9600)
    try:
        yield RawClient(reader, writer)
    finally:
        writer.close()


@pytest.mark.parametrize("transport", ["pty", "tcp"])
async def test_a_client_written_from_the_facts_drives_the_emulator(transport: str) -> None:
    robot = SimulatedRobot(World.from_toml(WORLD), seed=1, realtime=True, description=P3DX)
    tcp = ("127.0.0.1", 0) if transport == "tcp" else None
    async with robot, serve(robot, tcp) as served, client(served.path) as c:
        # Sync: each SYNC echoed; SYNC2's echo names the robot.
        c.send(command(0))
        assert await c.packet() == b"\x00"
        c.send(command(1))
        assert await c.packet() == b"\x01"
        c.send(command(2))
        echo = await c.packet()
        name, robot_class, subclass, _ = echo[1:].split(b"\0")
        assert echo[0] == 2 and name and (robot_class, subclass) == (b"Pioneer", b"p3dx")
        c.send(command(1))  # OPEN
        first = await c.sip()
        assert first["type"] == 0x32 and first["vel"] == 0 and not first["flags"] & 1
        # A VEL with a bad checksum is ignored; ENABLE, then a good VEL drives.
        bad = bytearray(command(11, 300))
        bad[-1] ^= 0xFF
        c.send(bytes(bad) + command(4, 1) + command(28, 1))
        await c.sip_where("flags", lambda f: bool(f & 1))
        assert (await c.sip())["vel"] == 0
        assert served.emulator.stats.checksum_errors == 1
        c.send(command(11, 300))
        moving = await c.sip_where("vel", lambda v: v >= 290)
        assert moving["type"] == 0x33
        await c.sip_where("sonars", lambda n: n > 0)
        # DHEAD 90: the heading set point (CONTROL) is a quarter turn on, then the
        # heading gets there.
        before = await c.sip()
        c.send(command(13, 90))
        quarter = 1024  # units of 2π/4096
        target = (before["th"] + quarter + 2048) % 4096 - 2048
        await c.sip_where("control", lambda u: abs(u - target) < 60)
        await c.sip_where("th", lambda u: abs(u - target) < 40)
        # VEL -200 (a negative argument), then silence: the watchdog stops the robot.
        c.send(command(11, -200))
        await c.sip_where("vel", lambda v: v <= -190)
        await c.sip_where("vel", lambda v: v == 0, pulse=False)
        assert served.emulator.stats.watchdog_stops == 1
        # SETO zeroes the position; CLOSE ends the stream.
        c.send(command(7))
        await c.sip_where("x", lambda x: min(x, 0x8000 - x) < 5)
        c.send(command(2))
        await asyncio.sleep(0.3)
        assert served.emulator.phase == "sync"
        sips = served.emulator.stats.sips
        await asyncio.sleep(0.3)
        assert served.emulator.stats.sips == sips
    assert robot.motion is Motion.STOPPED
