//! Plant outputs: the alarm state and readings a control system or an API 670 style monitor
//! rack takes as Modbus TCP registers (opt-in, `[plant] modbus_tcp`).
//!
//! [`PlantTable`] is the synchronous core: [`PlantTable::step`] takes what the tracking stage
//! emits (judged windows and alerts) and keeps, per analysed channel, its levels, OK state and
//! last readings; [`PlantTable::coils`] and [`PlantTable::input_registers`] answer reads by
//! address. [`serve`] is the thin tokio-modbus loop around it; writing ON to the reset coil
//! does what SIGUSR1 does (clears latched alarms).
//!
//! Register map (addresses from 0; channel k is the k-th analysed channel, 0 <= k < 32):
//! - coil 0: reset (write ON: latched alarms cleared; reads OFF);
//! - coils 16 + 8k + {0, 1, 2, 3}: channel k at alert or danger, at danger, not OK, bearing
//!   alarm (alert or danger);
//! - input registers 16k + {0..8}: 0 level (0 learning, 1 normal, 2 alert, 3 danger),
//!   1 1X, 2 2X, 3 the 2X vector's change from its baseline, 4 the alert boundary in its
//!   direction (each an amplitude in hundredths of the channel's display unit, 0-pk: um, mm/s,
//!   m/s^2 or g; saturating at 65535), 5 speed (rpm), 6 the last judged window's sequence
//!   (low 16 bits), 7 units code (0 um, 1 mm/s, 2 m/s^2, 3 g, 4 other), 8 bearing level
//!   (codes as 0).
//!
//! Anything else reads as an illegal data address; only coil 0 may be written.

use std::net::SocketAddr;
use std::sync::{Arc, Mutex};

use tokio_modbus::{ExceptionCode, Request, Response};

use crate::monitor::Level;
use crate::pipeline::alert::AlertKind;
use crate::pipeline::track::Tracked;
use crate::units::{Quantity, Unit};

/// Coils and input registers per channel (the stride of its block).
pub const COIL_BASE: u16 = 16;
pub const COIL_STRIDE: u16 = 8;
pub const REG_STRIDE: u16 = 16;
/// Input registers with a meaning in each channel's block.
pub const REGS: u16 = 9;
pub const MAX_CHANNELS: usize = 32;
/// Amplitudes are registered in hundredths of the display unit.
pub const SCALE: f64 = 100.0;

#[derive(Debug, Clone, PartialEq)]
struct ChannelState {
    unit: Unit,
    level: Level,
    bearing: Level,
    ok: bool,
    amp_1x: f64,
    amp_2x: f64,
    deviation: f64,
    radius: f64,
    rpm: f64,
    window: u64,
}

/// What the plant reads, per analysed channel.
#[derive(Debug, Clone, PartialEq)]
pub struct PlantTable {
    names: Vec<String>,
    channels: Vec<ChannelState>,
}

fn level_code(l: Level) -> u16 {
    match l {
        Level::Learning => 0,
        Level::Normal => 1,
        Level::Alert => 2,
        Level::Danger => 3,
    }
}

fn units_code(u: &Unit) -> u16 {
    match (u.quantity, u.display().0) {
        (Quantity::Displacement, _) => 0,
        (Quantity::Velocity, _) => 1,
        (Quantity::Acceleration, "g") => 3,
        (Quantity::Acceleration, _) => 2,
        (Quantity::Other, _) => 4,
    }
}

impl PlantTable {
    /// The analysed channels with their units (at most [`MAX_CHANNELS`] are mapped).
    pub fn new(channels: &[(String, Unit)]) -> Self {
        let channels: Vec<_> = channels.iter().take(MAX_CHANNELS).cloned().collect();
        Self {
            names: channels.iter().map(|c| c.0.clone()).collect(),
            channels: channels
                .into_iter()
                .map(|(_, unit)| ChannelState {
                    unit,
                    level: Level::Learning,
                    bearing: Level::Learning,
                    ok: true,
                    amp_1x: 0.0,
                    amp_2x: 0.0,
                    deviation: 0.0,
                    radius: 0.0,
                    rpm: 0.0,
                    window: 0,
                })
                .collect(),
        }
    }

