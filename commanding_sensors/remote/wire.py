"""What goes over Zenoh between a server and its remote clients: the key
expressions and one pydantic model per payload.

The protocol knows nothing about Zenoh's API (that is :mod:`.bridge` and
:mod:`.client`): it turns bytes into validated models and models into bytes, and a
malformed payload is one :class:`WireError` whose message names the field and
the value.  Every payload is JSON (frames, records and snapshots carry ``inf`` for
*no echo*, as the trace files do).

Keys, under a prefix (default ``commanding_sensors/<robot name>``):

==================  =========================================================
``P/rpc``           the server's queryable: a :data:`Request` in, a :data:`Reply` out
``P/submit``        a :class:`Submit` published (the fast way: no query to set up)
``P/answers/NAME``  the :class:`Answer` to each submission published by client NAME
``P/frames``        each sensor frame the server's hub publishes (:class:`FrameMessage`)
``P/records``       each verdict, decision and notice (:data:`ServerRecord`), those of
                    one turn of the server's loop in one message, one per line
``P/status``        who has control, the robot's state, every client (:class:`Status`)
``P/reacted``       a remote reactor that had no command for a frame (:class:`Reacted`)
``P/server``        the server's liveliness token
``P/clients/NAME``  each remote client's liveliness token (its presence)
==================  =========================================================

A submission may go either way: as a query on ``P/rpc`` (its reply is the
verdict) or published on ``P/submit`` (its answer comes on ``P/answers/NAME``,
which costs about half as much as setting up a query; :class:`~.client.RemoteClient`
does this).
"""

from __future__ import annotations

import json
import re
from typing import Annotated, Literal, TypeVar

from pydantic import AfterValidator, BaseModel, ConfigDict, Field, TypeAdapter, ValidationError

from ..commands import Command, CommandField, Priority, Verdict
from ..errors import CommandingSensorsError, explain
from ..frames import Frame
from ..robot import BumperState, CliffState, InfraredScan, RobotState, SonarScan
from ..server import Control, Decision, Notice, ServerRecord

__all__ = [
    "Answer",
    "ClientInfo",
    "ClientName",
    "Connect",
    "Connected",
    "Disconnect",
    "Done",
    "ExitReply",
    "FrameMessage",
    "Keys",
    "LockReply",
    "LockRequest",
    "Reacted",
    "Refusal",
    "Refused",
    "Release",
    "ReleaseControl",
    "RenewLock",
    "Reply",
    "Request",
    "SetPriority",
    "Snapshot",
    "SnapshotReply",
    "Status",
    "Submit",
    "Trigger",
    "Unlock",
    "WireError",
    "Withdraw",
    "decode",
    "decode_record",
    "decode_reply",
    "decode_request",
    "encode",
    "encode_submit",
]

_FORBIDDEN_IN_A_CHUNK = re.compile(r"[/*$?#\x00-\x1f]")


def _key_chunk(text: str) -> str:
    """A name that is one chunk of a key expression (no ``/ * $ ? #``)."""
    if _FORBIDDEN_IN_A_CHUNK.search(text):
        raise ValueError("may not contain '/', '*', '$', '?', '#' or control characters")
    return text


Hold = Annotated[float, Field(ge=0.0, allow_inf_nan=True, strict=True)]
"""A control hold in seconds (0: none; ``inf``: until released), as ``Server.connect``
takes it."""

Limit = Annotated[float, Field(gt=0.0, allow_inf_nan=False, strict=True)]
"""A client's limit: ``max_speed`` (m/s) or ``max_turn_rate`` (rad/s)."""

LockTimeout = Annotated[float, Field(gt=0.0, allow_inf_nan=False, strict=True)]
"""A heartbeat lock's timeout (s)."""

ClientName = Annotated[str, Field(min_length=1, max_length=64), AfterValidator(_key_chunk)]
"""A remote client's name: one chunk of its liveliness token's key."""

