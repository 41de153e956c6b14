"""Figures like the paper's Figures 5 to 7, drawn from a trace alone.

The world's walls, the robot's true path and its odometry path (put in the world
frame from the start pose), the sonar echo points along the way, the start and the
goal, and a mark where each client took control, coloured by client.

Needs the ``plot`` extra (``pip install -e ".[plot]"``); without it
:func:`plot_trace` raises :class:`FiguresUnavailable` saying so.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from .robot import sonar_angles
from .sim.world import World
from .trace import Trace

__all__ = ["FiguresUnavailable", "echo_points", "plot_trace", "world_frame_odometry"]

HOW_TO_GET_FIGURES = 'figures need matplotlib: pip install -e ".[plot]"'
RING_RADIUS = 0.25  # m, where the simulated sonars sit (SonarConfig.ring_radius)


class FiguresUnavailable(RuntimeError):
    """matplotlib is not installed."""


def _pyplot() -> Any:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as error:
        raise FiguresUnavailable(HOW_TO_GET_FIGURES) from error
    return plt


def _to_world(odo: np.ndarray, start: tuple[float, float, float]) -> np.ndarray:
    x0, y0, h0 = start
    c, s = math.cos(h0), math.sin(h0)
    return np.column_stack(
        (x0 + c * odo[:, 0] - s * odo[:, 1], y0 + s * odo[:, 0] + c * odo[:, 1], h0 + odo[:, 2])
    )


def _true_poses(trace: Trace) -> tuple[np.ndarray, np.ndarray]:
    """Times and poses of the robot: the truth on the simulator; for a trace without
    it (a serial robot), the odometry of the state readings in the world frame."""
    poses = trace.of_kind("pose")
    if poses:
        times = np.array([p.time for p in poses], dtype=float)
        xyh = np.array([p.true_pose for p in poses], dtype=float).reshape(-1, 3)
        return times, xyh
    states = trace.of_kind("state")
    times = np.array([s.time for s in states], dtype=float)
    odo = np.array([s.pose for s in states], dtype=float).reshape(-1, 3)
    world = trace.header.world
    start = (
        (world.start.x, world.start.y, math.radians(world.start.heading_deg))
        if world
        else (0.0, 0.0, 0.0)
    )
    return times, _to_world(odo, start)


def world_frame_odometry(trace: Trace, world: World) -> np.ndarray:
    """The odometry path as ``(x, y)`` rows in the world frame (odometry starts at
    the origin of the start pose)."""
    odo = np.array([p.odometry for p in trace.of_kind("pose")], dtype=float).reshape(-1, 3)
    return _to_world(odo, world.start)[:, :2]


def echo_points(trace: Trace) -> np.ndarray:
    """Every finite sonar echo as an ``(x, y)`` row, from the true pose (interpolated
    at each sonar's firing time); empty without pose records."""
    times, xyh = _true_poses(trace)
    scans = trace.of_kind("sonar")
    if len(times) == 0 or not scans:
        return np.empty((0, 2))
    angles = np.array(sonar_angles(len(scans[0].ranges)))
    fired = np.array([s.times for s in scans], dtype=float)
    ranges = np.array([s.ranges for s in scans], dtype=float)
    x = np.interp(fired, times, xyh[:, 0])
    y = np.interp(fired, times, xyh[:, 1])
    heading = np.interp(fired, times, np.unwrap(xyh[:, 2]))
    bearing = heading + angles[None, :]
    reach = ranges + RING_RADIUS
    points = np.stack((x + reach * np.cos(bearing), y + reach * np.sin(bearing)), axis=-1)
    finite: np.ndarray = points[np.isfinite(ranges)]
    return finite


def plot_trace(trace: Trace, path: str | Path, title: str | None = None) -> Path:
    """Draw the run in ``trace`` to a PNG at ``path``; returns the path."""
    plt = _pyplot()
    header = trace.header
    if header.world is None:
        raise ValueError("the trace has no world to draw")
    world = World(header.world)
    fig, ax = plt.subplots(figsize=(10, 6), dpi=110)
    seg = world.segments
    for (ax_, ay_), (bx, by) in zip(seg.a, seg.b, strict=True):
        ax.plot([ax_, bx], [ay_, by], color="black", linewidth=2, solid_capstyle="round")
    echoes = echo_points(trace)
    if len(echoes):
        ax.scatter(
            echoes[:, 0], echoes[:, 1], s=2, color="tab:gray", alpha=0.4, label="sonar echoes"
        )
    times, xyh = _true_poses(trace)
    truth = bool(trace.of_kind("pose"))
    if len(times):
        ax.plot(
            xyh[:, 0],
            xyh[:, 1],
            color="tab:blue",
            linewidth=1.8,
            label="true path" if truth else "odometry (no truth over serial)",
        )
    if truth:
        odo = world_frame_odometry(trace, world)
        ax.plot(
            odo[:, 0],
            odo[:, 1],
            color="tab:orange",
            linewidth=1.2,
            linestyle="--",
            label="odometry",
        )
    if len(times):
        colours = plt.rcParams["axes.prop_cycle"].by_key()["color"][2:]
        names = [c.name for c in header.clients]
        shown: set[str] = set()
        for notice in trace.of_kind("notice"):
            if notice.event != "control" or notice.client is None:
                continue
            index = names.index(notice.client) if notice.client in names else len(names)
            colour = colours[index % len(colours)]
            px = float(np.interp(notice.time, times, xyh[:, 0]))
            py = float(np.interp(notice.time, times, xyh[:, 1]))
            label = f"control: {notice.client}" if notice.client not in shown else None
            shown.add(notice.client)
            ax.scatter([px], [py], s=22, color=colour, zorder=5, label=label)
    for collision in trace.of_kind("collision"):
        ax.scatter(
            [collision.true_pose.x],
            [collision.true_pose.y],
            marker="x",
            s=80,
            color="red",
            zorder=6,
        )
    ax.scatter(
        [world.start.x], [world.start.y], marker="s", s=70, color="green", zorder=6, label="start"
    )
    if world.goal is not None:
        ax.scatter(
            [world.goal.x],
            [world.goal.y],
            marker="*",
            s=160,
            color="gold",
            edgecolor="black",
            zorder=6,
            label="goal",
        )
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(title or f"{header.experiment} (seed {header.seed}, {header.robot})")
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return path
