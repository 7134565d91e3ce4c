"""The agent loop: one robot behind its own iceoryx2 ports, exactly as
`swarm-agent` runs it (`runtime/transport/src/agent.rs`).

The supervisor starts every robot program the same way:
`PROGRAM ARGS... --spec FILE --prefix P --root DIR --parent PID
[--misbehave WHAT] [--slot N]`, with the robot's activation line on stdin
(`SLOT HEADING_BITS SEED TOKEN`, hex): at once, or, for a standby process,
when it is wanted. The seed is the robot's own (made of the run's seed and
its slot, `swarm_transport::robot_seed`); `make` finds it in `spec["seed"]`. The token never appears on argv, nor in shared memory: each
message carries the robot's proof instead (`proof.py`).

The process opens its node first, then waits for that line; opens
`cmd/<slot>` (publisher) and `cmd/wake` (notifier, every robot's), then
`sense/<slot>` (subscriber, `SenseHeader` user header, a slice of
`Neighbour`) and `sense/<slot>/wake` (listener); says READY with its pid
and node id; then sleeps on its sense event, acts on the newest sense and
answers with a command, waking physics when the sense asks it to. A
standby told `--slot N` (the slot a join will most likely give it) opens
slot N's topics before it waits; an activation for another slot opens
that slot's instead.
"""

import ctypes
import json
import os
import sys
import time
import traceback

from . import messages as m
from . import proof as proof_mod
from . import sense as sense_mod
from . import system

#: Longest sleep without looking at the sense topic (as `agent.rs`' IDLE):
#: iceoryx2 0.10 can lose a wake-up for good, and draining re-arms it.
IDLE_MS = 200


class Args:
    """How the robot was started (argv after the program's own)."""

    def __init__(self, spec, prefix, root, parent, misbehave, slot=None):
        self.spec = spec
        self.prefix = prefix
        self.root = root
        self.parent = parent
        self.misbehave = misbehave
        self.slot = slot


def parse_args(argv):
    """The supervisor's flags, as `swarm-agent` takes them. Anything before
    the first `--spec` is the program's own (returned as `rest`)."""
    vals = {}
    rest = []
    i = 0
    known = ("--spec", "--prefix", "--root", "--parent", "--misbehave", "--slot")
    while i < len(argv):
        flag = argv[i]
        if flag in known:
            if i + 1 >= len(argv):
                raise SystemExit(f"swarm_robot: {flag} needs a value")
            vals[flag] = argv[i + 1]
            i += 2
        else:
            rest.append(flag)
            i += 1
    for need in known[:4]:
        if need not in vals:
            raise SystemExit(f"swarm_robot: missing {need} (a robot program is started by `swarm run`)")
    try:
        parent = int(vals["--parent"])
    except ValueError:
        raise SystemExit("swarm_robot: --parent takes a pid") from None
    try:
        slot = int(vals["--slot"]) if "--slot" in vals else None
    except ValueError:
        raise SystemExit("swarm_robot: --slot takes a slot number") from None
    args = Args(vals["--spec"], vals["--prefix"], vals["--root"], parent, vals.get("--misbehave"), slot)
    return args, rest


class Activation:
    """The line the supervisor hands a robot on stdin."""

    def __init__(self, slot, heading, seed, token):
        self.slot = slot
        self.heading = heading
        self.seed = seed
        self.token = token

    @staticmethod
    def read(stream):
        """`None` when the supervisor hung up first (a standby never needed)."""
        line = stream.readline()
        if not line:
            return None
        parts = line.split()
        try:
            slot = int(parts[0])
            bits = int(parts[1], 16)
            seed = int(parts[2], 16)
            token = int(parts[3], 16)
        except (IndexError, ValueError):
            raise RuntimeError(f"stdin: expected `SLOT HEADING_BITS SEED TOKEN`, got {line.strip()!r}") from None
        heading = ctypes.c_double.from_buffer_copy(ctypes.c_uint64(bits)).value
        return Activation(slot, heading, seed, token)


def namespace_config(iox, prefix, root):
    """The run's iceoryx2 config, as `Namespace::config` makes it."""
    config = iox.config.default()
    g = config.global_cfg
    g.prefix = iox.FileName.new(prefix)
    g.root_path = iox.Path.new(root.rstrip("/") + "/")
    g.node.cleanup_dead_nodes_on_creation = False
    g.node.cleanup_dead_nodes_on_destruction = False
    g.service.cleanup_dead_nodes_on_open = False
    # `transport::EXPIRED_CONNECTIONS`.
    config.defaults.publish_subscribe.subscriber_expired_connection_buffer = 4
    return config


