"""Clients on other processes and machines: the server on Eclipse Zenoh.

:class:`ServeBridge` exposes a local :class:`~commanding_sensors.server.Server`
(and its sensor hub's frames) on Zenoh; :class:`RemoteServer` reaches it from
another process with the client interface of the local server;
:class:`RemoteHub` runs the paper's clients there on the frames the server
publishes.  :mod:`.wire` is the protocol (one pydantic model per payload),
:mod:`.session` the Zenoh session and its bridge into asyncio, :mod:`.watch` the
live terminal view.  Needs the ``remote`` extra (``eclipse-zenoh``); see
``docs/remote.md``.
"""

from .bridge import SESSION_EXIT, ServeBridge
from .client import (
    RemoteAttached,
    RemoteClient,
    RemoteExit,
    RemoteHub,
    RemoteLimitExceeded,
    RemoteLock,
    RemoteLockError,
    RemoteOutOfLimits,
    RemoteRefused,
    RemoteServer,
    RemoteSubscription,
)
from .session import DEFAULT_ENDPOINT, RemoteError, ZenohSettings
from .wire import Keys, Status, WireError

__all__ = [
    "DEFAULT_ENDPOINT",
    "SESSION_EXIT",
    "Keys",
    "RemoteAttached",
    "RemoteClient",
    "RemoteError",
    "RemoteExit",
    "RemoteHub",
    "RemoteLimitExceeded",
    "RemoteLock",
    "RemoteLockError",
    "RemoteOutOfLimits",
    "RemoteRefused",
    "RemoteServer",
    "RemoteSubscription",
    "ServeBridge",
    "Status",
    "WireError",
    "ZenohSettings",
]
