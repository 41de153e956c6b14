"""``python -m commanding_sensors replay TRACE [TRACE ...] [--plot PATH]``: redraw a
run's figure from its trace alone (JSON lines, or MCAP for a ``.mcap`` path), and
print what the trace holds; without
``--plot`` the figure goes beside the trace as ``STEM.replay.png`` (the run's own
figure is left alone).  Several traces: one figure overlaying their paths over the
first one's world (``STEM.overlay.png``), e.g. a simulated run against a serial one.
``python -m commanding_sensors run RUN.toml [options]``: run what a run file
declares (:mod:`commanding_sensors.tooling.runfile`).  ``serve`` and ``watch``:
the server on Zenoh and its live view (:mod:`commanding_sensors.tooling.serve`).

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

from .tooling.figures import FiguresUnavailable, plot_overlay, plot_trace
from .tooling.runner import OutputError, Parser, figure_path, prepare_output
from .tooling.serve import add_commands as add_remote_commands
from .tooling.trace import Trace, TraceError, load_trace


def _load(trace_path: Path) -> tuple[Trace | None, int]:
    """A trace and its status (0 whole, 1 partial, 2 nothing), what it holds printed."""
    status = 0
    try:
        trace = load_trace(trace_path)
    except TraceError as error:
        if error.trace is None:
            print(f"error: {error}", file=sys.stderr)
            return None, 2
        trace = error.trace
        print(
            f"warning: {error}; drawing the {len(trace.records)} records before it "
            "loaded (a partial trace)",
            file=sys.stderr,
        )
        status = 1
    except OSError as error:
        print(f"error: {trace_path}: {error.strerror}", file=sys.stderr)
        return None, 2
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
    return trace, status


def replay(trace_paths: Sequence[Path], plot: Path | None) -> int:
    """Print what each trace holds and draw it (several: one figure overlaying
    their paths); the exit status of the module docstring."""
    first = trace_paths[0]
    suffix = ".replay.png" if len(trace_paths) == 1 else ".overlay.png"
    try:
        target = figure_path(plot, f"{first.stem}{suffix}") if plot is not None else None
        target = target or first.with_name(f"{first.stem}{suffix}")
        if any(target.resolve() == path.resolve() for path in trace_paths):
            raise OutputError(f"figure {target}: the same file as a trace")
        prepare_output(target, "figure")
    except OutputError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    loaded = [_load(path) for path in trace_paths]
    status = max(status for _, status in loaded)
    traces = [trace for trace, _ in loaded if trace is not None]
    if status == 2:
        return 2
    try:
        if len(traces) == 1:
            print(f"figure: {plot_trace(traces[0], target)}")
        else:
            labels = [path.stem for path in trace_paths]
            print(f"figure: {plot_overlay(traces, labels, target)}")
    except (FiguresUnavailable, ValueError) as error:  # no matplotlib; no world
        print(f"figure: not drawn ({error})", file=sys.stderr)
        return 1
    return status


def main(argv: Sequence[str] | None = None) -> int:
    parser = Parser(prog="python -m commanding_sensors")
    commands = parser.add_subparsers(dest="command", required=True, parser_class=Parser)
    rp = commands.add_parser("replay", help="redraw the figure of a trace (or overlay several)")
    rp.add_argument(
        "trace",
        type=Path,
        nargs="+",
        help="a trace written with --trace (JSON lines or .mcap); several: overlaid",
    )
    rp.add_argument(
        "--plot",
        type=Path,
        default=None,
        help="figure path (default: beside the first, STEM.replay.png or STEM.overlay.png)",
    )
    commands.add_parser(
        "run", help="run what a run file (TOML) declares", add_help=False
    ).add_argument("options", nargs=argparse.REMAINDER)
    add_remote_commands(commands)  # serve, watch
    args = parser.parse_args(argv)
    if args.command == "run":
        from .tooling.runfile import main as run_file

        return run_file(args.options)
    if args.command in ("serve", "watch"):
        return int(args.handler(args))
    return replay(args.trace, args.plot)


if __name__ == "__main__":
    sys.exit(main())
