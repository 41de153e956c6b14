"""A live Foxglove view: the run's channels on Foxglove's WebSocket as it happens.

:class:`FoxgloveLive` serves the very channels an MCAP trace holds
(:class:`~.mcap_trace.FoxgloveChannels`: the world, the frames, the sonar and
infrared scans, the bumpers, the log in the paper's words, who has control, and
every record on its JSON channel) with the Foxglove SDK's WebSocket server, on
127.0.0.1 by default.  In Foxglove: *Open connection*, *Foxglove WebSocket*,
``ws://127.0.0.1:8765`` (the port it prints), then the layout in ``docs/``.

It is a :class:`~.trace.RecordSink` like the trace file (opened with the header,
``write``, ``flush``, ``close(end)``): the runner's
:class:`~.runner.TraceStream`, the one consumer of the run's records, feeds it
what it writes to the file, in time order, about every quarter of a second.  The
SDK's server runs on its own threads: logging a message only queues it, and a slow
viewer drops its oldest messages, never the run's.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import foxglove
import foxglove.layouts as fl
from pydantic import BaseModel

from ..errors import CommandingSensorsError
from .mcap_trace import RECORD_PREFIX, FoxgloveChannels
from .trace import HoldingWriter, TraceHeader

__all__ = ["DEFAULT_PORT", "FoxgloveLive", "LiveViewError", "layout"]

DEFAULT_PORT = 8765
"""Foxglove's own default for a WebSocket connection."""


class LiveViewError(CommandingSensorsError, RuntimeError):
    """The live view's server could not start (its port is taken, say)."""


class FoxgloveLive(HoldingWriter):
    """Foxglove's WebSocket server with the trace's channels; ``header`` is written
    first.  ``port=0`` takes any free port (:attr:`port` says which).

    As the trace file does (:class:`~.trace.HoldingWriter`), it holds what it is
    given until the next flush, which the run makes every quarter of a second of
    robot time, and sends it then; a record given after the close is dropped."""

    def __init__(
        self, header: TraceHeader, *, host: str = "127.0.0.1", port: int = DEFAULT_PORT
    ) -> None:
        self._context = foxglove.Context()
        self._channels = FoxgloveChannels(self._context)
        try:
            self._server = foxglove.start_server(
                name=f"commanding-sensors: {header.experiment}",
                host=host,
                port=port,
                context=self._context,
            )
        except RuntimeError as error:  # the SDK's FoxgloveError
            raise LiveViewError(f"cannot serve on {host}:{port}: {error}") from None
        self.host = host
        super().__init__(hand_every=0.0, closed=None)
        self._channels.write(header)

    @property
    def port(self) -> int:
        return self._server.port

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.port}"

    def _encode(self, records: Sequence[BaseModel]) -> None:
        """Send ``records`` (and the views they change) to every viewer."""
        write = self._channels.write
        for record in records:
            write(record)

    def _hand_over(self) -> None:
        """Nothing more to do: every message went out as it was encoded."""

    def _finish(self) -> None:
        """Send the paths whole, then stop the server (a join of the SDK's threads:
        tens of microseconds)."""
        try:
            self._channels.close()
        finally:
            self._server.stop()


def layout() -> fl.Layout:
    """The Foxglove layout shipped as ``docs/foxglove-layout.json`` (written with
    the SDK's own layout types, so Foxglove reads it): the map, the sonar view
    around the robot, the log, and who had control with the robot's speeds."""
    scans = fl.BaseRendererLaserScanTopicSettings(
        visible=True, point_size=6.0, color_mode="flat", flat_color="#e0442b", decay_time=0.0
    )
    infrared = fl.BaseRendererLaserScanTopicSettings(
        visible=True, point_size=8.0, color_mode="flat", flat_color="#8f2bd9", decay_time=0.0
    )
    scene = fl.BaseRendererSceneUpdateTopicSettings(visible=True)
    seen: dict[str, fl.BaseRendererTopicSettings] = {
        "/world": scene,
        "/paths": scene,
        "/paths/recent": scene,
        "/bumpers": scene,
        "/sonar": scans,
        "/infrared": infrared,
    }
    top_down = fl.ThreeDeeCameraState(perspective=False, distance=30.0, phi=0.0)
    map_view = fl.ThreeDeePanel(
        title="Map: the world, the paths, the robot's sonar",
        config=fl.ThreeDeeConfig(
            fixed_frame="world", follow_tf="world", camera_state=top_down, topics=seen
        ),
    )
    around = fl.ThreeDeeCameraState(perspective=False, distance=8.0, phi=0.0)
    sonar_view = fl.ThreeDeePanel(
        title="Sonar view: the ring, the infrared and the bumpers around the robot",
        config=fl.ThreeDeeConfig(
            fixed_frame="world",
            follow_tf="robot",
            follow_mode="follow-pose",
            camera_state=around,
            topics={t: v for t, v in seen.items() if not t.startswith("/paths")},
        ),
    )
    log = fl.LogPanel(
        title="Log: verdicts, decisions, notices",
        config=fl.LogConfig(topic_to_render="/log", show_name=True, show_level=True),
    )
    control = fl.StateTransitionsPanel(
        title="Who had control",
        config=fl.StateTransitionsConfig(
            paths=[fl.StateTransitionsSeries(value="/control.client", label="in control")]
        ),
    )
    state = f"{RECORD_PREFIX}state"
    speeds = fl.PlotPanel(
        title="Who had control (client number, 0: nobody) and the robot's speeds",
        config=fl.PlotConfig(
            paths=[
                fl.PlotSeries(
                    value="/control.client_id", label="client in control", line_interpolation="step"
                ),
                fl.PlotSeries(value=f"{state}.linear", label="linear m/s"),
                fl.PlotSeries(value=f"{state}.angular", label="angular rad/s"),
            ],
            show_legend=True,
        ),
    )

    def split(direction: Any, *panels: tuple[float, fl.Content]) -> fl.SplitContainer:
        items = [fl.SplitItem(proportion=p, content=c) for p, c in panels]
        return fl.SplitContainer(direction=direction, items=items)

    return fl.Layout(
        content=split(
            "row",
            (3.0, split("column", (3.0, map_view), (2.0, log))),
            (2.0, split("column", (2.0, sonar_view), (1.0, control), (1.5, speeds))),
        )
    )