    /// Takes one output of the tracking stage.
    pub fn step(&mut self, t: &Tracked) {
        match t {
            Tracked::Window(w) => {
                for (c, a) in &w.channels {
                    let Some(k) = self.names.iter().position(|n| *n == c.name) else {
                        continue;
                    };
                    let s = &mut self.channels[k];
                    (s.level, s.bearing, s.ok, s.window, s.rpm) =
                        (a.level, a.bearing_level, a.ok, w.info.seq, w.info.speed_rpm);
                    if c.obs.quality.is_ok() {
                        (s.amp_1x, s.amp_2x) = (c.obs.v1.norm(), c.obs.v2.norm());
                        (s.deviation, s.radius) =
                            (a.deviation.unwrap_or(0.0), a.radius.unwrap_or(0.0));
                    }
                }
            }
            // A reset clears levels before the next window says anything.
            Tracked::Alert(a) if a.kind == AlertKind::Cleared => {
                if let Some(k) = self.names.iter().position(|n| *n == a.channel) {
                    let s = &mut self.channels[k];
                    if a.message.contains("bearing") {
                        s.bearing = s.bearing.min(Level::Normal);
                    } else {
                        s.level = s.level.min(Level::Normal);
                    }
                }
            }
            _ => {}
        }
    }

    fn coil(&self, addr: u16) -> Option<bool> {
        if addr == 0 {
            return Some(false);
        }
        let rel = addr.checked_sub(COIL_BASE)?;
        let s = self.channels.get((rel / COIL_STRIDE) as usize)?;
        match rel % COIL_STRIDE {
            0 => Some(s.level >= Level::Alert),
            1 => Some(s.level >= Level::Danger),
            2 => Some(!s.ok),
            3 => Some(s.bearing >= Level::Alert),
            _ => None,
        }
    }

    fn register(&self, addr: u16) -> Option<u16> {
        let s = self.channels.get((addr / REG_STRIDE) as usize)?;
        let amp = |v: f64| {
            let (_, k) = s.unit.display();
            (v * k * SCALE).round().clamp(0.0, 65535.0) as u16
        };
        Some(match addr % REG_STRIDE {
            0 => level_code(s.level),
            1 => amp(s.amp_1x),
            2 => amp(s.amp_2x),
            3 => amp(s.deviation),
            4 => amp(s.radius),
            5 => s.rpm.round().clamp(0.0, 65535.0) as u16,
            6 => (s.window & 0xffff) as u16,
            7 => units_code(&s.unit),
            8 => level_code(s.bearing),
            _ => return None,
        })
    }

    /// `n` coils from `addr`, or None when any is outside the map.
    pub fn coils(&self, addr: u16, n: u16) -> Option<Vec<bool>> {
        (0..n)
            .map(|i| addr.checked_add(i).and_then(|a| self.coil(a)))
            .collect()
    }

    /// `n` input registers from `addr`, or None when any is outside the map.
    pub fn input_registers(&self, addr: u16, n: u16) -> Option<Vec<u16>> {
        (0..n)
            .map(|i| addr.checked_add(i).and_then(|a| self.register(a)))
            .collect()
    }

    /// The answer to one request; `reset` is called for ON written to coil 0.
    pub fn answer(
        &self,
        req: Request<'_>,
        reset: impl FnOnce(),
    ) -> Result<Response, ExceptionCode> {
        match req {
            Request::ReadCoils(a, n) => self
                .coils(a, n)
                .map(Response::ReadCoils)
                .ok_or(ExceptionCode::IllegalDataAddress),
            Request::ReadInputRegisters(a, n) => self
                .input_registers(a, n)
                .map(Response::ReadInputRegisters)
                .ok_or(ExceptionCode::IllegalDataAddress),
            Request::WriteSingleCoil(0, on) => {
                if on {
                    reset();
                }
                Ok(Response::WriteSingleCoil(0, on))
            }
            Request::WriteSingleCoil(..) | Request::WriteMultipleCoils(..) => {
                Err(ExceptionCode::IllegalDataAddress)
            }
            _ => Err(ExceptionCode::IllegalFunction),
        }
    }
}

struct PlantService {
    table: Arc<Mutex<PlantTable>>,
    reset: tokio::sync::mpsc::UnboundedSender<()>,
    /// Holds the connection's place among `plant.max_connections` until it closes.
    _slot: Slot,
}

/// One of the server's connection places: taken at accept, given back when dropped.
struct Slot(Arc<std::sync::atomic::AtomicUsize>);

impl Slot {
    /// A place when fewer than `max` are taken.
    fn take(count: &Arc<std::sync::atomic::AtomicUsize>, max: usize) -> Option<Self> {
        use std::sync::atomic::Ordering;
        count
            .fetch_update(Ordering::AcqRel, Ordering::Acquire, |n| {
                (n < max).then_some(n + 1)
            })
            .ok()
            .map(|_| Self(count.clone()))
    }
}

