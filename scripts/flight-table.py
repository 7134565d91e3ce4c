#!/usr/bin/env python3
"""The side-by-side table of docs/flight.md: the paper's flight experiments
(configs/flight) flown by quadrotors and by double integrators, each with the
paper's flight gains (kappa 1/8/6) and its simulation gains (30/100/80), over
seeds 1..N of `swarm sim`.

    python3 scripts/flight-table.py [--trials 20] [--swarm target/release/swarm] [--keep DIR]

T-I-E: per letter, the time from its switch until every robot enters it
(median and worst over the trials, "never" if some trial does not), how many
trials end the letter with every robot inside, the time the negotiation error
stays below 0.1 m, the closest pass. Group-scale T: the recovery time of each
join and leave (`summary.json`'s events) and whether every one recovered.
The variants are the shipped configs with their text edited (no other file).
"""
import argparse, csv, json, os, re, statistics, subprocess, sys, tempfile

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SIM_GAINS = {"kappa1": "30.0", "kappa2": "100.0", "kappa3": "80.0"}


def variant(name, dynamics, gains):
    text = open(os.path.join(REPO, "configs/flight", name)).read()
    text = text.replace('"../', '"' + os.path.join(REPO, "configs") + "/")
    if dynamics == "double-integrator":
        text = text.replace('dynamics = "quadrotor"', 'dynamics = "double-integrator"')
        text = re.sub(r"(# [^\n]*\n)*\[vehicle\]\n(.*\n)*?\n", "", text)
    if gains == "simulation":
        for k, v in SIM_GAINS.items():
            text = re.sub(rf"^{k} = .*$", f"{k} = {v}", text, flags=re.M)
    return text


def sim(swarm, cfg, seed, out):
    r = subprocess.run([swarm, "sim", cfg, "--seed", str(seed), "--json", "-q", "--out", out],
                       capture_output=True, text=True, check=True)
    return json.loads(r.stdout)


def letters(rows, switches, end):
    """Per letter window: seconds until entering first reaches 1, and the entering at its end."""
    out = []
    bounds = [0.0] + switches + [end]
    for a, b in zip(bounds, bounds[1:]):
        w = [r for r in rows if a < r["t"] <= b + 1e-9]
        first = next((r["t"] - a for r in w if r["entering"] >= 1.0 - 1e-12), None)
        out.append((first, w[-1]["entering"]))
    return out


def settled(rows, below=0.1):
    """The first time after which the negotiation error stays below `below`."""
    t = None
    for r in rows:
        if r["neg"] >= below:
            t = None
        elif t is None:
            t = r["t"]
    return t


def fmt(xs):
    if not xs:
        return "-"
    if any(x is None for x in xs):
        n = sum(x is None for x in xs)
        good = [x for x in xs if x is not None]
        return f"never in {n}" + (f" (median of the rest {statistics.median(good):.1f})" if good else "")
    return f"{statistics.median(xs):.1f} / {max(xs):.1f}"


def tie(swarm, trials, tmp):
    print("| dynamics | gains | T: s to 100 % (median / worst) | I | E | trials ending every letter at 100 % | negotiation < 0.1 m from (s, median / worst) | closest pass (m, worst) | collisions |")
    print("|---|---|---|---|---|---|---|---|---|")
    for dynamics in ["quadrotor", "double-integrator"]:
        for gains in ["flight", "simulation"]:
            cfg = os.path.join(tmp, f"tie-{dynamics}-{gains}.toml")
            open(cfg, "w").write(variant("tie.toml", dynamics, gains))
            per = [[], [], []]
            full, neg, closest, coll = 0, [], [], 0
            for seed in range(1, trials + 1):
                out = os.path.join(tmp, "run")
                v = sim(swarm, cfg, seed, out)
                rows = [{"t": float(r["time_s"]), "entering": float(r["entering"]),
                         "neg": float(r["negotiation_error_m"])}
                        for r in csv.DictReader(open(os.path.join(out, "metrics.csv")))]
                ls = letters(rows, [20.0, 40.0], v["duration_s"])
                for i, (first, _) in enumerate(ls):
                    per[i].append(first)
                full += all(e >= 1.0 - 1e-12 for _, e in ls)
                neg.append(settled(rows))
                closest.append(v["min_distance_m"])
                coll += v["collisions"]
            print(f"| {dynamics} | {gains} | {fmt(per[0])} | {fmt(per[1])} | {fmt(per[2])} | {full}/{trials} | {fmt(neg)} | {min(closest):.2f} | {coll} |")


def group(swarm, trials, tmp):
    print("| dynamics | gains | recovery after 4→5, 5→6, 6→5, 5→4 (s, median / worst) | trials recovering from every change | closest pass (m, worst) |")
    print("|---|---|---|---|---|")
    for dynamics in ["quadrotor", "double-integrator"]:
        for gains in ["flight", "simulation"]:
            cfg = os.path.join(tmp, f"group-{dynamics}-{gains}.toml")
            open(cfg, "w").write(variant("group-scale.toml", dynamics, gains))
            rec = [[], [], [], []]
            every, closest = 0, []
            for seed in range(1, trials + 1):
                v = sim(swarm, cfg, seed, os.path.join(tmp, "run"))
                changes = [e for e in v["events"] if e["action"] in ("add", "remove")]
                # A change that never happened (the T never held for the
                # first join's 3 s) is a change never recovered from.
                for i in range(4):
                    e = changes[i] if i < len(changes) else None
                    rec[i].append(e["recovery_s"] if e and e["recovered"] else None)
                every += len(changes) == 4 and all(e["recovered"] for e in changes)
                closest.append(v["min_distance_m"])
            print(f"| {dynamics} | {gains} | {'; '.join(fmt(r) for r in rec)} | {every}/{trials} | {min(closest):.2f} |")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--trials", type=int, default=20)
    ap.add_argument("--swarm", default=os.path.join(REPO, "target/release/swarm"))
    ap.add_argument("--keep", help="write the variant configs here (and keep them)")
    a = ap.parse_args()
    tmp = a.keep or tempfile.mkdtemp()
    os.makedirs(tmp, exist_ok=True)
    tie(a.swarm, a.trials, tmp)
    print()
    group(a.swarm, a.trials, tmp)


if __name__ == "__main__":
    sys.exit(main())
