"""Write a `swarm` robot in Python.

A robot is a function `act(sense) -> (accel, payload)`:

    import swarm_robot

    def act(sense):
        # sense.position, sense.velocity: numpy (2,); sense.neighbours: a
        # numpy structured array (position, velocity, payload, kind)
        return -sense.velocity, None      # accel (2 floats), payload (<= 12 floats or None)

    if __name__ == "__main__":
        swarm_robot.main(act)

or, for a robot with state or that reads the run's spec,
`swarm_robot.main(make=make)` with `make(spec, heading) -> act`; `spec["seed"]`
is the robot's own seed (`random.Random(spec["seed"])`): no two robots of a
run share it, and a run of the same seed gives each slot the same one.

A robot that broadcasts names its law's kind, `swarm_robot.main(act,
kind="my-law")`: its payloads go out under `swarm_robot.kind("my-law")`, and
it reads only its own kind's (`sense.told("my-law")`), so robots of other
programs in the swarm do not take its words for theirs, nor it theirs. A
payload longer than 12 words, or sent without a kind, is dropped and
counted in the run's `invalid_commands`.

`swarm run CONFIG --agent "python3 my_robot.py"` then makes every robot
that program: one process each, on the same iceoryx2 topics, with the same
admission, as `swarm-agent`. Examples: `swarm_robot.formation` (the paper's
law), `swarm_robot.aggregation` and `swarm_robot.walker`.
"""

from .agent import main_with as main
from .agent import run
from .messages import PAYLOAD_WORDS, kind
from .sense import Reference, Sense

__all__ = ["main", "run", "kind", "Sense", "Reference", "PAYLOAD_WORDS"]
