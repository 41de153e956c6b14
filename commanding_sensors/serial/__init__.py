"""The serial link: a LABMATE-style wire protocol (``docs/protocol.md``), a sans-I/O
codec for it, an asyncio driver and an emulator on a pseudo-terminal.

Layers, each usable alone: :mod:`.framing` (bytes and frames), :mod:`.messages`
(what frames mean), :mod:`.codec` (both together, still without I/O).
"""

from .codec import Codec, Malformed, Received
from .framing import Frame, FrameDecoder, FramingStats, crc16, encode_frame
from .messages import LABMATE, LabmateMessages, MessageSet, ProtocolError

__all__ = [
    "LABMATE",
    "Codec",
    "Frame",
    "FrameDecoder",
    "FramingStats",
    "LabmateMessages",
    "Malformed",
    "MessageSet",
    "ProtocolError",
    "Received",
    "crc16",
    "encode_frame",
]
