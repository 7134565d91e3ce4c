//! What the physics binary hands the library: the pieces that live in the
//! crates above the runtime (the run directory's writers, the live page, the
//! files drawn shapes become). Physics names only these traits; the binary
//! implements them.

use crate::series::LatencyRow;
use swarm_core::message::Command;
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

/// A command a host's robot sent, as its host's frame carries it (times on
/// the host's clock are spans, never instants).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HostCommand {
    pub tick: u64,
    pub command: Command,
    pub compute_ns: u64,
    /// The bridge had the sense -> it sent this command, ns.
    pub residence_ns: u64,
    /// The robot woke -> the bridge sent this command, ns.
    pub since_woke_ns: u64,
}

/// What a host said of one of its robots.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum News {
    /// Its process said READY there.
    Ready,
    /// Its process ended.
    Gone,
    /// The freeze asked went out (SIGSTOP).
    Frozen,
    Command(HostCommand),
}

/// One item of a host's frame, opened: whose host, whose slot, when physics
/// had it (CLOCK_MONOTONIC ns, stamped as the frame arrived).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FromHost {
    pub host: usize,
    pub slot: usize,
    pub at_ns: u64,
    pub news: News,
}

/// What one host's link carried, for the run's figures.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LinkCount {
    pub frames_sent: u64,
    pub bytes_sent: u64,
    pub frames_received: u64,
    pub bytes_received: u64,
    /// Frames refused: a bad seal, size, version, sequence or slot.
    pub frames_refused: u64,
}

/// The run's hosts, each one peer of physics: per host and tick one frame
/// each way carries every sense of that host's robots and every command,
/// READY and end back (`swarm-hosts` implements it over Zenoh). Physics
/// holds no port of a robot on another host.
pub trait HostLink {
    /// Adds `slot`'s sense to host `host`'s next frame (a frame that has
    /// one for `slot` goes first), its neighbours read where the tick keeps
    /// them.
    fn sense(
        &mut self,
        host: usize,
        slot: usize,
        header: &swarm_transport::SenseHeader,
        neighbours: &swarm_core::tick::Neighbours<'_>,
    ) -> Result<(), Foreign>;
    /// Adds an order for `slot`'s robot to host `host`'s next frame (a frame
    /// that has the same order for `slot` goes first: freezes nest).
    fn order(&mut self, host: usize, slot: usize, order: swarm_transport::HostOrder) -> Result<(), Foreign>;
    /// Seals and sends each host's frame that holds anything (of `tick`).
    fn flush(&mut self, tick: u64) -> Result<(), Foreign>;
    /// What the hosts sent since the last call, frames opened and checked.
    fn receive(&mut self, into: &mut Vec<FromHost>);
    /// Host `host` no longer holds the run: nothing more goes there.
    fn down(&mut self, host: usize);
    /// A daemon at host `host` took the run again (the offer tagged `tag`).
    fn back(&mut self, host: usize, tag: u64) -> Result<(), Foreign>;
    /// What each host's link carried.
    fn counts(&self) -> Vec<LinkCount>;
}

/// The pieces a run is handed; each is absent when its flag is.
#[derive(Default)]
pub struct Ends<'a> {
    pub run_dir: Option<&'a mut dyn RunDir>,
    pub live: Option<&'a mut dyn LiveView>,
    /// Used only when every robot runs on this machine (robots on other
    /// hosts could not read the file).
    pub shapes: Option<Box<dyn ShapeSink>>,
    /// `swarm run --hosts`: the links to the run's hosts.
    pub hosts: Option<Hosts>,
}

/// The links to the run's hosts, and the doorbell they ring when a frame
/// comes (physics sleeps on it).
pub struct Hosts {
    pub link: Box<dyn HostLink>,
    pub bell: swarm_transport::sys::Doorbell,
}
