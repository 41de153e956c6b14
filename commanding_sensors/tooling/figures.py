"""Figures like the paper's Figures 5 to 7, drawn from a trace alone.

The world's walls, the robot's true path and its odometry path (put in the world
frame from the start pose), the sonar echo points along the way, the start, the end
of the path and the goal, a mark where each client took control, and under the map
a timeline of who had control for how long (:func:`draw_control_strip`).
:func:`plot_overlay` draws several runs' paths over one world (the simulated
against the serial run, as the paper compares its simulated and real paths).

Every figure gives a client the same colour: client 1's is always
``CLIENT_COLOURS[0]``, client 2's ``CLIENT_COLOURS[1]`` and so on, whatever the
roster.  The axes show the world's walls and the paths with a margin of
:data:`MARGIN`; echoes never widen them (an echo is drawn on its sonar cone's axis
at its range, so a wall seen at the edge of a cone puts it beyond the wall: those
past the margin are cut off).  The figure follows the world's shape: a long
hallway gets a wide figure, not a thin strip in a square canvas.

Needs the ``plot`` extra (``pip install -e ".[plot]"``); without it
:func:`plot_trace` raises :class:`FiguresUnavailable` saying so.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from ..body import to_world
from ..description import DescriptionError, RobotDescription, load_description
from ..errors import CommandingSensorsError
from ..sim.world import World
from .trace import Trace

__all__ = [
    "CLIENT_COLOURS",
    "FiguresUnavailable",
    "client_colour",
    "control_spans",
    "draw_control_strip",
    "draw_overlay",
    "draw_trace",
    "echo_points",
    "plot_overlay",
    "plot_trace",
    "trace_description",
    "world_frame_odometry",
]

HOW_TO_GET_FIGURES = 'figures need matplotlib: pip install -e ".[plot]"'
MARGIN = 0.5  # m around the walls and paths
CLIENT_COLOURS = (
    "tab:red",
    "tab:green",
    "tab:purple",
    "tab:cyan",
    "tab:pink",
    "tab:olive",
    "tab:brown",
    "darkgoldenrod",
)
"""Far apart in hue, and apart from the paths' blue and orange (no two reds)."""
UNKNOWN_CLIENT_COLOUR = "tab:gray"
DPI = 100
AXES_WIDTH = 8.0  # in, for a world about as wide as high
AXES_HEIGHT_RANGE = (2.2, 7.0)  # in: the least, so a hallway stays readable; the most
AXES_WIDTH_MAX = 18.0  # in: a longer world gets a little thinner than the least height
LEGEND_WIDTH = 3.2  # in
STRIP = 0.8  # in: the control timeline under the map
WIDE = 4.0  # axes wider than this many times their height put the legend below


class FiguresUnavailable(CommandingSensorsError, RuntimeError):
    """matplotlib is not installed."""


def client_colour(client_id: int | None) -> str:
    """Client ``client_id``'s colour, the same in every figure (grey: unknown)."""
    if client_id is None or client_id < 1:
        return UNKNOWN_CLIENT_COLOUR
    return CLIENT_COLOURS[(client_id - 1) % len(CLIENT_COLOURS)]


def _pyplot() -> Any:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as error:
        raise FiguresUnavailable(HOW_TO_GET_FIGURES) from error
    return plt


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
    return times, to_world(start, odo)


def world_frame_odometry(trace: Trace, world: World) -> np.ndarray:
    """The odometry path as ``(x, y)`` rows in the world frame (odometry starts at
    the origin of the start pose)."""
    odo = np.array([p.odometry for p in trace.of_kind("pose")], dtype=float).reshape(-1, 3)
    return to_world(world.start, odo)[:, :2]


def trace_description(trace: Trace) -> RobotDescription:
    """The description of the robot a trace was run with (its header's
    ``config["model"]``: a shipped name or a path), the LABMATE's if it names none
    or one that cannot be read any more."""
    model = trace.header.config.get("model", "labmate")
    try:
        return load_description(str(model))
    except DescriptionError:
        return load_description("labmate")


def echo_points(trace: Trace, description: RobotDescription | None = None) -> np.ndarray:
    """Every finite sonar echo as an ``(x, y)`` row, from the true pose (interpolated
    at each sonar's firing time) and where ``description`` (default: the trace's,
    :func:`trace_description`) puts each sonar; empty without pose records, or
    when the scans do not have the description's sonars."""
    times, xyh = _true_poses(trace)
    scans = trace.of_kind("sonar")
    robot = description or trace_description(trace)
    sonars = robot.sonars
    if len(times) == 0 or not scans or not sonars or len(scans[0].ranges) != len(sonars):
        return np.empty((0, 2))
    angles = np.array([s.bearing for s in sonars])
    places = np.array([(s.x, s.y) for s in sonars], dtype=float)
    fired = np.array([s.times for s in scans], dtype=float)
    ranges = np.array([s.ranges for s in scans], dtype=float)
    x = np.interp(fired, times, xyh[:, 0])
    y = np.interp(fired, times, xyh[:, 1])
    heading = np.interp(fired, times, np.unwrap(xyh[:, 2]))
    c, s = np.cos(heading), np.sin(heading)
    ox = x + c * places[None, :, 0] - s * places[None, :, 1]
    oy = y + s * places[None, :, 0] + c * places[None, :, 1]
    bearing = heading + angles[None, :]
    points = np.stack((ox + ranges * np.cos(bearing), oy + ranges * np.sin(bearing)), axis=-1)
    finite: np.ndarray = points[np.isfinite(ranges)]
    return finite


