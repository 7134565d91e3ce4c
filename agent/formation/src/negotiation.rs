//! Negotiation of the shape's position and orientation (eqs. 2–5).
//!
//! Each robot holds an interpretation (p_c, v_c, φ_c, ω_c) of where the shape's
//! centre cell is and how it moves, and corrects it from its neighbours' last
//! broadcasts. Second-order consensus, integrated by semi-implicit Euler.

use swarm_core::Vec2;

pub use swarm_shape::interpretation::Interpretation;
pub use swarm_shape::params::{Gains, Protocol};

/// The reference as an informed robot knows it, in interpretation form.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RefState {
    pub p: Vec2,
    pub v: Vec2,
    pub dv: Vec2,
    pub phi: f64,
    pub w: f64,
    pub dw: f64,
}

/// One negotiation step of robot `me` given its neighbours' last broadcasts.
///
/// Decisions where the paper is unclear: eq. (3) uses `− Σ`
/// like eq. (2); informed robots count the reference as one more neighbour
/// (γ + 1, as in the proof of Theorem 2), which also puts v̇_ref inside the
/// 1/γ average; angles are not wrapped.
pub fn step(
    me: &Interpretation,
    neighbours: &[Interpretation],
    reference: Option<&RefState>,
    protocol: Protocol,
    g: &Gains,
    dt: f64,
) -> Interpretation {
    let gamma = neighbours.len() as f64 + reference.is_some() as u8 as f64;
    let (mut sp, mut sv, mut sdv) = (Vec2::zeros(), Vec2::zeros(), Vec2::zeros());
    let (mut sphi, mut sw, mut sdw) = (0.0, 0.0, 0.0);
    for j in neighbours {
        sp += me.p - j.p;
        sv += me.v - j.v;
        sdv += j.dv;
        sphi += me.phi - j.phi;
        sw += me.w - j.w;
        sdw += j.dw;
    }
    if let Some(r) = reference {
        sp += me.p - r.p;
        sv += me.v - r.v;
        sdv += r.dv;
        sphi += me.phi - r.phi;
        sw += me.w - r.w;
        sdw += r.dw;
    }
    let mut dv = Vec2::zeros();
    let mut dw = 0.0;
    if gamma > 0.0 {
        let c2 = g.mu1 + g.c1 / (g.mu1 * gamma);
        let c4 = g.mu2 + g.c3 / (g.mu2 * gamma);
        dv = -(g.c1 * sp + c2 * sv);
        dw = -(g.c3 * sphi + c4 * sw);
    }
    match protocol {
        Protocol::Stationary => {
            dv -= me.v;
            dw -= me.w;
        }
        Protocol::TimeVarying if gamma > 0.0 => {
            dv += sdv / gamma;
            dw += sdw / gamma;
        }
        Protocol::TimeVarying => {}
    }
    let mut next = Interpretation { dv, dw, ..*me };
    next.v += dv * dt;
    next.p += next.v * dt;
    next.w += dw * dt;
    next.phi += next.w * dt;
    next
}

#[cfg(test)]
mod tests {
    use super::*;

    const GAINS: Gains = Gains { c1: 1.5, mu1: 3.0, c3: 0.8, mu2: 1.5 };

    /// Runs a fixed graph synchronously: everyone reads last tick's broadcasts.
    fn run(
        init: Vec<Interpretation>,
        edges: &[(usize, usize)],
        informed: &[usize],
        reference: impl Fn(f64) -> RefState,
        protocol: Protocol,
        seconds: f64,
    ) -> Vec<Interpretation> {
        let dt = 0.01;
        let mut state = init;
        for k in 0..(seconds / dt) as usize {
            let t = k as f64 * dt;
            let prev = state.clone();
            for (i, s) in state.iter_mut().enumerate() {
                let nb: Vec<Interpretation> = edges
                    .iter()
                    .filter_map(|&(a, b)| {
                        if a == i {
                            Some(prev[b])
                        } else if b == i {
                            Some(prev[a])
                        } else {
                            None
                        }
                    })
                    .collect();
                let r = informed.contains(&i).then(|| reference(t));
                *s = step(&prev[i], &nb, r.as_ref(), protocol, &GAINS, dt);
            }
        }
        state
    }