SubmissionId = Annotated[str, Field(min_length=1, max_length=64)]
"""Chosen by the client, unique among its submissions: what makes a retried
submission execute at most once."""

T = TypeVar("T")

_WIRE = ConfigDict(frozen=True, extra="forbid", ser_json_inf_nan="constants")


class WireError(CommandingSensorsError, ValueError):
    """A payload that is not what the protocol says (its message names the field
    and the value)."""


class Keys:
    """The key expressions under one prefix (see the module's docstring)."""

    def __init__(self, prefix: str) -> None:
        prefix = prefix.strip("/")
        chunks = prefix.split("/")
        if not prefix or any(not c or _FORBIDDEN_IN_A_CHUNK.search(c) for c in chunks):
            raise WireError(
                f"prefix: {prefix!r} is not a key expression of plain chunks "
                "(like 'commanding_sensors/sim')"
            )
        self.prefix = prefix
        self.rpc = f"{prefix}/rpc"
        self.submit = f"{prefix}/submit"
        self.frames = f"{prefix}/frames"
        self.records = f"{prefix}/records"
        self.status = f"{prefix}/status"
        self.reacted = f"{prefix}/reacted"
        self.server = f"{prefix}/server"
        self.clients = f"{prefix}/clients/*"

    def client(self, name: str) -> str:
        return f"{self.prefix}/clients/{name}"

    def answers(self, name: str) -> str:
        return f"{self.prefix}/answers/{name}"

    def client_of(self, key: str) -> str | None:
        """The client's name in a token's key, ``None`` if it is not one."""
        head, _, name = key.rpartition("/")
        return name if head == f"{self.prefix}/clients" and name else None


# ---------------------------------------------------------------------- requests


class Connect(BaseModel):
    """Connect ``client`` (it must hold its liveliness token already).  A
    ``reactor`` reacts to every frame: the server waits for its reaction (a
    submission or a :class:`Reacted`) before deciding, as the hub does locally.
    ``hold``, ``max_speed``, ``max_turn_rate`` and ``clamp``: its stream settings,
    as ``Server.connect`` takes them (``hold`` ``None``: the server's default)."""

    model_config = _WIRE
    op: Literal["connect"] = "connect"
    client: ClientName
    priority: Priority = 5
    reactor: bool = False
    hold: Hold | None = None
    max_speed: Limit | None = None
    max_turn_rate: Limit | None = None
    clamp: bool = Field(False, strict=True)


class Submit(BaseModel):
    """Submit ``command`` for ``client``; ``frame``: the frame it reacts to;
    ``release``: its answer ends the client's control hold."""

    model_config = _WIRE
    op: Literal["submit"] = "submit"
    client: ClientName
    submission: SubmissionId
    command: CommandField
    priority: Priority | None = None
    frame: int | None = None
    release: bool = Field(False, strict=True)


class Withdraw(BaseModel):
    """The client stopped waiting for ``submission``: withdraw it if still pending."""

    model_config = _WIRE
    op: Literal["withdraw"] = "withdraw"
    client: ClientName
    submission: SubmissionId


class SetPriority(BaseModel):
    model_config = _WIRE
    op: Literal["priority"] = "priority"
    client: ClientName
    priority: Priority


class ReleaseControl(BaseModel):
    """``client`` lets its control hold go now."""

    model_config = _WIRE
    op: Literal["release-control"] = "release-control"
    client: ClientName


class LockRequest(BaseModel):
    """Engage a lock at ``priority`` owned by ``client`` (a heartbeat lock with a
    ``timeout``); the reply is a :class:`LockReply`."""

    model_config = _WIRE
    op: Literal["lock"] = "lock"
    client: ClientName
    priority: Priority
    timeout: LockTimeout | None = None


class RenewLock(BaseModel):
    """The heartbeat of ``client``'s heartbeat lock ``lock``."""

    model_config = _WIRE
    op: Literal["renew"] = "renew"
    client: ClientName
    lock: int


class Unlock(BaseModel):
    """Release ``client``'s lock ``lock`` for good."""

    model_config = _WIRE
    op: Literal["unlock"] = "unlock"
    client: ClientName
    lock: int


