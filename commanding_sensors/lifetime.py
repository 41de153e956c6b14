"""The lifetime of what a low-level controller runs over a link: ending an owned
task (:func:`reap`), and a driver's ``async with`` around its *link keeper*
(:class:`LinkKeeper`).

In the models layer so that every controller can use it (they do not import each
other): the serial driver and the Pioneer's are link keepers, and every emulator's
serve block reaps its task the same way.
"""

from __future__ import annotations

import abc
import asyncio
import contextlib
import logging
from types import TracebackType
from typing import Any, Self

from .robot import LinkState, RobotError

log = logging.getLogger(__name__)


async def reap(task: asyncio.Task[Any], what: str) -> None:
    """Cancel ``task`` and wait for it to end.  An error it had ended with is
    logged, naming ``what`` (leaving a block must not fail because a task already
    had).  ``gather``, not ``suppress``: a cancellation of the *calling* task
    goes on."""
    task.cancel()
    for outcome in await asyncio.gather(task, return_exceptions=True):
        if isinstance(outcome, Exception):
            log.error("%s: its task had failed: %r", what, outcome)


class LinkKeeper(abc.ABC):
    """A driver whose one owned task, the link keeper (:meth:`_keep_link`), opens
    the port, brings the link up and keeps it up, reconnecting after a loss.

    ``async with driver:`` starts the keeper and returns once the link is up; when
    it is not up within ``connect_timeout``, the driver is closed again and
    :class:`RobotError` names why (the keeper's last ``_why``).  Leaving the block
    (:meth:`aclose`) stops the robot if the link is up, ends the keeper, then
    :meth:`_close_link` closes the port and marks the link closed.

    The subclass sets ``label`` (``"serial /dev/ttyUSB0"``: it starts the error
    messages), ``link``, ``connect_timeout``, ``_why``, ``_keeper = None`` and
    ``_changed`` (an event set, and replaced, whenever the link changes).
    """

    label: str
    link: LinkState
    connect_timeout: float
    _why: str
    _keeper: asyncio.Task[None] | None
    _changed: asyncio.Event

    @abc.abstractmethod
    async def _keep_link(self) -> None:
        """The link keeper: runs until cancelled."""

    @abc.abstractmethod
    async def stop(self) -> None: ...

    @abc.abstractmethod
    async def _close_link(self) -> None:
        """After the keeper has ended: close the port, set the link ``CLOSED``."""

    async def wait_for(self, state: LinkState = LinkState.UP) -> None:
        """Return once the link is in ``state`` (bound it with ``asyncio.timeout``)."""
        while self.link is not state:
            await self._changed.wait()

    async def __aenter__(self) -> Self:
        self._keeper = asyncio.get_running_loop().create_task(self._keep_link())
        try:
            async with asyncio.timeout(self.connect_timeout):
                await self.wait_for(LinkState.UP)
        except TimeoutError:
            why = self._why
            await self.aclose()
            raise RobotError(
                f"{self.label}: no link in {self.connect_timeout:g} s ({why})"
            ) from None
        return self

    async def __aexit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        await self.aclose()

    async def aclose(self) -> None:
        """Stop the robot if the link is up, end the link keeper, close the port."""
        if self.link is LinkState.UP:
            with contextlib.suppress(RobotError):
                await self.stop()
        if self._keeper is not None:
            await reap(self._keeper, f"{self.label}: the link keeper")
            self._keeper = None
        await self._close_link()
