//! Reference trajectories the user gives the informed robots.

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
            position,
            velocity,
            accel,
            heading: self.heading + self.turn_rate * t,
            turn_rate: self.turn_rate,
            turn_accel: 0.0,
        }
    }
}

impl Trajectory {
    /// Position, velocity and acceleration at `t`.
    pub fn sample(&self, t: f64) -> ([f64; 2], [f64; 2], [f64; 2]) {
        match self {
            Trajectory::Fixed { position } => (*position, [0.0; 2], [0.0; 2]),
            Trajectory::Linear { start, velocity } => {
                ([start[0] + velocity[0] * t, start[1] + velocity[1] * t], *velocity, [0.0; 2])
            }
            Trajectory::Sinusoidal { centre, drift, amplitude, period, phase } => {
                let w = std::f64::consts::TAU / period;
                let (s, c) = (w * t + phase).sin_cos();
                let mut p = [0.0; 2];
                let mut v = [0.0; 2];
                let mut a = [0.0; 2];
                for k in 0..2 {
                    p[k] = centre[k] + drift[k] * t + amplitude[k] * s;
                    v[k] = drift[k] + amplitude[k] * w * c;
                    a[k] = -amplitude[k] * w * w * s;
                }
                (p, v, a)
            }
            Trajectory::Waypoints { points } => {
                let Some(first) = points.first() else {
                    return ([0.0; 2], [0.0; 2], [0.0; 2]);
                };
                if t <= first.0 {
                    return (first.1, [0.0; 2], [0.0; 2]);
                }
                for w in points.windows(2) {
                    let ((t0, p0), (t1, p1)) = (w[0], w[1]);
                    if t < t1 {
                        let span = t1 - t0;
                        let f = (t - t0) / span;
                        let v = [(p1[0] - p0[0]) / span, (p1[1] - p0[1]) / span];
                        return ([p0[0] + f * (p1[0] - p0[0]), p0[1] + f * (p1[1] - p0[1])], v, [0.0; 2]);
                    }
                }
                (points[points.len() - 1].1, [0.0; 2], [0.0; 2])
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
        assert_eq!(tr.sample(-1.0).0, [0.0, 0.0]);
        assert_eq!(tr.sample(5.0), ([5.0, 0.0], [1.0, 0.0], [0.0, 0.0]));
        assert_eq!(tr.sample(15.0).0, [10.0, 2.5]);
        assert_eq!(tr.sample(30.0).0, [10.0, 5.0]);
    }
}