class Disconnect(BaseModel):
    model_config = _WIRE
    op: Literal["disconnect"] = "disconnect"
    client: ClientName


class Trigger(BaseModel):
    """Trigger the emergency exit ``exit``: the robot stops before the reply."""

    model_config = _WIRE
    op: Literal["trigger"] = "trigger"
    exit: Annotated[str, Field(min_length=1, max_length=64)]
    reason: Annotated[str, Field(max_length=200)] = ""


class Release(BaseModel):
    model_config = _WIRE
    op: Literal["release"] = "release"
    exit: Annotated[str, Field(min_length=1, max_length=64)]


class Snapshot(BaseModel):
    """Ask for the status and the history of decisions."""

    model_config = _WIRE
    op: Literal["snapshot"] = "snapshot"


Request = Annotated[
    Connect
    | Submit
    | Withdraw
    | SetPriority
    | ReleaseControl
    | LockRequest
    | RenewLock
    | Unlock
    | Disconnect
    | Trigger
    | Release
    | Snapshot,
    Field(discriminator="op"),
]


class Reacted(BaseModel):
    """A remote reactor had no command for frame ``frame`` (published on ``P/reacted``)."""

    model_config = _WIRE
    client: ClientName
    frame: int


# ---------------------------------------------------------------------- replies


class Connected(BaseModel):
    model_config = _WIRE
    kind: Literal["connected"] = "connected"
    client: str
    client_id: int
    priority: Priority
    hold: float = 0.0
    max_speed: float | None = None
    max_turn_rate: float | None = None
    clamp: bool = False


Refused = Literal["", "ClientLimitExceeded", "CommandOutOfLimits", "LockError"]
"""The library's error a refusal stands for (``""``: none of these), so that the
remote side raises the same class as a local client would."""


class Refusal(BaseModel):
    """The request was not carried out; ``reason`` says why (an unknown client, a
    malformed payload, a command beyond the robot's or its client's limits, a
    stopped server).  ``error``: the class of the server's error, when it is one a
    local client would have caught (``reason`` is then its message, word for word)."""

    model_config = _WIRE
    kind: Literal["refusal"] = "refusal"
    op: str
    reason: str
    error: Refused = ""


class LockReply(BaseModel):
    """A lock after it was engaged, renewed or released."""

    model_config = _WIRE
    kind: Literal["lock"] = "lock"
    lock: int
    priority: Priority
    owner: str
    timeout: float | None
    engaged: bool
    released: bool = False


class Done(BaseModel):
    model_config = _WIRE
    kind: Literal["done"] = "done"
    op: str
    detail: str = ""


class ExitReply(BaseModel):
    """An exit after a trigger or a release; ``stopped``: the robot took the stop."""

    model_config = _WIRE
    kind: Literal["exit"] = "exit"
    exit: str
    triggered: bool
    count: int
    stopped: bool = True
    reason: str = ""


class ClientInfo(BaseModel):
    """One client as the server sees it; ``hold``: its control hold (s),
    ``holding``: whether that hold is active now."""

    model_config = _WIRE
    name: str
    id: int
    priority: Priority
    accepted: int
    rejected: int
    remote: bool
    hold: float = 0.0
    holding: bool = False


class Status(BaseModel):
    """The server at one moment (published on ``P/status``; in every snapshot)."""

    model_config = _WIRE
    kind: Literal["status"] = "status"
    time: float
    robot: str
    state: RobotState | None
    control: Control | None
    emergency: bool
    lock: int | None
    decisions: int
    pending: int
    clients: tuple[ClientInfo, ...]


class SnapshotReply(BaseModel):
    model_config = _WIRE
    kind: Literal["snapshot"] = "snapshot"
    status: Status
    history: tuple[Decision, ...]


