#!/usr/bin/env python3
"""The hosts benchmark: lockstep ticks/s and the network hop of
`swarm run` over 1, 2 and 3 local `swarm host` daemons, against raw
baselines of the same robots measured in the same invocation.

    python3 scripts/hosts-bench.py [--robots 50,200,800] [--hosts 1,2,3] [--seconds S] [--pairs K] [--raw-per robot|host] [--variant per|per-sem] [--json FILE]

For each N and H: H `swarm host` daemons on loopback (each in a process
group and runtime root of its own), `swarm run configs/paper/letter-g.toml
--robots N --mode lockstep` over them for S simulated seconds (default 2 up
to 200 robots, else 1; placement as documented: this machine takes
N/(H+1)), its ticks/s and per-host `network_us` (a remote robot's
sense leaving this machine -> its command back, less the time on the host).

The raw baseline (`raw`, run/raw) is the same wiring with nothing of the
run's in it: H `swarm-fanout host` routers and `swarm-fanout bench --n N
--hosts ...`, the robots placed as the run places them. Per tick the leader
sends each host one frame over Zenoh of the bytes of the run's host frame
(every sense of that host's robots, each robot's message once in its
table; each sense as long as the run's were on average, from the run's own
frames just before: `--sense-bytes`), fans out to its own share of followers over iceoryx2 as
`swarm-fanout` does, and the tick ends when every follower here replied and
every host answered; a host fans each frame out to its own followers the
same way and answers with a command per robot once all replied. No world,
no law, no hold rules, no seals: the transport's hops alone (`--variant`:
how followers are woken: `per-sem`, the default, by semaphores as the run wakes its robots by default, `per` by datagram sockets as with `wake = "socket"`).
Beside it, Zenoh alone (`swarm-zenoh-rtt`: only the frames, no iceoryx2, no
follower; measured once a row, in its first round; `--raw-per host`, the default: a host frame per host and tick, or
`robot`: one sense-sized frame per remote robot).

Every row is K rounds (`--pairs`, default 3): a round runs the row's run
and its raw baseline back to back, which goes first alternating, and the
same run with every robot on this machine once (`all here`, the run/here
ratio). A row's figures are the rounds' medians, its ratios the medians
of each round's own (and their range); single runs of a
second or less swing by up to 1.6x on these shared cores. Each of the
baselines' Zenoh ends runs on the Zenoh runtime the run's do (physics and
every `swarm host` hand `rx` and `app` over to `tx`, unless ZENOH_RUNTIME is
set), so the baseline keeps the run's wiring. Per row too what a robot
here and one on a host cost physics (`robot_cost`, `cpu_us_per_robot_tick`,
of the round whose run is the median). Prints a table, whether each run
ended with `swarm sim`'s checksum (lockstep waits for every
command: the deadline is 20 s), and writes every figure to --json. Needs
`cargo build --release` first. The daemons are stopped with SIGTERM (they
remove their runs' shared memory), the fan-out hosts by closing their
stdin, and killed if they do not go; /dev/shm objects their pids name are
removed after.
"""

import argparse
import json
import os
import secrets
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from statistics import median

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BIN = os.path.join(os.environ.get("CARGO_TARGET_DIR", os.path.join(REPO, "target")), "release")
PORT = 17620


def started(cmd, env, stdin=None):
    """A process in a group of its own that says `listening on` first."""
    p = subprocess.Popen(
        cmd, env=env, stdin=stdin, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, start_new_session=True, text=True
    )
    line = p.stdout.readline()
    if not line.startswith("listening on"):
        stop([p])
        sys.exit(f"{cmd[0]} did not start: {line!r}")
    return p


def reap(procs, patience, prefix):
    """Waits for each process (killed with its group after `patience` s),
    then removes the /dev/shm files and folders `prefix(pid)` names."""
    for p in procs:
        try:
            p.wait(timeout=patience)
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()
        for name in os.listdir("/dev/shm"):
            if name.startswith(prefix(p.pid)):
                path = os.path.join("/dev/shm", name)
                shutil.rmtree(path) if os.path.isdir(path) else os.remove(path)


def stop(procs):
    for p in procs:
        try:
            os.killpg(p.pid, signal.SIGTERM)
        except ProcessLookupError:
            pass
        if p.stdin:
            p.stdin.close()
    reap(procs, 10, lambda pid: f"sw{pid}x")


