"""The codec: framing and message set put together, still without any I/O.

``Codec.feed(bytes)`` returns :class:`Received` envelopes (a sequence number and a
message, or :class:`Malformed` when the frame was intact but its payload was not
understood); ``Codec.encode(seq, message)`` returns the bytes to write.  Both the
driver and the emulator are thin asyncio shells around one of these.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

from .framing import MAX_PAYLOAD, FrameDecoder, FramingStats, WireFrame, encode_frame, worth_logging
from .messages import LABMATE, Message, MessageSet, ProtocolError, UnknownType

log = logging.getLogger(__name__)


@dataclass(frozen=True, slots=True)
class Malformed:
    """An intact frame whose payload the message set refused."""

    type: int
    reason: str
    unknown_type: bool = False


@dataclass(frozen=True, slots=True)
class Received:
    """One frame off the wire: its sequence number and what it carried."""

    seq: int
    message: Message | Malformed


class Codec:
    """Bytes to :class:`Received`, messages to bytes.  :meth:`feed` never raises.

    ``messages`` is the message set (default: the LABMATE set of
    ``docs/protocol.md``), ``max_payload`` the framing's largest payload.
    """

    def __init__(self, messages: MessageSet = LABMATE, *, max_payload: int = MAX_PAYLOAD) -> None:
        self.messages = messages
        self.decoder = FrameDecoder(max_payload)
        self.malformed = 0
        """Intact frames whose payload the message set refused."""

    @property
    def stats(self) -> FramingStats:
        return self.decoder.stats

    def encode(self, seq: int, message: Message) -> bytes:
        """The frame carrying ``message`` with sequence number ``seq``."""
        type_, payload = self.messages.encode(message)
        return encode_frame(WireFrame(type_, seq, payload))

    def feed(self, data: bytes) -> list[Received]:
        """Add ``data``; return what the frames it completes carry, in order."""
        out: list[Received] = []
        for frame in self.decoder.feed(data):
            try:
                message: Message | Malformed = self.messages.decode(frame.type, frame.payload)
            except ProtocolError as exc:
                self.malformed += 1
                level = logging.WARNING if worth_logging(self.malformed) else logging.DEBUG
                log.log(
                    level,
                    "codec: seq %d: %s (malformed: %d so far)",
                    frame.seq,
                    exc,
                    self.malformed,
                )
                message = Malformed(frame.type, str(exc), isinstance(exc, UnknownType))
            out.append(Received(frame.seq, message))
        return out
