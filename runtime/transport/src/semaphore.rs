//! `Service`: `ipc::Service` with its event on a semaphore: the sense wake-up of a slot that
//! wakes by semaphore (`[runtime] wake`), and the fan-out baseline's
//! `per-sem` variant (scripts/fanout).
//!
//! Every building block is `ipc::Service`'s (vendor/iceoryx2/src/service/ipc.rs) except
//! `Event`: iceoryx2-cal's `SemaphoreShmCountingBitSet` instead of the recommended
//! `UnixDatagramShmCountingBitSet`. The listener puts an unnamed, process-shared POSIX
//! semaphore in its event's shared memory; a notify is `sem_post` (glibc: an atomic add, and
//! one futex wake only if somebody sleeps on it) where the datagram event makes one `sendto`.
//!
//! What that costs: a semaphore has no file descriptor (`IS_FILE_DESCRIPTOR_BASED` is false),
//! so such a listener cannot go into a WaitSet or poll(2). A process sleeps on it alone, in
//! `Listener::blocking_wait` (sem_wait, a futex). Not in `timed_wait`: with the monotonic
//! clock (the default on Linux) iceoryx2-bb-posix 0.10 implements it as an `AdaptiveWait`
//! around `sem_trywait` (10 000 `sched_yield`s, then 100 µs sleeps, then 10 ms ones), a spin.
//!
//! Both traits are public (`ServiceInternal` is `#[doc(hidden)]` but `pub`), so the type lives
//! here and iceoryx2 is not patched for it. A process that opens one of these services must
//! use this type too: the Python binding (`ServiceType.Ipc` or `Local` only) cannot.

use core::fmt::Debug;

use iceoryx2_bb_elementary_traits::testing::abandonable::Abandonable;
use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;
use iceoryx2_cal::shm_allocator::bump_allocator::BumpAllocator;
use iceoryx2_cal::shm_allocator::pool_allocator::PoolAllocator;
use iceoryx2_cal::{
    arc_sync_policy, bag, dynamic_storage, event, hash, monitoring, reactor, resizable_shared_memory, serialize,
    shared_memory, static_storage, zero_copy_connection,
};

/// `ipc::Service` whose events wake through a semaphore in shared memory.
#[derive(Debug, Clone)]
pub struct Service {}

impl iceoryx2::service::Service for Service {
    type StaticStorage = static_storage::recommended::Ipc;
    type ConfigSerializer = serialize::recommended::Recommended;
    type PersistentDynamicStorage<T: Debug + Send + Sync + ZeroCopySend + 'static> =
        dynamic_storage::recommended::PersistentIpc<T>;
    type Bag = bag::recommended::Recommended;
    type DynamicStorage<T: Debug + Send + Sync + ZeroCopySend + 'static> = dynamic_storage::recommended::Ipc<T>;
    type ServiceNameHasher = hash::recommended::Recommended;
    type SharedMemory = shared_memory::recommended::Ipc<PoolAllocator>;
    type ResizableSharedMemory = resizable_shared_memory::recommended::Ipc<PoolAllocator>;
    type Connection = zero_copy_connection::recommended::Ipc;
    /// The one difference from `ipc::Service` (`event::recommended::Ipc`).
    type Event = event::SemaphoreShmCountingBitSet;
    type Monitoring = monitoring::recommended::Ipc;
    type Reactor = reactor::recommended::Ipc;
    type ArcThreadSafetyPolicy<T: Send + Debug + Abandonable> = arc_sync_policy::single_threaded::SingleThreaded<T>;
    type BlackboardMgmt<KeyType: Send + Sync + Debug + ZeroCopySend + 'static> =
        dynamic_storage::recommended::Ipc<KeyType>;
    type BlackboardPayload = shared_memory::recommended::Ipc<BumpAllocator>;
    type UniqueId = iceoryx2::unique_id_generator::unique_system_id::UniqueSystemId;
}

impl iceoryx2::service::internal::ServiceInternal<Service> for Service {}

