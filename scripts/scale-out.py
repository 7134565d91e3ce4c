#!/usr/bin/env python3
"""Scale out: one lockstep run of many robot processes over local `swarm
host` daemons, checked against `swarm sim`, with what it took.

    python3 scripts/scale-out.py [--robots 10000] [--hosts 6] [--seconds 0.3] [--json FILE]

Starts H daemons on loopback (each in a process group and runtime root of
its own, `--max-robots` its share), then `swarm run configs/paper/letter-g.toml
--robots N --mode lockstep` over them for S simulated seconds (this machine
takes N/(H+1) of the robots, each host as many). While it runs, once every
robot process has started, it samples memory: the proportional set size
(PSS, `/proc/PID/smaps_rollup`) of every robot process, each daemon and
physics, and each one's open descriptors (once: reading every process's
smaps costs seconds of CPU). Prints the start-up time (first
robot spawned -> first tick), ticks/s, wall time, memory (PSS per robot of
400 drawn at random, per daemon, of physics; the machine's used memory at
the sample, before the reads), descriptors,
whether the run ended with `swarm sim`'s checksum and what was left (no
process, no shared memory). Needs `cargo build --release` first; each
daemon's descriptors stay under the machine's open-files limit when
N/(H+1) robots fit in it (about 10 a robot).
"""

import argparse
import importlib.util
import json
import os
import random
import secrets
import shutil
import subprocess
import sys
import tempfile
import threading
import time

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
_spec = importlib.util.spec_from_file_location("hosts_bench", os.path.join(REPO, "scripts", "hosts-bench.py"))
hb = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(hb)
BIN = hb.BIN
PORT = 17720
# Robot processes whose PSS is read.
SAMPLED = 400


def pss_kib(pid):
    """A process's PSS, KiB (None if it is gone or unreadable)."""
    try:
        with open(f"/proc/{pid}/smaps_rollup") as f:
            for line in f:
                if line.startswith("Pss:"):
                    return int(line.split()[1])
    except OSError:
        return None
    return None


def fds(pid):
    try:
        return len(os.listdir(f"/proc/{pid}/fd"))
    except OSError:
        return None


def comm(pid):
    try:
        with open(f"/proc/{pid}/comm") as f:
            return f.read().strip()
    except OSError:
        return ""


def used_mib():
    info = {}
    with open("/proc/meminfo") as f:
        for line in f:
            k, v = line.split(":", 1)
            info[k] = int(v.split()[0])
    return (info["MemTotal"] - info["MemAvailable"]) / 1024


def sample(daemons, n):
    """Memory and descriptors of the run's processes, once every robot
    process is up (None before): physics, each daemon, and the PSS of
    SAMPLED robot processes drawn at random (reading every one's smaps
    would take longer than the run, at a load of hundreds)."""
    pids = [p for p in map(int, filter(str.isdigit, os.listdir("/proc")))]
    agents = [p for p in pids if comm(p) == "swarm-agent"]
    if len(agents) < n:
        return None
    used = used_mib()
    physics = [p for p in pids if comm(p) == "swarm-physics"]
    out = {
        "at": time.time(),
        "robot_processes": len(agents),
        "machine_used_mib": used,
        "physics_pss_mib": sum(pss_kib(p) or 0 for p in physics) / 1024,
        "physics_fds": sum(fds(p) or 0 for p in physics),
        "daemons_pss_mib": [(pss_kib(d.pid) or 0) / 1024 for d in daemons],
        "daemons_fds": [fds(d.pid) for d in daemons],
    }
    agent_pss = [x for x in map(pss_kib, random.sample(agents, min(SAMPLED, len(agents)))) if x is not None]
    out["agents_sampled"] = len(agent_pss)
    out["agent_pss_mib_mean"] = sum(agent_pss) / max(1, len(agent_pss)) / 1024
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--robots", type=int, default=10000)
    ap.add_argument("--hosts", type=int, default=6)
    ap.add_argument("--seconds", type=float, default=0.3, help="simulated seconds")
    ap.add_argument("--json", help="write every figure here")
    a = ap.parse_args()
    if a.robots < 1 or not 1 <= a.hosts <= 16 or not 0 < a.seconds <= 10:
        print("--robots above 0, --hosts from 1 to 16, --seconds above 0 and at most 10", file=sys.stderr)
        sys.exit(2)
    tmp = tempfile.mkdtemp(prefix="so", dir="/dev/shm" if os.path.isdir("/dev/shm") else None)
    daemons = []
    try:
        key = os.path.join(tmp, "host.key")
        fd = os.open(key, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        with os.fdopen(fd, "w") as f:
            f.write(secrets.token_hex(16) + "\n")
        cfg = hb.config(tmp)
        load = os.getloadavg()[0]
        t = time.time()
        expected = hb.sim(cfg, a.robots, a.seconds)["checksum"]
        sim_s = time.time() - t
        share = a.robots // (a.hosts + 1) + 1
        for k in range(a.hosts):
            env = dict(os.environ, SWARM_RUNTIME_DIR=os.path.join(tmp, f"h{k}"))
            cmd = [f"{BIN}/swarm", "host", "--listen", f"tcp/127.0.0.1:{PORT + k}", "--key", key]
            daemons.append(hb.started(cmd + ["--max-robots", str(share)], env))
        hosts = ",".join(f"tcp/127.0.0.1:{PORT + k}" for k in range(a.hosts))
        with open(cfg, "a") as f:
            f.write("ready_timeout_s = 1800.0\n")
        env = dict(os.environ, SWARM_RUNTIME_DIR=os.path.join(tmp, "r"))
        cmd = [f"{BIN}/swarm", "run", cfg, "--robots", str(a.robots), "--mode", "lockstep"]
        cmd += ["--duration", str(a.seconds), "--hosts", hosts, "--host-key", key, "--json", "--quiet"]
        cmd += ["--out", os.path.join(tmp, "run")]
        samples = []
        done = threading.Event()

        def watch():
            # Once every robot process is up.
            while not done.wait(2.0):
                s = sample(daemons, a.robots)
                if s is not None:
                    samples.append(s)
                    return

        watcher = threading.Thread(target=watch, daemon=True)
        t = time.time()
        run = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        watcher.start()
        out, err = run.communicate(timeout=3600)
        wall = time.time() - t
        done.set()
        watcher.join()
        if run.returncode != 0:
            sys.exit(f"swarm run failed ({run.returncode}): {err[-3000:]}")
        v = json.loads(out)
    finally:
        hb.stop(daemons)
        shutil.rmtree(tmp, ignore_errors=True)
    mem = samples[-1] if samples else None
    result = {
        "robots": a.robots,
        "hosts": a.hosts,
        "seconds": a.seconds,
        "load_at_start": load,
        "checksum": v["checksum"],
        "sim_checksum": expected,
        "as_sim": v["checksum"] == expected,
        "sim_wall_s": sim_s,
        "wall_s": wall,
        "startup_s": v["startup_s"],
        "ticks_per_s": v["ticks_per_s"],
        "deadline_misses": v["deadline_misses"],
        "robots_lost": v["robots_lost"],
        "processes_alive_at_end": v["processes_alive_at_end"],
        "shm_objects_left": v["shm_objects_left"],
        "hosts_figures": v["hosts"],
        "robot_cost": v.get("robot_cost"),
        "memory": mem,
    }
    print(json.dumps({k: result[k] for k in result if k != "hosts_figures"}, indent=1))
    if a.json:
        with open(a.json, "w") as f:
            json.dump(result, f, indent=1)


if __name__ == "__main__":
    main()
