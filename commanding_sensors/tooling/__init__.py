"""The experiment tooling, above the library core: running an experiment
(:mod:`.runner`) or a run file (:mod:`.runfile`), its trace (:mod:`.trace`) and
replay (:mod:`.replay`), its figure (:mod:`.figures`) and live window
(:mod:`.live`), and the serial emulator's command line (:mod:`.emulator`).

Nothing here is imported by the library; importing this package imports none of
its modules (and so never matplotlib, which :mod:`.figures` and :mod:`.live` load
only when they draw).
"""
