"""``python -m examples.NAME`` from the repository's root: each module here hands on
to :mod:`commanding_sensors.examples`, where the examples live (so that
``python -m commanding_sensors.examples.NAME`` works from any folder)."""
