"""Remote clients: run an experiment's clients in another process, over Zenoh.

Start a server first (``python -m commanding_sensors serve --experiment
experiment1 --remote-only --wait-for 2``), then in another terminal::

    python -m examples.remote_client --experiment experiment1 --client 0 --client 1

``--client N`` attaches the experiment's N-th client (0: collision avoidance in
experiment 1), unchanged, on the frames the server publishes; ``--navigator NAME``
adds a navigator of that name at priority 10.  It runs until the server goes or
disconnects them all (or Ctrl-C).
"""

from __future__ import annotations

import argparse
import asyncio
import logging
import sys
from collections.abc import Sequence

from commanding_sensors.clients import Navigator
from commanding_sensors.description import load_description
from commanding_sensors.frames import Reactor
from commanding_sensors.remote import RemoteHub, RemoteServer, ZenohSettings
from commanding_sensors.sim import World
from commanding_sensors.tooling.runner import _clients
from commanding_sensors.tooling.serve import load_experiment


def reactors(
    experiment: str | None, indices: Sequence[int], navigators: Sequence[str]
) -> list[Reactor]:
    chosen: list[Reactor] = []
    if experiment is not None:
        spec = load_experiment(experiment)
        # the LABMATE's clients (the shipped description the server defaults to)
        clients = list(_clients(spec, World.from_toml(spec.world), load_description("labmate")))
        chosen += [clients[i] for i in indices]
    chosen += [Navigator(name=name, priority=10, reset_first=False) for name in navigators]
    return chosen


async def run(args: argparse.Namespace) -> int:
    settings = ZenohSettings(connect=tuple(args.connect), lease=args.lease)
    async with RemoteServer(args.prefix, settings=settings) as remote, RemoteHub(remote) as hub:
        for reactor in reactors(args.experiment, args.client, args.navigator):
            attached = await hub.attach(reactor)
            print(f"{attached.client.name}: client {attached.client.id}", flush=True)
        while remote.server_present and hub.attached:  # noqa: ASYNC110 (set by Zenoh)
            await asyncio.sleep(0.1)
    print(f"done after {hub.frames} frames", flush=True)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m examples.remote_client", description=__doc__)
    parser.add_argument(
        "--prefix", default="commanding_sensors/sim", help="the server's key prefix"
    )
    parser.add_argument(
        "--connect", action="append", default=[], help="Zenoh endpoint (default tcp/127.0.0.1:7447)"
    )
    parser.add_argument("--lease", type=float, default=1.0, help="Zenoh lease, s (as the server's)")
    parser.add_argument("--experiment", default=None, help="whose clients (experiment1, ...)")
    parser.add_argument("--client", type=int, action="append", default=[], help="client index")
    parser.add_argument("--navigator", action="append", default=[], help="an extra navigator")
    args = parser.parse_args(argv)
    args.connect = args.connect or ["tcp/127.0.0.1:7447"]
    logging.basicConfig(level=logging.WARNING, format="%(message)s")
    try:
        return asyncio.run(run(args))
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
