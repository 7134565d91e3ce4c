"""Test-only ways for a Python robot to misbehave, so the runtime's
defences can be checked with a real Python process.

`--misbehave crash@T|nan@T|hang@T` (what `swarm run --misbehave SLOT:WHAT`
hands the robot in `SLOT`, as it does `swarm-agent`), and `garbage@T`, given
as the program's own argument: `python3 -m swarm_robot.misbehave garbage@T`
runs the aggregation robot and, from tick T on, every tick publishes a
command of random bytes (kind TICK, so physics checks it: its proof is
wrong, and it is rejected) and then its real answer with random bytes for
acceleration and payload and a NaN first word (counted as invalid and
neutralised).
"""

import ctypes
import os
import sys

from . import messages as m


class Misbehaviour:
    def __init__(self, kind, tick):
        self.kind = kind
        self.tick = tick

    @staticmethod
    def parse(text):
        if text is None:
            return None
        kind, _, tick = text.partition("@")
        if kind not in ("crash", "nan", "hang", "garbage") or not tick.isdigit():
            raise SystemExit(f"swarm_robot: --misbehave takes crash@T, nan@T, hang@T or garbage@T, got {text!r}")
        return Misbehaviour(kind, int(tick))

    def applies(self, tick):
        return tick >= self.tick

    def act(self, ports, tick, woke, compute, wake):
        """Misbehaves at `tick`; True when the tick's answer is done (or never comes)."""
        if self.kind == "crash":
            os._exit(101)
        if self.kind == "hang":
            return True
        if self.kind == "nan":
            ports.send(tick, m.CMD_TICK, woke, compute, (float("nan"), float("inf")), (), wake)
            return True
        # garbage: a forged command of random bytes, then random bits for a real one.
        sample = ports.publisher.loan_uninit()
        ctypes.memmove(sample.payload_ptr, os.urandom(ctypes.sizeof(m.CmdMsg)), ctypes.sizeof(m.CmdMsg))
        msg = ctypes.cast(sample.payload_ptr, ctypes.POINTER(m.CmdMsg)).contents
        msg.kind = m.CMD_TICK
        msg.tick = tick
        if msg.proof == ports.proof:
            msg.proof ^= 1
        sample.assume_init().send()
        words = ctypes.cast(os.urandom(8 * (2 + m.PAYLOAD_WORDS)), ctypes.POINTER(ctypes.c_double * 14)).contents
        accel = (float("nan"), words[1])
        ports.send(tick, m.CMD_TICK, woke, compute, accel, words[2:], wake)
        return True


def main():
    """`python3 -m swarm_robot.misbehave WHAT@T`: the aggregation robot,
    misbehaving as told (the supervisor's `--misbehave`, if any, wins)."""
    from . import aggregation
    from .agent import main_with, parse_args

    _, rest = parse_args(sys.argv[1:])
    main_with(make=aggregation.make, misbehave=rest[0] if rest else None)


if __name__ == "__main__":
    main()
