//! `[world]`, `[vehicle]`, `[sensing]` and `[radio]`: how robots move under
//! their commands, how they see the world, and how their commands reach them.

use super::Checker;
use super::sections::WorldSettings;
use crate::error::InputError;
use serde::Deserialize;
use swarm_core::dynamics::G;
use swarm_core::sensing::{MotionCapture, RadioLink};
use swarm_core::{Dynamics, Vehicle};

/// `[world]`.
#[derive(Deserialize, Debug, Clone, Default)]
#[serde(deny_unknown_fields)]
pub(super) struct WorldSection {
    /// "double-integrator" (default) or "quadrotor".
    dynamics: Option<String>,
}

/// `[vehicle]`: a quadrotor's parameters, each defaulting to the Crazyflie's.
#[derive(Deserialize, Debug, Clone, Default)]
#[serde(deny_unknown_fields)]
pub(super) struct VehicleSection {
    /// kg.
    mass: Option<f64>,
    /// N.
    max_thrust: Option<f64>,
    /// Degrees from vertical.
    max_tilt: Option<f64>,
    /// s.
    attitude_time_constant: Option<f64>,
    /// 1/s.
    drag: Option<f64>,
}

/// `[sensing]`: the motion-capture system.
#[derive(Deserialize, Debug, Clone, Default)]
#[serde(deny_unknown_fields)]
pub(super) struct SensingSection {
    /// m, standard deviation per coordinate.
    position_noise: Option<f64>,
    /// m/s, standard deviation per component.
    velocity_noise: Option<f64>,
    /// Fixes per second (default: one a tick).
    rate: Option<f64>,
    /// s.
    latency: Option<f64>,
}

/// `[radio]`: the link that carries each robot's setpoint.
#[derive(Deserialize, Debug, Clone, Default)]
#[serde(deny_unknown_fields)]
pub(super) struct RadioSection {
    /// s.
    latency: Option<f64>,
    /// Probability a setpoint is lost, in [0, 1).
    loss: Option<f64>,
}

/// The longest motion-capture or radio latency, s: every robot keeps that
/// long a history.
pub const MAX_LATENCY_S: f64 = 1.0;

/// The sections of the config this module reads.
pub(super) struct Sections<'a> {
    pub(super) world: Option<&'a WorldSection>,
    pub(super) vehicle: Option<&'a VehicleSection>,
    pub(super) sensing: Option<&'a SensingSection>,
    pub(super) radio: Option<&'a RadioSection>,
}

pub(super) fn check_world(ck: &Checker, s: &Sections, dt: f64) -> Result<WorldSettings, InputError> {
    let dynamics = match s.world.and_then(|w| w.dynamics.as_deref()) {
        None | Some("double-integrator") => {
            if s.vehicle.is_some() {
                return Err(ck.err(
                    &["vehicle"],
                    "`[vehicle]` sets a quadrotor's parameters: it needs `[world] dynamics = \"quadrotor\"` (the double integrator has none)",
                ));
            }
            Dynamics::DoubleIntegrator
        }
        Some("quadrotor") => Dynamics::Quadrotor(check_vehicle(ck, s.vehicle.cloned().unwrap_or_default())?),
        Some(other) => {
            return Err(ck.err(
                &["world", "dynamics"],
                format!(
                    "`world.dynamics` is \"double-integrator\" (the command is the acceleration, the default) or \"quadrotor\" (a Crazyflie-like robot holding its altitude), got {other:?}"
                ),
            ));
        }
    };
    let sensing = s.sensing.map(|m| check_sensing(ck, m, dt)).transpose()?;
    let radio = s.radio.map(|r| check_radio(ck, r, dt)).transpose()?;
    Ok(WorldSettings { dynamics, sensing, radio })
}

