"""Aggregation: a simple behaviour that is not the formation law. Each
robot accelerates towards the centroid of the robots it senses, keeps
`r_avoid` from each (the spec's), and matches their mean velocity, damped;
a robot that senses nobody wanders to find some, its way drawn from its own
seed (`spec["seed"]`), so no two lone robots search alike. It broadcasts
nothing, so the formation metrics say nothing about it; look at the
positions (`min distance`, the recording).

Run by `swarm run CONFIG --agent "python3 -m swarm_robot.aggregation"`.
"""

import math
import random

import numpy as np

#: Gains: cohesion, separation, alignment, damping.
COHESION = 1.0
SEPARATION = 20.0
ALIGNMENT = 1.0
DAMPING = 1.5
#: A lone robot's search: speed (m/s) and heading noise per tick (rad).
WANDER = 0.3
TURN = 0.1


def make(spec, heading):
    r_avoid = float(spec.get("r_avoid", 1.5))
    rng = random.Random(spec["seed"])
    way = [rng.uniform(0.0, 2.0 * math.pi)]

    def act(s):
        nb = s.neighbours
        accel = -DAMPING * s.velocity
        if not len(nb):
            way[0] += rng.gauss(0.0, TURN)
            accel = accel + DAMPING * WANDER * np.array([math.cos(way[0]), math.sin(way[0])])
        else:
            d = nb["position"] - s.position
            accel = accel + COHESION * d.mean(axis=0)
            dist = np.sqrt((d * d).sum(axis=1))
            near = (dist < r_avoid) & (dist > 0.0)
            if near.any():
                push = (r_avoid - dist[near]) / r_avoid / dist[near]
                accel = accel - SEPARATION * (push[:, None] * d[near]).sum(axis=0)
            accel = accel + ALIGNMENT * (nb["velocity"].mean(axis=0) - s.velocity)
        return accel, None

    return act


def main():
    from .agent import main_with

    main_with(make=make)


if __name__ == "__main__":
    main()
