"""``python -m examples.experiment3`` from the repository's root: the same as
``python -m commanding_sensors.examples.experiment3``, which runs from any folder
(the example lives in :mod:`commanding_sensors.examples.experiment3`)."""

import runpy

if __name__ == "__main__":
    runpy.run_module("commanding_sensors.examples.experiment3", run_name="__main__", alter_sys=True)
else:
    from commanding_sensors.examples.experiment3 import *  # noqa: F403  (its names, as before)