def _limits(world: World, paths: list[np.ndarray]) -> tuple[tuple[float, float], ...]:
    """``((xmin, xmax), (ymin, ymax))``: the walls, the start, the goal and the
    paths, with :data:`MARGIN` around them."""
    seg = world.segments
    points = [np.asarray(seg.a, dtype=float).reshape(-1, 2)]
    points.append(np.asarray(seg.b, dtype=float).reshape(-1, 2))
    points.append(np.array([world.start[:2]], dtype=float))
    if world.goal is not None:
        points.append(np.array([[world.goal.x, world.goal.y]], dtype=float))
    points.extend(p[:, :2] for p in paths if len(p))
    every = np.concatenate(points)
    low, high = every.min(axis=0) - MARGIN, every.max(axis=0) + MARGIN
    return (float(low[0]), float(high[0])), (float(low[1]), float(high[1]))


def _axes_size(width: float, height: float) -> tuple[float, float]:
    """Inches for axes showing ``width`` x ``height`` metres at one scale."""
    ratio = width / height
    least, most = AXES_HEIGHT_RANGE
    w, h = AXES_WIDTH, AXES_WIDTH / ratio
    if h > most:
        w, h = most * ratio, most
    elif h < least:
        w = min(least * ratio, AXES_WIDTH_MAX)
        h = w / ratio
    return w, h


def draw_trace(trace: Trace, title: str | None = None) -> Any:
    """The figure of the run in ``trace`` (a matplotlib ``Figure``; close it with
    ``matplotlib.pyplot.close`` when done).  :func:`plot_trace` saves it."""
    plt = _pyplot()
    header = trace.header
    if header.world is None:
        raise ValueError("the trace has no world to draw")
    world = World(header.world)
    times, xyh = _true_poses(trace)
    truth = bool(trace.of_kind("pose"))
    odo = world_frame_odometry(trace, world) if truth else np.empty((0, 2))
    (x0, x1), (y0, y1) = _limits(world, [xyh, odo])
    ax_w, ax_h = _axes_size(x1 - x0, y1 - y0)
    wide = ax_w / ax_h > WIDE  # a long hallway: the legend goes below, not beside
    fig, (ax, strip) = plt.subplots(
        2,
        1,
        figsize=(ax_w + (0 if wide else LEGEND_WIDTH), ax_h + 1.2 + STRIP + (1.0 if wide else 0)),
        height_ratios=(ax_h, STRIP),
        dpi=DPI,
        layout="constrained",
    )
    seg = world.segments
    for (ax_, ay_), (bx, by) in zip(seg.a, seg.b, strict=True):
        ax.plot([ax_, bx], [ay_, by], color="black", linewidth=2, solid_capstyle="round")
    echoes = echo_points(trace)
    if len(echoes):
        ax.scatter(
            echoes[:, 0],
            echoes[:, 1],
            s=2,
            color="tab:gray",
            alpha=0.4,
            label="sonar echoes (on each cone's axis)",
        )
    if len(times):
        ax.plot(
            xyh[:, 0],
            xyh[:, 1],
            color="tab:blue",
            linewidth=1.8,
            label="true path" if truth else "odometry (no truth over serial)",
        )
    if len(odo):
        ax.plot(
            odo[:, 0],
            odo[:, 1],
            color="tab:orange",
            linewidth=1.2,
            linestyle="--",
            label="odometry",
        )
    if len(times):
        ids = {c.name: c.id for c in header.clients}
        marks: dict[str, list[tuple[float, float]]] = {}  # by client, in order of first control
        for notice in trace.of_kind("notice"):
            if notice.event == "control" and notice.client is not None:
                px = float(np.interp(notice.time, times, xyh[:, 0]))
                py = float(np.interp(notice.time, times, xyh[:, 1]))
                marks.setdefault(notice.client, []).append((px, py))
        for name, points in marks.items():
            client_id = ids.get(name)
            named = f" (client {client_id})" if client_id is not None else ""
            xy = np.array(points)
            ax.scatter(
                xy[:, 0],
                xy[:, 1],
                s=22,
                color=client_colour(client_id),
                zorder=5,
                label=f"control: {name}{named}",
            )
    for number, collision in enumerate(trace.of_kind("collision")):
        ax.scatter(
            [collision.true_pose.x],
            [collision.true_pose.y],
            marker="X",
            s=80,
            color="black",
            zorder=6,
            label="collision" if number == 0 else None,
        )
    ax.scatter(
        [world.start.x], [world.start.y], marker="s", s=70, color="green", zorder=6, label="start"
    )
    if len(times):
        ax.scatter(
            [xyh[-1, 0]],
            [xyh[-1, 1]],
            marker="o",
            s=70,
            color="tab:blue",
            edgecolor="black",
            zorder=6,
            label="end" if truth else "end (odometry)",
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
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(title or f"{header.experiment} (seed {header.seed}, {header.robot})")
    draw_control_strip(strip, trace)
    if wide:
        fig.legend(loc="outside lower center", fontsize=9, ncols=4)
    else:
        fig.legend(loc="outside right upper", fontsize=8)
    return fig


def plot_trace(trace: Trace, path: str | Path, title: str | None = None) -> Path:
    """Draw the run in ``trace`` to a PNG at ``path``; returns the path."""
    fig = draw_trace(trace, title)
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path)
    finally:
        _pyplot().close(fig)
    return path


