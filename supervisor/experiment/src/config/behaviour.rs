//! `[run] behaviour`, the `[mean_shift]` and `[assignment]` sections: which
//! law the robots run, checked against what the rest of the config asks of it.

use super::init::Init;
use super::{Checker, InitialHeading, InitialInterpretation};
use crate::error::{InputError, present};
use serde::Deserialize;
use swarm_shape::params::assignment::{self, Reassign};
use swarm_shape::params::mean_shift::Params;
use swarm_shape::{GrayShape, Law};

/// `[mean_shift]`: the gains, each defaulting to the authors' value.
#[derive(Deserialize, Debug, Clone, Default)]
#[serde(deny_unknown_fields)]
pub(super) struct MeanShiftSection {
    enter_gain: Option<f64>,
    fill_gain: Option<f64>,
    explore_gain: Option<f64>,
    avoid_gain: Option<f64>,
    consensus_gain: Option<f64>,
    velocity_gain: Option<f64>,
}

/// `[assignment]`: the planner's policy and the robot's gains, each with a
/// default ([`assignment::Params::default`]).
#[derive(Deserialize, Debug, Clone, Default)]
#[serde(deny_unknown_fields)]
pub(super) struct AssignmentSection {
    reassign: Option<ReassignKind>,
    detect_s: Option<f64>,
    position_gain: Option<f64>,
    damping_gain: Option<f64>,
}

#[derive(Deserialize, Debug, Clone, Copy)]
#[serde(rename_all = "kebab-case")]
enum ReassignKind {
    Never,
    OnDetect,
}

/// Keys of `[formation]` only the identity-less law reads: given with a
/// baseline they would silently do nothing, so they are errors. (The
/// assignment baseline reads `kappa3`: it avoids as the identity-less law.)
const IDENTITY_LESS_ONLY: [&str; 11] =
    ["c1", "mu1", "c3", "mu2", "kappa1", "kappa2", "kappa3", "kappa4", "negotiation", "explore", "explore_gain"];

/// A baseline told the shape's pose, in the words of its errors.
struct Baseline {
    /// `run.behaviour`'s value.
    name: &'static str,
    /// Its section (where its gains are).
    section: &'static str,
    /// Why `[formation] explore` does not apply.
    explore: &'static str,
    /// Why a `[reference]` does not apply.
    reference: &'static str,
    /// `[formation]` keys it reads after all.
    reads: &'static [&'static str],
}

const MEAN_SHIFT: Baseline = Baseline {
    name: "mean-shift",
    section: "mean_shift",
    explore: "the mean-shift behaviour explores by itself (its gain is `mean_shift.explore_gain`)",
    reference: "the mean-shift behaviour keeps the shape where every robot is told it is (`init.shape_at`)",
    reads: &[],
};

const ASSIGNMENT: Baseline = Baseline {
    name: "assignment",
    section: "assignment",
    explore: "the assignment behaviour does not explore: its planner gives every robot a goal in the shape",
    reference: "the assignment behaviour's goals are fixed in the world, in the shape where every robot is told it is (`init.shape_at`): remove the [reference]",
    reads: &["kappa3"],
};

/// What the law check needs from the rest of the config, already checked.
pub(super) struct Context<'a> {
    pub(super) init: &'a Init,
    /// `run.robots`, and the shapes (after `cell_scale`) with their files.
    pub(super) robots: usize,
    pub(super) shapes: &'a [GrayShape],
    pub(super) shape_files: &'a [std::path::PathBuf],
    pub(super) has_reference: bool,
    pub(super) dt: f64,
    pub(super) r_body: f64,
    pub(super) max_speed: f64,
}

