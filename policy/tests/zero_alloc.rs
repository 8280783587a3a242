//! The robot's batch-1 decision (normalise + stack + encode + act) allocates nothing
//! on the heap once the policy is built: checked with a counting global allocator,
//! which counts the deciding thread's allocations only (libtest's own threads
//! allocate meanwhile: a full suite once saw 4).

use navrl_policy::obs::{raw_state, FrameStack, ObsInput, ScanView};
use navrl_policy::{Arch, Ddpg, Policy, Variant};
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

struct Counting;

static ALLOCS: AtomicUsize = AtomicUsize::new(0);

thread_local! {
    /// Set on the thread whose allocations count; const-initialised, so reading it
    /// never allocates.
    static COUNTING: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

fn count() {
    if COUNTING.try_with(|c| c.get()).unwrap_or(false) {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
    }
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        count();
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        count();
        unsafe { System.realloc(p, l, n) }
    }
}

#[global_allocator]
static A: Counting = Counting;

#[test]
fn batch_one_decision_does_not_allocate() {
    for variant in [Variant::Full, Variant::NoDr, Variant::NoGate, Variant::NoSmooth] {
        let arch = Arch { variant, ..Arch::default() };
        let d = Ddpg::<f32>::new(arch.clone(), Default::default(), 1);
        let mut policy = Policy::from_bundle(&d.export_policy(1), Some(&arch)).unwrap();
        let ranges: Vec<f32> = (0..180).map(|i| 0.5 + (i % 11) as f32 * 0.4).collect();
        let sd = arch.obs.state_dim();
        let (mut s, mut z) = (vec![0.0f32; sd], vec![0.0f32; arch.zdim()]);
        let mut stack = FrameStack::new(sd, arch.obs.frames);
        let mut prev = [0.0f32; 2];
        let mut step = |k: usize, prev: &mut [f32; 2]| {
            let scan = ScanView { angle_min: -3.14159, angle_increment: 0.0349, range_min: 0.0, range_max: 6.0, ranges: &ranges };
            let inp = ObsInput { pose: [k as f32 * 0.01, 1.0, 0.2], velocity: [0.4, 0.1], goal: [5.0, 5.0], target: [5.0, 5.0], scan, prev_action: *prev };
            raw_state(&arch.obs, &inp, &mut s);
            stack.push(&s, &mut z);
            *prev = policy.decide(&z, *prev);
        };
        for k in 0..10 {
            step(k, &mut prev);
        }
        let before = ALLOCS.load(Ordering::Relaxed);
        COUNTING.with(|c| c.set(true));
        for k in 10..1010 {
            step(k, &mut prev);
        }
        COUNTING.with(|c| c.set(false));
        let after = ALLOCS.load(Ordering::Relaxed);
        assert_eq!(after - before, 0, "{variant:?}: {} heap allocations in 1000 decisions", after - before);
        assert!(prev.iter().all(|v| v.is_finite()));
    }
}
