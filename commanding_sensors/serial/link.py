"""Byte links for the asyncio shells: a serial port by pyserial URL or the master
side of a pseudo-terminal made here.

All come back as a :class:`Link` (``write``, ``close``) that calls ``on_data`` with
every chunk received and ``on_lost`` once when the link ends.  Nothing here blocks
the event loop except opening a port (one ``open`` call).

A port with a file descriptor (a device, ``socket://``) is watched by the event loop
through pyserial-asyncio.  One without (``loop://``, ``rfc2217://``, any URL
handler that is not file-based), which pyserial-asyncio cannot watch, gets a
:class:`ThreadedLink`: a reader thread and a writer thread do pyserial's blocking
calls and hand the bytes to the event loop.

:func:`serve_link` is the robot's side of a link: an emulator's task, fed by it,
for as long as a block runs (the LABMATE's and the Create 2's emulators serve
through it).

A :class:`PseudoTerminal` keeps its own slave side open for as long as it lives, so
a client may close the port and open it again (reading the master never sees the
slave hang up), and the slave starts in raw mode, so nothing is echoed or
translated before a client has configured it.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import os
import queue
import threading
import tty
from collections.abc import AsyncIterator, Callable, Coroutine
from typing import Any, Protocol

import serial
import serial_asyncio

from ..lifetime import reap

OnData = Callable[[bytes], None]
OnLost = Callable[[Exception | None], None]
Write = Callable[[bytes], None]

log = logging.getLogger(__name__)

READ_TIMEOUT = 0.05
"""Seconds a :class:`ThreadedLink` read blocks at most: how soon closing takes effect
on a port that cannot cancel a read."""
WRITE_GRACE = 1.0
"""Seconds closing waits for a write in progress to finish."""


class Link(Protocol):
    def write(self, data: bytes) -> None: ...

    def close(self) -> None: ...


class PseudoTerminal:
    """A new pseudo-terminal (``os.openpty``).  ``path`` is the slave's device path,
    the "serial port" a driver opens; this object serves the master side."""

    def __init__(self) -> None:
        self.master, self._slave = os.openpty()
        tty.setraw(self._slave)
        self.path = os.ttyname(self._slave)
        self.closed = False

    def close(self) -> None:
        """Close both sides: a client reading the port then gets an I/O error."""
        if not self.closed:
            self.closed = True
            os.close(self.master)
            os.close(self._slave)

    def __repr__(self) -> str:
        return f"PseudoTerminal({self.path!r})"


class _Forward(asyncio.Protocol):
    def __init__(self, on_data: OnData, on_lost: OnLost) -> None:
        self.on_data = on_data
        self.on_lost = on_lost

    def data_received(self, data: bytes) -> None:
        self.on_data(data)

    def connection_lost(self, exc: Exception | None) -> None:
        self.on_lost(exc)


class _PtyLink:
    def __init__(self, reader: asyncio.ReadTransport, writer: asyncio.WriteTransport) -> None:
        self._reader = reader
        self._writer = writer

    def write(self, data: bytes) -> None:
        self._writer.write(data)

    def close(self) -> None:
        self._reader.close()
        self._writer.close()


async def open_link(
    port: str | PseudoTerminal,
    on_data: OnData,
    on_lost: OnLost,
    *,
    baudrate: int = 9600,
    **serial_options: Any,
) -> Link:
    """Open ``port``: a pyserial URL or device path (8N1, no flow control, plus
    ``serial_options``), or a :class:`PseudoTerminal` (its master side; the baud
    rate means nothing there).  Raises ``OSError`` (``serial.SerialException`` is
    one) when the port cannot be opened."""
    loop = asyncio.get_running_loop()
    forward = _Forward(on_data, on_lost)
    if isinstance(port, PseudoTerminal):
        # Each transport closes its own file, so each gets its own descriptor.
        reader, _ = await loop.connect_read_pipe(
            lambda: forward, os.fdopen(os.dup(port.master), "rb", buffering=0)
        )
        writer, _ = await loop.connect_write_pipe(
            asyncio.BaseProtocol, os.fdopen(os.dup(port.master), "wb", buffering=0)
        )
        return _PtyLink(reader, writer)
    instance = serial.serial_for_url(port, baudrate=baudrate, **serial_options)
    try:
        instance.fileno()
    except (OSError, ValueError, AttributeError):  # io.UnsupportedOperation is both
        return ThreadedLink(loop, instance, on_data, on_lost)
    link: Link = serial_asyncio.SerialTransport(loop, forward, instance)
    return link


async def try_open_link(
    port: str | PseudoTerminal,
    on_data: OnData,
    on_lost: OnLost,
    *,
    on_failure: Callable[[str], None],
    baudrate: int = 9600,
    **serial_options: Any,
) -> Link | None:
    """:func:`open_link`, or ``None`` when the port cannot be opened, after
    ``on_failure`` was told why (``"cannot open: ..."``): how a driver's link
    keeper opens its port, to try again later."""
    try:
        return await open_link(port, on_data, on_lost, baudrate=baudrate, **serial_options)
    except OSError as exc:
        on_failure(f"cannot open: {exc}")
        return None


@contextlib.asynccontextmanager
async def serve_link(
    port: str | PseudoTerminal | None,
    on_data: OnData,
    run: Callable[[Write], Coroutine[Any, Any, None]],
    *,
    baudrate: int = 9600,
    name: str = "emulator",
) -> AsyncIterator[str]:
    """The robot's side of a link, for as long as the block runs: opens ``port``
    (a pyserial URL, an existing :class:`PseudoTerminal`, left open on exit so a
    new emulator can take over the same "cable", or ``None`` for a new
    pseudo-terminal, closed on exit) with ``on_data`` receiving, runs
    ``run(write)`` as one task, and yields the path a driver opens.  Leaving the
    block cancels and reaps that task (an emulator stops its robot as it ends),
    then closes the link.  ``name`` starts the log lines."""
    own = port is None
    where = PseudoTerminal() if port is None else port

    def on_lost(exc: Exception | None) -> None:
        if exc is not None:
            log.warning("%s: port lost: %s", name, exc)

    link: Link | None = None
    try:
        link = await open_link(where, on_data, on_lost, baudrate=baudrate)
        runner = asyncio.get_running_loop().create_task(run(link.write), name=name)
        try:
            yield where.path if isinstance(where, PseudoTerminal) else where
        finally:
            await reap(runner, name)
    finally:
        if link is not None:
            link.close()
            await asyncio.sleep(0)  # let the transports finish closing
        if own and isinstance(where, PseudoTerminal):
            where.close()


class ThreadedLink:
    """A :class:`Link` over a pyserial port the event loop cannot watch (no file
    descriptor).  A reader thread reads with a short timeout (``READ_TIMEOUT``, and
    ``cancel_read`` where the port has it) and hands each chunk to the event loop; a
    writer thread writes what :meth:`write` queued.  :meth:`close` returns at once;
    the reader thread closes the port within a read timeout, then ``on_lost`` is
    called on the event loop, once, as for any other link.  An error in either
    thread ends the link the same way, with that error."""

    def __init__(
        self,
        loop: asyncio.AbstractEventLoop,
        port: serial.SerialBase,
        on_data: OnData,
        on_lost: OnLost,
    ) -> None:
        self._loop = loop
        self._port = port
        self._on_data = on_data
        self._on_lost = on_lost
        self._closing = threading.Event()
        self._ending = threading.Lock()
        self._error: Exception | None = None
        self._outbox: queue.SimpleQueue[bytes | None] = queue.SimpleQueue()
        port.timeout = READ_TIMEOUT
        name = f"serial {port.name}"
        self._writer = threading.Thread(target=self._write_all, name=f"{name} writer", daemon=True)
        self._reader = threading.Thread(target=self._read_all, name=f"{name} reader", daemon=True)
        self._writer.start()
        self._reader.start()

    def write(self, data: bytes) -> None:
        if data and not self._closing.is_set():
            self._outbox.put(bytes(data))

    def close(self) -> None:
        self._end(None)

    # ---- the threads (and what they share with the event loop) -------------------

    def _end(self, error: Exception | None) -> None:
        with self._ending:
            if self._closing.is_set():
                return
            self._error = error
            self._closing.set()
        self._outbox.put(None)
        cancel = getattr(self._port, "cancel_read", None)
        if cancel is not None:
            try:
                cancel()
            except (OSError, ValueError) as exc:  # the port is failing anyway
                log.debug("%s: cancel_read: %s", self._port.name, exc)

    def _write_all(self) -> None:
        while (data := self._outbox.get()) is not None:
            try:
                self._port.write(data)
            except (OSError, ValueError) as exc:  # SerialException is an OSError
                self._end(exc)
                return

    def _read_all(self) -> None:
        while not self._closing.is_set():
            try:
                data = self._port.read(1)  # blocks for READ_TIMEOUT at most
                waiting = self._port.in_waiting if data else 0
                if waiting:
                    data += self._port.read(waiting)
            except (OSError, ValueError) as exc:
                self._end(exc)
                break
            if data and not self._call(self._deliver, data):
                self._end(None)  # the event loop is gone
        self._writer.join(WRITE_GRACE)  # a write stuck past it fails when the port closes
        try:
            self._port.close()
        except (OSError, ValueError) as exc:
            log.debug("%s: close: %s", self._port.name, exc)
        self._call(self._on_lost, self._error)

    def _call(self, callback: Callable[..., None], *args: object) -> bool:
        try:
            self._loop.call_soon_threadsafe(callback, *args)
        except RuntimeError:  # the event loop was closed
            return False
        return True

    def _deliver(self, data: bytes) -> None:
        if not self._closing.is_set():  # as a closed transport, nothing after close()
            self._on_data(data)
