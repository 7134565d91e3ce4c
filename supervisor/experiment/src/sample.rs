//! One row of the metric time series: what the observer samples and the
//! recovery module judges events by.

use serde::Serialize;

/// One row of the metric time series.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct Sample {
    pub time: f64,
    pub robots: usize,
    pub entering: f64,
    pub coverage: f64,
    pub uniformity: f64,
    pub min_distance: Option<f64>,
    /// Pairs in contact now.
    pub contacts: usize,
    /// Contact onsets so far.
    pub collisions: u64,
    pub negotiation_error: f64,
    pub mean_speed: f64,
    /// The sensing graph's connected groups; `None` read from a metrics file
    /// written before they were counted.
    pub groups: Option<swarm_core::metrics::Groups>,
}
