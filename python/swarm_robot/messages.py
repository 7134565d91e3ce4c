"""The wire messages, mirrored from the Rust `#[repr(C)]` types.

This file is the Python side's one definition of the layouts. Each class
mirrors a Rust type of the same name and carries that type's iceoryx2 type
name (`#[type_name(..)]`), so iceoryx2 itself refuses a service whose size,
alignment or name differ. `tests/python_robot.rs` checks every size, field
name and offset here against `core::mem::offset_of!` in Rust: change a Rust
message, and that test names the field that no longer matches.

Rust sources: `runtime/core/src/message.rs` (Payload, Neighbour, Reference,
Command) and `runtime/transport/src/wire.rs` (SenseHeader, CmdMsg, and the
kinds' numbers).
"""

import ctypes

#: `swarm_core::message::PAYLOAD_WORDS`: f64 words of a broadcast payload.
PAYLOAD_WORDS = 12

#: `SenseKind`: what physics tells a robot.
SENSE_TICK = 0
SENSE_STOP = 1

#: `CmdKind`: what a robot tells physics.
CMD_TICK = 0
CMD_READY = 2

Vec2 = ctypes.c_double * 2


def kind(name):
    """The kind a name stands for, as `swarm_core::Kind::named` computes it:
    FNV-1a (32 bits) of its UTF-8 bytes, 1 where that is 0. A payload's kind
    says what its words mean; a law reads only payloads of its own kind. An
    int in 1..2**32-1 is taken as a kind already."""
    if isinstance(name, int) and not isinstance(name, bool):
        if not 0 < name < 1 << 32:
            raise ValueError(f"a kind is a nonzero 32-bit number, got {name}")
        return name
    if not isinstance(name, str):
        raise TypeError(f"a kind is named by a str (or given as an int), got {type(name).__name__}")
    h = 0x811C9DC5
    for b in name.encode("utf-8"):
        h = ((h ^ b) * 0x01000193) & 0xFFFFFFFF
    return h or 1


class U128(ctypes.Union):
    """A Rust `u128`: 16 bytes, 16-byte aligned on x86-64 (since Rust 1.77).

    ctypes has no 128-bit integer; `c_longdouble` is the one ctypes type with
    that size and alignment here, so it sets the union's layout and is never
    read. The value is two little-endian words.
    """

    _fields_ = [("_align", ctypes.c_longdouble), ("words", ctypes.c_uint64 * 2)]

    def set(self, value):
        self.words[0] = value & 0xFFFF_FFFF_FFFF_FFFF
        self.words[1] = (value >> 64) & 0xFFFF_FFFF_FFFF_FFFF

    def get(self):
        return self.words[0] | (self.words[1] << 64)


class Payload(ctypes.Structure):
    """`swarm_core::Payload`: 12 opaque f64 words a robot broadcasts."""

    _fields_ = [("words", ctypes.c_double * PAYLOAD_WORDS)]

    @staticmethod
    def type_name():
        return "swarm::Payload"


class Neighbour(ctypes.Structure):
    """`swarm_core::Neighbour`: one sensed robot, without identity."""

    _fields_ = [
        ("position", Vec2),
        ("velocity", Vec2),
        ("payload", Payload),
        ("kind", ctypes.c_uint32),
        ("_pad", ctypes.c_uint32),
    ]

    @staticmethod
    def type_name():
        return "swarm::Neighbour"


class Reference(ctypes.Structure):
    """`swarm_core::Reference`: the formation's reference, for informed robots."""

    _fields_ = [
        ("position", Vec2),
        ("velocity", Vec2),
        ("accel", Vec2),
        ("heading", ctypes.c_double),
        ("turn_rate", ctypes.c_double),
        ("turn_accel", ctypes.c_double),
    ]

    @staticmethod
    def type_name():
        return "swarm::Reference"


class Command(ctypes.Structure):
    """`swarm_core::Command`: an acceleration and the broadcast (its payload and kind)."""

    _fields_ = [("accel", Vec2), ("payload", Payload), ("kind", ctypes.c_uint32), ("_pad", ctypes.c_uint32)]

    @staticmethod
    def type_name():
        return "swarm::Command"


class SenseHeader(ctypes.Structure):
    """`swarm_transport::SenseHeader`: the user header of `sense/<slot>`."""

    _fields_ = [
        ("tick", ctypes.c_uint64),
        ("time", ctypes.c_double),
        ("dt", ctypes.c_double),
        ("sent_ns", ctypes.c_uint64),
        ("kind", ctypes.c_uint32),
        ("robots", ctypes.c_uint32),
        ("target", ctypes.c_uint32),
        ("informed", ctypes.c_uint32),
        ("wake", ctypes.c_uint32),
        ("has_goal", ctypes.c_uint32),
        ("reference", Reference),
        ("position", Vec2),
        ("velocity", Vec2),
        ("goal", Vec2),
    ]

    @staticmethod
    def type_name():
        return "swarm::SenseHeader"


class CmdMsg(ctypes.Structure):
    """`swarm_transport::CmdMsg`: the payload of `cmd/<slot>`."""

    _fields_ = [
        ("tick", ctypes.c_uint64),
        ("slot", ctypes.c_uint32),
        ("kind", ctypes.c_uint32),
        ("woke_ns", ctypes.c_uint64),
        ("sent_ns", ctypes.c_uint64),
        ("compute_ns", ctypes.c_uint64),
        ("command", Command),
        ("proof", ctypes.c_uint64),
        ("pid", ctypes.c_uint32),
        ("node", U128),
        ("wake_node", U128),
    ]

    @staticmethod
    def type_name():
        return "swarm::CmdMsg"


#: Every mirrored type, by its Rust name (what the layout test walks).
ALL = {
    "Payload": Payload,
    "Neighbour": Neighbour,
    "Reference": Reference,
    "Command": Command,
    "SenseHeader": SenseHeader,
    "CmdMsg": CmdMsg,
}


def layout():
    """Each type's iceoryx2 type name, size, alignment and fields (name,
    offset, size), as the Rust layout test reads them: one line per type,
    `Name type_name size align field:offset:size ...`."""
    lines = []
    for name, t in ALL.items():
        fields = " ".join(
            f"{f}:{getattr(t, f).offset}:{getattr(t, f).size}" for f, _ in t._fields_
        )
        lines.append(f"{name} {t.type_name()} {ctypes.sizeof(t)} {ctypes.alignment(t)} {fields}")
    return "\n".join(lines)


if __name__ == "__main__":
    print(layout())
