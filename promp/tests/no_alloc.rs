//! The real-time path allocates nothing: `Evaluator::update` and `Basis::values` under a
//! counting global allocator.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicUsize, Ordering};

use mimic_promp::{Demo, Evaluator, FitOptions, ProMp};
use nalgebra::DMatrix;

struct Counting;

static ALLOCS: AtomicUsize = AtomicUsize::new(0);

thread_local! {
    // Only the test's own thread is counted (the test harness allocates on other threads).
    static TRACK: Cell<bool> = const { Cell::new(false) };
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if TRACK.with(|t| t.get()) {
            ALLOCS.fetch_add(1, Ordering::SeqCst);
        }
        // SAFETY: forwards the caller's layout to the system allocator unchanged.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` was allocated by `System.alloc` with this layout.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn update_does_not_allocate() {
    let demos: Vec<Demo> = (0..3)
        .map(|k| {
            let t: Vec<f64> = (0..100).map(|i| i as f64).collect();
            Demo::new(
                t,
                DMatrix::from_fn(100, 6, |r, c| (r as f64 * 0.05 + c as f64 + k as f64).sin()),
            )
            .unwrap()
        })
        .collect();
    let p = ProMp::fit(&demos, &FitOptions::default()).unwrap();
    let mut e = Evaluator::empty();
    e.configure_mean(&p).unwrap();
    let mut phi = [0.0; 18];
    TRACK.with(|t| t.set(true));
    let before = ALLOCS.load(Ordering::SeqCst);
    let mut acc = 0.0;
    for k in 0..10_000 {
        let z = k as f64 / 9_999.0;
        let (y, dy) = e.update(z);
        p.basis.values(z, &mut phi);
        acc += y[0] + dy[5] + phi[3];
    }
    let (y, _) = e.update(f64::NAN);
    let after = ALLOCS.load(Ordering::SeqCst);
    assert!(acc.is_finite() && y.iter().all(|v| v.is_finite()));
    assert_eq!(
        after - before,
        0,
        "the per-tick path allocated {} times",
        after - before
    );
    // The counter works: a heap allocation is seen.
    let v = std::hint::black_box(vec![1.0_f64; 8]);
    assert!(ALLOCS.load(Ordering::SeqCst) > after && v.len() == 8);
}