def config(tmp):
    """letter-g with its shape found from anywhere and a lockstep deadline
    that waits for every command (so the run is `swarm sim`'s, checked)."""
    with open(os.path.join(REPO, "configs/paper/letter-g.toml")) as f:
        text = f.read().replace('"../shapes', '"' + os.path.join(REPO, "configs/shapes"))
    path = os.path.join(tmp, "letter-g.toml")
    with open(path, "w") as f:
        f.write(text + "\n[runtime]\ndeadline_ms = 20000.0\n")
    return path


def sim(cfg, n, seconds):
    cmd = [f"{BIN}/swarm", "sim", cfg, "--robots", str(n), "--duration", str(seconds), "--json", "--quiet"]
    o = subprocess.run(cmd, capture_output=True, text=True, timeout=1800)
    if o.returncode != 0:
        sys.exit(f"swarm sim --robots {n} failed ({o.returncode}): {o.stderr[-2000:]}")
    return json.loads(o.stdout)


def swarm_run(tmp, cfg, n, h, seconds):
    key = os.path.join(tmp, "host.key")
    daemons = []
    try:
        for k in range(h):
            env = dict(os.environ, SWARM_RUNTIME_DIR=os.path.join(tmp, f"h{k}"))
            cmd = [f"{BIN}/swarm", "host", "--listen", f"tcp/127.0.0.1:{PORT + k}", "--key", key]
            daemons.append(started(cmd + ["--max-robots", "5000"], env))
        hosts = ",".join(f"tcp/127.0.0.1:{PORT + k}" for k in range(h))
        env = dict(os.environ, SWARM_RUNTIME_DIR=os.path.join(tmp, "r"))
        cmd = [f"{BIN}/swarm", "run", cfg, "--robots", str(n), "--mode", "lockstep", "--duration", str(seconds)]
        # No hosts: every robot on this machine, the run the hosts' is held to.
        if h > 0:
            cmd += ["--hosts", hosts, "--host-key", key]
        cmd += ["--json", "--quiet", "--out", os.path.join(tmp, f"run-{n}-{h}")]
        o = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=1800)
        if o.returncode != 0:
            sys.exit(f"swarm run --robots {n} over {h} hosts failed ({o.returncode}): {o.stderr[-2000:]}")
        return json.loads(o.stdout)
    finally:
        stop(daemons)


def stop_fanout_hosts(procs):
    """Closing stdin ends a fan-out host in order (its followers told to
    exit, its namespace removed); killed after 20 s if not."""
    for p in procs:
        if p.stdin:
            p.stdin.close()
    reap(procs, 20, lambda pid: f"sfh{pid}")


# A host frame's header and seal, an item's head and a message in its table, bytes
# (runtime/hosts/src/frame.rs, messages.rs).
FRAME_BYTES, ITEM_BYTES, MESSAGE_BYTES = 36 + 16, 12, 132


def sense_bytes(run):
    """The bytes a sense took in the run's frames to its hosts, each robot's message in the
    table not counted (as the raw frame adds one per robot): the mean over its hosts."""
    per = []
    for x in run["hosts"]:
        if x["frames_sent"] and x["robots"]:
            frame = x["bytes_sent"] / x["frames_sent"]
            per.append((frame - FRAME_BYTES) / x["robots"] - ITEM_BYTES - MESSAGE_BYTES)
    return max(1, round(sum(per) / len(per))) if per else None


# The Zenoh runtime physics and `swarm host` run on unless the operator set one
# (`swarm_hosts::ZENOH_RUNTIME`, runtime/hosts/src/lib.rs): the baselines' ends get it too.
ZENOH_RUNTIME = "(rx: (handover: tx), app: (handover: tx))"


def zenoh_env():
    return dict(os.environ, ZENOH_RUNTIME=os.environ.get("ZENOH_RUNTIME", ZENOH_RUNTIME))


