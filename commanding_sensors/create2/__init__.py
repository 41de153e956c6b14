"""The iRobot Create 2 (Roomba 600) over its serial Open Interface: a sans-I/O core
(:mod:`.oi`), an asyncio driver (:class:`Create2Robot`) and an emulator serving a
simulated Create 2 on a pseudo-terminal (:mod:`.emulator`).  See
``docs/create2.md``."""

from ..robot import LinkState
from .driver import Create2Robot
from .emulator import Create2Emulator, serve_create2
from .light import LightBumpModel
from .oi import EncoderOdometry, Hazards, Mode, ModeMachine, Opcode, StreamDecoder

__all__ = [
    "Create2Emulator",
    "Create2Robot",
    "EncoderOdometry",
    "Hazards",
    "LightBumpModel",
    "LinkState",
    "Mode",
    "ModeMachine",
    "Opcode",
    "StreamDecoder",
    "serve_create2",
]
