//! How a robot's acceleration command moves it: an ideal double integrator
//! (the command is the acceleration), or a quadrotor holding its altitude
//! (the command becomes a thrust and an attitude, as a Crazyflie is flown).
//!
//! The quadrotor: the command `u` (the law is planar, so `u_z = 0`) is
//! limited to the vehicle's tilt (`|u_xy| ≤ (u_z + g) tan(max_tilt)`) and
//! converted as the paper's Appendix B (CrazyChoir's interface) does, into a
//! thrust `T = n_zᵀ R (m u + m g n_z)` (`R` the robot's present attitude, so
//! a robot not yet tilted gets the thrust along its present axis) clamped to
//! `[0, max_thrust]`, and a roll, pitch and yaw whose thrust axis is
//! `u + g n_z`. The attitude follows that setpoint with a first-order lag of
//! time constant `attitude_tau`, each angle exactly discretised over the
//! tick. The horizontal acceleration is what the thrust along the present
//! attitude gives, `(T/m)·b_z`'s horizontal part, less linear drag
//! `drag·v`. The vertical is not integrated: the robot holds its altitude
//! (its altitude loop absorbs `T b_z,z − m g`, which is zero once the
//! attitude has reached its setpoint).
//!
//! Angles follow the Crazyflie's convention, which Appendix B's formulas are
//! written in: the body's thrust axis is `Rz(yaw) Ry(−pitch) Rx(roll) n_z`
//! (a positive pitch tilts the thrust towards −x).

use crate::Vec2;
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

/// Gravity, m/s².
pub const G: f64 = 9.81;

/// How every robot of a run moves.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
pub enum Dynamics {
    /// The command is the acceleration (the paper's simulations).
    #[default]
    DoubleIntegrator,
    /// A quadrotor holding its altitude (the paper's flight experiments).
    Quadrotor(Vehicle),
}

/// A quadrotor's physical parameters.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Vehicle {
    /// kg.
    pub mass: f64,
    /// The most thrust all four motors give together, N.
    pub max_thrust: f64,
    /// The largest angle the thrust axis may lean from vertical, rad, in (0, π/2).
    pub max_tilt: f64,
    /// Time constant of the attitude's first-order response to its setpoint, s.
    pub attitude_tau: f64,
    /// Linear drag: the deceleration per unit of speed, 1/s.
    pub drag: f64,
}

/// Roll, pitch and yaw, rad (the Crazyflie's convention, see the module).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Attitude {
    pub roll: f64,
    pub pitch: f64,
    pub yaw: f64,
}

impl Attitude {
    /// The body's thrust axis in the world frame.
    pub fn thrust_axis(&self) -> Vector3<f64> {
        let (sr, cr) = self.roll.sin_cos();
        let (sp, cp) = (-self.pitch).sin_cos();
        let (sy, cy) = self.yaw.sin_cos();
        Vector3::new(cy * sp * cr + sy * sr, sy * sp * cr - cy * sr, cp * cr)
    }

    /// The angle between the thrust axis and vertical, rad.
    pub fn tilt(&self) -> f64 {
        self.thrust_axis().z.clamp(-1.0, 1.0).acos()
    }
}

/// What the robot is told: a collective thrust and an attitude.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Setpoint {
    /// N.
    pub thrust: f64,
    pub attitude: Attitude,
}

/// Appendix B's conversion of the acceleration command `u` (m/s², z up) for
/// a robot of `mass` whose attitude is `current`, without any limit.
pub fn convert(u: Vector3<f64>, current: Attitude, mass: f64) -> Setpoint {
    let lift = u.z + G;
    let a = Vector3::new(u.x, u.y, lift);
    let norm = a.norm();
    let side = u.y.hypot(lift);
    let attitude = Attitude {
        roll: (-u.y * norm / (lift * side)).atan(),
        pitch: (-u.x * lift / (norm * side)).clamp(-1.0, 1.0).asin(),
        yaw: (-u.x * u.y / (side * side)).atan(),
    };
    Setpoint { thrust: current.thrust_axis().dot(&(mass * a)), attitude }
}