class Ports:
    """Robot `slot`'s own topics: its command port and its sense port
    (`me`, the activation, is set before the first send)."""

    def __init__(self, iox, node, slot):
        svc = lambda name: iox.ServiceName.new(name)  # noqa: E731
        self.iox = iox
        self.slot = slot
        self.me = None
        self.proof = None
        cmd = node.service_builder(svc(f"cmd/{slot}")).publish_subscribe(m.CmdMsg).open()
        self.publisher = cmd.publisher_builder().create()
        wake = node.service_builder(svc("cmd/wake")).event().open()
        self.notifier = wake.notifier_builder().create()
        sense = (
            node.service_builder(svc(f"sense/{slot}"))
            .publish_subscribe(iox.Slice[m.Neighbour])
            .user_header(m.SenseHeader)
            .open()
        )
        self.subscriber = sense.subscriber_builder().create()
        ev = node.service_builder(svc(f"sense/{slot}/wake")).event().open()
        self.listener = ev.listener_builder().create()
        self.waitset = (
            iox.WaitSetBuilder.new().signal_handling_mode(iox.SignalHandlingMode.Disabled).create(iox.ServiceType.Ipc)
        )
        self.guard = self.waitset.attach_notification(self.listener)
        self.idle = iox.Duration.from_millis(IDLE_MS)

    def send(self, tick, kind, woke_ns, compute_ns, accel, payload, wake, pid=0, node=0, told=0):
        """Publishes one command and wakes physics if `wake`: `payload`, at
        most PAYLOAD_WORDS floats, broadcast under kind `told` (0: none)."""
        sample = self.publisher.loan_uninit()
        msg = ctypes.cast(sample.payload_ptr, ctypes.POINTER(m.CmdMsg)).contents
        ctypes.memset(ctypes.addressof(msg), 0, ctypes.sizeof(m.CmdMsg))
        msg.tick = tick
        msg.slot = self.me.slot
        msg.kind = kind
        msg.woke_ns = woke_ns
        msg.compute_ns = compute_ns
        msg.command.accel[0] = accel[0]
        msg.command.accel[1] = accel[1]
        words = msg.command.payload.words
        for k in range(min(len(payload), m.PAYLOAD_WORDS)):
            words[k] = payload[k]
        msg.command.kind = told
        msg.proof = self.proof
        msg.pid = pid
        msg.node.set(node)
        msg.sent_ns = time.monotonic_ns()
        sample.assume_init().send()
        if wake:
            self.notifier.notify()

    def next(self):
        """Sleeps until the next tick's sense; `None`: physics said stop.
        Only the newest sense counts (older ones are stale after a stall)."""
        while True:
            try:
                self.waitset.wait_and_process_with_timeout(self.idle)
            except Exception as e:  # a SIGSTOP/SIGCONT interrupting the wait: carry on
                if "Interrupt" not in repr(e):
                    raise
            # Consume the notification, then every sample (data goes before the notify).
            self.listener.try_wait()
            newest = None
            while True:
                sample = self.subscriber.receive()
                if sample is None:
                    break
                kind = sample.user_header().contents.kind
                if kind == m.SENSE_STOP:
                    sample.delete()
                    if newest is not None:
                        newest.delete()
                    return None
                if kind == m.SENSE_TICK:
                    if newest is not None:
                        newest.delete()
                    newest = sample
                else:
                    # Only physics publishes here; a kind it never sends is nothing to act on.
                    sample.delete()
            if newest is not None:
                return newest


#: The iceoryx2 release the runtime speaks (its shared-memory layouts are per release).
ICEORYX2 = "0.10.0"


def binding():
    """The iceoryx2 Python binding, of the release the runtime speaks."""
    from importlib import metadata

    try:
        version = metadata.version("iceoryx2")
    except metadata.PackageNotFoundError:
        raise RuntimeError(f"the iceoryx2 Python binding is missing: pip install iceoryx2=={ICEORYX2}") from None
    if version != ICEORYX2:
        raise RuntimeError(f"iceoryx2 {version} is installed; swarm speaks {ICEORYX2}: pip install iceoryx2=={ICEORYX2}")
    import iceoryx2

    return iceoryx2


def read_spec(path):
    """The run's robot spec, with `spec_dir`: its folder, where physics
    writes the shapes a person draws during the run (`shape-K.txt`, target
    index K, rows as in `shapes`) before the first sense that names them."""
    with open(path, encoding="utf-8") as f:
        spec = json.load(f)
    spec["spec_dir"] = os.path.dirname(os.path.abspath(path))
    return spec


#: What the agent sends for a payload it refuses: no kind, and words no
#: law would write. Physics counts a payload without a kind as an invalid
#: command (`invalid_commands` in the run's summary) and drops it; the
#: robot's acceleration stands.
REFUSED = (float("nan"),) * m.PAYLOAD_WORDS