def fanout(n, h, ticks, variant, sense=None):
    """The raw baseline: the run's hops, nothing else (see the docstring)."""
    hosts_ = []
    try:
        for k in range(h):
            cmd = [f"{BIN}/swarm-fanout", "host", f"tcp/127.0.0.1:{PORT + 20 + k}", "--variant", variant]
            hosts_.append(started(cmd + ["--root-base", "/dev/shm"], zenoh_env(), stdin=subprocess.PIPE))
        hosts = ",".join(f"tcp/127.0.0.1:{PORT + 20 + k}" for k in range(h))
        cmd = [f"{BIN}/swarm-fanout", "bench", "--n", str(n), "--ticks", str(ticks), "--variant", variant]
        cmd += ["--hosts", hosts, "--root-base", "/dev/shm", "--json"]
        if sense:
            cmd += ["--sense-bytes", str(sense)]
        o = subprocess.run(cmd, env=zenoh_env(), capture_output=True, text=True, timeout=1800)
        if o.returncode != 0:
            sys.exit(f"swarm-fanout bench --n {n} --hosts over {h} failed: {o.stderr[-2000:]}")
        return json.loads(o.stdout)["runs"][0]
    finally:
        stop_fanout_hosts(hosts_)


def raw(n, h, ticks, per):
    echoes = []
    try:
        for k in range(h):
            cmd = [f"{BIN}/swarm-zenoh-rtt", "echo", f"tcp/127.0.0.1:{PORT + 10 + k}"]
            echoes.append(started(cmd, zenoh_env(), stdin=subprocess.PIPE))
        hosts = ",".join(f"tcp/127.0.0.1:{PORT + 10 + k}" for k in range(h))
        cmd = [f"{BIN}/swarm-zenoh-rtt", "lead", "--hosts", hosts, "--robots", str(n), "--ticks", str(ticks), "--per", per]
        o = subprocess.run(cmd, env=zenoh_env(), capture_output=True, text=True, timeout=1800)
        if o.returncode != 0:
            sys.exit(f"swarm-zenoh-rtt lead --robots {n} over {h} failed: {o.stderr[-2000:]}")
        return json.loads(o.stdout)
    finally:
        stop(echoes)


def say_round(n, h, k, run, f, here):
    print(
        f"  N={n} hosts={h} round {k + 1}: run {run['ticks_per_s']:.1f} ticks/s, raw {f['ticks_per_s']:.1f}"
        f" ({run['ticks_per_s'] / f['ticks_per_s']:.2f}), all here {here['ticks_per_s']:.1f}"
        f" ({run['ticks_per_s'] / here['ticks_per_s']:.2f})",
        flush=True,
    )