impl Vehicle {
    /// The Crazyflie 2.x (docs/flight.md gives each value's source).
    pub const CRAZYFLIE: Vehicle = Vehicle {
        mass: 0.034,
        max_thrust: 0.57,
        max_tilt: 20.0 * std::f64::consts::PI / 180.0,
        attitude_tau: 0.1,
        drag: 0.18,
    };

    /// The setpoint the robot is sent for the planar command `u`: the
    /// command limited to the tilt, converted, the thrust clamped.
    pub fn setpoint(&self, u: Vec2, current: Attitude) -> Setpoint {
        let most = G * self.max_tilt.tan();
        let n = u.norm();
        let u = if n > most { u * (most / n) } else { u };
        let mut sp = convert(Vector3::new(u.x, u.y, 0.0), current, self.mass);
        sp.thrust = sp.thrust.clamp(0.0, self.max_thrust);
        sp
    }

    /// The horizontal acceleration of a robot at `attitude` under `thrust`
    /// moving at `velocity`.
    pub fn acceleration(&self, thrust: f64, attitude: Attitude, velocity: Vec2) -> Vec2 {
        let axis = attitude.thrust_axis();
        Vec2::new(axis.x, axis.y) * (thrust / self.mass) - velocity * self.drag
    }

    /// The share of the way to its setpoint the attitude goes in `dt`.
    pub fn lag(&self, dt: f64) -> f64 {
        1.0 - (-dt / self.attitude_tau).exp()
    }
}

