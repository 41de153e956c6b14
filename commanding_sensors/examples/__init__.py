"""Runnable examples, shipped with the package: ``python -m commanding_sensors.examples``
lists them, ``python -m commanding_sensors.examples.NAME`` runs one from any folder
(from the repository's root ``python -m examples.NAME`` runs the same).  Their
worlds are in ``worlds/``, their run files in ``runs/``."""
