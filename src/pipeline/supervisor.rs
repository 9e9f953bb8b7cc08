//! The supervisor of the worker pool: which worker is busy on which window since when, which
//! workers are stalled or dead and must be replaced, and which windows no worker should take
//! any more. A synchronous core ([`Supervisor::step`]) behind a mutex the workers and the app
//! share ([`WorkerTable`]); the pool (`analyzer::Pool::supervise`, on the app's timer) calls
//! `step` and spawns the replacements.
//!
//! - A worker busy on one window longer than the stall timeout is stalled: its window is
//!   recorded as failed, the worker gets a new generation (the stalled thread, when it wakes,
//!   sees it is retired and exits without reporting) and a replacement is spawned.
//! - A worker thread that ended while it should run (a panic outside the per-window guard) is
//!   dead: its window, if any, fails and it is replaced. A panic inside a window's analysis is
//!   caught by the worker itself and fails only that window.
//! - A failed (abandoned) window and every window already finished in order are not wanted:
//!   a replacement that reads them from the service history skips them.

use std::collections::BTreeSet;
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};

#[derive(Debug, Clone, Default)]
struct Slot {
    generation: u64,
    busy: Option<(u64, Instant)>,
}

/// A worker to spawn again, and the window that failed with the old one.
#[derive(Debug, Clone, PartialEq)]
pub struct Replacement {
    pub worker: usize,
    pub generation: u64,
    pub failed: Option<(u64, String)>,
}

#[derive(Debug)]
pub struct Supervisor {
    slots: Vec<Slot>,
    stall: Duration,
    finished_below: u64,
    abandoned: BTreeSet<u64>,
}

impl Supervisor {
    pub fn new(workers: usize, stall: Duration) -> Self {
        Self {
            slots: vec![Slot::default(); workers],
            stall,
            finished_below: 0,
            abandoned: BTreeSet::new(),
        }
    }

    pub fn workers(&self) -> usize {
        self.slots.len()
    }

    pub fn generation(&self, id: usize) -> u64 {
        self.slots[id].generation
    }

    /// Whether worker `id` of `generation` has been replaced.
    pub fn retired(&self, id: usize, generation: u64) -> bool {
        self.slots
            .get(id)
            .is_none_or(|s| s.generation != generation)
    }

    /// Whether window `seq` still needs a worker.
    pub fn wanted(&self, seq: u64) -> bool {
        seq >= self.finished_below && !self.abandoned.contains(&seq)
    }

    pub fn begin(&mut self, id: usize, generation: u64, seq: u64, now: Instant) {
        if !self.retired(id, generation) {
            self.slots[id].busy = Some((seq, now));
        }
    }

    pub fn end(&mut self, id: usize, generation: u64) {
        if !self.retired(id, generation) {
            self.slots[id].busy = None;
        }
    }

    /// Every window below `seq` is finished in order.
    pub fn finished_below(&mut self, seq: u64) {
        self.finished_below = self.finished_below.max(seq);
        self.abandoned = self.abandoned.split_off(&seq);
    }

    /// Finds stalled and dead workers (`dead[id]`: its thread ended) and retires them.
    pub fn step(&mut self, now: Instant, dead: &[bool]) -> Vec<Replacement> {
        let mut out = Vec::new();
        for (id, s) in self.slots.iter_mut().enumerate() {
            let stalled = s
                .busy
                .is_some_and(|(_, t)| now.saturating_duration_since(t) > self.stall);
            let died = dead.get(id).copied().unwrap_or(false);
            if !(stalled || died) {
                continue;
            }
            let failed = s.busy.take().map(|(seq, _)| {
                let why = if stalled {
                    format!(
                        "worker {id} stalled for more than {} s",
                        self.stall.as_secs_f64()
                    )
                } else {
                    format!("worker {id} died")
                };
                self.abandoned.insert(seq);
                (seq, why)
            });
            s.generation += 1;
            out.push(Replacement {
                worker: id,
                generation: s.generation,
                failed,
            });
        }
        out
    }
}

/// The supervisor shared between the app and the worker threads.
#[derive(Debug, Clone)]
pub struct WorkerTable(Arc<Mutex<Supervisor>>);

impl WorkerTable {
    pub fn new(s: Supervisor) -> Self {
        Self(Arc::new(Mutex::new(s)))
    }

    /// The supervisor; a poisoned lock (a panic while holding it) still gives its state, which
    /// every method leaves consistent.
    pub fn lock(&self) -> MutexGuard<'_, Supervisor> {
        self.0.lock().unwrap_or_else(|p| p.into_inner())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_stalled_worker_fails_its_window_and_is_retired() {
        let mut s = Supervisor::new(2, Duration::from_secs(5));
        let t0 = Instant::now();
        s.begin(0, 0, 3, t0);
        s.begin(1, 0, 4, t0);
        assert!(s
            .step(t0 + Duration::from_secs(4), &[false, false])
            .is_empty());
        s.end(1, 0);
        let r = s.step(t0 + Duration::from_secs(6), &[false, false]);
        assert_eq!(r.len(), 1);
        assert_eq!((r[0].worker, r[0].generation), (0, 1));
        let (seq, why) = r[0].failed.clone().unwrap();
        assert!(seq == 3 && why.contains("stalled"), "{why}");
        // The stalled thread is retired; its replacement is not; window 3 is no longer wanted.
        assert!(s.retired(0, 0) && !s.retired(0, 1) && !s.retired(1, 0));
        assert!(!s.wanted(3) && s.wanted(4));
        // The retired thread waking up changes nothing.
        s.end(0, 0);
        s.begin(0, 0, 5, t0);
        assert!(s
            .step(t0 + Duration::from_secs(100), &[false, false])
            .is_empty());
    }

    #[test]
    fn a_dead_worker_is_replaced_and_its_window_fails() {
        let mut s = Supervisor::new(2, Duration::from_secs(60));
        let t0 = Instant::now();
        s.begin(1, 0, 9, t0);
        let r = s.step(t0, &[true, true]);
        assert_eq!(
            r,
            vec![
                Replacement {
                    worker: 0,
                    generation: 1,
                    failed: None
                },
                Replacement {
                    worker: 1,
                    generation: 1,
                    failed: Some((9, "worker 1 died".into()))
                }
            ]
        );
        assert!(s.step(t0, &[false, false]).is_empty());
    }

    #[test]
    fn a_panicking_worker_thread_is_seen_dead_and_replaced() {
        let table = WorkerTable::new(Supervisor::new(1, Duration::from_secs(60)));
        let t = table.clone();
        let h = std::thread::spawn(move || {
            t.lock().begin(0, 0, 2, Instant::now());
            panic!("boom");
        });
        assert!(h.join().is_err());
        let r = table.lock().step(Instant::now(), &[true]);
        assert_eq!(r[0].failed.as_ref().map(|f| f.0), Some(2));
    }

    #[test]
    fn windows_finished_in_order_are_not_wanted() {
        let mut s = Supervisor::new(1, Duration::from_secs(60));
        s.finished_below(5);
        assert!(!s.wanted(4) && s.wanted(5));
        s.finished_below(3);
        assert!(!s.wanted(4), "never goes back");
    }
}
