//! A snapshot is encoded from what the table holds, not from its preallocated
//! capacity: with a million slots and a few hundred items, encoding one allocates about
//! the items' bytes. A copy of the table would allocate the whole capacity (at the
//! million-slot default, the likely cause of the resends a CI run's duplicates
//! showed). Checked with a global allocator that sums the bytes this thread
//! asks for.

use navrl_proto::{encode, Dims, F32s, TransitionBatch};
use navrl_replay::{ReplayConfig, ReplayState};
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

struct Summing;

static BYTES: AtomicUsize = AtomicUsize::new(0);

thread_local! {
    static ON: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

fn add(n: usize) {
    if ON.try_with(|c| c.get()).unwrap_or(false) {
        BYTES.fetch_add(n, Ordering::Relaxed);
    }
}

unsafe impl GlobalAlloc for Summing {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        add(l.size());
        unsafe { System.alloc(l) }
    }
    // Forwarded so that the million-slot table is calloc'd, not written page by page.
    unsafe fn alloc_zeroed(&self, l: Layout) -> *mut u8 {
        add(l.size());
        unsafe { System.alloc_zeroed(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        add(n);
        unsafe { System.realloc(p, l, n) }
    }
}

#[global_allocator]
static A: Summing = Summing;

const D: Dims = Dims { obs_dim: 64, act_dim: 2 };

fn batch(seqs: std::ops::Range<u64>) -> TransitionBatch {
    let n = (seqs.end - seqs.start) as usize;
    let v = |k: usize| F32s((0..k).map(|i| i as f32 * 0.01).collect());
    TransitionBatch {
        worker: "w".into(),
        epoch: 1,
        floor: 0,
        obs_dim: D.obs_dim as u32,
        act_dim: D.act_dim as u32,
        seq: seqs.collect(),
        policy_version: vec![1; n],
        env_slot: vec![0; n],
        step: vec![0; n],
        obs: v(D.obs_dim * n),
        next_obs: v(D.obs_dim * n),
        action: v(D.act_dim * n),
        prev_action: v(D.act_dim * n),
        reward: v(n),
        done: vec![0; n],
        truncated: vec![0; n],
        logp: F32s::default(),
        ..Default::default()
    }
}

#[test]
fn a_snapshot_of_a_million_slot_table_allocates_for_its_items_only() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = ReplayConfig { capacity: 1_000_000, data_dir: Some(dir.path().to_path_buf()), ..Default::default() };
    let (mut s, _) = ReplayState::open(cfg, D, 1).unwrap();
    for k in 0..4 {
        s.offer(None, &encode(&batch(k * 64..(k + 1) * 64)));
    }
    assert_eq!(s.table.len(), 256);
    ON.with(|c| c.set(true));
    let (_, body) = s.snapshot_body().expect("a snapshot body");
    ON.with(|c| c.set(false));
    let allocated = BYTES.load(Ordering::Relaxed);
    // The table's capacity in f32s alone: obs and next_obs of a million slots.
    let capacity_bytes = 1_000_000 * 2 * D.obs_dim * 4;
    let items_bytes = body.len();
    assert!(items_bytes > 256 * 2 * D.obs_dim * 4, "the body holds the items: {items_bytes} bytes");
    assert!(allocated < 4 * items_bytes + (1 << 20), "encoding allocated {allocated} bytes for a {items_bytes}-byte body (the capacity is {capacity_bytes} bytes)");
}
