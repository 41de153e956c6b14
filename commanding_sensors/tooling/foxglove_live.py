"""A live Foxglove view: the run's channels on Foxglove's WebSocket as it happens.

:class:`FoxgloveLive` serves the very channels an MCAP trace holds
(:class:`~.mcap_trace.FoxgloveChannels`: the world, the frames, the sonar and
infrared scans, the bumpers, the log in the paper's words, who has control, and
every record on its JSON channel) with the Foxglove SDK's WebSocket server, on
127.0.0.1 by default.  In Foxglove: *Open connection*, *Foxglove WebSocket*,
``ws://127.0.0.1:8765`` (the port it prints), then the layout in ``docs/``.

It is a trace writer like :class:`~.mcap_trace.McapTraceWriter` (``write``,
``flush``, ``close``), so anything that streams records can feed it;
:meth:`FoxgloveLive.follow` feeds it from the runner's growing lists of records
until cancelled.  The SDK's server runs on its own threads: logging a message
only queues it, and a slow viewer drops its oldest messages, never the run's.
"""

from __future__ import annotations

import asyncio
from collections.abc import Collection, Sequence
from types import TracebackType
from typing import Any

import foxglove
from pydantic import BaseModel

from .mcap_trace import FoxgloveChannels
from .trace import TraceHeader

__all__ = ["DEFAULT_PORT", "FoxgloveLive", "Source"]

DEFAULT_PORT = 8765
"""Foxglove's own default for a WebSocket connection."""

Source = tuple[Sequence[Any], Collection[str] | None]
"""A list (or deque) of records that only grows, and the kinds of its records to
show (``None``: all)."""


class FoxgloveLive:
    """Foxglove's WebSocket server with the trace's channels; ``header`` is written
    first.  ``port=0`` takes any free port (:attr:`port` says which)."""

    def __init__(
        self, header: TraceHeader, *, host: str = "127.0.0.1", port: int = DEFAULT_PORT
    ) -> None:
        self._context = foxglove.Context()
        self._channels = FoxgloveChannels(self._context)
        self._server = foxglove.start_server(
            name=f"commanding-sensors: {header.experiment}",
            host=host,
            port=port,
            context=self._context,
        )
        self.host = host
        self._closed = False
        self._channels.write(header)

    @property
    def port(self) -> int:
        return self._server.port

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.port}"

    def write(self, record: BaseModel) -> None:
        """Send ``record`` (and the views it changes) to every viewer."""
        if not self._closed:
            self._channels.write(record)

    def flush(self) -> None:
        """Nothing to do: every message goes out as it is written."""

    def close(self) -> None:
        """Stop the server (a quick join of the SDK's threads)."""
        if not self._closed:
            self._closed = True
            self._channels.close()
            self._server.stop()

    async def follow(self, sources: Sequence[Source], period: float = 0.1) -> None:
        """Every ``period`` seconds, write what ``sources`` gained since the last
        look, in time order; until cancelled.  Each look costs what it finds."""
        seen = [0] * len(sources)
        while True:
            fresh: list[BaseModel] = []
            for i, (items, kinds) in enumerate(sources):
                new, seen[i] = len(items) - seen[i], len(items)
                # From the end: a deque is indexed cheaply there.
                batch = [items[-k] for k in range(new, 0, -1)]
                fresh.extend(r for r in batch if kinds is None or r.kind in kinds)
            fresh.sort(key=_time_of)
            for record in fresh:
                self.write(record)
            await asyncio.sleep(period)

    async def __aenter__(self) -> FoxgloveLive:
        return self

    async def __aexit__(
        self,
        kind: type[BaseException] | None,
        error: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        await asyncio.to_thread(self.close)

    def __enter__(self) -> FoxgloveLive:
        return self

    def __exit__(
        self,
        kind: type[BaseException] | None,
        error: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        self.close()


def _time_of(record: Any) -> float:
    value: float = record.decided_at if record.kind == "verdict" else record.time
    return value