impl Drop for Slot {
    fn drop(&mut self) {
        self.0.fetch_sub(1, std::sync::atomic::Ordering::AcqRel);
    }
}

impl tokio_modbus::server::Service for PlantService {
    type Request = Request<'static>;
    type Response = Response;
    type Exception = ExceptionCode;
    type Future = std::future::Ready<Result<Response, ExceptionCode>>;

    fn call(&self, req: Self::Request) -> Self::Future {
        let table = self
            .table
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        std::future::ready(table.answer(req, || {
            tracing::info!("Modbus: reset coil written, resetting latched alarms.");
            let _ = self.reset.send(());
        }))
    }
}

/// The plant output: the table the tracking stage's outputs update, served over Modbus TCP.
pub struct PlantOutput {
    table: Arc<Mutex<PlantTable>>,
    task: tokio::task::JoinHandle<std::io::Result<()>>,
}

impl PlantOutput {
    /// Listens on `addr` (errors name `plant.modbus_tcp`) and serves the table of `channels`
    /// to at most `max_connections` clients at once.
    pub async fn start(
        addr: SocketAddr,
        max_connections: usize,
        channels: &[(String, Unit)],
        reset: tokio::sync::mpsc::UnboundedSender<()>,
    ) -> anyhow::Result<Self> {
        use anyhow::Context;
        let listener = tokio::net::TcpListener::bind(addr)
            .await
            .with_context(|| format!("plant.modbus_tcp: cannot listen on {addr}"))?;
        tracing::info!(%addr, "Modbus TCP server listening (plant outputs).");
        let table = Arc::new(Mutex::new(PlantTable::new(channels)));
        let task = tokio::spawn(serve(listener, max_connections, table.clone(), reset));
        Ok(Self { table, task })
    }
}

impl super::Output for PlantOutput {
    fn name(&self) -> &'static str {
        "plant"
    }

    fn tracked(&mut self, t: &Tracked, _origin_ns: u64) -> anyhow::Result<()> {
        // A poisoned lock still holds a whole table: keep serving it.
        self.table
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
            .step(t);
        Ok(())
    }

    fn finish(self: Box<Self>, _end: &super::RunEnd) -> super::Finishing {
        self.task.abort();
        Box::pin(async {})
    }
}

