"""A statistics run: every experiment over N seeds with sonar noise on.

    python -m examples.campaign [--seeds N] [--first SEED] [--only experiment2]
        [--model labmate | p3dx | FILE.toml]

Prints one row per experiment: success rate, mean robot time, collisions, and how
often each client was in control (its share of the time someone was).
"""

from __future__ import annotations

import argparse
import importlib
import logging
import statistics
import sys
import time
from collections import defaultdict

from commanding_sensors.tooling.runner import Experiment, RunResult, run_sync

NAMES = ("experiment1", "experiment2", "experiment3")


def experiments(only: str | None = None) -> list[Experiment]:
    names = [only] if only else NAMES
    return [importlib.import_module(f"examples.{name}").EXPERIMENT for name in names]


def campaign(experiment: Experiment, seeds: range, model: str = "labmate") -> list[RunResult]:
    return [run_sync(experiment, seed=seed, model=model) for seed in seeds]


def table(rows: list[tuple[Experiment, list[RunResult]]]) -> str:
    lines = [
        f"{'experiment':<12} {'success':>9} {'mean time':>10} {'collisions':>10}  in control",
    ]
    for experiment, results in rows:
        wins = sum(r.success for r in results)
        share: defaultdict[str, float] = defaultdict(float)
        for result in results:
            for name, part in result.control_share().items():
                share[name] += part / len(results)
        control = ", ".join(f"{name} {part:.0%}" for name, part in share.items())
        lines.append(
            f"{experiment.name:<12} {wins:>4}/{len(results):<4} "
            f"{statistics.mean(r.sim_seconds for r in results):>8.1f} s "
            f"{sum(r.collisions for r in results):>10}  {control}"
        )
        for result in results:
            if not result.success:
                lines.append(f"    seed {result.seed}: {'; '.join(result.failures)}")
    return "\n".join(lines)


def at_least_one(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"{value}: give at least 1 seed")
    return value


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m examples.campaign", description=__doc__)
    parser.add_argument("--seeds", type=at_least_one, default=20, help="runs per experiment (20)")
    parser.add_argument("--first", type=int, default=1, help="first seed (1)")
    parser.add_argument("--only", choices=NAMES, default=None, help="one experiment only")
    parser.add_argument("--model", default="labmate", help="labmate, p3dx or a TOML file")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.ERROR, format="%(message)s")
    started = time.perf_counter()
    rows = []
    for experiment in experiments(args.only):
        seeds = range(args.first, args.first + args.seeds)
        rows.append((experiment, campaign(experiment, seeds, args.model)))
        print(f"... {experiment.name} done", file=sys.stderr)
    print(table(rows))
    print(f"({time.perf_counter() - started:.1f} s of wall time)")
    return 0 if all(r.success for _, results in rows for r in results) else 1


if __name__ == "__main__":
    sys.exit(main())
