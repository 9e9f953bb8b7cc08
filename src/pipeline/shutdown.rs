//! Shutdown: one type every stage holds. A broadcast of the run's phase (running, draining,
//! stopped) that async stages await and thread stages read between steps, in the manner of
//! mini-redis' `Shutdown`.
//!
//! - `Draining`: sources stop taking input; windows already published still finish (at most
//!   [`super::DRAIN_TIMEOUT`]).
//! - `Stopped`: workers leave their loops; nothing more is analysed.

use tokio::sync::watch;

/// The phase of a run, in order.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Phase {
    Running,
    Draining,
    Stopped,
}

/// A handle on the run's phase: clone it into every stage.
#[derive(Debug, Clone)]
pub struct Shutdown {
    tx: std::sync::Arc<watch::Sender<Phase>>,
    rx: watch::Receiver<Phase>,
}

impl Default for Shutdown {
    fn default() -> Self {
        Self::new()
    }
}

impl Shutdown {
    pub fn new() -> Self {
        let (tx, rx) = watch::channel(Phase::Running);
        Self {
            tx: std::sync::Arc::new(tx),
            rx,
        }
    }

    /// Moves the run to `phase` (never back).
    pub fn advance(&self, phase: Phase) {
        self.tx.send_if_modified(|p| {
            let later = phase > *p;
            if later {
                *p = phase;
            }
            later
        });
    }

    pub fn phase(&self) -> Phase {
        *self.rx.borrow()
    }

    /// Sources stop at draining.
    pub fn draining(&self) -> bool {
        self.phase() >= Phase::Draining
    }

    /// Workers stop at stopped.
    pub fn stopped(&self) -> bool {
        self.phase() >= Phase::Stopped
    }

    /// Resolves once the run has reached `phase`.
    pub async fn reached(&mut self, phase: Phase) {
        let _ = self.rx.wait_for(|p| *p >= phase).await;
    }
}

/// Turns SIGINT/SIGTERM into draining and SIGUSR1 into a reset request, until aborted.
pub async fn signals(
    shutdown: Shutdown,
    reset: tokio::sync::mpsc::UnboundedSender<()>,
) -> std::io::Result<()> {
    use tokio::signal::unix::{signal, SignalKind};
    let (mut term, mut int, mut usr1) = (
        signal(SignalKind::terminate())?,
        signal(SignalKind::interrupt())?,
        signal(SignalKind::user_defined1())?,
    );
    loop {
        tokio::select! {
            _ = term.recv() => { tracing::info!("SIGTERM: draining."); shutdown.advance(Phase::Draining); }
            _ = int.recv() => { tracing::info!("SIGINT: draining."); shutdown.advance(Phase::Draining); }
            _ = usr1.recv() => { tracing::info!("SIGUSR1: resetting latched alarms."); let _ = reset.send(()); }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn phases_only_advance_and_every_clone_sees_them() {
        let s = Shutdown::new();
        let t = s.clone();
        assert_eq!(t.phase(), Phase::Running);
        s.advance(Phase::Draining);
        assert!(t.draining() && !t.stopped());
        s.advance(Phase::Running);
        assert_eq!(t.phase(), Phase::Draining, "a phase never goes back");
        t.advance(Phase::Stopped);
        assert!(s.stopped());
    }

    #[test]
    fn awaiting_a_phase_resolves_when_it_is_reached() {
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .unwrap();
        let s = Shutdown::new();
        let mut w = s.clone();
        rt.block_on(async move {
            let h = tokio::spawn(async move { w.reached(Phase::Draining).await });
            tokio::task::yield_now().await;
            assert!(!h.is_finished());
            s.advance(Phase::Stopped);
            h.await.unwrap();
        });
    }
}
