"""``python -m commanding_sensors.emulator``: the simulator (or ``--robot recording``)
behind the serial protocol on a new pseudo-terminal; prints the port's path::

    python -m commanding_sensors.emulator --experiment experiment2   # prints PORT
    python -m examples.experiment2 --robot serial:PORT               # real time

``--experiment`` serves that experiment's world (``--world`` any other);
``--keep-pose`` keeps the simulated robot where the last session left it instead
of putting it back at the start.  See :mod:`commanding_sensors.tooling.emulator`."""

from .tooling.emulator import main

if __name__ == "__main__":
    main()
