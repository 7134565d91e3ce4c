//! `swarm export RUN_DIR --csv`: the recording as per-robot trajectories in
//! CSV, one row per robot per frame, for pandas and spreadsheets. Slots are the
//! operator's handles, so they are in here.

use super::files::{Pending, WriteError};
use super::recording::Recording;
use std::path::Path;

pub use super::rundir::TRAJECTORIES;

/// The columns; `roll, pitch, yaw` (rad) are 0 for a level robot, as a
/// double integrator always is.
pub const HEADER: &str = "tick,time_s,slot,x,y,vx,vy,pc_x,pc_y,pc_vx,pc_vy,phi,omega,target,roll,pitch,yaw";

/// Writes the trajectories CSV to `path` (under a temporary name, renamed
/// into place: never through a link); returns the number of rows. Floats
/// are formatted by `Display`, the shortest text that reads back to the
/// same bits (the csv crate's serde writer would write `1.0` for `1`).
pub fn csv(rec: &Recording, path: &Path) -> Result<usize, WriteError> {
    let mut out = Pending::create(path, super::files::DEFAULT_MODE)?;
    let mut rows = 0;
    let wr = |e: csv::Error| WriteError::Failed(format!("{}: {e}", path.display()));
    {
        let mut w = csv::Writer::from_writer(out.writer());
        w.write_record(HEADER.split(',')).map_err(wr)?;
        let mut fields: Vec<String> = Vec::with_capacity(17);
        for f in &rec.frames {
            for r in &f.robots {
                fields.clear();
                fields.extend([f.tick.to_string(), f.time.to_string(), r.slot.to_string()]);
                fields.extend([r.p[0], r.p[1], r.v[0], r.v[1]].map(|x| x.to_string()));
                match r.interp {
                    Some(i) => fields.extend([i.p[0], i.p[1], i.v[0], i.v[1], i.phi, i.w].map(|x| x.to_string())),
                    None => fields.extend(std::iter::repeat_n(String::new(), 6)),
                }
                fields.push(f.target.to_string());
                fields.extend(r.attitude.unwrap_or_default().map(|x| x.to_string()));
                w.write_record(&fields).map_err(wr)?;
                rows += 1;
            }
        }
        w.flush().map_err(|e| wr(e.into()))?;
    }
    out.commit()?;
    Ok(rows)
}
