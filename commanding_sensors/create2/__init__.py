"""The iRobot Create 2 (Roomba 600) over its serial Open Interface: a sans-I/O core
(:mod:`.oi`), an asyncio driver (:class:`Create2Robot`) and an emulator serving a
simulated Create 2 on a pseudo-terminal (:mod:`.emulator`).  See
``docs/create2.md``."""

from .oi import EncoderOdometry, Mode, ModeMachine, Opcode, StreamDecoder

__all__ = ["EncoderOdometry", "Mode", "ModeMachine", "Opcode", "StreamDecoder"]
