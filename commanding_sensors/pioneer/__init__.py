"""A Pioneer 2/3 (P3-DX by default) over its firmware's protocol, ARCOS
(``docs/pioneer.md``): a sans-I/O core, an asyncio driver and an emulator.

Layers, each usable alone: :mod:`.protocol` (bytes and packets, command
arguments), :mod:`.sip` (the SIP's fields, the robot's conversion factors, the
odometry unwrapped), :mod:`.connection` (the host's connection as a state table),
still without I/O; then the asyncio shells: :mod:`.driver` (:class:`PioneerRobot`)
and :mod:`.emulator` (:func:`serve`), over :mod:`.link`.
"""

from .connection import TABLE, Connection, Event, State
from .driver import LinkState, PioneerRobot, PioneerStats
from .emulator import DEFAULT_PORT, ArcosEmulator, Served, serve
from .protocol import Op, Packet, PacketDecoder, checksum, decode_command, encode_command
from .sip import P3DX, ArcosParams, Odometry, Sip, decode_sip

__all__ = [
    "DEFAULT_PORT",
    "P3DX",
    "TABLE",
    "ArcosEmulator",
    "ArcosParams",
    "Connection",
    "Event",
    "LinkState",
    "Odometry",
    "Op",
    "Packet",
    "PacketDecoder",
    "PioneerRobot",
    "PioneerStats",
    "Served",
    "Sip",
    "State",
    "checksum",
    "decode_command",
    "decode_sip",
    "encode_command",
    "serve",
]
