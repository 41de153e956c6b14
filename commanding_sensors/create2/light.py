"""The light bumper's signal strength (packets 46-51, 0-4095) as a range.

The specification gives the signal, not a distance: it depends on the surface's
colour and texture as much as on the distance.  :class:`LightBumpModel` is this
library's model of it, an inverse square law cut off at ``max_range``, used both
by the emulator (range to signal) and by the driver (signal to range), so the two
agree; calibrate ``gain`` on your robot and walls (``docs/create2.md``).
"""

from __future__ import annotations

import math
from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field

from .oi import MAX_LIGHT_SIGNAL


class LightBumpModel(BaseModel):
    """``signal = gain / range**2``, at most 4095; below ``floor`` nothing is seen."""

    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)

    gain: Annotated[float, Field(gt=0)] = 1.8
    """signal × m²: 4095 at 21 mm, 45 at 0.2 m (for a light, matt wall)."""
    max_range: Annotated[float, Field(gt=0)] = 0.2
    """m: the farthest a wall is seen."""

    @property
    def floor(self) -> int:
        """The weakest signal that counts as something seen: the one at ``max_range``."""
        return math.ceil(self.gain / self.max_range**2)

    def signal_of(self, distance: float) -> int:
        """The signal of a wall ``distance`` m from the sensor (0 beyond ``max_range``)."""
        if not distance <= self.max_range:  # inf and nan too
            return 0
        return min(MAX_LIGHT_SIGNAL, round(self.gain / max(distance, 1e-3) ** 2))

    def range_of(self, signal: int) -> float:
        """The distance a signal stands for (``inf`` under the floor)."""
        if signal < self.floor:
            return math.inf
        return min(self.max_range, math.sqrt(self.gain / signal))