fn check_vehicle(ck: &Checker, v: VehicleSection) -> Result<Vehicle, InputError> {
    let d = Vehicle::CRAZYFLIE;
    let mass = ck.positive(&["vehicle", "mass"], v.mass.unwrap_or(d.mass))?;
    let max_thrust = ck.positive(&["vehicle", "max_thrust"], v.max_thrust.unwrap_or(d.max_thrust))?;
    if max_thrust <= mass * G {
        return Err(ck.err(
            &["vehicle", "max_thrust"],
            format!(
                "`vehicle.max_thrust` ({max_thrust} N) must exceed the vehicle's weight, {:.4} N (mass {mass} kg × g): it could not hover",
                mass * G
            ),
        ));
    }
    let tilt = v.max_tilt.unwrap_or(d.max_tilt.to_degrees());
    if !(tilt > 0.0 && tilt < 90.0) {
        return Err(ck.err(
            &["vehicle", "max_tilt"],
            format!("`vehicle.max_tilt` is an angle from vertical in degrees, in (0, 90), got {tilt}"),
        ));
    }
    let attitude_tau =
        ck.positive(&["vehicle", "attitude_time_constant"], v.attitude_time_constant.unwrap_or(d.attitude_tau))?;
    let drag = v.drag.unwrap_or(d.drag);
    if !(drag.is_finite() && drag >= 0.0) {
        return Err(
            ck.err(&["vehicle", "drag"], format!("`vehicle.drag` must be a finite number >= 0 (1/s), got {drag}"))
        );
    }
    Ok(Vehicle { mass, max_thrust, max_tilt: tilt.to_radians(), attitude_tau, drag })
}

/// A standard deviation: finite, at least 0, no longer than the arena.
fn spread(ck: &Checker, path: &[&str], v: Option<f64>, unit: &str) -> Result<f64, InputError> {
    let v = v.unwrap_or(0.0);
    if !(v.is_finite() && v >= 0.0) {
        return Err(ck.err(
            path,
            format!("`{}` is a standard deviation in {unit}: a finite number >= 0, got {v}", path.join(".")),
        ));
    }
    if v > 0.0 {
        crate::bounds::length(v).map_err(|e| ck.bound(path, e))?;
    }
    Ok(v)
}

/// A latency in seconds, as whole ticks.
fn latency(ck: &Checker, path: &[&str], v: Option<f64>, dt: f64) -> Result<usize, InputError> {
    let v = v.unwrap_or(0.0);
    if !(v.is_finite() && (0.0..=MAX_LATENCY_S).contains(&v)) {
        return Err(
            ck.err(path, format!("`{}` is a latency in seconds, from 0 to {MAX_LATENCY_S}, got {v}", path.join(".")))
        );
    }
    Ok((v / dt).round() as usize)
}

fn check_sensing(ck: &Checker, m: &SensingSection, dt: f64) -> Result<MotionCapture, InputError> {
    let position_noise = spread(ck, &["sensing", "position_noise"], m.position_noise, "m")?;
    let velocity_noise = spread(ck, &["sensing", "velocity_noise"], m.velocity_noise, "m/s")?;
    let period = match m.rate {
        None => 1,
        Some(r) => {
            let r = ck.positive(&["sensing", "rate"], r)?;
            // At most one fix a tick; at least one a run.
            (1.0 / (r * dt)).round().clamp(1.0, super::MAX_TICKS as f64) as u64
        }
    };
    let latency = latency(ck, &["sensing", "latency"], m.latency, dt)?;
    Ok(MotionCapture { position_noise, velocity_noise, period, latency })
}

fn check_radio(ck: &Checker, r: &RadioSection, dt: f64) -> Result<RadioLink, InputError> {
    let latency = latency(ck, &["radio", "latency"], r.latency, dt)?;
    let loss = r.loss.unwrap_or(0.0);
    if !(0.0..1.0).contains(&loss) {
        return Err(ck.err(
            &["radio", "loss"],
            format!("`radio.loss` is the probability a setpoint is lost, in [0, 1), got {loss}"),
        ));
    }
    Ok(RadioLink { latency, loss })
}