/// The law the robots run, with its parameters resolved.
/// `behaviour` is `[run] behaviour` as written (a string: toml checks that).
pub(super) fn check_law(
    ck: &Checker,
    behaviour: Option<&str>,
    section: Option<&MeanShiftSection>,
    assigned: Option<&AssignmentSection>,
    cx: &Context,
) -> Result<Law, InputError> {
    if behaviour != Some("assignment") && assigned.is_some() {
        let at: &[&str] =
            if present(ck.src, &["assignment", "reassign"]) { &["assignment", "reassign"] } else { &["assignment"] };
        return Err(ck.err(
            at,
            "`[assignment]` (and its `reassign`) set the assignment baseline's planner and gains: it needs `run.behaviour = \"assignment\"`",
        ));
    }
    let Some(ms) = (match behaviour {
        Some("mean-shift") => Some(section.cloned().unwrap_or_default()),
        Some("assignment") if section.is_none() => {
            return check_assignment(ck, assigned.cloned().unwrap_or_default(), cx);
        }
        None | Some("identity-less") | Some("assignment") => None,
        Some(other) => {
            return Err(ck.err(
                &["run", "behaviour"],
                format!(
                    "`run.behaviour` is \"identity-less\" (the paper's law, the default), \"mean-shift\" (the baseline of Sun et al. 2023) or \"assignment\" (the identity-based baseline), got {other:?}"
                ),
            ));
        }
    }) else {
        if section.is_some() {
            return Err(ck.err(
                &["mean_shift"],
                "`[mean_shift]` holds the mean-shift behaviour's gains: it needs `run.behaviour = \"mean-shift\"` (the default is \"identity-less\")",
            ));
        }
        return Ok(Law::IdentityLess);
    };
    check_known_pose(ck, cx, &MEAN_SHIFT)?;
    let d = Params::default();
    let gain = |key: &str, v: Option<f64>, default: f64| -> Result<f64, InputError> {
        match v {
            None => Ok(default),
            Some(g) if g.is_finite() && g >= 0.0 => Ok(g),
            Some(g) => Err(ck.err(
                &["mean_shift", key],
                format!("`mean_shift.{key}` must be a finite number >= 0 (0 switches the term off), got {g}"),
            )),
        }
    };
    let velocity_gain = ck.positive(&["mean_shift", "velocity_gain"], ms.velocity_gain.unwrap_or(d.velocity_gain))?;
    if velocity_gain * cx.dt > 1.0 {
        return Err(ck.err(
            &["mean_shift", "velocity_gain"],
            format!(
                "`mean_shift.velocity_gain` × `run.dt` is {}: it must be at most 1, or each tick's step overshoots the velocity command",
                velocity_gain * cx.dt
            ),
        ));
    }
    Ok(Law::MeanShift(Params {
        enter_gain: gain("enter_gain", ms.enter_gain, d.enter_gain)?,
        fill_gain: gain("fill_gain", ms.fill_gain, d.fill_gain)?,
        explore_gain: gain("explore_gain", ms.explore_gain, d.explore_gain)?,
        avoid_gain: gain("avoid_gain", ms.avoid_gain, d.avoid_gain)?,
        consensus_gain: gain("consensus_gain", ms.consensus_gain, d.consensus_gain)?,
        velocity_gain,
        r_body: cx.r_body,
        max_speed: cx.max_speed,
    }))
}

