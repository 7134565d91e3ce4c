"""A random walker: a robot of another law to mix into a swarm. Each walker
heads its own way (its initial heading drawn from its own seed,
`spec["seed"]`), turns at random, keeps `r_avoid` from every robot it
senses, and broadcasts how many robots it senses under its own kind
(`KIND`); it reads only its fellow walkers' counts and slows down where
they say it is crowded. A formation robot beside it reads none of its
words: they are not of the interpretation's kind.

Run by `swarm run CONFIG --agent "python3 -m swarm_robot.walker"`, or as
some of the slots (`[[runtime.agents]]`). `--kind NAME` (the program's own
argument) broadcasts under another kind's name instead: a test's way of
making its words pass for another law's.
"""

import math
import random
import sys

import numpy as np

from .messages import kind

#: The walker's kind.
NAME = "swarm_robot/walker"
KIND = kind(NAME)

#: Cruise speed (m/s), heading noise per tick (rad), separation gain.
SPEED = 0.6
TURN = 0.15
SEPARATION = 4.0


def make(spec, heading, told=KIND):
    """A walker with its own random numbers; `heading` (the run's initial
    heading interpretation, the same for every robot by default) is not
    used: the walker draws its own."""
    rng = random.Random(spec["seed"])
    r_avoid = float(spec.get("r_avoid", 1.5))
    state = {"heading": rng.uniform(0.0, 2.0 * math.pi)}

    def act(s):
        nb = s.neighbours
        state["heading"] += rng.gauss(0.0, TURN)
        h = state["heading"]
        crowd = s.told(told)[:, 0]
        speed = SPEED / (1.0 + 0.1 * max(float(crowd.mean()), 0.0)) if len(crowd) else SPEED
        accel = 2.0 * (speed * np.array([math.cos(h), math.sin(h)]) - s.velocity)
        if len(nb):
            d = nb["position"] - s.position
            dist = np.sqrt((d * d).sum(axis=1))
            near = (dist < r_avoid) & (dist > 0.0)
            if near.any():
                push = (r_avoid - dist[near]) / r_avoid / dist[near]
                accel = accel - SEPARATION * (push[:, None] * d[near]).sum(axis=0)
        return accel, [float(len(nb))]

    return act


def main():
    from .agent import main_with, parse_args

    _, rest = parse_args(sys.argv[1:])
    told = KIND
    if len(rest) == 2 and rest[0] == "--kind":
        told = kind(rest[1])
    elif rest:
        raise SystemExit(f"swarm_robot.walker: takes only --kind NAME, got {rest}")
    main_with(make=lambda spec, heading: make(spec, heading, told), kind=told)


if __name__ == "__main__":
    main()