class Broadcaster:
    """How a law's payloads go out: under its kind, checked once; a payload
    the agent cannot send is refused (sent as `REFUSED`, so the run counts
    it), said once per reason on stderr, never an exception."""

    def __init__(self, kind):
        self.kind, self.why = None, None
        if kind is not None:
            try:
                self.kind = m.kind(kind)
            except (TypeError, ValueError) as e:
                self.why = f"run() was given kind={kind!r}: {e}"
        self.refused = 0
        self.said = set()

    def words(self, payload):
        """`(words, kind)` to send for what `act` returned: `((), 0)` for
        None (no broadcast)."""
        if payload is None:
            return (), 0
        try:
            words = [float(w) for w in payload]
        except (TypeError, ValueError) as e:
            return self.refuse(f"a payload that is not a sequence of numbers ({e})")
        if len(words) > m.PAYLOAD_WORDS:
            return self.refuse(f"a payload of {len(words)} words, more than {m.PAYLOAD_WORDS}")
        if self.kind is None:
            return self.refuse(self.why or "a payload, but run() was given no kind= to send it under")
        return words, self.kind

    def refuse(self, why):
        self.refused += 1
        if why not in self.said:
            self.said.add(why)
            print(f"swarm_robot {os.getpid()}: {why}: not sent (counted as an invalid command)", file=sys.stderr)
        return REFUSED, 0


def run(act=None, *, make=None, argv=None, misbehave=None, kind=None):
    """Runs one robot until physics says stop or the supervisor dies.

    `act(sense) -> (accel, payload)`; or `make(spec, heading) -> act`, called
    once when the robot is given its slot (`spec`: the run's robot spec as a
    dict, with `spec["seed"]` this robot's own seed; `heading`: its initial
    heading interpretation). `payload` (None, or at most 12 numbers) is
    broadcast under `kind`: the law's name (`swarm_robot.kind(name)`, or the
    number itself), which the law's readers filter on (`Sense.told`). A
    payload longer than 12 words, not numbers, or without a kind is not
    sent and is counted as an invalid command.
    Returns the process's exit code (0: told to stop, or never needed).
    """
    if (act is None) == (make is None):
        raise TypeError("run() takes act or make=, one of them")
    args, _ = parse_args(sys.argv[1:] if argv is None else argv)
    # First: drop inherited descriptors (iceoryx2 opens without O_CLOEXEC)
    # and die with the supervisor.
    system.close_inherited_fds()
    system.die_with_parent(args.parent)
    spec = read_spec(args.spec)
    iox = binding()

    node = (
        iox.NodeBuilder.new()
        .config(namespace_config(iox, args.prefix, args.root))
        .signal_handling_mode(iox.SignalHandlingMode.Disabled)
        .create(iox.ServiceType.Ipc)
    )
    prepared = None
    if args.slot is not None:
        try:
            prepared = Ports(iox, node, args.slot)
        except Exception:  # a predecessor's subscriber not gone yet: opened once activated
            prepared = None
    me = Activation.read(sys.stdin)
    if me is None:
        return 0
    if prepared is not None and prepared.slot == me.slot:
        ports = prepared
    else:
        prepared = None
        ports = Ports(iox, node, me.slot)
    ports.me = me
    # What every message carries instead of the token (never in shared memory).
    ports.proof = proof_mod.proof(me.token, me.slot, ports.publisher.id.value)
    ports.send(0, m.CMD_READY, 0, 0, (0.0, 0.0), (), True, pid=os.getpid(), node=node.id.value)
    # Made after the READY: physics admits the robot meanwhile (its first
    # sense waits in the topic).
    spec["seed"] = me.seed
    behave = make(spec, me.heading) if make is not None else act
    out = Broadcaster(kind)
    from .misbehave import Misbehaviour

    bad = Misbehaviour.parse(args.misbehave or misbehave)
    while True:
        sample = ports.next()
        if sample is None:
            return 0
        woke = time.monotonic_ns()
        header = sample.user_header().contents
        s = sense_mod.Sense.read(header, sample.payload_ptr, sample.header.number_of_elements)
        tick, wake = header.tick, header.wake != 0
        sample.delete()
        before = time.monotonic_ns()
        accel, payload = behave(s)
        compute = time.monotonic_ns() - before
        if bad is not None and bad.applies(tick):
            if bad.act(ports, tick, woke, compute, wake):
                continue
        words, told = out.words(payload)
        ports.send(tick, m.CMD_TICK, woke, compute, accel, words, wake, told=told)


def main_with(act=None, *, make=None, misbehave=None, kind=None):
    """`run`, as a program's entry point: exits with its code, and with 1
    and the error on stderr if the robot fails."""
    try:
        code = run(act, make=make, misbehave=misbehave, kind=kind)
    except KeyboardInterrupt:
        code = 130
    except SystemExit:
        raise
    except Exception:  # the robot failed: its whole traceback, exit 1 (the supervisor counts it)
        print(f"swarm_robot {os.getpid()}: the robot failed:", file=sys.stderr)
        traceback.print_exc(file=sys.stderr)
        code = 1
    sys.exit(code)
