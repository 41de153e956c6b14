"""The figures (issue 5) drawn from real runs on the simulator: the axes fit the
world, the figure follows its shape, a client keeps its colour in every figure,
the end of the path is marked, and a serial run (no truth) still draws."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from commanding_sensors.clients import Navigator
from commanding_sensors.tooling.runner import Experiment, RunResult, run_sync
from commanding_sensors.tooling.trace import Trace
from examples.experiment1 import EXPERIMENT
from examples.experiment2 import EXPERIMENT as EXPERIMENT2

matplotlib = pytest.importorskip("matplotlib")
figures = pytest.importorskip("commanding_sensors.tooling.figures")
plt = pytest.importorskip("matplotlib.pyplot")
to_rgba = matplotlib.colors.to_rgba

HALLWAY = ((0.0, 30.0), (0.0, 2.4))  # examples/worlds/hallway.toml's walls
ROOM = ((0.0, 12.0), (0.0, 8.0))  # examples/worlds/wall_between.toml's


@pytest.fixture(scope="module")
def hallway_run() -> RunResult:
    return run_sync(EXPERIMENT, seed=3, duration=40.0)


@pytest.fixture(scope="module")
def room_run() -> RunResult:
    """Experiment 2's room, with a navigator alone: it is client 1 here."""
    alone = Experiment(
        name="alone", title="a navigator alone", world=EXPERIMENT2.world,
        clients=lambda world: [Navigator()], duration=10.0,
    )  # fmt: skip
    return run_sync(alone, seed=2)


@pytest.fixture
def drawn() -> Iterator[list[Any]]:
    """Figures drawn in a test, closed after it."""
    made: list[Any] = []
    yield made
    for fig in made:
        plt.close(fig)


def _draw(trace: Trace, made: list[Any]) -> Any:
    fig = figures.draw_trace(trace)
    made.append(fig)
    return fig


def _labelled(ax: Any) -> dict[str, Any]:
    handles, labels = ax.figure.legends[0].legend_handles, ax.figure.legends[0].texts
    return {t.get_text(): h for h, t in zip(handles, labels, strict=True)}


def _control_colours(ax: Any) -> dict[str, tuple[float, ...]]:
    """The colour of each client's control marks, by legend label."""
    colours = {}
    for collection in ax.collections:
        if collection.get_label().startswith("control: "):
            faces = {tuple(c) for c in collection.get_facecolor()}
            assert len(faces) == 1 and len(collection.get_offsets()) >= 1
            colours[collection.get_label()] = faces.pop()
    return colours


def _limits(ax: Any) -> list[float]:
    return [*ax.get_xlim(), *ax.get_ylim()]


def _expected_limits(walls: tuple[tuple[float, float], ...]) -> Any:
    m = figures.MARGIN
    return pytest.approx([v for lo, hi in walls for v in (lo - m, hi + m)])


def test_the_axes_are_the_walls_with_a_margin_and_the_figure_follows_the_world(
    hallway_run: RunResult, room_run: RunResult, drawn: list[Any]
) -> None:
    hall = _draw(hallway_run.trace, drawn)
    room = _draw(room_run.trace, drawn)
    for fig, walls in ((hall, HALLWAY), (room, ROOM)):
        ax = fig.axes[0]
        assert _limits(ax) == _expected_limits(walls)
    # Echoes fall far outside the walls, but do not widen the axes.
    echoes = figures.echo_points(hallway_run.trace)
    assert echoes[:, 0].max() > HALLWAY[0][1] + 1.0 or echoes[:, 1].max() > HALLWAY[1][1] + 1.0
    # The hallway (31 x 3.4 m with the margins) gets a wide figure, still tall
    # enough to read (its legend below the map, the control timeline under it);
    # the room a figure about as high as wide.
    hall_w, hall_h = (v * figures.DPI for v in hall.get_size_inches())
    room_w, room_h = (v * figures.DPI for v in room.get_size_inches())
    assert hall_w > 3 * hall_h and hall_h >= figures.AXES_HEIGHT_RANGE[0] * figures.DPI
    assert 1.0 < room_w / room_h < 2.5


def test_the_png_has_the_figure_s_size(hallway_run: RunResult, tmp_path: Path) -> None:
    path = figures.plot_trace(hallway_run.trace, tmp_path / "hallway.png")
    image = matplotlib.image.imread(path)
    height, width = image.shape[:2]
    assert width > 3 * height and height >= figures.AXES_HEIGHT_RANGE[0] * figures.DPI
    assert image[..., :3].std() > 0.05  # walls, paths and echoes, not a blank canvas


def test_a_client_has_its_number_s_colour_in_every_figure(
    hallway_run: RunResult, room_run: RunResult, drawn: list[Any]
) -> None:
    trace = hallway_run.trace
    # The same run with its roster listed the other way round: positions change,
    # the clients' numbers do not, nor their colours.
    reversed_roster = Trace(
        trace.header.model_copy(update={"clients": tuple(reversed(trace.header.clients))}),
        trace.records,
    )
    first = _control_colours(_draw(trace, drawn).axes[0])
    second = _control_colours(_draw(reversed_roster, drawn).axes[0])
    alone = _control_colours(_draw(room_run.trace, drawn).axes[0])
    assert set(first) == {
        "control: Collision Avoidance (client 1)",
        "control: Simple Navigation (client 2)",
    }
    assert first == second
    for label, colour in first.items():
        number = int(label.rsplit("client ", 1)[1].rstrip(")"))
        assert colour == to_rgba(figures.client_colour(number))
    # In another experiment the navigator is client 1: it gets client 1's colour.
    assert alone == {"control: Simple Navigation (client 1)": to_rgba(figures.client_colour(1))}
    assert figures.client_colour(1) != figures.client_colour(2)


def test_the_legend_says_where_echoes_are_drawn_and_the_end_is_marked(
    hallway_run: RunResult, drawn: list[Any]
) -> None:
    ax = _draw(hallway_run.trace, drawn).axes[0]
    labels = _labelled(ax)
    assert any("echo" in name and "cone's axis" in name for name in labels)
    assert {"true path", "odometry", "start", "end"} <= set(labels)
    end = next(c for c in ax.collections if c.get_label() == "end")
    last = hallway_run.trace.of_kind("pose")[-1].true_pose
    assert tuple(end.get_offsets()[0]) == pytest.approx((last.x, last.y))


def test_a_serial_run_draws_its_odometry_path_alone(
    hallway_run: RunResult, drawn: list[Any], tmp_path: Path
) -> None:
    trace = hallway_run.trace
    serial = Trace(
        trace.header.model_copy(update={"robot": "serial:/dev/ttyUSB0"}),
        [
            r
            for r in trace.records
            if getattr(r, "kind", None) not in ("pose", "collision", "placed")
        ],
    )
    ax = _draw(serial, drawn).axes[0]
    labels = _labelled(ax)
    assert "odometry (no truth over serial)" in labels and "end (odometry)" in labels
    assert "true path" not in labels and "odometry" not in labels
    assert "control: Collision Avoidance (client 1)" in labels
    assert _limits(ax) == _expected_limits(HALLWAY)
    path = figures.plot_trace(serial, tmp_path / "serial.png")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