/// The node name of a process's second node, the one of this service type: dead-node clean-up
/// must remove each node's resources with the type that made them (`namespace`).
pub fn node_name(ipc_node: &str) -> String {
    format!("{ipc_node}{NODE_SUFFIX}")
}

const NODE_SUFFIX: &str = "-sem";

/// Was the node of this name made with this service type (see `node_name`)?
pub fn is_node(name: &str) -> bool {
    name.ends_with(NODE_SUFFIX)
}

#[cfg(test)]
mod tests {
    use std::time::Duration;

    use iceoryx2::prelude::*;

    use super::Service as SemService;
    use super::*;
    use crate::Namespace;

    /// A namespace of its own per test (in a private root of its own), removed at the end.
    struct Scratch {
        ns: Namespace,
        runs: std::path::PathBuf,
    }

    impl Scratch {
        fn new(test: &str) -> Scratch {
            let runs = std::env::temp_dir().join(format!("swsem-{test}-{}", std::process::id()));
            let _ = std::fs::remove_dir_all(&runs);
            let (ns, lease) = Namespace::create(&runs, std::process::id()).unwrap();
            lease.release();
            Scratch { ns, runs }
        }
        fn config(&self) -> Config {
            self.ns.config().unwrap()
        }
    }

    impl Drop for Scratch {
        fn drop(&mut self) {
            self.ns.remove();
            let _ = std::fs::remove_dir_all(&self.runs);
        }
    }

    #[test]
    fn a_notify_before_the_wait_is_kept_and_wakes_the_blocking_wait_at_once() {
        let ns = Scratch::new("kept");
        let node = NodeBuilder::new().config(&ns.config()).create::<SemService>().unwrap();
        let ev = node.service_builder(&"t/ev".try_into().unwrap()).event().create().unwrap();
        let listener = ev.listener_builder().create().unwrap();
        let notifier = ev.notifier_builder().default_event_id(EventId::new(7)).create().unwrap();
        assert_eq!(notifier.notify().unwrap(), 1);
        let mut ids = Vec::new();
        listener.blocking_wait(|e| ids.push(e.id.as_value())).unwrap();
        assert_eq!(ids, [7]);
        // consumed: nothing is left for a second look
        ids.clear();
        listener.try_wait(|e| ids.push(e.id.as_value())).unwrap();
        assert!(ids.is_empty());
    }

    /// The agent's (and the fan-out follower's) sleep: a thread waiting in `blocking_wait` is woken by a notify from
    /// another node (physics, in another process). Timeouts bound the test.
    #[test]
    fn a_waiting_listener_wakes_on_a_notify_from_another_node() {
        let ns = Scratch::new("wake");
        let config = ns.config();
        let node = NodeBuilder::new().config(&config).create::<SemService>().unwrap();
        let ev = node.service_builder(&"t/ev".try_into().unwrap()).event().create().unwrap();
        let (ready_tx, ready_rx) = std::sync::mpsc::channel();
        let (done_tx, done_rx) = std::sync::mpsc::channel();
        let sleeper = std::thread::spawn(move || {
            let node = NodeBuilder::new().config(&config).create::<SemService>().unwrap();
            let ev = node.service_builder(&"t/ev".try_into().unwrap()).event().open().unwrap();
            let listener = ev.listener_builder().create().unwrap();
            ready_tx.send(()).unwrap();
            let woken = listener.blocking_wait(|_| {}).unwrap();
            done_tx.send(woken).unwrap();
        });
        ready_rx.recv_timeout(Duration::from_secs(10)).unwrap();
        // most likely asleep in sem_wait by then (the path under test); early, it must wake too
        std::thread::sleep(Duration::from_millis(50));
        let notifier = ev.notifier_builder().create().unwrap();
        // the listener registered before `ready`: the notify reaches it
        assert_eq!(notifier.notify().unwrap(), 1);
        assert_eq!(done_rx.recv_timeout(Duration::from_secs(10)).expect("the listener was not woken"), 1);
        sleeper.join().unwrap();
    }

    #[test]
    fn nodes_of_this_type_are_told_by_name() {
        assert!(is_node(&node_name("f12")));
        assert!(!is_node("f12"));
        assert!(!is_node("leader"));
    }
}
