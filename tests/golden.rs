//! Golden checksums: the exact bits of shipped cases under `swarm sim`.
//!
//! Parity tests compare `swarm run` with `swarm sim`, so a change that moves
//! both executors together passes them. These pin the bits themselves
//! (rapier's `issue_868_same_machine_determinism`): a change that alters any
//! trajectory must update them on purpose, and say why in its commit.

mod common;
use common::{repo, swarm};

fn checksum(args: &[&str]) -> String {
    let out_dir = tempfile::tempdir().unwrap();
    let out = swarm()
        .args(args)
        .args(["--json", "--quiet", "--out"])
        .arg(out_dir.path().join("run"))
        .output()
        .expect("swarm runs");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{args:?}: exit {:?}: {err}", out.status);
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap_or_else(|e| panic!("{e}: {err}"));
    v["checksum"].as_str().unwrap().to_string()
}

fn config(rel: &str) -> String {
    repo().join(rel).display().to_string()
}

/// Paper cases, in full: a stationary formation, the letter G from a common
/// start (Fig. 3(c)) and from each robot's own (the same bits as before
/// `[init] interpretation` existed), the same G by the mean-shift baseline,
/// and T-I-E with informed robots following a sinusoidal reference through
/// shape changes.
#[test]
fn golden_paper_cases() {
    for (case, want) in [
        ("configs/paper/triangle.toml", "aeca79249d5aa280"),
        ("configs/paper/letter-g.toml", "ba9c5e009f707d10"),
        ("configs/paper/letter-g-own.toml", "4b95778980fe484f"),
        ("configs/paper/letter-g-mean-shift.toml", "674612433b283d90"),
        ("configs/paper/tie.toml", "97e7a2ced6eb3cc9"),
    ] {
        assert_eq!(checksum(&["sim", &config(case)]), want, "{case}");
    }
}

/// Shipped scenarios: membership changes, freezes, partitions, link loss.
#[test]
fn golden_scenarios() {
    for (case, want) in [
        ("configs/experiments/group-scale.toml", "ef416730cdc30cea"),
        ("configs/experiments/freeze-and-partition.toml", "1f60c3efef7154fc"),
        ("configs/experiments/chaos-200.toml", "c55536dd69ea6191"),
    ] {
        assert_eq!(checksum(&["sim", &config(case)]), want, "{case}");
    }
}

/// The paper's flight experiments on quadrotors (configs/flight): T-I-E with
/// 7 robots, and the T of 4-5-6-5-4 robots, with motion capture and radio.
#[test]
fn golden_flight_cases() {
    for (case, want) in
        [("configs/flight/tie.toml", "72538b43f15bb3f2"), ("configs/flight/group-scale.toml", "906cbedd874ae0f3")]
    {
        assert_eq!(checksum(&["sim", &config(case)]), want, "{case}");
    }
}

/// Every scenario action once (tests/run.rs plays the same with processes).
#[test]
fn golden_each_action() {
    let dir = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(repo().join("configs/paper/triangle.toml")).unwrap();
    let shapes = repo().join("configs/shapes");
    let text = text.replace("\"../shapes", &format!("\"{}", shapes.display()));
    let cfg = dir.path().join("triangle.toml");
    std::fs::write(&cfg, format!("{text}\n[runtime]\nmax_robots = 12\n")).unwrap();
    let sc = config("tests/scenarios/each-action.toml");
    let c = cfg.display().to_string();
    let args = ["sim", &c, "--robots", "8", "--duration", "6", "--scenario", &sc];
    assert_eq!(checksum(&args), "19c69340b4b9aaa9");
}
