"""``python -m commanding_sensors watch``: a live terminal view of a server on
Zenoh: who has control and since when, the robot's state, each client's
priority, control hold (and whether it is active) and counts, and the stream of
decisions.

:func:`render` is a pure function of what the server published (a test calls it
directly); :func:`watch` redraws it every ``interval`` seconds.
"""

from __future__ import annotations

import asyncio
import sys
from collections import deque
from collections.abc import Iterable
from typing import TextIO

from ..server import Decision, Notice
from .client import RemoteServer
from .wire import ClientInfo, Status

__all__ = ["render", "watch"]

CLEAR = "\x1b[H\x1b[2J"


def _hold(client: ClientInfo) -> str:
    """A client's control hold: ``-`` (none), ``0.3 s``, ``0.3 s active``."""
    if client.hold == 0:
        return "-"
    text = "until released" if client.hold == float("inf") else f"{client.hold:g} s"
    return text + (" active" if client.holding else "")


def _decision_line(decision: Decision) -> str:
    winner = decision.winner
    if winner is None:
        head = "nothing chosen"
    else:
        outcome = decision.outcome.value if decision.outcome is not None else "executing"
        head = f"{winner.command} from {winner.client_id} ({winner.client}) {outcome}"
    losers = ", ".join(f"{s.command} from {s.client_id}" for s in decision.losers)
    return f"#{decision.id:<5} {decision.time:9.2f} s  {head}" + (
        f"; over {losers}" if losers else ""
    )


def render(
    prefix: str, status: Status | None, decisions: Iterable[Decision], notices: Iterable[Notice]
) -> str:
    """One screen: what ``status`` says, then the last decisions and notices."""
    lines = [f"commanding-sensors server {prefix}"]
    if status is None:
        lines.append("no status yet (is the server running?)")
        return "\n".join(lines)
    control = status.control
    if control is None:
        lines.append("control: nobody (idle)")
    else:
        lines.append(
            f"control: client {control.client_id} ({control.client}) since "
            f"{control.since:.2f} s, for {status.time - control.since:.2f} s"
        )
    flags = []
    if status.emergency:
        flags.append("EMERGENCY EXIT TRIGGERED")
    if status.lock is not None:
        flags.append(f"locked at priority {status.lock}")
    lines.append(
        f"robot {status.robot} at {status.time:.2f} s: "
        + (
            f"{status.state.motion}, pose ({status.state.pose.x:.2f}, {status.state.pose.y:.2f},"
            f" {status.state.pose.heading:.2f}), v {status.state.linear:.2f} m/s"
            if status.state is not None
            else "state unknown"
        )
        + ("; " + "; ".join(flags) if flags else "")
    )
    lines.append(f"{status.decisions} decisions, {status.pending} pending")
    lines.append("")
    lines.append(
        f"{'id':>3}  {'client':<24} {'prio':>4} {'accepted':>9} {'rejected':>9}  {'hold':<21} where"
    )
    for client in sorted(status.clients, key=lambda c: c.id):
        where = "remote" if client.remote else "local"
        mark = "*" if control is not None and control.client_id == client.id else " "
        lines.append(
            f"{client.id:>3}{mark} {client.name:<24} {client.priority:>4} {client.accepted:>9}"
            f" {client.rejected:>9}  {_hold(client):<21} {where}"
        )
    lines.append("")
    lines.append("decisions (newest last):")
    lines.extend(_decision_line(d) for d in decisions)
    notes = [f"{n.time:9.2f} s  {n.event} {n.client or ''} {n.detail}".rstrip() for n in notices]
    if notes:
        lines.append("")
        lines.append("notices (newest last):")
        lines.extend(notes)
    return "\n".join(lines)


async def watch(
    remote: RemoteServer,
    *,
    count: int | None = None,
    interval: float = 0.5,
    out: TextIO = sys.stdout,
    keep: int = 12,
) -> None:
    """Redraw :func:`render` every ``interval`` s (``count`` times, or for ever)."""
    decisions: deque[Decision] = deque(remote.history[-keep:], maxlen=keep)
    notices: deque[Notice] = deque(maxlen=6)
    stream = remote.subscribe()

    async def follow() -> None:
        async for record in stream:
            if isinstance(record, Decision):
                decisions.append(record)
            elif isinstance(record, Notice):
                notices.append(record)

    async with asyncio.TaskGroup() as tasks:
        follower = tasks.create_task(follow())
        try:
            drawn = 0
            while count is None or drawn < count:
                if drawn:
                    await asyncio.sleep(interval)
                screen = render(remote.keys.prefix, remote.status, decisions, notices)
                out.write((CLEAR if out.isatty() else "") + screen + "\n")
                out.flush()
                drawn += 1
        finally:
            stream.close()
            follower.cancel()
