//! End-to-end tests of quadrotor flight (configs/flight): `swarm run` in
//! lockstep gives `swarm sim`'s bits with quadrotor dynamics, a noisy, late
//! motion capture and a lossy radio, through joins and leaves; and the
//! quadrotor is not the double integrator under another name. A guard kills
//! the supervisor and removes its namespace even when a test fails.

use std::path::{Path, PathBuf};
use std::process::{Child, Output, Stdio};

mod common;
use common::{kill_run, namespace_leftovers, remove_namespace, repo, swarm};

/// A flight config made test-friendly: absolute shape and scenario paths and
/// a lockstep deadline generous enough for a loaded machine (parity needs no
/// misses). `edit` changes its text first.
fn config(name: &str, edit: impl Fn(String) -> String) -> (tempfile::TempDir, PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(repo().join("configs/flight").join(name)).unwrap();
    let configs = repo().join("configs");
    let text = edit(text.replace("\"../", &format!("\"{}/", configs.display())));
    let path = dir.path().join(name);
    let text = match text.contains("\n[runtime]\n") {
        true => text.replace("\n[runtime]\n", "\n[runtime]\ndeadline_ms = 5000.0\n"),
        false => format!("{text}\n[runtime]\ndeadline_ms = 5000.0\n"),
    };
    std::fs::write(&path, text).unwrap();
    (dir, path)
}

/// Kills the supervisor (its children follow) and removes its namespace.
struct Supervisor(Option<Child>);

impl Drop for Supervisor {
    fn drop(&mut self) {
        if let Some(mut c) = self.0.take() {
            kill_run(&mut c);
        }
    }
}

fn json(o: &Output) -> serde_json::Value {
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "exit {:?}: {err}", o.status);
    serde_json::from_str(String::from_utf8_lossy(&o.stdout).trim()).unwrap_or_else(|e| panic!("{e}: {err}"))
}

fn sim(cfg: &Path, duration: &str) -> serde_json::Value {
    json(&swarm().args(["sim", cfg.to_str().unwrap(), "--json", "-q", "--duration", duration]).output().unwrap())
}

fn run(cfg: &Path, duration: &str) -> serde_json::Value {
    let args = ["run", cfg.to_str().unwrap(), "--json", "-q", "--mode", "lockstep", "--duration", duration];
    let child = swarm().args(args).stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().expect("swarm runs");
    let pid = child.id();
    let mut sup = Supervisor(Some(child));
    let out = sup.0.take().unwrap().wait_with_output().unwrap();
    remove_namespace(pid);
    let v = json(&out);
    assert_eq!(v["processes_alive_at_end"], 0, "{v}");
    assert_eq!(v["shm_objects_left"], 0, "{v}");
    assert!(namespace_leftovers(pid).is_empty(), "{:?}", namespace_leftovers(pid));
    v
}

/// T then I (a switch at 20 s), and 4 robots becoming 6 (two joins at about
/// 6 s and 21 s): every draw of the motion capture and the radio and every
/// quadrotor's attitude made alike by both executors.
#[test]
fn flying_quadrotors_run_and_sim_agree_to_the_bit() {
    for (name, duration) in [("tie.toml", "22"), ("group-scale.toml", "24")] {
        let (_d, cfg) = config(name, |t| t);
        let (r, s) = (run(&cfg, duration), sim(&cfg, duration));
        assert_eq!(r["deadline_misses"], 0, "{name}: {r}");
        assert_eq!(r["checksum"], s["checksum"], "{name}: run and sim differ");
        for k in ["entering_rate", "min_distance_m", "negotiation_error_m", "robots_added"] {
            assert_eq!(r[k], s[k], "{name}: {k}");
        }
    }
}

/// The same config as double integrators, as quadrotors, and as quadrotors
/// that see the world exactly: three different runs (each section acts), and
/// the quadrotors still form the T.
#[test]
fn quadrotors_and_their_senses_change_the_run() {
    let world = |t: String| t.replace("dynamics = \"quadrotor\"", "dynamics = \"double-integrator\"");
    let strip = |t: String, section: &str| {
        let start = t.find(section).unwrap();
        let end = t[start..].find("\n\n").map_or(t.len(), |e| start + e);
        format!("{}{}", &t[..start], &t[end..])
    };
    let (_a, quad) = config("tie.toml", |t| t);
    let (_b, di) = config("tie.toml", |t| strip(world(t), "[vehicle]"));
    let (_c, exact) = config("tie.toml", |t| strip(strip(t, "[sensing]"), "[radio]"));
    let (q, d, e) = (sim(&quad, "15"), sim(&di, "15"), sim(&exact, "15"));
    assert_ne!(q["checksum"], d["checksum"], "the quadrotor moves otherwise than the double integrator");
    assert_ne!(q["checksum"], e["checksum"], "motion capture and radio change what robots do");
    assert_eq!(q["entering_rate"], 1.0, "{q}");
}
