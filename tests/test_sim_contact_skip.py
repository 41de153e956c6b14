"""Skipping the contact and bumper casts while the body is clear never changes
what happens: a robot driven at walls from random poses at random speeds touches
exactly when, where and how a robot that casts on every step does, and its
bumpers read the same on every read.  The clearance that licenses the skipping is
checked against a plain dense sampling."""

from __future__ import annotations

import asyncio
import math
import random
from pathlib import Path

import numpy as np

from commanding_sensors import Command, clock
from commanding_sensors.body import to_world
from commanding_sensors.sim import SimConfig, SimulatedRobot, World, WorldError
from commanding_sensors.sim.geometry import outline_distance, rectangle

WORLDS = Path(__file__).resolve().parent.parent / "examples" / "worlds"
HALLWAY = World.from_toml(WORLDS / "hallway.toml")
TWO_DOORS = World.from_toml(WORLDS / "two_doors.toml")
CASTING = SimConfig(skip_clear_casts=False)


def random_pose(world: World, robot: SimulatedRobot, rng: random.Random) -> None:
    xs, ys = world.segments.a[:, 0], world.segments.a[:, 1]
    while True:
        try:
            robot.place(
                rng.uniform(xs.min(), xs.max()),
                rng.uniform(ys.min(), ys.max()),
                rng.uniform(-math.pi, math.pi),
            )
        except WorldError:
            continue
        return


def drive_both(world: World, seed: int) -> tuple[int, int]:
    """A skipping and a casting robot, placed alike, given the same random commands
    and read alike every 20 ms; returns (contacts, bumper reads with one pressed)."""
    rng = random.Random(seed)
    contacts = pressed_reads = 0

    async def main() -> None:
        nonlocal contacts, pressed_reads
        skipping = SimulatedRobot(world, seed=seed)
        casting = SimulatedRobot(world, seed=seed, config=CASTING)
        async with skipping, casting:
            for _ in range(4):
                random_pose(world, skipping, rng)
                casting.place(*skipping.true_pose)
                for _ in range(3):  # drive; after a contact, back off or turn away
                    command = Command.velocity(rng.uniform(-1.0, 1.0), rng.uniform(-1.5, 1.5))
                    for robot in (skipping, casting):
                        await robot.execute(command)
                    for _ in range(rng.randint(20, 150)):
                        await asyncio.sleep(0.02)
                        a, b = await skipping.read_bumpers(), await casting.read_bumpers()
                        assert a.pressed == b.pressed
                        pressed_reads += any(a.pressed)
                        assert skipping.true_pose == casting.true_pose
                        assert skipping.odometry == casting.odometry
        hits = skipping.telemetry.of_kind("collision")
        assert hits == casting.telemetry.of_kind("collision")
        contacts += len(hits)

    clock.run(main())
    return contacts, pressed_reads


def test_skipping_casts_touches_exactly_when_casting_every_step_does() -> None:
    contacts = pressed = 0
    for seed in range(6):
        for world in (HALLWAY, TWO_DOORS):
            got = drive_both(world, seed)
            contacts, pressed = contacts + got[0], pressed + got[1]
    # not vacuous: the robots did hit walls and read pressed bumpers
    assert contacts >= 10
    assert pressed >= 10


def test_the_outline_distance_matches_a_dense_sampling_at_random_poses() -> None:
    rng = np.random.default_rng(3)
    s = np.linspace(0.0, 1.0, 401)
    body = rectangle(0.7, 0.6)
    for _ in range(100):
        x, y = rng.uniform(-1, 1, 2).tolist()
        corners = to_world((x, y, float(rng.uniform(-4, 4))), body)
        a, b = rng.uniform(-2, 2, (5, 2)), rng.uniform(-2, 2, (5, 2))
        got = outline_distance(corners, a, b)
        ends = np.roll(corners, -1, axis=0)
        outline = np.concatenate(
            [c + s[:, None] * (d - c) for c, d in zip(corners, ends, strict=True)]
        )
        walls = np.concatenate([p + s[:, None] * (q - p) for p, q in zip(a, b, strict=True)])
        sampled = np.min(np.linalg.norm(outline[:, None] - walls[None], axis=2))
        # the sampling only ever overestimates, by at most a sample's spacing
        assert got <= sampled + 1e-12
        assert sampled - got <= 4 / 400 * 2
    assert outline_distance(body, np.zeros((0, 2)), np.zeros((0, 2))) == math.inf
