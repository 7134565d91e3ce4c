//! The supervisor's side of the control topic: what it tells physics (a
//! robot gone, a freeze applied, a host fault done, stop).

use super::{RunError, fail};
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::prelude::*;
use swarm_transport::{self as transport, ControlKind, ControlMsg, Namespace};

type Svc = ipc::Service;

/// The control topic's publisher and its wake-up event.
pub struct Control {
    publisher: Publisher<Svc, ControlMsg, ()>,
    notifier: Notifier<Svc>,
    // Owns the ports above.
    _node: Node<Svc>,
}

impl Control {
    pub fn open(ns: &Namespace) -> Result<Control, RunError> {
        let node = NodeBuilder::new()
            .config(&ns.config().map_err(fail)?)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<Svc>()
            .map_err(|e| fail(format!("supervisor node: {e:?}")))?;
        let publisher = node
            .service_builder(&transport::service(transport::CONTROL_TOPIC).map_err(fail)?)
            .publish_subscribe::<ControlMsg>()
            .open()
            .map_err(|e| fail(format!("control topic: {e:?}")))?
            .publisher_builder()
            .create()
            .map_err(|e| fail(format!("control publisher: {e:?}")))?;
        let notifier = node
            .service_builder(&transport::service(transport::CONTROL_WAKE).map_err(fail)?)
            .event()
            .open()
            .map_err(|e| fail(format!("control event: {e:?}")))?
            .notifier_builder()
            .create()
            .map_err(|e| fail(format!("control notifier: {e:?}")))?;
        Ok(Control { publisher, notifier, _node: node })
    }

    pub fn tell(&self, msg: ControlMsg) {
        if let Ok(s) = self.publisher.loan_uninit() {
            let _ = s.write_payload(msg).send();
            let _ = self.notifier.notify();
        }
    }

    /// `slot`'s process ended (seen at `seen_ns`; the scenario's SIGKILL
    /// went out at `killed_ns`).
    pub fn gone(&self, slot: usize, seen_ns: u64, killed_ns: Option<u64>) {
        self.tell(ControlMsg::new(ControlKind::Gone, slot, seen_ns, killed_ns));
    }

    pub fn stop(&self) {
        self.tell(ControlMsg::new(ControlKind::Stop, 0, 0, None));
    }
}
