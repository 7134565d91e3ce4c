//! The scheduling physics asks for (`[runtime] physics_priority`).

use swarm_experiment::config::{Mode, Priority};
use swarm_transport::sys;

/// SCHED_FIFO priority and nice value physics asks for: above every robot
/// (they run at the default), below the kernel's own real-time threads.
const FIFO_PRIORITY: i32 = 10;
const NICE: i32 = -10;

/// Asks for the scheduling `[runtime] physics_priority` names and says what
/// it got (and why not, when refused). Realtime physics sleeps between its
/// reads of a tick's commands, and a tick that starts late slips the
/// schedule instead of running back to back, so raised it holds a core only
/// while it works; only a tick whose own work took longer than dt (far
/// above the capacity: 400 robots send in about 4.5 ms) would keep it busy,
/// and the kernel's real-time throttling still leaves the others 5 %.
pub(crate) fn raise_priority(want: Priority, mode: Mode) -> String {
    let fifo = || format!("fifo {FIFO_PRIORITY}");
    let nice = || format!("nice {NICE}");
    match want {
        Priority::Normal => "normal".into(),
        Priority::Auto if mode == Mode::Lockstep => "normal (lockstep)".into(),
        Priority::Fifo => match sys::set_fifo(FIFO_PRIORITY) {
            Ok(()) => fifo(),
            Err(e) => format!("normal (SCHED_FIFO refused: {e})"),
        },
        Priority::Nice => match sys::set_nice(NICE) {
            Ok(()) => nice(),
            Err(e) => format!("normal (nice {NICE} refused: {e})"),
        },
        Priority::Auto => match sys::set_fifo(FIFO_PRIORITY) {
            Ok(()) => fifo(),
            Err(f) => match sys::set_nice(NICE) {
                Ok(()) => nice(),
                Err(n) => format!("normal (SCHED_FIFO refused: {f}; nice {NICE}: {n})"),
            },
        },
    }
}
