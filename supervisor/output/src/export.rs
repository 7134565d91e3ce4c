//! `swarm export RUN_DIR --csv`: the recording as per-robot trajectories in
//! CSV, one row per robot per frame, for pandas and spreadsheets. Slots are the
//! operator's handles, so they are in here.

use super::files::{Pending, WriteError};
use super::recording::Recording;
use std::io::Write;
use std::path::Path;

pub use super::rundir::TRAJECTORIES;

pub const HEADER: &str = "tick,time_s,slot,x,y,vx,vy,pc_x,pc_y,pc_vx,pc_vy,phi,omega,target";

/// Writes the trajectories CSV to `path` (under a temporary name, renamed
/// into place: never through a link); returns the number of rows.
pub fn csv(rec: &Recording, path: &Path) -> Result<usize, WriteError> {
    let mut out = Pending::create(path, super::files::DEFAULT_MODE)?;
    let w = out.writer();
    let mut rows = 0;
    let wr = |e: std::io::Error| WriteError::Failed(format!("{}: {e}", path.display()));
    writeln!(w, "{HEADER}").map_err(wr)?;
    for f in &rec.frames {
        for r in &f.robots {
            write!(w, "{},{},{},{},{},{},{},", f.tick, f.time, r.slot, r.p[0], r.p[1], r.v[0], r.v[1]).map_err(wr)?;
            match r.interp {
                Some(i) => write!(w, "{},{},{},{},{},{},", i.p[0], i.p[1], i.v[0], i.v[1], i.phi, i.w).map_err(wr)?,
                None => write!(w, ",,,,,,").map_err(wr)?,
            }
            writeln!(w, "{}", f.target).map_err(wr)?;
            rows += 1;
        }
    }
    out.commit()?;
    Ok(rows)
}
