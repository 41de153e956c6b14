"""``python -m commanding_sensors replay TRACE [--plot PATH]``: redraw a run's figure
from its trace alone (JSON lines, or MCAP for a ``.mcap`` path), and print what
the trace holds.

Exit status: 0, the whole trace was drawn; 1, a partial trace was drawn (a bad line,
whose error is printed as a warning, and the records before it; an MCAP file cut
short, and the records of its complete chunks; or no end record:
the run or the file was cut short) or no figure could be drawn; 2, nothing could be
loaded (no file, no header)."""

from __future__ import annotations

import argparse
import sys
from collections import Counter
from collections.abc import Sequence
from pathlib import Path

from .tooling.figures import FiguresUnavailable, plot_trace
from .tooling.trace import TraceError, read_trace


def replay(trace_path: Path, plot: Path | None) -> int:
    status = 0
    read = read_trace
    if trace_path.suffix == ".mcap":
        try:
            from .tooling.mcap_trace import read_mcap_trace as read
        except ImportError as error:
            extra = 'pip install -e ".[foxglove]"'
            print(f"error: MCAP traces need the foxglove extra ({error}): {extra}", file=sys.stderr)
            return 2
    try:
        trace = read(trace_path)
    except TraceError as error:
        if error.trace is None:
            print(f"error: {error}", file=sys.stderr)
            return 2
        trace = error.trace
        print(
            f"warning: {error}; drawing the {len(trace.records)} records before it "
            "loaded (a partial trace)",
            file=sys.stderr,
        )
        status = 1
    except OSError as error:
        print(f"error: {trace_path}: {error.strerror}", file=sys.stderr)
        return 2
    if not trace.complete and status == 0:
        print(
            f"warning: {trace_path}: no end record: the run or the file was cut short "
            "(a partial trace)",
            file=sys.stderr,
        )
        status = 1
    header = trace.header
    kinds = Counter(getattr(r, "kind", "?") for r in trace.records)
    print(
        f"{trace_path}: {header.experiment}, seed {header.seed}, robot {header.robot}, "
        f"trace version {header.version}"
    )
    for client in header.clients:
        print(f"{client.name}: client {client.id} (priority {client.priority})")
    print(", ".join(f"{n} {kind}" for kind, n in sorted(kinds.items())) or "no records")
    if trace.end is not None:
        print(f"ended at {trace.end.time:.1f} s: {trace.end.reason}")
    target = plot or trace_path.with_suffix(".png")
    try:
        print(f"figure: {plot_trace(trace, target)}")
    except (FiguresUnavailable, ValueError) as error:  # no matplotlib; no world
        print(f"figure: not drawn ({error})", file=sys.stderr)
        return 1
    return status


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m commanding_sensors")
    commands = parser.add_subparsers(dest="command", required=True)
    rp = commands.add_parser("replay", help="redraw the figure of a trace")
    rp.add_argument("trace", type=Path, help="a trace written with --trace (JSON lines or .mcap)")
    rp.add_argument("--plot", type=Path, default=None, help="figure path (default: beside it)")
    args = parser.parse_args(argv)
    return replay(args.trace, args.plot)


if __name__ == "__main__":
    sys.exit(main())
