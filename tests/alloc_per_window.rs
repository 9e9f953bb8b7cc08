//! What the daemon's per-window analysis allocates (a worker's `Analyzer::analyze_into`:
//! CEEMDAN, band selection, CWT orders, spectra, scalogram thumbnail, bearing envelope,
//! revolutions), counted over 10 windows after 10 warm ones (which see every speed and kind of marks the
//! counted ones do): nothing. The worker then hands on
//! a copy of the result (its orders, spectra, thumbnail, bearing lines and revolutions), whose
//! size is bounded here; and the result equals what a fresh analysis gives, to the bit.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

use rotorwatch::dsp::analysis::WindowAnalyzer;
use rotorwatch::dsp::ceemdan::CeemdanConfig;
use rotorwatch::dsp::cwt::Morlet;
use rotorwatch::dsp::select::SelectConfig;
use rotorwatch::dsp::synth::{rotor_window, RotorWindowSpec};
use rotorwatch::monitor::BearingRules;
use rotorwatch::pipeline::analyzer::{Analyzer, ChannelResult, WindowPlace};

struct Counting;
static ALLOCS: AtomicUsize = AtomicUsize::new(0);
static BYTES: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        BYTES.fetch_add(l.size(), Ordering::Relaxed);
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        BYTES.fetch_add(n, Ordering::Relaxed);
        unsafe { System.realloc(p, l, n) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn the_per_window_analysis_allocates_nothing_and_gives_what_a_fresh_one_does() {
    let spec = RotorWindowSpec::default();
    let cfg = CeemdanConfig {
        ensemble: 8,
        threads: 1,
        max_imfs: Some(10),
        ..Default::default()
    };
    let analyzer = || {
        let window = WindowAnalyzer::new(
            spec.len,
            spec.rate_hz,
            cfg.clone(),
            SelectConfig::default(),
            Morlet::default(),
        )
        .unwrap();
        Analyzer::new(window, 1, true, vec![0.0], BearingRules::default())
    };
    let (mut an, mut twin) = (analyzer(), analyzer());
    // The speed moves from window to window (as a measured speed does), so every plan that
    // follows it is re-planned each time.
    let windows: Vec<(f64, Vec<f64>)> = (0..20)
        .map(|k| {
            let speed_hz = spec.speed_hz * (1.0 + 0.002 * (k % 5) as f64);
            (
                speed_hz,
                rotor_window(
                    &RotorWindowSpec {
                        speed_hz,
                        ..spec.clone()
                    },
                    40 + k,
                )
                .signal,
            )
        })
        .collect();
    let mut out = ChannelResult::empty();
    let mut per_window = Vec::new();
    let mut handed = Vec::new();
    for (k, (speed_hz, x)) in windows.iter().enumerate() {
        let rev = (1e9 / speed_hz) as u64;
        let marks: Vec<u64> = (0..140).map(|j| j * rev).collect();
        let at = WindowPlace {
            seq: k as u64,
            start_s: 0.0,
            end_s: 4.0,
            centre_ns: 2_000_000_000,
            marks: &marks,
            marks_from_speed: k % 2 == 1,
        };
        let (a0, b0) = (
            ALLOCS.load(Ordering::Relaxed),
            BYTES.load(Ordering::Relaxed),
        );
        an.analyze_into(0, "x", x, spec.rate_hz, speed_hz * 60.0, &at, &mut out);
        let (a1, b1) = (
            ALLOCS.load(Ordering::Relaxed),
            BYTES.load(Ordering::Relaxed),
        );
        let copy = out.clone();
        let (a2, b2) = (
            ALLOCS.load(Ordering::Relaxed),
            BYTES.load(Ordering::Relaxed),
        );
        assert!(out.obs.quality.is_ok(), "{:?}", out.obs.quality);
        assert_eq!(out.scalogram.len(), 48 * 256, "the thumbnail is made");
        assert!(
            out.obs.bearing.is_some() && !out.revolutions.is_empty(),
            "the bearing and revolutions analyses ran"
        );
        if k >= 10 {
            per_window.push((a1 - a0, b1 - b0));
            handed.push((a2 - a1, b2 - b1));
        }
        // A second analyzer beside it making a fresh result each window (the band choice's
        // hysteresis gives both the same history): the same, to the bit (Debug prints every
        // f64 exactly), whatever the reused buffers held before.
        let fresh = twin.analyze(0, "x", x, spec.rate_hz, speed_hz * 60.0, &at);
        assert!(
            format!("{fresh:?}") == format!("{copy:?}"),
            "window {k}: the reused result differs from a fresh one"
        );
    }
    println!("per channel-window after warming: analysis (allocations, bytes) {per_window:?}; the copy handed on {handed:?}");
    assert!(
        per_window.iter().all(|&(n, b)| n == 0 && b == 0),
        "the analysis allocated: {per_window:?}"
    );
    // The copy: a fixed few buffers, the 48 x 256 thumbnail (48 kB) most of it.
    assert!(
        handed.iter().all(|&(n, b)| n <= 64 && b < 96 << 10),
        "{handed:?}"
    );
}
