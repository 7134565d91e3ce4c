//! How far and how fast what a person gives may place and move robots: one
//! bound for every coordinate and length, one for every speed, checked
//! wherever they enter (a config's `[init]`, `[robot]`, `[formation]` and
//! `[reference]`, a scenario's events, the live page's actions, which are
//! scenario events).
//!
//! Both are far beyond any real arena or robot; they exist so that every
//! number the run derives from them (positions after a day of flight,
//! squared distances, a figure's axis) stays many orders of magnitude away
//! from overflow. A run moves its robots on from there at most
//! `robot.max_speed` (itself bounded) for at most 10⁸ ticks (the config's
//! `MAX_TICKS`) of at most 10 s: within 10¹³ m, finite. This module names
//! no other: the config and the scenario both depend on it.

/// Largest |x| or |y| of a position, and largest length (a pitch, a body,
/// a sensing range, a noise's standard deviation), m: 1000 km.
pub const MAX_COORDINATE_M: f64 = 1e6;

/// Largest speed (`robot.max_speed`, a reference's velocity, drift or
/// peak speed), m/s: about Mach 3.
pub const MAX_SPEED_MPS: f64 = 1e3;

/// Why a number is out of bounds (the caller names the key it came from).
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum OutOfBounds {
    #[error("{} is not a finite number", number(*.0))]
    NotFinite(f64),
    #[error(
        "{} m is beyond the arena: every coordinate is within ±{MAX_COORDINATE_M:e} m of the origin (move it nearer)",
        number(*.0)
    )]
    Far(f64),
    #[error("{} m is longer than any arena: lengths are at most {MAX_COORDINATE_M:e} m", number(*.0))]
    Long(f64),
    #[error("{} m/s is faster than any robot: speeds are at most {MAX_SPEED_MPS:e} m/s", number(*.0))]
    Fast(f64),
}

/// `x` as a person reads it: 1e308 rather than its 309 digits.
fn number(x: f64) -> String {
    if x.is_finite() && x != 0.0 && !(1e-3..1e9).contains(&x.abs()) { format!("{x:e}") } else { format!("{x}") }
}

/// Each of `xs` a finite coordinate within ±[`MAX_COORDINATE_M`].
pub fn coordinates(xs: &[f64]) -> Result<(), OutOfBounds> {
    for &x in xs {
        if !x.is_finite() {
            return Err(OutOfBounds::NotFinite(x));
        }
        if x.abs() > MAX_COORDINATE_M {
            return Err(OutOfBounds::Far(x));
        }
    }
    Ok(())
}

/// A finite length (of either sign; the caller checks its own sign) of at
/// most [`MAX_COORDINATE_M`].
pub fn length(x: f64) -> Result<f64, OutOfBounds> {
    match x {
        x if !x.is_finite() => Err(OutOfBounds::NotFinite(x)),
        x if x.abs() > MAX_COORDINATE_M => Err(OutOfBounds::Long(x)),
        x => Ok(x),
    }
}

/// A speed of at most [`MAX_SPEED_MPS`] (a velocity: its norm). An
/// infinite one is too fast: one derived from finite numbers (a distance
/// over a tiny time) may be.
pub fn speed(v: f64) -> Result<f64, OutOfBounds> {
    match v {
        v if v.is_nan() => Err(OutOfBounds::NotFinite(v)),
        v if v.abs() > MAX_SPEED_MPS => Err(OutOfBounds::Fast(v)),
        v => Ok(v),
    }
}

/// A velocity `[vx, vy]` whose speed is within [`MAX_SPEED_MPS`].
pub fn velocity(v: [f64; 2]) -> Result<(), OutOfBounds> {
    if let Some(&x) = v.iter().find(|x| !x.is_finite()) {
        return Err(OutOfBounds::NotFinite(x));
    }
    // Components past 1e154 make an infinite norm: name the larger instead.
    let s = v[0].hypot(v[1]);
    match s {
        s if s > MAX_SPEED_MPS => Err(OutOfBounds::Fast(if s.is_finite() { s } else { v[0].abs().max(v[1].abs()) })),
        _ => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_bounds_hold_at_their_edge_and_refuse_past_it() {
        assert_eq!(coordinates(&[MAX_COORDINATE_M, -MAX_COORDINATE_M, 0.0]), Ok(()));
        assert_eq!(coordinates(&[0.0, 1e308]), Err(OutOfBounds::Far(1e308)));
        assert_eq!(coordinates(&[-1.000001e6]), Err(OutOfBounds::Far(-1.000001e6)));
        assert!(matches!(coordinates(&[f64::NAN]), Err(OutOfBounds::NotFinite(_))));
        assert_eq!(length(2.5), Ok(2.5));
        assert_eq!(length(1e7), Err(OutOfBounds::Long(1e7)));
        assert_eq!(speed(MAX_SPEED_MPS), Ok(MAX_SPEED_MPS));
        assert_eq!(velocity([800.0, 800.0]), Err(OutOfBounds::Fast(800f64.hypot(800.0))));
        assert_eq!(velocity([f64::INFINITY, 0.0]), Err(OutOfBounds::NotFinite(f64::INFINITY)));
        let words = OutOfBounds::Far(1e308).to_string();
        assert!(words.contains("1e308 m is beyond the arena") && words.contains("±1e6 m"), "{words}");
    }
}