def control_spans(trace: Trace) -> list[tuple[str, float, float]]:
    """``(client, start, end)`` of each stretch a client had control, from the
    ``control`` notices to the next ``control``, ``idle`` or ``stop`` (or the end)."""
    spans: list[tuple[str, float, float]] = []
    current: tuple[str, float] | None = None
    last = trace.records[-1] if trace.records else None
    end = trace.end.time if trace.end is not None else getattr(last, "time", 0.0)
    for notice in trace.of_kind("notice"):
        if notice.event not in ("control", "idle", "stop"):
            continue
        if current is not None:
            spans.append((current[0], current[1], notice.time))
        current = (notice.client, notice.time) if notice.event == "control" else None
    if current is not None:
        spans.append((current[0], current[1], max(end, current[1])))
    return spans


def draw_control_strip(ax: Any, trace: Trace) -> None:
    """Who had control, when: one bar per client (in the roster's order), coloured
    as the client is everywhere, against the run's time."""
    roster = [(c.name, c.id) for c in trace.header.clients]
    names = [name for name, _ in roster]
    ids = dict(roster)
    spans = control_spans(trace)
    for name in dict.fromkeys(n for n, _, _ in spans):
        if name not in ids:
            names.append(name)
    zero = spans[0][1] if spans else 0.0
    for row, name in enumerate(names):
        bars = [(start - zero, end - start) for who, start, end in spans if who == name]
        ax.broken_barh(bars, (row - 0.4, 0.8), color=client_colour(ids.get(name)))
    ax.set_yticks(range(len(names)), names, fontsize=8)
    ax.set_ylim(-0.6, len(names) - 0.4)
    ax.invert_yaxis()
    ax.set_xlabel("robot time (s) from the first control")
    ax.set_title("in control", fontsize=9, loc="left")


OVERLAY_STYLES = (("tab:blue", "-"), ("tab:orange", "--"), ("tab:green", ":"), ("tab:red", "-."))


def draw_overlay(traces: list[Trace], labels: list[str], title: str | None = None) -> Any:
    """One figure of several runs over the first one's world: each run's path (the
    truth where known, else the odometry in the world frame) in its own colour and
    line style, its end marked."""
    plt = _pyplot()
    header = traces[0].header
    if header.world is None:
        raise ValueError("the first trace has no world to draw")
    world = World(header.world)
    paths = [_true_poses(trace)[1] for trace in traces]
    (x0, x1), (y0, y1) = _limits(world, paths)
    ax_w, ax_h = _axes_size(x1 - x0, y1 - y0)
    wide = ax_w / ax_h > WIDE
    fig, ax = plt.subplots(
        figsize=(ax_w + (0 if wide else LEGEND_WIDTH), ax_h + 1.2 + (0.8 if wide else 0)),
        dpi=DPI,
        layout="constrained",
    )
    seg = world.segments
    for (ax_, ay_), (bx, by) in zip(seg.a, seg.b, strict=True):
        ax.plot([ax_, bx], [ay_, by], color="black", linewidth=2, solid_capstyle="round")
    for number, (trace, path, label) in enumerate(zip(traces, paths, labels, strict=True)):
        colour, style = OVERLAY_STYLES[number % len(OVERLAY_STYLES)]
        kind = "true path" if trace.of_kind("pose") else "odometry"
        if len(path):
            ax.plot(path[:, 0], path[:, 1], color=colour, linestyle=style, linewidth=1.8,
                    label=f"{label}: {kind} ({trace.header.robot})")  # fmt: skip
            ax.scatter([path[-1, 0]], [path[-1, 1]], color=colour, edgecolor="black", zorder=6)
    ax.scatter([world.start.x], [world.start.y], marker="s", s=70, color="green", label="start")
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(title or f"{header.experiment}: {len(traces)} runs")
    if wide:
        fig.legend(loc="outside lower center", fontsize=9, ncols=3)
    else:
        fig.legend(loc="outside right upper", fontsize=8)
    return fig


def plot_overlay(traces: list[Trace], labels: list[str], path: str | Path) -> Path:
    """:func:`draw_overlay` saved at ``path``; returns the path."""
    fig = draw_overlay(traces, labels)
    path = Path(path)
    try:
        fig.savefig(path)
    finally:
        _pyplot().close(fig)
    return path