/// Serves `table` on `listener` until the task is dropped, to at most `max_connections`
/// clients at once (one more is closed at accept, and the first refusal is logged); ON written
/// to coil 0 sends on `reset` (what SIGUSR1 does).
pub async fn serve(
    listener: tokio::net::TcpListener,
    max_connections: usize,
    table: Arc<Mutex<PlantTable>>,
    reset: tokio::sync::mpsc::UnboundedSender<()>,
) -> std::io::Result<()> {
    let server = tokio_modbus::server::tcp::Server::new(listener);
    let count = Arc::new(std::sync::atomic::AtomicUsize::new(0));
    let refused = std::sync::atomic::AtomicU64::new(0);
    let new_service = |peer: SocketAddr| {
        let Some(slot) = Slot::take(&count, max_connections) else {
            if refused.fetch_add(1, std::sync::atomic::Ordering::Relaxed) == 0 {
                tracing::warn!(%peer, max_connections, "Modbus connection refused: plant.max_connections are open (said once).");
            }
            return Ok(None);
        };
        Ok(Some(PlantService {
            table: table.clone(),
            reset: reset.clone(),
            _slot: slot,
        }))
    };
    let on_connected = |stream, peer| {
        let r = tokio_modbus::server::tcp::accept_tcp_connection(stream, peer, new_service);
        async move { r }
    };
    server
        .serve(
            &on_connected,
            |e| tracing::warn!(error = %e, "Modbus connection failed."),
        )
        .await
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::monitor::{Assessment, Observation, Vector};
    use crate::pipeline::analyzer::ChannelResult;
    use crate::pipeline::track::{TrackedWindow, WindowInfo};

    fn window(seq: u64, level: Level, ok: bool, amp2_m: f64) -> Tracked {
        let obs = Observation {
            window_seq: seq,
            start_s: 0.0,
            end_s: 4.0,
            rpm: 2000.0,
            v1: Vector::new(3e-6, 0.0),
            v2: Vector::new(0.0, amp2_m),
            v3: Vector::new(0.0, 0.0),
            fft_2x: 0.0,
            coherence_2x: 0.9,
            line_db_2x: 20.0,
            bearing: None,
            imfs: vec![],
            quality: if ok {
                Ok(())
            } else {
                Err(crate::monitor::QualityFault::Missing)
            },
        };
        let a = Assessment {
            level,
            ok,
            deviation: Some(0.5e-6),
            radius: Some(0.2e-6),
            baseline_2x: None,
            line_2x: true,
            bearing: None,
            bearing_level: Level::Normal,
            acceptance: None,
            seq_statistic: None,
            seq_change: None,
        };
        let info = WindowInfo {
            seq,
            start_s: 0.0,
            end_s: 4.0,
            end_ns: 0,
            speed_rpm: 2000.4,
            slope_rpm_per_s: None,
        };
        Tracked::Window(Box::new(TrackedWindow {
            info,
            state: crate::monitor::transient::MachineState::Steady,
            channels: vec![(ChannelResult::of("disk2_x", obs), a)],
            processing_s: 0.1,
            workers: vec![0],
        }))
    }

    #[test]
    fn the_map_reads_levels_and_scaled_readings_and_refuses_what_is_not_mapped() {
        let mut t = PlantTable::new(&[
            ("disk2_x".into(), Unit::metre()),
            ("acc".into(), Unit::parse("g")),
        ]);
        t.step(&window(70_000, Level::Danger, true, 1.234e-6));
        assert_eq!(t.coils(16, 4), Some(vec![true, true, false, false]));
        assert_eq!(
            t.coils(24, 4),
            Some(vec![false; 4]),
            "the second channel is still learning"
        );
        // 1X 3 um, 2X 1.234 um, change 0.5 um, boundary 0.2 um in hundredths of um.
        assert_eq!(
            t.input_registers(0, 9),
            Some(vec![
                3,
                300,
                123,
                50,
                20,
                2000,
                (70_000 & 0xffff) as u16,
                0,
                1
            ])
        );
        assert_eq!(t.input_registers(16 + 7, 1), Some(vec![3]), "g");
        assert_eq!(t.input_registers(9, 1), None);
        assert_eq!(t.coils(40, 1), None, "a third channel does not exist");
        assert_eq!(
            t.answer(Request::WriteSingleCoil(17, true), || panic!("no reset")),
            Err(ExceptionCode::IllegalDataAddress)
        );
        assert_eq!(
            t.answer(Request::ReadHoldingRegisters(0, 1), || ()),
            Err(ExceptionCode::IllegalFunction)
        );
        // Saturation rather than wrap-around.
        t.step(&window(1, Level::Alert, true, 1e-3));
        assert_eq!(t.input_registers(2, 1), Some(vec![65535]));
        // Bad data: not OK, the last good readings kept.
        t.step(&window(2, Level::Alert, false, 0.0));
        assert_eq!(
            (t.coils(18, 1), t.input_registers(2, 1)),
            (Some(vec![true]), Some(vec![65535]))
        );
    }

    #[test]
    fn the_reset_coil_resets_and_a_cleared_alert_lowers_the_level_at_once() {
        let mut t = PlantTable::new(&[("disk2_x".into(), Unit::metre())]);
        t.step(&window(5, Level::Danger, true, 1e-6));
        let mut reset = false;
        assert_eq!(
            t.answer(Request::WriteSingleCoil(0, true), || reset = true),
            Ok(Response::WriteSingleCoil(0, true))
        );
        assert!(reset);
        let mut cleared =
            crate::pipeline::alert::Alert::failed_window(1, "r", 5, 0.0, 4.0, Level::Normal, "", 0);
        (cleared.kind, cleared.channel, cleared.message) = (
            AlertKind::Cleared,
            "disk2_x".into(),
            "disk2_x: latched alarm reset".into(),
        );
        t.step(&Tracked::Alert(cleared));
        assert_eq!(t.coils(16, 2), Some(vec![false, false]));
        assert_eq!(t.coils(0, 1), Some(vec![false]), "the reset coil reads OFF");
    }

    #[test]
    fn a_bare_port_is_loopback() {
        use crate::config::listen_addr;
        assert_eq!(
            listen_addr("plant.modbus_tcp", "5020").unwrap(),
            "127.0.0.1:5020".parse().unwrap()
        );
        assert_eq!(
            listen_addr("plant.modbus_tcp", "0.0.0.0:502").unwrap(),
            "0.0.0.0:502".parse().unwrap()
        );
        assert!(listen_addr("plant.modbus_tcp", "plc")
            .unwrap_err()
            .contains("plant.modbus_tcp"));
    }
}
