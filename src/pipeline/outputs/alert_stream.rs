//! The iceoryx2 alert stream `rotorwatch/<rig>/alert`: every alert as the fixed
//! `rotorwatch::AlertV2` payload (see [`crate::ipc::AlertMsg`]) for other processes, with an
//! event service of the same name that wakes their listeners.

use anyhow::Result;

use super::{Output, Tick};
use crate::ipc;
use crate::pipeline::alert::Alert;
use crate::pipeline::track::Tracked;

/// The alert stream `rotorwatch/<rig>/alert` for other processes.
pub struct AlertPublisher {
    publisher: iceoryx2::port::publisher::Publisher<ipc::Svc, ipc::AlertMsg, ()>,
    notifier: iceoryx2::port::notifier::Notifier<ipc::Svc>,
    _node: iceoryx2::node::Node<ipc::Svc>,
}

impl AlertPublisher {
    pub fn create(rig: &str) -> Result<Self> {
        let node = ipc::node(&format!("rotorwatch-{rig}-alerts"))?;
        let service = ipc::alert_service(&node, rig)?;
        let events = ipc::event_service(&node, &ipc::alert_service_name(rig))?;
        let publisher = service
            .publisher_builder()
            .create()
            .map_err(|e| ipc::err("alert publisher", e))?;
        let notifier = events
            .notifier_builder()
            .create()
            .map_err(|e| ipc::err("alert notifier", e))?;
        Ok(Self {
            publisher,
            notifier,
            _node: node,
        })
    }

    /// Connects subscribers that joined since the last call and hands them the history (the
    /// last [`ipc::ALERT_HISTORY`] alerts: every channel's latest, latched level included).
    /// iceoryx2 delivers history only when the publisher updates its connections, which a send
    /// does too; without this a consumer that joins after the last alert would see nothing
    /// until the next one.
    pub fn connect_late_joiners(&self) {
        use iceoryx2::port::update_connections::UpdateConnections;
        if let Err(e) = self.publisher.update_connections() {
            tracing::debug!(error = ?e, "Alert subscribers not all connected yet.");
        }
    }

    pub fn publish(&self, a: &Alert) -> Result<()> {
        let sample = self
            .publisher
            .loan_uninit()
            .map_err(|e| ipc::err("alert loan", e))?;
        sample
            .write_payload(a.to_msg())
            .send()
            .map_err(|e| ipc::err("alert send", e))?;
        let _ = self.notifier.notify();
        Ok(())
    }
}

impl Output for AlertPublisher {
    fn name(&self) -> &'static str {
        "alert stream"
    }

    fn tracked(&mut self, t: &Tracked, _origin_ns: u64) -> Result<()> {
        match t {
            Tracked::Alert(a) => self.publish(a),
            _ => Ok(()),
        }
    }

    fn tick(&mut self, _t: &Tick) {
        self.connect_late_joiners();
    }
}
