//! `[run] behaviour` and the `[mean_shift]` section: which law the robots run,
//! checked against what the rest of the config asks of it.

use super::init::Init;
use super::{Checker, InitialHeading, InitialInterpretation};
use crate::error::{InputError, present};
use serde::Deserialize;
use swarm_formation::Law;
use swarm_formation::mean_shift::Params;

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

/// Keys of `[formation]` only the identity-less law reads: given with the
/// mean-shift behaviour they would silently do nothing, so they are errors.
const IDENTITY_LESS_ONLY: [&str; 11] =
    ["c1", "mu1", "c3", "mu2", "kappa1", "kappa2", "kappa3", "kappa4", "negotiation", "explore", "explore_gain"];

/// What the law check needs from the rest of the config, already checked.
pub(super) struct Context<'a> {
    pub(super) init: &'a Init,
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
    cx: &Context,
) -> Result<Law, InputError> {
    let Some(ms) = (match behaviour {
        Some("mean-shift") => Some(section.cloned().unwrap_or_default()),
        None | Some("identity-less") => None,
        Some(other) => {
            return Err(ck.err(
                &["run", "behaviour"],
                format!(
                    "`run.behaviour` is \"identity-less\" (the paper's law, the default) or \"mean-shift\" (the baseline of Sun et al. 2023), got {other:?}"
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
    check_mean_shift_context(ck, cx)?;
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

/// The mean-shift baseline does not negotiate: every robot must be told one
/// shape pose, and nothing of the identity-less law may be asked for.
fn check_mean_shift_context(ck: &Checker, cx: &Context) -> Result<(), InputError> {
    for key in IDENTITY_LESS_ONLY {
        if !present(ck.src, &["formation", key]) {
            continue;
        }
        let why = if key.starts_with("explore") {
            "adds mean-shift exploration to the identity-less law; the mean-shift behaviour explores by itself (its gain is `mean_shift.explore_gain`)"
        } else {
            "belongs to the identity-less law, which `run.behaviour = \"mean-shift\"` does not run (its gains are in [mean_shift])"
        };
        return Err(ck.err(&["formation", key], format!("`formation.{key}` {why}")));
    }
    if cx.has_reference {
        return Err(ck.err(
            &["reference"],
            "a [reference] steers the identity-less law's negotiation; the mean-shift behaviour keeps the shape where every robot is told it is (`init.shape_at`)",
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
            "the mean-shift behaviour needs the shape's place known to every robot: set `[init] interpretation = \"common\"` (and `shape_at`, or the initial cluster's centroid); it does not negotiate it",
        ));
    }
    if cx.init.heading == InitialHeading::Random {
        return Err(ck.err(
            &["init", "heading"],
            "the mean-shift behaviour needs one known heading for every robot: `init.heading` must be an angle, not \"random\"",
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
        assert_eq!(il.law, Law::IdentityLess);
        let named = parse_str(&MS.replace("mean-shift", "identity-less")).unwrap();
        assert_eq!(named.law, Law::IdentityLess);
        assert_eq!(parse_str(MS).unwrap().law, Law::MeanShift(Params::default()));
        // Given gains, and the body and speed limit from [robot].
        let e = parse_str(&format!(
            "{MS}\n[robot]\nr_body = 0.1\nmax_speed = 2.0\n[mean_shift]\nexplore_gain = 7\nfill_gain = 0.0\n"
        ))
        .unwrap();
        let want = Params { explore_gain: 7.0, fill_gain: 0.0, r_body: 0.1, max_speed: 2.0, ..Params::default() };
        assert_eq!(e.law, Law::MeanShift(want));
        // Shared keys are fine: the shape's grid, r_avoid, shape switches.
        let shared = MS.replace(
            "triangle.txt\"\n",
            "triangle.txt\"\ncell_scale = 2\ngray_levels = 4\nr_avoid = 1.2\n[[formation.switch]]\nat = 5.0\nshape = \"../shapes/ring.txt\"\n",
        );
        assert!(matches!(parse_str(&shared).unwrap().law, Law::MeanShift(_)));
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
}
