"""Write a `swarm` robot in Python.

A robot is a function `act(sense) -> (accel, payload)`:

    import swarm_robot

    def act(sense):
        # sense.position, sense.velocity: numpy (2,); sense.neighbours: a
        # numpy structured array (position, velocity, payload, has_payload)
        return -sense.velocity, None      # accel (2 floats), payload (<= 12 floats or None)

    if __name__ == "__main__":
        swarm_robot.main(act)

or, for a robot with state or that reads the run's spec,
`swarm_robot.main(make=make)` with `make(spec, heading) -> act`.

`swarm run CONFIG --agent "python3 my_robot.py"` then makes every robot
that program: one process each, on the same iceoryx2 topics, with the same
admission, as `swarm-agent`. Examples: `swarm_robot.formation` (the paper's
law) and `swarm_robot.aggregation`.
"""

from .agent import main_with as main
from .agent import run
from .messages import PAYLOAD_WORDS
from .sense import Reference, Sense

__all__ = ["main", "run", "Sense", "Reference", "PAYLOAD_WORDS"]
