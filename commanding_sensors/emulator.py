"""``python -m commanding_sensors.emulator``: the simulator (or ``--robot recording``)
behind the serial protocol on a new pseudo-terminal; prints the port's path.
See :mod:`commanding_sensors.serial.emulator`."""

from .serial.emulator import main

if __name__ == "__main__":
    main()
