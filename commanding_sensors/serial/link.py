"""Byte links for the asyncio shells: a serial port by pyserial URL (through
pyserial-asyncio) or the master side of a pseudo-terminal made here.

Both come back as a :class:`Link` (``write``, ``close``) that calls ``on_data`` with
every chunk received and ``on_lost`` once when the link ends.  Nothing here blocks
the event loop except opening a port (one ``open`` call).

A :class:`PseudoTerminal` keeps its own slave side open for as long as it lives, so
a client may close the port and open it again (reading the master never sees the
slave hang up), and the slave starts in raw mode, so nothing is echoed or
translated before a client has configured it.
"""

from __future__ import annotations

import asyncio
import os
import tty
from collections.abc import Callable
from typing import Any, Protocol

import serial
import serial_asyncio

OnData = Callable[[bytes], None]
OnLost = Callable[[Exception | None], None]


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
    if port.startswith("loop://"):
        # pyserial's loop:// has no file descriptor for the event loop to watch.
        raise serial.SerialException("loop:// cannot be used with asyncio (no file descriptor)")
    transport, _ = await serial_asyncio.create_serial_connection(
        loop, lambda: forward, port, baudrate=baudrate, **serial_options
    )
    link: Link = transport
    return link