/// `[assignment]` resolved: its policy, its gains, and a swarm the planner
/// can place (no more robots than any shape has black cells).
fn check_assignment(ck: &Checker, a: AssignmentSection, cx: &Context) -> Result<Law, InputError> {
    check_known_pose(ck, cx, &ASSIGNMENT)?;
    let d = assignment::Params::default();
    let detect_s = match a.detect_s {
        None => d.detect_s,
        Some(s) if s.is_finite() && s >= 0.0 => s,
        Some(s) => {
            return Err(ck.err(
                &["assignment", "detect_s"],
                format!(
                    "`assignment.detect_s` is how long the planner takes to notice a robot gone or joined, simulated seconds: a finite number >= 0, got {s}"
                ),
            ));
        }
    };
    let position_gain = ck.positive(&["assignment", "position_gain"], a.position_gain.unwrap_or(d.position_gain))?;
    let damping_gain = ck.positive(&["assignment", "damping_gain"], a.damping_gain.unwrap_or(d.damping_gain))?;
    if damping_gain * cx.dt > 1.0 {
        return Err(ck.err(
            &["assignment", "damping_gain"],
            format!(
                "`assignment.damping_gain` × `run.dt` is {}: it must be at most 1, or each tick's step overshoots",
                damping_gain * cx.dt
            ),
        ));
    }
    for (shape, file) in cx.shapes.iter().zip(cx.shape_files) {
        let most = shape.n_cell.min(assignment::MAX_PLANNED);
        if cx.robots > most {
            return Err(ck.err(
                &["run", "robots"],
                format!(
                    "the assignment planner gives each robot a black cell of its own, and {} holds {} (after `formation.cell_scale`; the planner takes at most {}): use at most {most} robots, or a larger `cell_scale`",
                    file.display(),
                    shape.n_cell,
                    assignment::MAX_PLANNED
                ),
            ));
        }
    }
    let reassign = match a.reassign {
        None | Some(ReassignKind::Never) => Reassign::Never,
        Some(ReassignKind::OnDetect) => Reassign::OnDetect,
    };
    Ok(Law::Assignment(assignment::Params { position_gain, damping_gain, max_speed: cx.max_speed, reassign, detect_s }))
}

