//! The `[init]` section: the initial cluster, and where the robots'
//! interpretations of the shape (heading and position) start.

use super::Checker;
use crate::error::InputError;
use serde::Deserialize;

#[derive(Deserialize, Debug, Clone, Default)]
#[serde(deny_unknown_fields)]
pub(super) struct InitSection {
    pitch: Option<f64>,
    jitter: Option<f64>,
    #[serde(default)]
    pub(super) centre: [f64; 2],
    /// Initial heading interpretations: one angle for all, rad (default 0, as
    /// in the paper's flights), or `"random"` (uniform, shifted to zero mean).
    heading: Option<HeadingInit>,
    /// Where the position interpretations start: `"own"` (each robot's own
    /// position, the default) or `"common"` (every robot the same).
    interpretation: Option<String>,
    /// The common start `[x, y]` (default: the initial cluster's centroid).
    shape_at: Option<toml::Value>,
}

#[derive(Deserialize, Debug, Clone)]
#[serde(untagged)]
enum HeadingInit {
    Angle(f64),
    Word(String),
}

/// Where the robots' interpretations of the shape's position start.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, Deserialize)]
pub enum InitialInterpretation {
    /// Each robot at its own position (the paper's general case).
    Own,
    /// Every robot at the same position: this one, or (`None`) the initial
    /// cluster's centroid, which `start::start` computes.
    Common(Option<[f64; 2]>),
}

/// How the robots' heading interpretations start.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, Deserialize)]
pub enum InitialHeading {
    /// Uniform in [0, 2π), shifted so the mean is zero.
    Random,
    Fixed(f64),
}

/// The `[init]` section, checked.
pub(super) struct Init {
    pub(super) pitch: f64,
    pub(super) jitter: f64,
    pub(super) heading: InitialHeading,
    pub(super) interpretation: InitialInterpretation,
}

/// The `[init]` section: the initial cluster's pitch and jitter, and how
/// the interpretations (heading, and position) start.
pub(super) fn check_init(ck: &Checker, init: &InitSection, r_sense: f64) -> Result<Init, InputError> {
    let pitch = match init.pitch {
        Some(p) => ck.length(&["init", "pitch"], p)?,
        None => r_sense / (1.5 * 2f64.sqrt()),
    };
    let heading = match &init.heading {
        None => InitialHeading::Fixed(0.0),
        Some(HeadingInit::Angle(a)) if a.is_finite() => InitialHeading::Fixed(*a),
        Some(HeadingInit::Word(w)) if w == "random" => InitialHeading::Random,
        Some(_) => {
            return Err(ck.err(&["init", "heading"], "`init.heading` is \"random\" or an angle in radians"));
        }
    };
    let jitter = init.jitter.unwrap_or(0.18);
    if !(0.0..0.5).contains(&jitter) {
        return Err(ck.err(&["init", "jitter"], "`init.jitter` is a share of the pitch, in [0, 0.5)"));
    }
    if init.centre.iter().any(|x| !x.is_finite()) {
        return Err(ck.err(&["init", "centre"], "`init.centre` must hold finite numbers (no nan or inf)"));
    }
    ck.position(&["init", "centre"], &init.centre)?;
    Ok(Init { pitch, jitter, heading, interpretation: check_interpretation(ck, init)? })
}

/// `init.interpretation` and `init.shape_at`.
fn check_interpretation(ck: &Checker, init: &InitSection) -> Result<InitialInterpretation, InputError> {
    let shape_at = match &init.shape_at {
        None => None,
        Some(v) => {
            let xy: Option<Vec<f64>> = v
                .as_array()
                .filter(|a| a.len() == 2)
                .and_then(|a| a.iter().map(|x| x.as_float().or_else(|| x.as_integer().map(|i| i as f64))).collect());
            match xy {
                Some(xy) if xy.iter().all(|x| x.is_finite()) => {
                    ck.position(&["init", "shape_at"], &xy)?;
                    Some([xy[0], xy[1]])
                }
                _ => {
                    return Err(ck.err(
                        &["init", "shape_at"],
                        format!("`init.shape_at` is a position [x, y] of two finite numbers, got {v}"),
                    ));
                }
            }
        }
    };
    match (init.interpretation.as_deref(), shape_at) {
        (None | Some("own"), None) => Ok(InitialInterpretation::Own),
        (Some("common"), at) => Ok(InitialInterpretation::Common(at)),
        (None | Some("own"), Some(_)) => Err(ck.err(
            &["init", "shape_at"],
            "`init.shape_at` is the common start: it needs `init.interpretation = \"common\"` (with \"own\", the default, each robot starts from its own position)",
        )),
        (Some(w), _) => Err(ck.err(
            &["init", "interpretation"],
            format!("`init.interpretation` is \"own\" (each robot's own position) or \"common\" (every robot the same), got {w:?}"),
        )),
    }
}
