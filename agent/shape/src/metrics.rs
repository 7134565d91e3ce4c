//! Formation metrics, as the authors' own code computes them: the swarm is
//! judged against the shape placed at the *mean* of all interpretations.

use super::gray::{GrayShape, Placement};
use super::interpretation::Interpretation;
use swarm_core::{Reference, Vec2};

/// Formation quality at one instant.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct FormationMetrics {
    /// Share of robots whose cell has ξ ≤ 1/h.
    pub entering: f64,
    /// Share of black cells covered (each robot covers the cells within
    /// ⌊r_avoid / l_cell⌋ cells, Chebyshev, of its own).
    pub coverage: f64,
    /// Largest distance of an interpretation p_c,i from their mean, m.
    pub spread: f64,
    /// Mean distance of the interpretations from the reference, m (`None`
    /// without a reference).
    pub error: Option<f64>,
    /// Mean |φ_c,i − φ_ref|, rad.
    pub heading_error: Option<f64>,
}

/// Computes the metrics for robots at `positions` holding `interps`, the
/// shape sized for `robots` (the live count the robots are told, which is
/// more than `positions` when robots of other laws share the world);
/// coverage (the costly one) only when `coverage` is set, else it is 0.
pub fn measure(
    shape: &GrayShape,
    robots: usize,
    positions: &[Vec2],
    interps: &[Interpretation],
    r_avoid: f64,
    reference: Option<&Reference>,
    coverage: bool,
) -> FormationMetrics {
    let n = positions.len();
    if n == 0 || interps.is_empty() {
        return FormationMetrics::default();
    }
    let k = interps.len() as f64;
    let mut mean = Vec2::zeros();
    let mut phi = 0.0;
    for s in interps {
        mean += s.p / k;
        phi += s.phi / k;
    }
    let cell = shape.cell_size(robots.max(n), r_avoid);
    let pl = Placement::new(shape, mean, phi, cell);
    let threshold = 1.0 / shape.levels as f64 + 1e-12;
    let reach = (r_avoid / cell).floor() as i64;
    let mut covered = if coverage { vec![false; shape.xi.len()] } else { Vec::new() };
    // Black cells covered, counted as they are first marked (a pass over
    // the whole shape at every sample cost more than the marking).
    let mut covered_black = 0usize;
    let mut entered = 0;
    let (w, h) = (shape.width as i64, shape.height as i64);
    for p in positions {
        let (cx, cy) = pl.cell_of(*p);
        if shape.xi_at(cx, cy) <= threshold {
            entered += 1;
        }
        if !coverage {
            continue;
        }
        let xs = (cx - reach).max(0)..(cx + reach + 1).min(w);
        for y in (cy - reach).max(0)..(cy + reach + 1).min(h) {
            let row = y as usize * shape.width;
            for x in xs.clone() {
                let i = row + x as usize;
                if !covered[i] {
                    covered[i] = true;
                    covered_black += (shape.xi[i] == 0.0) as usize;
                }
            }
        }
    }
    let distance = |a: Vec2, b: Vec2| (a.x - b.x).hypot(a.y - b.y);
    let spread = interps.iter().map(|s| distance(s.p, mean)).fold(0.0, f64::max);
    let (error, heading_error) = match reference {
        Some(r) => (
            Some(interps.iter().map(|s| distance(s.p, r.position.into())).sum::<f64>() / k),
            Some(interps.iter().map(|s| (s.phi - r.heading).abs()).sum::<f64>() / k),
        ),
        None => (None, None),
    };
    FormationMetrics {
        entering: entered as f64 / n as f64,
        coverage: covered_black as f64 / shape.n_cell as f64,
        spread,
        error,
        heading_error,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::shape::BinaryGrid;

    #[test]
    fn entering_and_coverage_of_a_placed_swarm() {
        // A 4x1 bar, 2 robots: l_cell = sqrt(√3/2 · 2/4) · 1.5 ≈ 0.99.
        let g = GrayShape::new(&BinaryGrid::parse_ascii("####\n").unwrap(), 2);
        let l = g.cell_size(2, 1.5);
        let interp = Interpretation::default();
        let pl = Placement::new(&g, Vec2::zeros(), 0.0, l);
        let inside = pl.to_world(Vec2::new(g.centre.0 as f64, g.centre.1 as f64));
        let far = Vec2::new(50.0, 50.0);
        let m = measure(&g, 2, &[inside, far], &[interp, interp], 1.5, None, true);
        assert_eq!(m.entering, 0.5);
        // Reach ⌊1.5 / 0.99⌋ = 1: the robot covers its cell and one each side.
        assert_eq!(m.coverage, 0.75);
        assert_eq!(m.spread, 0.0);
        assert_eq!(m.error, None);
        let r = Reference { position: [3.0, 4.0], ..Default::default() };
        let m = measure(&g, 2, &[inside, far], &[interp, interp], 1.5, Some(&r), false);
        assert_eq!(m.error, Some(5.0));
        // The robot inside alone, the shape still sized for both: the same
        // cell, so it is still inside (sized for one it would be larger).
        let m = measure(&g, 2, &[inside], &[interp], 1.5, None, true);
        assert_eq!((m.entering, m.coverage), (1.0, 0.75));
    }
}
