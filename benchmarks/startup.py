"""Start-up: how long importing the library and the runner takes, and where a short
experiment's time goes (importing, running, writing the trace, drawing the figure).

Each import is timed in a fresh interpreter with ``python -X importtime`` (the
module's own cumulative time, the median of ``repeat`` processes), so nothing is
cached between them; whether it loaded matplotlib is reported beside it.  The
short experiment is experiment 1 for ``duration`` robot-seconds, in virtual time,
its phases timed in one fresh process (the median of ``repeat``).  Run from the
checkout (the experiments are in ``examples``).  Prints one JSON line.

    python -m benchmarks.startup [--repeat N] [--duration S] [--runner MODULE]

``--runner`` names the runner's module, to measure an older checkout the same way
(``PYTHONPATH=OLD python benchmarks/startup.py --runner commanding_sensors.runner``).
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile

RUNNER = "commanding_sensors.tooling.runner"

PHASES = """
import sys, time
t0 = time.perf_counter()
import examples.experiment1 as e
from {runner} import run_sync
from {trace} import write_trace
from {figures} import plot_trace
t1 = time.perf_counter()
result = run_sync(e.EXPERIMENT, duration={duration})
t2 = time.perf_counter()
path = write_trace({out!r} + "/t.jsonl", result.trace.header, result.trace.records,
                   end=result.trace.end)
t3 = time.perf_counter()
loaded = "matplotlib" in sys.modules
plot_trace(result.trace, {out!r} + "/t.png")
t4 = time.perf_counter()
print(t1 - t0, t2 - t1, t3 - t2, t4 - t3, loaded)
"""


def import_time(module: str) -> tuple[float, bool]:
    """Seconds to import ``module`` in a fresh interpreter, and whether matplotlib
    came with it."""
    done = subprocess.run(
        [
            sys.executable,
            "-X",
            "importtime",
            "-c",
            f"import sys, {module}; print('matplotlib' in sys.modules)",
        ],
        capture_output=True,
        text=True,
        check=True,
    )
    own = [line for line in done.stderr.splitlines() if line.rstrip().endswith(f"| {module}")]
    micros = int(own[-1].split("|")[1])
    return micros / 1e6, done.stdout.strip() == "True"


def phases(runner: str, duration: float) -> list[float]:
    package = runner.rpartition(".")[0]
    with tempfile.TemporaryDirectory() as out:
        code = PHASES.format(
            runner=runner,
            trace=f"{package}.trace",
            figures=f"{package}.figures",
            duration=duration,
            out=out,
        )
        done = subprocess.run(
            [sys.executable, "-c", code], capture_output=True, text=True, check=True
        )
    *seconds, _ = done.stdout.split()
    return [float(s) for s in seconds]


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.startup")
    parser.add_argument("--repeat", type=int, default=7)
    parser.add_argument("--duration", type=float, default=10.0)
    parser.add_argument("--runner", default=RUNNER)
    args = parser.parse_args(argv)
    out: dict[str, object] = {"repeat": args.repeat, "duration_s": args.duration}
    for label, module in (("library", "commanding_sensors"), ("runner", args.runner)):
        runs = [import_time(module) for _ in range(args.repeat)]
        out[f"import_{label}_ms"] = round(statistics.median(t for t, _ in runs) * 1e3, 1)
        out[f"import_{label}_loads_matplotlib"] = any(m for _, m in runs)
    timed = [phases(args.runner, args.duration) for _ in range(args.repeat)]
    names = ("import", "run", "trace", "figure")
    medians = [statistics.median(r[i] for r in timed) for i in range(len(names))]
    total = sum(medians)
    for name, seconds in zip(names, medians, strict=True):
        out[f"experiment_{name}_ms"] = round(seconds * 1e3, 1)
        out[f"experiment_{name}_share"] = round(seconds / total, 3)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
