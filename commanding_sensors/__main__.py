"""``python -m commanding_sensors replay TRACE [--plot PATH]``: redraw a run's figure
from its trace alone, and print what the trace holds."""

from __future__ import annotations

import argparse
import sys
from collections import Counter
from collections.abc import Sequence
from pathlib import Path

from .figures import FiguresUnavailable, plot_trace
from .trace import TraceError, read_trace


def replay(trace_path: Path, plot: Path | None) -> int:
    try:
        trace = read_trace(trace_path)
    except TraceError as error:
        print(f"error: {error}", file=sys.stderr)
        if error.trace is not None:
            print(f"({len(error.trace.records)} records before it loaded)", file=sys.stderr)
        return 2
    except OSError as error:
        print(f"error: {trace_path}: {error.strerror}", file=sys.stderr)
        return 2
    header = trace.header
    kinds = Counter(getattr(r, "kind", "?") for r in trace.records)
    print(
        f"{trace_path}: {header.experiment}, seed {header.seed}, robot {header.robot}, "
        f"trace version {header.version}"
    )
    for client in header.clients:
        print(f"{client.name}: client {client.id} (priority {client.priority})")
    print(", ".join(f"{n} {kind}" for kind, n in sorted(kinds.items())))
    target = plot or trace_path.with_suffix(".png")
    try:
        print(f"figure: {plot_trace(trace, target)}")
    except FiguresUnavailable as error:
        print(f"figure: not drawn ({error})", file=sys.stderr)
        return 1
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m commanding_sensors")
    commands = parser.add_subparsers(dest="command", required=True)
    rp = commands.add_parser("replay", help="redraw the figure of a trace")
    rp.add_argument("trace", type=Path, help="a trace written with --trace (JSON lines)")
    rp.add_argument("--plot", type=Path, default=None, help="figure path (default: beside it)")
    args = parser.parse_args(argv)
    return replay(args.trace, args.plot)


if __name__ == "__main__":
    sys.exit(main())
