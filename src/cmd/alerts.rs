//! `rotorwatch alerts`: a separate-process consumer of a daemon's alert stream.

use std::time::{Duration, Instant};

use anyhow::Result;
use clap::Args;
use rotorwatch::ipc;
use rotorwatch::pipeline::alert::Alert;

#[derive(Args, Debug)]
pub struct AlertsArgs {
    #[arg(long, default_value = "rig1")]
    pub rig: String,
    /// Stop after this many alerts (default: run until killed).
    #[arg(value_parser = super::InRange(1u64, 1_000_000_000), long)]
    pub count: Option<u64>,
    /// Give up waiting for the service to appear after this many seconds (default: wait forever).
    #[arg(value_parser = super::InRange(0.0, 86400.0), long)]
    pub wait_s: Option<f64>,
}

pub fn run(a: AlertsArgs) -> Result<()> {
    if let Some(w) = a.wait_s {
        anyhow::ensure!(
            w.is_finite() && w >= 0.0,
            "--wait-s must be a number of seconds >= 0, got {w}"
        );
    }
    ipc::init_logging()?;
    let node = ipc::node(&format!(
        "rotorwatch-{}-alerts-{}",
        a.rig,
        std::process::id()
    ))?;
    let start = Instant::now();
    let mut said = false;
    let service = loop {
        if let Some(s) = ipc::open_alert_service(&node, &a.rig)? {
            break s;
        }
        if a.wait_s.is_some_and(|w| start.elapsed().as_secs_f64() > w) {
            anyhow::bail!(
                "no alert service {} after {} s",
                ipc::alert_service_name(&a.rig),
                a.wait_s.unwrap_or(0.0)
            );
        }
        if !said {
            said = true;
            eprintln!(
                "waiting for {} (no daemon of rig '{}' yet)",
                ipc::alert_service_name(&a.rig),
                a.rig
            );
        }
        std::thread::sleep(Duration::from_millis(100));
    };
    let subscriber = service
        .subscriber_builder()
        .create()
        .map_err(|e| ipc::err("alert subscriber", e))?;
    let events = ipc::event_service(&node, &ipc::alert_service_name(&a.rig))?;
    let listener = events
        .listener_builder()
        .create()
        .map_err(|e| ipc::err("alert listener", e))?;
    eprintln!("listening on {}", ipc::alert_service_name(&a.rig));
    let mut n = 0u64;
    let mut last_seq = 0u64;
    loop {
        while let Some(s) = subscriber
            .receive()
            .map_err(|e| ipc::err("receive alert", e))?
        {
            let m = *s.payload();
            // A restarted daemon starts its sequence again: print everything, in order received.
            if m.sequence == last_seq && m.sequence != 0 {
                continue;
            }
            last_seq = m.sequence;
            let line = match Alert::from_msg(&m) {
                Ok(alert) => alert.to_json().to_string(),
                Err(e) => {
                    eprintln!("skipped: {e}");
                    continue;
                }
            };
            // A closed stdout (| head) ends the process quietly: SIGPIPE is at its default.
            println!("{line}");
            n += 1;
            if a.count.is_some_and(|c| n >= c) {
                return Ok(());
            }
        }
        let _ = listener.timed_wait(|_| {}, Duration::from_millis(200));
    }
}