    fn line_graph(n: usize) -> Vec<(usize, usize)> {
        (1..n).map(|i| (i - 1, i)).collect()
    }

    fn ring_graph(n: usize) -> Vec<(usize, usize)> {
        (0..n).map(|i| (i, (i + 1) % n)).collect()
    }

    /// Theorem 1 holds exactly when every γ_i is equal (c2 is then one
    /// constant and the Laplacian terms sum to zero): a ring.
    #[test]
    fn stationary_converges_to_the_mean_of_initial_interpretations() {
        let ps = [[0.0, 0.0], [4.0, 1.0], [1.0, 5.0], [-3.0, 2.0], [2.0, -6.0]];
        let phis = [0.0, 0.4, -0.2, 1.0, 0.3];
        let init: Vec<_> = ps
            .iter()
            .zip(phis)
            .map(|(p, phi)| Interpretation { p: Vec2::from(*p), phi, ..Default::default() })
            .collect();
        let mean = Vec2::new(0.8, 0.4);
        let mean_phi = 0.3;
        let out = run(init.clone(), &ring_graph(5), &[], |_| unreachable!(), Protocol::Stationary, 120.0);
        for s in &out {
            assert!((s.p - mean).abs().max() < 1e-3, "{s:?}");
            assert!((s.phi - mean_phi).abs() < 1e-3, "{s:?}");
            assert!(s.v[0].abs() < 1e-4 && s.w.abs() < 1e-4);
        }
        // On an irregular graph c2 = μ1 + c1/(μ1 γ_i) differs per robot, so the
        // agreed value is a weighted mean: still a consensus, near the mean.
        let out = run(init, &line_graph(5), &[], |_| unreachable!(), Protocol::Stationary, 120.0);
        for s in &out {
            assert!((s.p[0] - out[0].p[0]).abs() < 1e-6 && (s.phi - out[0].phi).abs() < 1e-6, "{s:?}");
            assert!((s.p - mean).norm() < 1.0, "{s:?}");
        }
    }

    #[test]
    fn time_varying_tracks_a_moving_reference() {
        let init: Vec<_> =
            (0..6).map(|i| Interpretation { p: Vec2::new(i as f64, -(i as f64)), ..Default::default() }).collect();
        let reference = |t: f64| RefState {
            p: Vec2::new(0.5 * t, 2.0 * (0.3 * t).sin()),
            v: Vec2::new(0.5, 0.6 * (0.3 * t).cos()),
            dv: Vec2::new(0.0, -0.18 * (0.3 * t).sin()),
            phi: 0.5 + 0.1 * t,
            w: 0.1,
            dw: 0.0,
        };
        let seconds = 40.0;
        let out = run(init, &line_graph(6), &[0, 3], reference, Protocol::TimeVarying, seconds);
        let r = reference(seconds);
        for s in &out {
            let e = (s.p - r.p).norm();
            assert!(e < 0.05, "position error {e}");
            assert!((s.phi - r.phi).abs() < 0.05, "heading error {}", s.phi - r.phi);
        }
    }

    #[test]
    fn an_isolated_robot_damps_out_and_keeps_its_place() {
        let me = Interpretation { p: Vec2::new(1.0, 2.0), v: Vec2::new(1.0, 0.0), ..Default::default() };
        let mut s = me;
        for _ in 0..2000 {
            s = step(&s, &[], None, Protocol::Stationary, &GAINS, 0.01);
        }
        assert!(s.v[0].abs() < 1e-6);
        assert!((s.p[0] - 2.0).abs() < 0.02, "{s:?}");
    }
}
