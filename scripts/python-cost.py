#!/usr/bin/env python3
"""What a Python robot costs per robot-tick against swarm-agent, under
`swarm run` in lockstep (README, "Write a robot in Python").

    python3 scripts/python-cost.py [SWARM] [--robots N] [--short S] [--long S]

Runs the triangle (configs/paper/triangle.toml) with every robot
swarm-agent, then every robot `python3 -m swarm_robot.formation`, each for
a short and a long simulated time. While a run goes it samples each robot
process's CPU time (utime + stime in /proc/<pid>/stat); the difference
between the long and the short run, divided by the extra robot-ticks, is
the CPU one robot-tick costs with start-up taken out. Prints that, the
tick loop's ticks/s, the behaviour's own step (`compute` p50), the loop
latency (sense published -> command read, p50) and each robot process's
CPU before its first tick (what the short run used beyond its ticks).
Needs iceoryx2 and numpy for python3 (`pip install iceoryx2==0.10.0 numpy`);
the package is taken from python/ here.
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
HZ = os.sysconf("SC_CLK_TCK")


def children(pid):
    """{child pid: (comm, cpu seconds)} of process `pid`."""
    out = {}
    for name in os.listdir("/proc"):
        if not name.isdigit():
            continue
        try:
            with open(f"/proc/{name}/stat") as f:
                stat = f.read()
        except OSError:
            continue
        comm = stat[stat.index("(") + 1 : stat.rindex(")")]
        rest = stat[stat.rindex(")") + 2 :].split()
        if int(rest[1]) == pid:
            out[int(name)] = (comm, (int(rest[11]) + int(rest[12])) / HZ)
    return out


def run(swarm, config, robots, duration, agent):
    """One lockstep run: its summary and the robots' CPU seconds in all."""
    args = [swarm, "run", config, "--json", "--quiet", "--robots", str(robots), "--duration", str(duration)]
    if agent:
        args += ["--agent", agent]
    env = dict(os.environ, PYTHONPATH=os.path.join(REPO, "python"))
    with tempfile.TemporaryDirectory() as out:
        p = subprocess.Popen(args + ["--out", os.path.join(out, "run")], stdout=subprocess.PIPE, env=env)
        cpu = {}
        while p.poll() is None:
            for pid, (comm, s) in children(p.pid).items():
                if comm != "swarm-physics":
                    cpu[pid] = s
            time.sleep(0.05)
        summary = json.loads(p.stdout.read())
    return summary, sum(cpu.values())


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("swarm", nargs="?", default=os.path.join(REPO, "target/release/swarm"))
    ap.add_argument("--robots", type=int, default=32)
    ap.add_argument("--short", type=float, default=2.0)
    ap.add_argument("--long", type=float, default=8.0)
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        text = open(os.path.join(REPO, "configs/paper/triangle.toml")).read()
        text = text.replace('"../shapes', '"' + os.path.join(REPO, "configs/shapes"))
        config = os.path.join(d, "triangle.toml")
        with open(config, "w") as f:
            f.write(text + "\n[runtime]\ndeadline_ms = 5000.0\n")
        print(f"{'robots':<34} {'ticks/s':>8} {'CPU/robot-tick':>15} {'compute p50':>12} {'loop p50':>9} {'start-up CPU':>13}")
        for name, agent in [("swarm-agent", None), ("python3 -m swarm_robot.formation", "python3 -m swarm_robot.formation")]:
            s1, c1 = run(a.swarm, config, a.robots, a.short, agent)
            s2, c2 = run(a.swarm, config, a.robots, a.long, agent)
            per = (c2 - c1) / ((s2["ticks"] - s1["ticks"]) * a.robots)
            start = (c1 - per * s1["ticks"] * a.robots) / a.robots
            lat = s2["latency_us"]
            print(
                f"{name:<34} {s2['ticks_per_s']:>8.0f} {per * 1e6:>12.0f} µs {lat['compute']['p50']:>9.0f} µs"
                f" {lat['loop']['p50']:>6.0f} µs {start * 1e3:>10.0f} ms"
            )
            sys.stdout.flush()


if __name__ == "__main__":
    main()
