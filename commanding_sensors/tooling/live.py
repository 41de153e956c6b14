"""A live window, like XSim's: the world, the robot moving, its sonar cones and the
client in control.  For real-time runs on a machine with a display.

:func:`open_live_view` returns ``None`` (and says why) when there is no display or
no matplotlib; the run then carries on with files only.  The view redraws every
``period`` seconds from a task the caller owns; each redraw is a few milliseconds
of matplotlib work on the event loop, which is why it is for real-time watching and
never on in fast mode.  It stays for a machine without Foxglove; ``--live`` also
serves the run to Foxglove (:mod:`.foxglove_live`), which needs no display here.
"""

from __future__ import annotations

import asyncio
import math
import os
from collections.abc import Callable
from typing import Any

from ..body import to_world
from ..description import RobotDescription, load_description
from ..robot import Pose, SonarScan
from ..sim.world import World

__all__ = ["LiveView", "live_view_unavailable", "open_live_view"]


def live_view_unavailable() -> str | None:
    """Why there can be no live window here, or ``None`` if there can be one."""
    if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        return "no display"
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        return 'no matplotlib (pip install -e ".[plot]")'
    return None


def _outline(description: RobotDescription) -> list[tuple[float, float]]:
    """The body seen from above, in its own frame, closed, with a nose that shows
    its heading."""
    outline = list(description.outline())
    front = max(x for x, _ in outline)
    return [*outline, outline[0], (front + 0.15, 0.0)]


class LiveView:
    """The window; :meth:`run` redraws it until cancelled.  ``description``: the
    robot drawn (default: the LABMATE)."""

    def __init__(self, plt: Any, world: World, description: RobotDescription | None = None) -> None:
        robot = description or load_description("labmate")
        self._outline = _outline(robot)
        self._places = [(s.x, s.y, s.bearing) for s in robot.sonars]
        self._plt = plt
        self.fig, self.ax = plt.subplots(figsize=(10, 5))
        seg = world.segments
        for (ax_, ay_), (bx, by) in zip(seg.a, seg.b, strict=True):
            self.ax.plot([ax_, bx], [ay_, by], color="black", linewidth=2)
        self.ax.set_aspect("equal")
        (self._trail,) = self.ax.plot([], [], color="tab:blue", linewidth=1)
        (self._body,) = self.ax.plot([], [], color="tab:blue", linewidth=2)
        self._cones = self.ax.scatter([], [], s=4, color="tab:gray")
        self._xs: list[float] = []
        self._ys: list[float] = []
        plt.show(block=False)

    def draw(self, pose: Pose, scan: SonarScan | None, active: str | None) -> None:
        x, y, heading = pose
        self._xs.append(x)
        self._ys.append(y)
        self._trail.set_data(self._xs, self._ys)
        outline = to_world(pose, self._outline)
        self._body.set_data(outline[:, 0], outline[:, 1])
        if scan is not None and len(scan.ranges) == len(self._places):
            c, s = math.cos(heading), math.sin(heading)
            points = [
                (
                    x + c * u - s * v + r * math.cos(heading + a),
                    y + s * u + c * v + r * math.sin(heading + a),
                )
                for r, (u, v, a) in zip(scan.ranges, self._places, strict=True)
                if math.isfinite(r)
            ]
            self._cones.set_offsets(points or [(x, y)])
        self.ax.set_title(f"in control: {active or 'nobody (idle)'}")
        self.fig.canvas.draw_idle()
        self.fig.canvas.flush_events()

    async def run(
        self,
        pose: Callable[[], Pose],
        scan: Callable[[], SonarScan | None],
        active: Callable[[], str | None],
        period: float = 0.2,
    ) -> None:
        while True:
            self.draw(pose(), scan(), active())
            await asyncio.sleep(period)

    def close(self) -> None:
        self._plt.close(self.fig)


def open_live_view(world: World, description: RobotDescription | None = None) -> LiveView | str:
    """A live window (drawing the robot ``description`` describes, default the
    LABMATE), or the reason there can be none."""
    why = live_view_unavailable()
    if why is not None:
        return why
    try:
        import matplotlib

        matplotlib.use("TkAgg")
        import matplotlib.pyplot as plt

        plt.ion()
        return LiveView(plt, world, description)
    except Exception as error:  # no Tk, a display that refuses us, ...
        return f"cannot open a window: {error}"
