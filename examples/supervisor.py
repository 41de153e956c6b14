"""``python -m examples.supervisor`` from the repository's root: the same as
``python -m commanding_sensors.examples.supervisor``, which runs from any folder
(the example lives in :mod:`commanding_sensors.examples.supervisor`)."""

import runpy

if __name__ == "__main__":
    runpy.run_module("commanding_sensors.examples.supervisor", run_name="__main__", alter_sys=True)
else:
    from commanding_sensors.examples.supervisor import *  # noqa: F403  (its names, as before)