/// `from` moved the share `k` of the way to `to`, angle by angle.
pub fn follow(from: Attitude, to: Attitude, k: f64) -> Attitude {
    Attitude {
        roll: from.roll + (to.roll - from.roll) * k,
        pitch: from.pitch + (to.pitch - from.pitch) * k,
        yaw: from.yaw + (to.yaw - from.yaw) * k,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::FRAC_PI_4;

    const M: f64 = 0.034;

    fn close(a: f64, b: f64, what: &str) {
        assert!((a - b).abs() < 1e-12, "{what}: {a} != {b}");
    }

    fn level() -> Attitude {
        Attitude::default()
    }

    /// Appendix B by hand: hover, pure x, pure y and x and y together, each
    /// with the thrust taken along the attitude the robot has reached.
    #[test]
    fn the_conversion_matches_hand_computed_cases() {
        let hover = convert(Vector3::zeros(), level(), M);
        assert_eq!(hover.attitude, level());
        close(hover.thrust, M * G, "hover thrust is the weight");

        // u = (g, 0, 0): the axis leans 45° towards +x, which is pitch −45°.
        let x = convert(Vector3::new(G, 0.0, 0.0), level(), M);
        close(x.attitude.pitch, -FRAC_PI_4, "pure x pitch");
        close(x.attitude.roll, 0.0, "pure x roll");
        close(x.attitude.yaw, 0.0, "pure x yaw");
        close(convert(Vector3::new(G, 0.0, 0.0), x.attitude, M).thrust, M * G * 2f64.sqrt(), "pure x thrust");

        // u = (0, g, 0): roll −45°.
        let y = convert(Vector3::new(0.0, G, 0.0), level(), M);
        close(y.attitude.roll, -FRAC_PI_4, "pure y roll");
        close(y.attitude.pitch, 0.0, "pure y pitch");
        close(y.attitude.yaw, 0.0, "pure y yaw");
        close(convert(Vector3::new(0.0, G, 0.0), y.attitude, M).thrust, M * G * 2f64.sqrt(), "pure y thrust");

        // u = (g, g, 0): |a| = g√3, √(u_y² + g²) = g√2, so
        // yaw = atan(−1/2), pitch = asin(−1/√6), roll = atan(−√(3/2)).
        let xy = convert(Vector3::new(G, G, 0.0), level(), M);
        close(xy.attitude.yaw, (-0.5f64).atan(), "combined yaw");
        close(xy.attitude.pitch, (-1.0 / 6f64.sqrt()).asin(), "combined pitch");
        close(xy.attitude.roll, (-(1.5f64).sqrt()).atan(), "combined roll");
        close(convert(Vector3::new(G, G, 0.0), xy.attitude, M).thrust, M * G * 3f64.sqrt(), "combined thrust");
        // The attitude's thrust axis is the command's direction.
        let axis = xy.attitude.thrust_axis();
        let want = Vector3::new(1.0, 1.0, 1.0) / 3f64.sqrt();
        assert!((axis - want).norm() < 1e-12, "{axis:?}");
        // Not yet tilted, the robot gets the thrust along its present axis.
        close(xy.thrust, M * G, "thrust along the level axis");
    }

    /// Once the attitude has settled, the acceleration is the command.
    #[test]
    fn a_settled_quadrotor_accelerates_as_commanded() {
        let v = Vehicle { drag: 0.0, ..Vehicle::CRAZYFLIE };
        let u = Vec2::new(1.2, -0.7);
        let mut att = level();
        for _ in 0..2000 {
            att = follow(att, v.setpoint(u, att).attitude, v.lag(0.01));
        }
        let a = v.acceleration(v.setpoint(u, att).thrust, att, Vec2::zeros());
        assert!((a - u).norm() < 1e-9, "{a:?}");
    }

    /// The largest command a robot may send (1e4 m/s² each way) leans the
    /// robot no further than its limit, at any tick on the way, and its
    /// thrust stays within the motors'.
    #[test]
    fn the_tilt_limit_holds_under_the_largest_command() {
        for max_tilt_deg in [5.0, 20.0, 45.0, 80.0] {
            let v = Vehicle { max_tilt: f64::to_radians(max_tilt_deg), ..Vehicle::CRAZYFLIE };
            for u in [Vec2::new(1e4, 0.0), Vec2::new(0.0, -1e4), Vec2::new(1e4, 1e4), Vec2::new(-7e3, 1e4)] {
                let mut att = level();
                let mut most: f64 = 0.0;
                for _ in 0..500 {
                    let sp = v.setpoint(u, att);
                    assert!(sp.attitude.tilt() <= v.max_tilt + 1e-12, "setpoint tilt {}", sp.attitude.tilt());
                    assert!((0.0..=v.max_thrust).contains(&sp.thrust), "thrust {}", sp.thrust);
                    att = follow(att, sp.attitude, v.lag(0.01));
                    most = most.max(att.tilt());
                }
                assert!(most <= v.max_tilt + 1e-12, "{max_tilt_deg}° {u:?}: leaned {}°", most.to_degrees());
                assert!(most > v.max_tilt - 1e-6, "{max_tilt_deg}° {u:?}: the limit is reached");
            }
        }
    }

    /// A limit of 20° caps the horizontal acceleration at g tan 20°.
    #[test]
    fn the_tilt_limit_caps_the_acceleration() {
        let v = Vehicle { drag: 0.0, ..Vehicle::CRAZYFLIE };
        let mut att = level();
        for _ in 0..2000 {
            att = follow(att, v.setpoint(Vec2::new(0.0, 50.0), att).attitude, v.lag(0.01));
        }
        let a = v.acceleration(v.setpoint(Vec2::new(0.0, 50.0), att).thrust, att, Vec2::zeros());
        close(a.norm(), G * v.max_tilt.tan(), "capped");
        assert!(a.y > 0.0 && a.x.abs() < 1e-12, "{a:?}");
    }

    #[test]
    fn drag_slows_a_level_robot() {
        let v = Vehicle::CRAZYFLIE;
        let a = v.acceleration(v.mass * G, level(), Vec2::new(2.0, 0.0));
        close(a.x, -2.0 * v.drag, "drag");
    }
}
