"""Byte transports for ARCOS: a serial port (pyserial-asyncio), a TCP connection
(``tcp://host:port``, asyncio), and the robot's side of a new pseudo-terminal.

Each comes back as a :class:`Transport` that calls ``on_data`` with every chunk
received and ``on_lost`` once when it ends.  Only opening blocks (one ``open``
call for a serial port).
"""

from __future__ import annotations

import asyncio
import os
import tty
from collections.abc import Callable
from typing import Any
from urllib.parse import urlsplit

import serial_asyncio

__all__ = ["PseudoTerminal", "Transport", "open_transport", "split_tcp"]

OnData = Callable[[bytes], None]
OnLost = Callable[[Exception | None], None]


class _Forward(asyncio.Protocol):
    def __init__(self, on_data: OnData, on_lost: OnLost) -> None:
        self.on_data = on_data
        self.on_lost = on_lost

    def data_received(self, data: bytes) -> None:
        self.on_data(data)

    def connection_lost(self, exc: Exception | None) -> None:
        self.on_lost(exc)


class Transport:
    """A byte stream: ``write``, ``close``, and for a serial port ``set_baudrate``."""

    def __init__(self, transport: asyncio.BaseTransport, serial: Any = None) -> None:
        self._transport = transport
        self._serial = serial

    @property
    def is_serial(self) -> bool:
        return self._serial is not None

    def write(self, data: bytes) -> None:
        assert isinstance(self._transport, asyncio.WriteTransport)
        if not self._transport.is_closing():
            self._transport.write(data)

    def set_baudrate(self, baud: int) -> None:
        """Change the port's baud rate (a serial port only)."""
        if self._serial is not None:
            self._serial.baudrate = baud

    def close(self) -> None:
        self._transport.close()


def split_tcp(url: str) -> tuple[str, int] | None:
    """``(host, port)`` of a ``tcp://host:port`` URL, else ``None``; ``ValueError``
    for a ``tcp://`` URL without a port."""
    if not url.startswith("tcp://"):
        return None
    parts = urlsplit(url)
    if parts.hostname is None or parts.port is None:
        raise ValueError(f"{url!r}: give tcp://HOST:PORT")
    return parts.hostname, parts.port


async def open_transport(
    url: str, on_data: OnData, on_lost: OnLost, *, baudrate: int = 9600
) -> Transport:
    """Open ``tcp://host:port`` or a serial port (a device path or pyserial URL, 8N1,
    at ``baudrate``).  Raises ``OSError`` when it cannot be opened."""
    loop = asyncio.get_running_loop()
    tcp = split_tcp(url)
    if tcp is not None:
        transport, _ = await loop.create_connection(lambda: _Forward(on_data, on_lost), *tcp)
        return Transport(transport)
    transport, _ = await serial_asyncio.create_serial_connection(
        loop, lambda: _Forward(on_data, on_lost), url, baudrate=baudrate
    )
    return Transport(transport, transport.serial)


class PseudoTerminal:
    """A new pseudo-terminal: :attr:`path` is the "serial port" a host opens; the
    robot's side is the master, opened with :meth:`open`.  The slave side stays
    open here while this object lives (a host may close and reopen the port), in
    raw mode (nothing echoed or translated)."""

    def __init__(self) -> None:
        self.master, self._slave = os.openpty()
        tty.setraw(self._slave)
        self.path = os.ttyname(self._slave)
        self.closed = False

    async def open(self, on_data: OnData, on_lost: OnLost) -> Transport:
        loop = asyncio.get_running_loop()
        forward = _Forward(on_data, on_lost)
        reader, _ = await loop.connect_read_pipe(
            lambda: forward, os.fdopen(os.dup(self.master), "rb", buffering=0)
        )
        writer, _ = await loop.connect_write_pipe(
            asyncio.BaseProtocol, os.fdopen(os.dup(self.master), "wb", buffering=0)
        )
        return _PtyTransport(reader, writer)

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            os.close(self.master)
            os.close(self._slave)


class _PtyTransport(Transport):
    def __init__(self, reader: asyncio.ReadTransport, writer: asyncio.WriteTransport) -> None:
        super().__init__(writer)
        self._reader = reader

    def close(self) -> None:
        self._reader.close()
        super().close()
