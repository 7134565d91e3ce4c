//! What the physics binary hands the library: the pieces that live in the
//! crates above the runtime (the run directory's writers, the live page, the
//! files drawn shapes become). Physics names only these traits; the binary
//! implements them.

use crate::series::LatencyRow;
use swarm_experiment::config::Experiment;
use swarm_experiment::drive::Hook;
use swarm_experiment::driver::BinaryGrid;
use swarm_experiment::freezes::Freezes;
use swarm_experiment::observer::Recorder;

/// An error of a piece the binary handed in, kept whole for its message.
pub type Foreign = Box<dyn std::error::Error + Send + Sync>;

/// The run directory (`--out`).
pub trait RunDir {
    /// The recorder of the run's frames, samples and events, opened once the
    /// robots are up. It marks frozen robots by `freezes`, which the
    /// executor keeps.
    fn recorder(&mut self, exp: &Experiment, freezes: Freezes) -> Result<Box<dyn Recorder>, Foreign>;
    /// Writes the control loop's latency per metric sample (`latency.csv`).
    fn latency_series(&mut self, rows: &[LatencyRow]) -> Result<(), Foreign>;
}

/// The live page (`--serve`), listening before physics creates its
/// services, so before any robot starts.
pub trait LiveView {
    /// The loop's hook: a person's actions in, frames out.
    fn hook(&mut self) -> &mut dyn Hook;
    /// The run ended at `time` (`stopped`: before its duration): the
    /// session is written, the server stopped, its counters told.
    fn finish(&mut self, time: f64, stopped: bool);
}

/// Where a shape a person drew goes for the robots (a file beside their
/// spec, written before the first sense whose target names it).
pub trait ShapeSink {
    /// Shape `index` is `drawn`. False if the robots cannot be told.
    fn drawn(&mut self, index: usize, drawn: &BinaryGrid) -> bool;
}

/// The pieces a run is handed; each is absent when its flag is.
#[derive(Default)]
pub struct Ends<'a> {
    pub run_dir: Option<&'a mut dyn RunDir>,
    pub live: Option<&'a mut dyn LiveView>,
    /// Used only when every robot runs on this machine (robots on other
    /// hosts could not read the file).
    pub shapes: Option<Box<dyn ShapeSink>>,
}
