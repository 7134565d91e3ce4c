//! A robot of some law, as an executor that runs robots in its own process
//! makes one (`swarm sim`): the executor is generic over it, so it names no
//! law; `swarm-formation`'s `Brain` (every law this project ships) is the
//! one the supervisor gives it.

use crate::{GrayShape, Law, Params};
use std::sync::Arc;
use swarm_core::Behaviour;

/// A robot of the law a config names.
pub trait Robot: Behaviour + Sized {
    /// A fresh robot of `law`; `params` holds the shared settings (r_sense,
    /// r_avoid, the initial or known pose of the shape, its own initial
    /// heading) and the identity-less gains.
    fn new(law: &Law, params: Params, shapes: Arc<Vec<GrayShape>>) -> Self;

    /// The shapes a target index names, now: told to every robot when a
    /// person draws a new one (a superset of what it knew).
    fn learn_shapes(&mut self, shapes: Arc<Vec<GrayShape>>);
}