/// A baseline does not negotiate: every robot must be told one shape pose,
/// and nothing of the identity-less law it does not read may be asked for.
fn check_known_pose(ck: &Checker, cx: &Context, b: &Baseline) -> Result<(), InputError> {
    for key in IDENTITY_LESS_ONLY.iter().filter(|k| !b.reads.contains(k)) {
        if !present(ck.src, &["formation", key]) {
            continue;
        }
        let why = if key.starts_with("explore") {
            format!("adds mean-shift exploration to the identity-less law; {}", b.explore)
        } else {
            format!(
                "belongs to the identity-less law, which `run.behaviour = \"{}\"` does not run (its gains are in [{}])",
                b.name, b.section
            )
        };
        return Err(ck.err(&["formation", key], format!("`formation.{key}` {why}")));
    }
    if cx.has_reference {
        return Err(ck.err(
            &["reference"],
            format!("a [reference] steers the identity-less law's negotiation; {}", b.reference),
        ));
    }
    if cx.init.interpretation == InitialInterpretation::Own {
        let at: &[&str] = if present(ck.src, &["init", "interpretation"]) {
            &["init", "interpretation"]
        } else {
            &["run", "behaviour"]
        };
        return Err(ck.err(
            at,
            format!(
                "the {} behaviour needs the shape's place known to every robot: set `[init] interpretation = \"common\"` (and `shape_at`, or the initial cluster's centroid); it does not negotiate it",
                b.name
            ),
        ));
    }
    if cx.init.heading == InitialHeading::Random {
        return Err(ck.err(
            &["init", "heading"],
            format!(
                "the {} behaviour needs one known heading for every robot: `init.heading` must be an angle, not \"random\"",
                b.name
            ),
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{Experiment, Overrides, parse};
    use std::path::Path;

    fn parse_str(src: &str) -> Result<Experiment, InputError> {
        parse(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/paper/x.toml"), src, &Overrides::default())
    }

    /// Lines: 4 the behaviour, 7 the shape, 10 the interpretation; 11 on free.
    const MS: &str = "[run]\nrobots = 32\nduration = 10.0\nbehaviour = \"mean-shift\"\n\n[formation]\nshape = \"../shapes/triangle.txt\"\n\n[init]\ninterpretation = \"common\"\n";

    #[test]
    fn the_default_is_identity_less_and_mean_shift_takes_the_authors_gains() {
        let il = parse_str(&MS.replace("behaviour = \"mean-shift\"\n", "")).unwrap();
        assert_eq!(il.formation.law, Law::IdentityLess);
        let named = parse_str(&MS.replace("mean-shift", "identity-less")).unwrap();
        assert_eq!(named.formation.law, Law::IdentityLess);
        assert_eq!(parse_str(MS).unwrap().formation.law, Law::MeanShift(Params::default()));
        // Given gains, and the body and speed limit from [robot].
        let e = parse_str(&format!(
            "{MS}\n[robot]\nr_body = 0.1\nmax_speed = 2.0\n[mean_shift]\nexplore_gain = 7\nfill_gain = 0.0\n"
        ))
        .unwrap();
        let want = Params { explore_gain: 7.0, fill_gain: 0.0, r_body: 0.1, max_speed: 2.0, ..Params::default() };
        assert_eq!(e.formation.law, Law::MeanShift(want));
        // Shared keys are fine: the shape's grid, r_avoid, shape switches.
        let shared = MS.replace(
            "triangle.txt\"\n",
            "triangle.txt\"\ncell_scale = 2\ngray_levels = 4\nr_avoid = 1.2\n[[formation.switch]]\nat = 5.0\nshape = \"../shapes/ring.txt\"\n",
        );
        assert!(matches!(parse_str(&shared).unwrap().formation.law, Law::MeanShift(_)));
    }

    #[test]
    fn bad_behaviours_are_located() {
        let at_shape = |extra: &str| MS.replace("triangle.txt\"\n", &format!("triangle.txt\"\n{extra}"));
        let cases = [
            (MS.replace("\"mean-shift\"", "\"mean_shift\""), (4, 13), "got \"mean_shift\"".to_string()),
            (MS.replace("\"mean-shift\"", "\"Mean-Shift\""), (4, 13), "\"identity-less\" (the paper's law".into()),
            (MS.replace("\"mean-shift\"", "1"), (4, 13), "invalid type".into()),
            (
                format!("{}[mean_shift]\nfill_gain = 1.0\n", MS.replace("mean-shift", "identity-less")),
                (11, 1),
                "needs `run.behaviour = \"mean-shift\"`".into(),
            ),
            (format!("{MS}[mean_shift]\nexplore = 1.0\n"), (12, 1), "unknown field `explore`".into()),
            (format!("{MS}[mean_shift]\nfill_gain = -1.0\n"), (12, 13), "finite number >= 0".into()),
            (format!("{MS}[mean_shift]\navoid_gain = nan\n"), (12, 14), "finite number >= 0".into()),
            (format!("{MS}[mean_shift]\nvelocity_gain = 0.0\n"), (12, 17), "positive".into()),
            (format!("{MS}[mean_shift]\nvelocity_gain = 150.0\n"), (12, 17), "at most 1".into()),
            (at_shape("explore = true\n"), (8, 11), "the mean-shift behaviour explores by itself".into()),
            (at_shape("explore_gain = 3.0\n"), (8, 16), "`mean_shift.explore_gain`".into()),
            (at_shape("kappa1 = 30.0\n"), (8, 10), "belongs to the identity-less law".into()),
            (at_shape("negotiation = \"stationary\"\n"), (8, 15), "belongs to the identity-less law".into()),
            (MS.replace("\"common\"", "\"own\""), (10, 18), "known to every robot".into()),
            (MS.replace("interpretation = \"common\"\n", ""), (4, 13), "known to every robot".into()),
            (format!("{MS}heading = \"random\"\n"), (11, 11), "not \"random\"".into()),
            (format!("{MS}[reference]\ninformed = 0.5\nkind = \"fixed\"\n"), (11, 1), "keeps the shape".into()),
        ];
        for (src, (line, column), what) in cases {
            let e = parse_str(&src).unwrap_err();
            assert_eq!((e.line, e.column), (Some(line), Some(column)), "{src}: {e}");
            assert!(e.message.contains(&what), "{src}: {e}");
        }
    }

    /// Lines as in [`MS`]: 2 the robots, 4 the behaviour, 7 the shape (132
    /// black cells), 10 the interpretation; 11 on free.
    const AS: &str = "[run]\nrobots = 32\nduration = 10.0\nbehaviour = \"assignment\"\n\n[formation]\nshape = \"../shapes/triangle.txt\"\n\n[init]\ninterpretation = \"common\"\n";

    #[test]
    fn assignment_takes_its_defaults_and_its_section() {
        let d = assignment::Params::default();
        assert_eq!(parse_str(AS).unwrap().formation.law, Law::Assignment(d));
        assert_eq!((d.position_gain, d.damping_gain, d.detect_s, d.reassign), (4.0, 4.0, 0.5, Reassign::Never));
        let e = parse_str(&format!(
            "{AS}[robot]\nmax_speed = 2.0\n[assignment]\nreassign = \"on-detect\"\ndetect_s = 0.0\nposition_gain = 9\ndamping_gain = 6\n"
        ))
        .unwrap();
        let want = assignment::Params {
            position_gain: 9.0,
            damping_gain: 6.0,
            max_speed: 2.0,
            reassign: Reassign::OnDetect,
            detect_s: 0.0,
        };
        assert_eq!(e.formation.law, Law::Assignment(want));
        // It avoids as the identity-less law: kappa3 and r_avoid are read.
        let shared = AS.replace("triangle.txt\"\n", "triangle.txt\"\nkappa3 = 40.0\nr_avoid = 1.2\n");
        assert!(matches!(parse_str(&shared).unwrap().formation.law, Law::Assignment(_)));
        // Exactly as many robots as black cells is fine.
        assert!(parse_str(&AS.replace("robots = 32", "robots = 132")).is_ok());
        assert!(
            parse_str(
                &AS.replace("robots = 32", "robots = 200")
                    .replace("triangle.txt\"\n", "triangle.txt\"\ncell_scale = 2\n")
            )
            .is_ok()
        );
    }

    #[test]
    fn bad_assignment_configs_are_located() {
        let il = AS.replace("assignment", "identity-less");
        let ms = AS.replace("assignment", "mean-shift");
        let at_shape = |extra: &str| AS.replace("triangle.txt\"\n", &format!("triangle.txt\"\n{extra}"));
        let cases = [
            (format!("{AS}[assignment]\nspeed = 1.0\n"), (12, 1), "unknown field `speed`"),
            (format!("{AS}[assignment]\nreassign = \"always\"\n"), (12, 12), "unknown variant `always`"),
            (
                format!("{il}[assignment]\nreassign = \"on-detect\"\n"),
                (12, 12),
                "needs `run.behaviour = \"assignment\"`",
            ),
            (format!("{ms}[assignment]\ndetect_s = 1.0\n"), (11, 1), "needs `run.behaviour = \"assignment\"`"),
            (format!("{AS}[assignment]\ndetect_s = -0.5\n"), (12, 12), "finite number >= 0"),
            (format!("{AS}[assignment]\ndetect_s = inf\n"), (12, 12), "finite number >= 0"),
            (format!("{AS}[assignment]\nposition_gain = -1.0\n"), (12, 17), "positive"),
            (format!("{AS}[assignment]\ndamping_gain = nan\n"), (12, 16), "positive"),
            (format!("{AS}[assignment]\ndamping_gain = 200.0\n"), (12, 16), "at most 1"),
            (AS.replace("robots = 32", "robots = 133"), (2, 10), "use at most 132 robots, or a larger `cell_scale`"),
            (at_shape("kappa1 = 30.0\n"), (8, 10), "which `run.behaviour = \"assignment\"` does not run"),
            (at_shape("explore = true\n"), (8, 11), "does not explore"),
            (format!("{AS}[reference]\ninformed = 0.5\nkind = \"fixed\"\n"), (11, 1), "remove the [reference]"),
            (AS.replace("\"common\"", "\"own\""), (10, 18), "the assignment behaviour needs the shape's place"),
            (format!("{AS}heading = \"random\"\n"), (11, 11), "not \"random\""),
            (AS.replace("\"assignment\"", "\"assign\""), (4, 13), "\"assignment\" (the identity-based baseline)"),
        ];
        for (src, (line, column), what) in cases {
            let e = parse_str(&src).unwrap_err();
            assert_eq!((e.line, e.column), (Some(line), Some(column)), "{src}: {e}");
            assert!(e.message.contains(what), "{src}: {e}");
        }
    }
}
