//! The raw recording's on-alert capture (`recording.raw = "on_alert"`): a raised or transient
//! alert keeps the raw data from `pre_alert_s` before its window to `post_alert_s` after it.

use std::sync::Arc;

use anyhow::Result;

use super::Output;
use crate::pipeline::alert::AlertKind;
use crate::pipeline::sources::Capture;
use crate::pipeline::track::Tracked;

pub struct AlertCapture {
    capture: Arc<Capture>,
    pre_ns: u64,
    post_ns: u64,
}

impl AlertCapture {
    pub fn new(capture: Arc<Capture>, pre_alert_s: f64, post_alert_s: f64) -> Self {
        Self {
            capture,
            pre_ns: (pre_alert_s * 1e9) as u64,
            post_ns: (post_alert_s * 1e9) as u64,
        }
    }
}

impl Output for AlertCapture {
    fn name(&self) -> &'static str {
        "raw capture"
    }

    fn tracked(&mut self, t: &Tracked, origin_ns: u64) -> Result<()> {
        if let Tracked::Alert(a) = t {
            if matches!(a.kind, AlertKind::Raised | AlertKind::Transient) {
                let at = |s: f64| origin_ns + (s.max(0.0) * 1e9) as u64;
                self.capture.keep(
                    at(a.start_s).saturating_sub(self.pre_ns),
                    at(a.end_s) + self.post_ns,
                );
            }
        }
        Ok(())
    }
}
