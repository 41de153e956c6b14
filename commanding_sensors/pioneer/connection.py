"""The host's side of an ARCOS connection as a state machine, its rules in one
table (:data:`TABLE`), as h11 keeps its own.  Sans-I/O: it turns events (a packet
received, a timeout, a request to close) into packets to send.

::

    IDLE --start--> SYNC0 --echo 0--> SYNC1 --echo 1--> SYNC2 --echo 2--> OPEN
      ^               ^  \\___________ a SIP (the robot was left open):      |
      |               |                CLOSE, then SYNC0 again              |
      +--- timeout / lost (the driver reconnects) -------------------------+

On the SYNC2 echo the connection reads the robot's name, class and subclass (three
NUL-terminated strings) and sends OPEN, ENABLE 1, SONAR 1 (and CONFIG, if asked).
Closing sends STOP and CLOSE when open.  An event the table does not list for a
state is ignored (a late echo, a stray packet).
"""

from __future__ import annotations

from collections.abc import Mapping
from enum import StrEnum

from .protocol import Op, Packet, encode_command
from .sip import SIP_TYPES

__all__ = ["TABLE", "Connection", "Event", "State", "Step"]


class State(StrEnum):
    IDLE = "idle"
    """Not connected (before the first start, or after the link was lost)."""
    SYNC0 = "sync0"
    """SYNC0 sent; waiting for its echo."""
    SYNC1 = "sync1"
    SYNC2 = "sync2"
    OPEN = "open"
    """OPEN sent: the robot streams SIPs."""
    CLOSED = "closed"


class Event(StrEnum):
    START = "start"
    ECHO0 = "echo0"
    ECHO1 = "echo1"
    ECHO2 = "echo2"
    SIP = "sip"
    OTHER = "other"
    """Any other packet (a CONFIGpac, ...)."""
    TIMEOUT = "timeout"
    """No answer in time (during sync), or no SIP in time (when open)."""
    LOST = "lost"
    """The transport ended."""
    CLOSE = "close"


class Step(StrEnum):
    """What a transition does."""

    SEND_SYNC0 = "send SYNC0"
    SEND_SYNC1 = "send SYNC1"
    SEND_SYNC2 = "send SYNC2"
    SEND_CLOSE = "send CLOSE"
    SEND_STOP = "send STOP"
    OPEN = "read the robot's name; send OPEN, ENABLE 1, SONAR 1 (CONFIG)"
    DELIVER = "hand the SIP on"


_SYNCING = (State.SYNC0, State.SYNC1, State.SYNC2)
_RESTART = (State.SYNC0, (Step.SEND_SYNC0,))

TABLE: Mapping[tuple[State, Event], tuple[State, tuple[Step, ...]]] = {
    (State.IDLE, Event.START): _RESTART,
    (State.CLOSED, Event.START): _RESTART,
    (State.SYNC0, Event.ECHO0): (State.SYNC1, (Step.SEND_SYNC1,)),
    (State.SYNC1, Event.ECHO1): (State.SYNC2, (Step.SEND_SYNC2,)),
    (State.SYNC2, Event.ECHO2): (State.OPEN, (Step.OPEN,)),
    # An echo out of turn: start over.
    (State.SYNC0, Event.ECHO1): _RESTART,
    (State.SYNC0, Event.ECHO2): _RESTART,
    (State.SYNC1, Event.ECHO2): _RESTART,
    (State.SYNC2, Event.ECHO1): _RESTART,
    # SIPs while syncing: the robot was left open by an earlier host.
    **{(s, Event.SIP): (State.SYNC0, (Step.SEND_CLOSE, Step.SEND_SYNC0)) for s in _SYNCING},
    **{(s, Event.TIMEOUT): _RESTART for s in _SYNCING},
    **{(s, Event.LOST): (State.IDLE, ()) for s in _SYNCING},
    **{(s, Event.CLOSE): (State.CLOSED, (Step.SEND_CLOSE,)) for s in _SYNCING},
    (State.OPEN, Event.SIP): (State.OPEN, (Step.DELIVER,)),
    (State.OPEN, Event.TIMEOUT): (State.IDLE, ()),
    (State.OPEN, Event.LOST): (State.IDLE, ()),
    (State.OPEN, Event.CLOSE): (State.CLOSED, (Step.SEND_STOP, Step.SEND_CLOSE)),
    (State.IDLE, Event.CLOSE): (State.CLOSED, ()),
}

_ECHOES = {int(Op.SYNC0): Event.ECHO0, int(Op.SYNC1): Event.ECHO1, int(Op.SYNC2): Event.ECHO2}


class Connection:
    """The host's connection state.  Each method takes one event and returns the
    packets to send, in order; :attr:`delivered` holds the SIPs (as packets) handed
    on by the last :meth:`receive`.  ``config``: also send CONFIG when opening (the
    robot answers with a CONFIGpac, type ``0x20``, kept in :attr:`config_packet`)."""

    def __init__(self, *, sonar: bool = True, config: bool = False) -> None:
        self.sonar = sonar
        self.config = config
        self.state = State.IDLE
        self.name = self.robot_class = self.subclass = ""
        """What the SYNC2 echo says the robot is."""
        self.config_packet: Packet | None = None
        self.delivered: Packet | None = None
        self.recoveries = 0
        """Times a SIP during the sync showed a robot left open (closed, synced again)."""

    def start(self) -> list[bytes]:
        return self._handle(Event.START)

    def timeout(self) -> list[bytes]:
        return self._handle(Event.TIMEOUT)

    def lost(self) -> list[bytes]:
        return self._handle(Event.LOST)

    def close(self) -> list[bytes]:
        return self._handle(Event.CLOSE)

    def receive(self, packet: Packet) -> list[bytes]:
        self.delivered = None
        if packet.type in SIP_TYPES:
            event = Event.SIP
        elif self.state in _SYNCING and packet.type in _ECHOES:
            event = _ECHOES[packet.type]
        else:
            event = Event.OTHER
            if packet.type == 0x20:
                self.config_packet = packet
        return self._handle(event, packet)

    def _handle(self, event: Event, packet: Packet | None = None) -> list[bytes]:
        rule = TABLE.get((self.state, event))
        if rule is None:
            return []
        if event is Event.SIP and self.state in _SYNCING:
            self.recoveries += 1
        self.state, steps = rule
        out: list[bytes] = []
        for step in steps:
            match step:
                case Step.SEND_SYNC0:
                    out.append(encode_command(Op.SYNC0))
                case Step.SEND_SYNC1:
                    out.append(encode_command(Op.SYNC1))
                case Step.SEND_SYNC2:
                    out.append(encode_command(Op.SYNC2))
                case Step.SEND_CLOSE:
                    out.append(encode_command(Op.CLOSE))
                case Step.SEND_STOP:
                    out.append(encode_command(Op.STOP))
                case Step.OPEN:
                    self._read_name(packet)
                    out.append(encode_command(Op.OPEN))
                    out.append(encode_command(Op.ENABLE, 1))
                    out.append(encode_command(Op.SONAR, 1 if self.sonar else 0))
                    if self.config:
                        out.append(encode_command(Op.CONFIG))
                case Step.DELIVER:
                    self.delivered = packet
        return out

    def _read_name(self, packet: Packet | None) -> None:
        fields = (packet.data if packet is not None else b"").split(b"\0")
        names = [f.decode("latin-1") for f in fields[:3]]
        names += [""] * (3 - len(names))
        self.name, self.robot_class, self.subclass = names
