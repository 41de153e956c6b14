"""``python -m examples.remote_client`` from the repository's root: the same as
``python -m commanding_sensors.examples.remote_client``, which runs from any folder
(the example lives in :mod:`commanding_sensors.examples.remote_client`)."""

import runpy

if __name__ == "__main__":
    runpy.run_module(
        "commanding_sensors.examples.remote_client", run_name="__main__", alter_sys=True
    )
else:
    from commanding_sensors.examples.remote_client import *  # noqa: F403  (its names, as before)
