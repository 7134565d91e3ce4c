#!/usr/bin/env python3
"""Where a running swarm's CPU goes: every swarm process's CPU (utime +
stime from /proc/PID/stat) over a window, summed by role.

    python3 scripts/cpu-split.py [SECONDS]      # default 4

Start it while a run (or a baseline) is going, after its start-up. Roles:
the executable's name (`swarm-physics`, `swarm-agent`, `swarm-fanout
bench|host|follow`, `swarm host`, ...); a `swarm-agent` whose parent is a
`swarm host` daemon is `swarm-agent (host)`, any other `(here)`. Only
processes alive at both ends of the window count. Divide a role's CPU by
the robot-ticks of the window (ticks/s x seconds x robots of that role) for
its cost per robot-tick, as docs/benchmarks.md does ("Where the run's extra
CPU goes").
"""

import collections
import os
import sys
import time

HZ = os.sysconf("SC_CLK_TCK")


def role(pid, argv, daemons):
    exe = os.path.basename(argv[0])
    if exe in ("swarm", "swarm-fanout") and len(argv) > 1:
        exe += " " + argv[1]
    if exe == "swarm-agent":
        exe += " (host)" if parent(pid) in daemons else " (here)"
    return exe


def parent(pid):
    try:
        return int(stat(pid)[1])
    except (OSError, ValueError, IndexError):
        return None


def stat(pid):
    """/proc/PID/stat's fields after the command's closing parenthesis."""
    with open(f"/proc/{pid}/stat") as f:
        return f.read().rsplit(")", 1)[1].split()


def swarm_processes():
    out = {}
    for p in os.listdir("/proc"):
        if not p.isdigit():
            continue
        try:
            with open(f"/proc/{p}/cmdline", "rb") as f:
                argv = [a.decode(errors="replace") for a in f.read().split(b"\0") if a]
        except OSError:
            continue
        if argv and os.path.basename(argv[0]).startswith("swarm"):
            out[int(p)] = argv
    return out


def snapshot():
    procs = swarm_processes()
    daemons = {p for p, a in procs.items() if os.path.basename(a[0]) == "swarm" and a[1:2] == ["host"]}
    out = {}
    for p, argv in procs.items():
        try:
            s = stat(p)
            out[p] = (role(p, argv, daemons), int(s[11]), int(s[12]))
        except (OSError, ValueError, IndexError):
            pass
    return out


def main():
    try:
        seconds = float(sys.argv[1]) if len(sys.argv) > 1 else 4.0
    except ValueError:
        seconds = -1
    if not 0 < seconds <= 3600:
        print("usage: cpu-split.py [SECONDS]  (above 0, at most 3600)", file=sys.stderr)
        sys.exit(2)
    a = snapshot()
    t0 = time.monotonic()
    time.sleep(seconds)
    b = snapshot()
    window = time.monotonic() - t0
    roles = collections.defaultdict(lambda: [0, 0, 0])
    for p, (r, user, sys_) in a.items():
        if p in b and b[p][0] == r:
            e = roles[r]
            e[0] += 1
            e[1] += b[p][1] - user
            e[2] += b[p][2] - sys_
    if not roles:
        print("cpu-split: no swarm process lived through the window", file=sys.stderr)
        sys.exit(1)
    print(f"{'role':24} {'procs':>5} {'cpu s':>7} {'user s':>7} {'sys s':>7}   over {window:.2f} s")
    for r, (n, user, sys_) in sorted(roles.items(), key=lambda x: -(x[1][1] + x[1][2])):
        print(f"{r:24} {n:5} {(user + sys_) / HZ:7.2f} {user / HZ:7.2f} {sys_ / HZ:7.2f}")


if __name__ == "__main__":
    main()