def summarise(n, h, heres, runs, raws, zenoh, expected):
    """A row: the medians of its rounds, every round kept. Its ratios are the medians of the
    rounds' own (each round's pair back to back, as `swarm bench` takes them): a drift of
    the machine's speed between rounds moves both sides of a round, not its ratio."""
    run_tps = median([r["ticks_per_s"] for r in runs])
    raw_tps = median([f["ticks_per_s"] for f in raws])
    here_tps = median([x["ticks_per_s"] for x in heres])
    pair = [r["ticks_per_s"] / f["ticks_per_s"] for r, f in zip(runs, raws)]
    here = [r["ticks_per_s"] / x["ticks_per_s"] for r, x in zip(runs, heres)]
    # The round whose run is the median's (the lower middle one), for its other figures.
    mid = sorted(runs, key=lambda r: r["ticks_per_s"])[(len(runs) - 1) // 2]
    hops = [x["network_us"] for x in mid["hosts"]]
    cost = mid.get("robot_cost") or {}
    return {
        "robots": n,
        "hosts": h,
        "rounds": len(runs),
        "remote": zenoh["remote"],
        "run_ticks_per_s": run_tps,
        "raw_ticks_per_s": raw_tps,
        "here_ticks_per_s": here_tps,
        "ratio": median(pair),
        "ratio_rounds": pair,
        "vs_here": median(here),
        "vs_here_rounds": here,
        "as_sim": all(r["checksum"] == expected for r in runs),
        "here_as_sim": all(x["checksum"] == expected for x in heres),
        "sim_checksum": expected,
        "checksums": sorted({r["checksum"] for r in runs + heres}),
        "local_us": cost.get("local_us"),
        "remote_us": cost.get("remote_us"),
        "robot_cost": cost,
        "raw_leftover_shm": sum(f["leftover_shm"] for f in raws),
        "raw_host_frame_bytes": raws[0]["host_frame_bytes"],
        "raw_host_rtt_p50_us": median([f["host_rtt_us"]["p50"] for f in raws]),
        "zenoh_ticks_per_s": zenoh["ticks_per_s"],
        "vs_zenoh": run_tps / zenoh["ticks_per_s"],
        "run_network_p50_us": max(x["p50"] for x in hops),
        "run_network_p99_us": max(x["p99"] for x in hops),
        "run_loop_p50_us": mid["latency_us"]["loop"]["p50"],
        "physics_us_per_robot_tick": mid["cpu_us_per_robot_tick"],
        "raw_rtt_p50_us": zenoh["rtt_us"]["p50"],
        "raw_rtt_p99_us": zenoh["rtt_us"]["p99"],
        "deadline_misses": sum(r["deadline_misses"] for r in runs),
        "robots_lost": sum(r["robots_lost"] for r in runs),
        "processes_alive_at_end": sum(r["processes_alive_at_end"] for r in runs),
        "shm_objects_left": sum(r["shm_objects_left"] for r in runs),
        "wall_s": sum(r["wall_s"] for r in runs),
        "per_host": mid["hosts"],
        "zenoh": zenoh,
        "runs": runs,
        "raws": raws,
        "heres": heres,
    }


def say_row(row):
    print(
        f"N={row['robots']:4} hosts={row['hosts']}: run {row['run_ticks_per_s']:7.1f} ticks/s (all here {row['here_ticks_per_s']:.1f},"
        f" {row['vs_here']:.2f} of it), raw {row['raw_ticks_per_s']:7.1f}"
        f" (run/raw {row['ratio']:.2f}, rounds {min(row['ratio_rounds']):.2f}-{max(row['ratio_rounds']):.2f}),"
        f" Zenoh alone {row['zenoh_ticks_per_s']:.1f}; network hop p50/p99 {row['run_network_p50_us'] / 1e3:.2f}/"
        f"{row['run_network_p99_us'] / 1e3:.2f} ms, raw round trip {row['raw_rtt_p50_us'] / 1e3:.2f}/"
        f"{row['raw_rtt_p99_us'] / 1e3:.2f} ms; misses {row['deadline_misses']}, lost {row['robots_lost']},"
        f" left {row['processes_alive_at_end']} processes {row['shm_objects_left']} shm;"
        f" physics {row['physics_us_per_robot_tick']:.1f} µs a robot-tick (a robot here"
        f" {row['local_us'] or 0:.1f}, on a host {row['remote_us'] or 0:.1f});"
        f" checksum {'= swarm sim' if row['as_sim'] else '!= swarm sim'} in every round; {row['wall_s']:.0f} s",
        flush=True,
    )


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--robots", default="50,200,800")
    ap.add_argument("--hosts", default="1,2,3")
    ap.add_argument("--seconds", type=float, help="simulated seconds of each run")
    ap.add_argument("--raw-per", choices=["robot", "host"], default="host", help="Zenoh alone: its framing")
    ap.add_argument("--variant", choices=["per", "per-sem"], default="per-sem", help="the raw fan-out's wake-ups (per-sem: semaphores, as the run wakes swarm-agent by default)")
    ap.add_argument("--pairs", type=int, default=3, help="rounds of each row (its run and raw back to back): medians")
    ap.add_argument("--json", help="write every figure here")
    a = ap.parse_args()
    try:
        ns = [int(x) for x in a.robots.split(",")]
        hs = [int(x) for x in a.hosts.split(",")]
    except ValueError:
        print("--robots and --hosts take comma-separated whole numbers", file=sys.stderr)
        sys.exit(2)
    if (
        any(n < 1 for n in ns)
        or any(not 1 <= h <= 8 for h in hs)
        or (a.seconds is not None and not 0 < a.seconds <= 60)
        or not 1 <= a.pairs <= 20
    ):
        print("--robots above 0, --hosts from 1 to 8, --seconds above 0 and at most 60, --pairs from 1 to 20", file=sys.stderr)
        sys.exit(2)
    for b in ["swarm", "swarm-zenoh-rtt", "swarm-fanout"]:
        if not os.access(f"{BIN}/{b}", os.X_OK):
            sys.exit(f"{BIN}/{b} is missing: cargo build --release first")
    rows = []
    # Runtime roots and run folders on tmpfs, as the default root is: iceoryx2
    # writes (and syncs) a file per service there, far slower on a disk.
    # (Short: a runtime root has at most 27 bytes.)
    tmp = tempfile.mkdtemp(prefix="hb", dir="/dev/shm" if os.path.isdir("/dev/shm") else None)
    try:
        # A key of this invocation's own (0600 before it is written).
        fd = os.open(os.path.join(tmp, "host.key"), os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        with os.fdopen(fd, "w") as f:
            f.write(secrets.token_hex(16) + "\n")
        load = os.getloadavg()[0]
        cfg = config(tmp)
        for n in ns:
            seconds = a.seconds or (2.0 if n <= 200 else 1.0)
            ticks = int(seconds * 100)
            expected = sim(cfg, n, seconds)["checksum"]
            heres, runs, raws = [], {h: [] for h in hs}, {h: [] for h in hs}
            zenoh, sense = {}, {}
            # Rounds: each row's run and raw back to back, which goes first
            # alternating, so a drift of the machine's speed favours neither;
            # the same run with every robot here once a round.
            for k in range(a.pairs):
                heres.append(swarm_run(tmp, cfg, n, 0, seconds))
                for h in hs:
                    if k % 2 == 0:
                        runs[h].append(swarm_run(tmp, cfg, n, h, seconds))
                        # The run's senses are the same bits every round (same
                        # seed): their size, from the first.
                        sense.setdefault(h, sense_bytes(runs[h][0]))
                        raws[h].append(fanout(n, h, ticks, a.variant, sense[h]))
                    else:
                        raws[h].append(fanout(n, h, ticks, a.variant, sense[h]))
                        runs[h].append(swarm_run(tmp, cfg, n, h, seconds))
                    if k == 0:
                        zenoh[h] = raw(n, h, ticks, a.raw_per)
                    say_round(n, h, k, runs[h][-1], raws[h][-1], heres[-1])
            for h in hs:
                row = summarise(n, h, heres, runs[h], raws[h], zenoh[h], expected)
                row["raw_sense_bytes"] = sense[h]
                rows.append(row)
                say_row(row)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    load_end = os.getloadavg()[0]
    print(
        f"\nload average at the start {load:.1f}, at the end {load_end:.1f}; {len(rows)} rows of {a.pairs} rounds"
        " (medians; the ratios: medians of each round's, and the range of run/raw);"
        f" raw fan-out {a.variant}, Zenoh alone framed per {a.raw_per}\n"
    )
    print(
        "| robots | hosts | remote | run ticks/s | all here ticks/s | run/here | raw ticks/s | run/raw | rounds' run/raw | Zenoh alone ticks/s"
        " | network hop p50 / p99 ms | raw round trip p50 / p99 ms | physics µs a robot-tick: here / on a host"
        " | = swarm sim |"
    )
    print("|---:|---:|---:|---:|---:|---:|---:|---:|---|---:|---:|---:|---:|:---:|")
    for r in rows:
        print(
            f"| {r['robots']} | {r['hosts']} | {r['remote']} | {r['run_ticks_per_s']:.1f} | {r['here_ticks_per_s']:.1f} |"
            f" {r['vs_here']:.2f} | {r['raw_ticks_per_s']:.1f} |"
            f" {r['ratio']:.2f} | {min(r['ratio_rounds']):.2f}–{max(r['ratio_rounds']):.2f} | {r['zenoh_ticks_per_s']:.1f} | {r['run_network_p50_us'] / 1e3:.2f} / {r['run_network_p99_us'] / 1e3:.2f} |"
            f" {r['raw_rtt_p50_us'] / 1e3:.2f} / {r['raw_rtt_p99_us'] / 1e3:.2f} |"
            f" {r['local_us'] or 0:.1f} / {r['remote_us'] or 0:.1f} |"
            f" {'yes' if r['as_sim'] and r['here_as_sim'] else 'no'} |"
        )
    if a.json:
        with open(a.json, "w") as f:
            json.dump(
                {"load_at_start": load, "load_at_end": load_end, "raw_per": a.raw_per, "variant": a.variant, "rows": rows},
                f,
                indent=1,
            )


if __name__ == "__main__":
    main()
