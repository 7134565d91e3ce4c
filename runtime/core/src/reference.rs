//! Reference trajectories the user gives the informed robots.

use crate::Vec2;
use crate::message::Reference;

/// Where the formation should be, as a function of time. The heading is
/// `heading + turn_rate · t` for every kind.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum Trajectory {
    /// A fixed point.
    Fixed { position: [f64; 2] },
    /// Constant velocity from `start`.
    Linear { start: [f64; 2], velocity: [f64; 2] },
    /// `centre + drift·t + amplitude ⊙ sin(2π t / period + phase)`.
    Sinusoidal { centre: [f64; 2], drift: [f64; 2], amplitude: [f64; 2], period: f64, phase: f64 },
    /// Piecewise linear through `(time, position)` points, sorted by time;
    /// holds the first point before it and the last after it.
    Waypoints { points: Vec<(f64, [f64; 2])> },
}

/// A trajectory with its heading profile.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ReferencePath {
    pub trajectory: Trajectory,
    pub heading: f64,
    pub turn_rate: f64,
}

impl ReferencePath {
    pub fn sample(&self, t: f64) -> Reference {
        let (position, velocity, accel) = self.trajectory.sample(t);
        Reference {
            position: position.into(),
            velocity: velocity.into(),
            accel: accel.into(),
            heading: self.heading + self.turn_rate * t,
            turn_rate: self.turn_rate,
            turn_accel: 0.0,
        }
    }
}

impl Trajectory {
    /// Position, velocity and acceleration at `t`.
    pub fn sample(&self, t: f64) -> (Vec2, Vec2, Vec2) {
        let zero = Vec2::zeros();
        match self {
            Trajectory::Fixed { position } => (Vec2::from(*position), zero, zero),
            Trajectory::Linear { start, velocity } => {
                let v = Vec2::from(*velocity);
                (Vec2::from(*start) + v * t, v, zero)
            }
            Trajectory::Sinusoidal { centre, drift, amplitude, period, phase } => {
                let w = std::f64::consts::TAU / period;
                let (s, c) = (w * t + phase).sin_cos();
                let (drift, amplitude) = (Vec2::from(*drift), Vec2::from(*amplitude));
                let p = Vec2::from(*centre) + drift * t + amplitude * s;
                let v = drift + amplitude * w * c;
                let a = -amplitude * w * w * s;
                (p, v, a)
            }
            Trajectory::Waypoints { points } => {
                let Some(first) = points.first() else {
                    return (zero, zero, zero);
                };
                if t <= first.0 {
                    return (Vec2::from(first.1), zero, zero);
                }
                for w in points.windows(2) {
                    let ((t0, p0), (t1, p1)) = (w[0], w[1]);
                    if t < t1 {
                        let (span, p0, step) = (t1 - t0, Vec2::from(p0), Vec2::from(p1) - Vec2::from(p0));
                        let f = (t - t0) / span;
                        return (p0 + step * f, step / span, zero);
                    }
                }
                (Vec2::from(points[points.len() - 1].1), zero, zero)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sinusoid_derivatives_match_finite_differences() {
        let tr = Trajectory::Sinusoidal {
            centre: [1.0, 2.0],
            drift: [0.3, 0.0],
            amplitude: [0.0, 3.0],
            period: 20.0,
            phase: 0.2,
        };
        let h = 1e-5;
        for &t in &[0.0, 3.3, 17.0] {
            let (p0, v0, a0) = tr.sample(t);
            let (p1, v1, _) = tr.sample(t + h);
            for k in 0..2 {
                assert!(((p1[k] - p0[k]) / h - v0[k]).abs() < 1e-3);
                assert!(((v1[k] - v0[k]) / h - a0[k]).abs() < 1e-3);
            }
        }
    }

    #[test]
    fn waypoints_interpolate_and_hold() {
        let tr = Trajectory::Waypoints { points: vec![(0.0, [0.0, 0.0]), (10.0, [10.0, 0.0]), (20.0, [10.0, 5.0])] };
        assert_eq!(tr.sample(-1.0).0, Vec2::new(0.0, 0.0));
        assert_eq!(tr.sample(5.0), (Vec2::new(5.0, 0.0), Vec2::new(1.0, 0.0), Vec2::zeros()));
        assert_eq!(tr.sample(15.0).0, Vec2::new(10.0, 2.5));
        assert_eq!(tr.sample(30.0).0, Vec2::new(10.0, 5.0));
    }
}
