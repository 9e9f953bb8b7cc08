//! What the daemon's per-window analysis allocates (a worker's `Analyzer::analyze`: CEEMDAN,
//! band selection, CWT orders, spectra, scalogram thumbnail, bearing envelope, revolutions),
//! counted over 10 windows after two warm ones. Not zero yet: about 400 allocations and 25.8 MB
//! a channel-window of 32768 samples (the decomposition's result 6.3 MB, the selection's and
//! orders' spectra most of the rest). The test holds that to a bound the old [48, n] scalogram
//! matrix (6.3 MB more) would break, and checks nothing grows with the run.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

use rotorwatch::dsp::analysis::WindowAnalyzer;
use rotorwatch::dsp::ceemdan::CeemdanConfig;
use rotorwatch::dsp::cwt::Morlet;
use rotorwatch::dsp::select::SelectConfig;
use rotorwatch::dsp::synth::{rotor_window, RotorWindowSpec};
use rotorwatch::monitor::BearingRules;
use rotorwatch::pipeline::analyzer::{Analyzer, WindowPlace};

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
fn the_per_window_analysis_allocates_a_bounded_and_steady_amount() {
    let spec = RotorWindowSpec::default();
    let cfg = CeemdanConfig { ensemble: 8, threads: 1, max_imfs: Some(10), ..Default::default() };
    let window = WindowAnalyzer::new(spec.len, spec.rate_hz, cfg, SelectConfig::default(), Morlet::default()).unwrap();
    let mut an = Analyzer::new(window, 1, true, vec![0.0], BearingRules::default());
    let windows: Vec<Vec<f64>> = (0..12).map(|k| rotor_window(&spec, 40 + k).signal).collect();
    let rev = (1e9 / spec.speed_hz) as u64;
    let marks: Vec<u64> = (0..140).map(|k| k * rev).collect();
    let mut per_window = Vec::new();
    for (k, x) in windows.iter().enumerate() {
        let at = WindowPlace { seq: k as u64, start_s: 0.0, end_s: 4.0, centre_ns: 2_000_000_000, marks: &marks, marks_from_speed: false };
        let (a0, b0) = (ALLOCS.load(Ordering::Relaxed), BYTES.load(Ordering::Relaxed));
        let r = an.analyze(0, "x", x, spec.rate_hz, spec.speed_hz * 60.0, &at);
        let (a1, b1) = (ALLOCS.load(Ordering::Relaxed), BYTES.load(Ordering::Relaxed));
        assert!(r.obs.quality.is_ok(), "{:?}", r.obs.quality);
        assert_eq!(r.scalogram.len(), 48 * 256, "the thumbnail is made");
        drop(r);
        if k >= 2 {
            per_window.push((a1 - a0, b1 - b0));
        }
    }
    let (allocs, bytes): (Vec<usize>, Vec<usize>) = per_window.iter().copied().unzip();
    println!("per channel-window after warming: allocations {allocs:?}, bytes {bytes:?}");
    let (lo, hi) = (*allocs.iter().min().unwrap(), *allocs.iter().max().unwrap());
    // The count follows the data a little (how many IMFs the selection weighs), not the run.
    assert!(hi <= lo + lo / 5, "allocations vary from window to window: {allocs:?}");
    let most = *bytes.iter().max().unwrap();
    assert!(most < 28 << 20, "{most} bytes a channel-window: something large is allocated per window again");
}

