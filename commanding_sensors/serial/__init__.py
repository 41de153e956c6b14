"""The serial link: a LABMATE-style wire protocol (``docs/protocol.md``), a sans-I/O
codec for it, an asyncio driver, an emulator on a pseudo-terminal and a
fault-injecting relay.

Layers, each usable alone: :mod:`.framing` (bytes and frames), :mod:`.messages`
(what frames mean), :mod:`.codec` (both together, still without I/O),
:mod:`.session` (sessions and sequence numbers: what makes a command run exactly
once, still without I/O), then the asyncio shells: :mod:`.driver`
(:class:`SerialRobot`), :mod:`.emulator` (:func:`serve`), :mod:`.relay`
(:class:`FaultyRelay`), over :mod:`.link`.
"""

from ..robot import LinkState
from .codec import Codec, Malformed, Received
from .driver import LinkStats, SerialRobot
from .emulator import Emulator, Served, serve
from .framing import FrameDecoder, FramingStats, WireFrame, crc16, encode_frame
from .link import PseudoTerminal
from .messages import LABMATE, LabmateMessages, MessageSet, ProtocolError
from .relay import Faults, FaultyRelay
from .session import Deduplicator, Numbering

__all__ = [
    "LABMATE",
    "Codec",
    "Deduplicator",
    "Emulator",
    "Faults",
    "FaultyRelay",
    "FrameDecoder",
    "FramingStats",
    "LabmateMessages",
    "LinkState",
    "LinkStats",
    "Malformed",
    "MessageSet",
    "Numbering",
    "ProtocolError",
    "PseudoTerminal",
    "Received",
    "SerialRobot",
    "Served",
    "WireFrame",
    "crc16",
    "encode_frame",
    "serve",
]
