"""What a robot knows at one tick, as numpy arrays (copied out of the
shared-memory sample, which goes back to physics before `act` runs)."""

import ctypes

import numpy as np

from . import messages as m

#: One `Neighbour`, as numpy reads it: the same bytes as `messages.Neighbour`.
NEIGHBOUR = np.dtype(
    {
        "names": ["position", "velocity", "payload", "kind"],
        "formats": [(np.float64, 2), (np.float64, 2), (np.float64, m.PAYLOAD_WORDS), np.uint32],
        "offsets": [m.Neighbour.position.offset, m.Neighbour.velocity.offset, m.Neighbour.payload.offset,
                    m.Neighbour.kind.offset],
        "itemsize": ctypes.sizeof(m.Neighbour),
    }
)


class Reference:
    """The formation's reference signal (informed robots only)."""

    __slots__ = ("position", "velocity", "accel", "heading", "turn_rate", "turn_accel")

    def __init__(self, r):
        self.position = np.array(r.position[:])
        self.velocity = np.array(r.velocity[:])
        self.accel = np.array(r.accel[:])
        self.heading = r.heading
        self.turn_rate = r.turn_rate
        self.turn_accel = r.turn_accel


class Sense:
    """One tick's sense, the inverse of `SenseHeader::tick` in Rust.

    - `tick`, `time` (s), `dt` (s), `robots` (live count), `target` (shape index)
    - `reference`: a `Reference`, or None for a robot that is not informed
    - `goal`: what a central planner told this robot, shape (2,), or None
      (identity-less laws ignore it; only the assignment baseline sets it)
    - `position`, `velocity`: own, shape (2,)
    - `neighbours`: a numpy structured array, one row per robot in range,
      fields `position` (2), `velocity` (2), `payload` (12), `kind` (the
      payload's kind, `swarm_robot.kind(name)`; 0: that robot broadcasts
      nothing). No identity; the order follows positions only. Read a
      payload only if its kind is your law's: `told(kind)` gives those rows.
    """

    __slots__ = ("tick", "time", "dt", "robots", "target", "reference", "goal", "position", "velocity", "neighbours")

    @staticmethod
    def read(header, ptr, count):
        """From a sample's user header and its slice of `count` neighbours at
        `ptr`. (The binding's `Sample.payload()` of a received slice is as long
        as the publisher's largest loan, not as this sample: the count is the
        sample header's `number_of_elements`.)"""
        s = Sense()
        s.tick = header.tick
        s.time = header.time
        s.dt = header.dt
        s.robots = header.robots
        s.target = header.target
        s.reference = Reference(header.reference) if header.informed != 0 else None
        s.goal = np.array(header.goal[:]) if header.has_goal != 0 else None
        s.position = np.array(header.position[:])
        s.velocity = np.array(header.velocity[:])
        if count == 0:
            s.neighbours = np.zeros(0, dtype=NEIGHBOUR)
        else:
            raw = (ctypes.c_char * (count * NEIGHBOUR.itemsize)).from_address(ptr)
            s.neighbours = np.frombuffer(raw, dtype=NEIGHBOUR, count=count).copy()
        return s

    def told(self, kind):
        """The payloads (rows of 12 words) of the neighbours that broadcast
        under `kind` (a name or its number, `swarm_robot.kind`), in the
        neighbours' order: what a law of that kind reads."""
        nb = self.neighbours
        return nb["payload"][nb["kind"] == m.kind(kind)]
