"""``python -m examples.streams`` from the repository's root: the same as
``python -m commanding_sensors.examples.streams``, which runs from any folder
(the example lives in :mod:`commanding_sensors.examples.streams`)."""

import runpy

if __name__ == "__main__":
    runpy.run_module("commanding_sensors.examples.streams", run_name="__main__", alter_sys=True)
else:
    from commanding_sensors.examples.streams import *  # noqa: F403  (its names, as before)