class Answer(BaseModel):
    """The answer to a published :class:`Submit` (on ``P/answers/NAME``): its
    verdict, or why it was refused."""

    model_config = _WIRE
    kind: Literal["answer"] = "answer"
    submission: SubmissionId
    reply: Annotated[Verdict | Refusal, Field(discriminator="kind")]


Reply = Annotated[
    Connected | Verdict | Refusal | Done | ExitReply | LockReply | SnapshotReply,
    Field(discriminator="kind"),
]


# ---------------------------------------------------------------------- frames


class FrameMessage(BaseModel):
    """A :class:`~commanding_sensors.frames.Frame` on the wire (``cliffs``: ``None``
    for a robot without cliff sensors, as in the frame, and for a server that does
    not send them)."""

    model_config = _WIRE
    kind: Literal["frame"] = "frame"
    seq: int
    time: float
    sonar: SonarScan | None
    infrared: InfraredScan | None
    bumpers: BumperState | None
    state: RobotState | None
    errors: dict[str, str] = {}
    cliffs: CliffState | None = None

    @classmethod
    def of(cls, frame: Frame) -> FrameMessage:
        return cls(
            seq=frame.seq,
            time=frame.time,
            sonar=frame.sonar,
            infrared=frame.infrared,
            bumpers=frame.bumpers,
            state=frame.state,
            errors=frame.errors,
            cliffs=frame.cliffs,
        )

    def frame(self) -> Frame:
        return Frame(
            self.seq,
            self.time,
            self.sonar,
            self.infrared,
            self.bumpers,
            self.state,
            self.errors,
            self.cliffs,
        )


# ---------------------------------------------------------------------- coding

M = TypeVar("M", bound=BaseModel)
_REQUEST: TypeAdapter[Request] = TypeAdapter(Request)
_REPLY: TypeAdapter[Reply] = TypeAdapter(Reply)
_RECORD: TypeAdapter[ServerRecord] = TypeAdapter(
    Annotated[Verdict | Decision | Notice, Field(discriminator="kind")]
)


def _validate(adapter: TypeAdapter[T], payload: bytes | None, source: str) -> T:
    if not payload:
        raise WireError(f"{source}: an empty payload (expected JSON)")
    try:
        return adapter.validate_json(payload)
    except ValidationError as error:
        raise WireError(explain(source, error, whole_path=True)) from None


def decode(model: type[M], payload: bytes | None, source: str) -> M:
    """``payload`` validated as ``model``; a :class:`WireError` naming ``source``,
    the field and the value if it is not one."""
    if not payload:
        raise WireError(f"{source}: an empty payload (expected JSON)")
    try:
        return model.model_validate_json(payload)
    except ValidationError as error:
        raise WireError(explain(source, error, whole_path=True)) from None


def decode_request(payload: bytes | None) -> Request:
    return _validate(_REQUEST, payload, "request")


def decode_reply(payload: bytes | None) -> Reply:
    return _validate(_REPLY, payload, "reply")


def decode_record(payload: bytes | None) -> ServerRecord:
    return _validate(_RECORD, payload, "record")


def encode(message: BaseModel) -> bytes:
    return message.model_dump_json().encode()


def encode_submit(
    client: str,
    submission: str,
    command: Command,
    priority: int | None = None,
    frame: int | None = None,
    release: bool = False,
) -> bytes:
    """The JSON of ``Submit(client=..., ...)`` with what is at its default left
    out, without building the model: a client's hot path.  The values must be
    valid already (the client's name was checked at connect, ``command`` is a
    :class:`~commanding_sensors.commands.Command`); the server validates the
    payload as a :class:`Submit` all the same."""
    parts = [
        b'{"op":"submit","client":',
        json.dumps(client).encode(),
        b',"submission":',
        json.dumps(submission).encode(),
        b',"command":',
        command.model_dump_json(exclude_none=True).encode(),
    ]
    if priority is not None:
        parts.append(b',"priority":%d' % priority)
    if frame is not None:
        parts.append(b',"frame":%d' % frame)
    if release:
        parts.append(b',"release":true')
    parts.append(b"}")
    return b"".join(parts)
