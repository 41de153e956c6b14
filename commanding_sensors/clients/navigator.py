"""The simple navigator: a general controller that always commands GO-FRWD.

:Reads: the motion state of each frame (nothing else).
:Commands: at priority **9** (low): RESET on its first frame once attached (as in
    the paper's log), then GO-FRWD at ``speed`` on every frame, except while the robot is
    rotating: a turn resumes the forward motion by itself, and a GO-FRWD would cut
    the turn short.
:Status: always running.
"""

from __future__ import annotations

from ..commands import Command
from ..frames import Behaviour, Frame
from ..robot import Motion

__all__ = ["PRIORITY", "Navigator"]

PRIORITY = 9
NAME = "Simple Navigation"


class Navigator(Behaviour):
    """``react(frame)``: GO-FRWD unless rotating."""

    def __init__(
        self,
        speed: float = 0.3,
        name: str = NAME,
        priority: int = PRIORITY,
        reset_first: bool = True,
    ) -> None:
        self.name = name
        self.priority = priority
        self.command = Command.go_forward(speed)
        self.reset_first = reset_first
        self.on_attach()

    def on_attach(self) -> None:
        """Called when attached (and once when made, for a reactor fed by hand):
        RESET on its next frame if ``reset_first``."""
        self._reset_pending = self.reset_first

    def react(self, frame: Frame) -> Command | None:
        if self._reset_pending:
            self._reset_pending = False
            return Command.reset()
        if frame.motion is Motion.ROTATING:
            return None
        return self.command
