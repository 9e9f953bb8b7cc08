//! The CEEMDAN hot loop allocates nothing per ensemble member: with a warm workspace, a
//! decomposition with 32 members allocates exactly as often as one with 8.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

use rotorwatch::dsp::ceemdan::{CeemdanConfig, CeemdanPlan, CeemdanWorkspace};
use rotorwatch::dsp::emd::{SiftConfig, StopRule};
use rotorwatch::dsp::synth::{rotor_window, RotorWindowSpec};

struct Counting;
static ALLOCS: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.realloc(p, l, n) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn allocations(ensemble: usize, stop: StopRule) -> usize {
    let x = rotor_window(
        &RotorWindowSpec {
            len: 4096,
            ..Default::default()
        },
        3,
    )
    .signal;
    let cfg = CeemdanConfig {
        ensemble,
        threads: 1,
        max_imfs: Some(5),
        sift: SiftConfig {
            stop,
            ..Default::default()
        },
        ..Default::default()
    };
    let plan = CeemdanPlan::new(x.len(), cfg).unwrap();
    let mut ws = CeemdanWorkspace::default();
    // Warm: buffers grow to their working size on the first windows.
    for _ in 0..2 {
        plan.decompose_with(&x, &mut ws).unwrap();
    }
    let before = ALLOCS.load(Ordering::Relaxed);
    let d = plan.decompose_with(&x, &mut ws).unwrap();
    let used = ALLOCS.load(Ordering::Relaxed) - before;
    assert_eq!(d.count(), 5);
    drop(d);
    used
}

#[test]
fn allocations_do_not_grow_with_the_ensemble() {
    for stop in [StopRule::RILLING, StopRule::Sd(0.1), StopRule::SNumber(4)] {
        let (small, large) = (allocations(8, stop), allocations(32, stop));
        println!("{stop}: {small} allocations with 8 members, {large} with 32");
        assert_eq!(small, large, "{stop}: allocations grew with the ensemble");
    }
}
