//! The freezes in force, per slot, as the executor carries them out: shared
//! with the run directory's writer, which marks frozen robots in the
//! recording's frames.
//!
//! The executor sets a slot when it freezes it (`Processes::frozen`)
//! and clears it on the last thaw; the recorder reads the set when it records a
//! frame. Both happen on the tick's thread whenever a freeze can happen: a
//! scenario or a person at the boundary runs the observer inline (see
//! `Watch::for_run`), so a frame shows the freezes the tick
//! that made it ran under.

use std::sync::{Arc, Mutex, PoisonError};

/// Which slots are frozen now (a cheap handle: clones share the set).
#[derive(Clone, Debug, Default)]
pub struct Freezes(Arc<Mutex<Vec<bool>>>);

impl Freezes {
    fn set(&self, slot: usize, frozen: bool) {
        let mut v = self.0.lock().unwrap_or_else(PoisonError::into_inner);
        if slot >= v.len() {
            if !frozen {
                return;
            }
            v.resize(slot + 1, false);
        }
        v[slot] = frozen;
    }

    /// `slot` is frozen (a nested freeze of a frozen slot changes nothing).
    pub fn freeze(&self, slot: usize) {
        self.set(slot, true);
    }

    /// `slot`'s last freeze in force ended.
    pub fn thaw(&self, slot: usize) {
        self.set(slot, false);
    }

    /// `f` of the set as it is now: `frozen[slot]`, slots past its end are
    /// not frozen.
    pub fn with<T>(&self, f: impl FnOnce(&[bool]) -> T) -> T {
        f(&self.0.lock().unwrap_or_else(PoisonError::into_inner))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clones_share_the_freezes_in_force() {
        let f = Freezes::default();
        let seen = f.clone();
        f.thaw(7);
        assert!(seen.with(|v| v.is_empty()), "thawing a slot never frozen grows nothing");
        f.freeze(2);
        f.freeze(2);
        assert_eq!(seen.with(|v| v.to_vec()), vec![false, false, true]);
        f.thaw(2);
        assert!(seen.with(|v| v.iter().all(|x| !x)));
    }
}
