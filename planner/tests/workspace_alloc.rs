//! A workspace keeps a planning cycle's buffers: once warm, preparing a snapshot of the same
//! size, and planning it through both stages, allocates a small fraction of what doing so from
//! nothing does (under 1/10 to prepare, under 1/16 for the whole cycle), and with the plan
//! handed back it allocates nothing at all on one thread, and on two two small blocks (the
//! search helper's jobs). Bytes are counted
//! by a global allocator over every thread (rayon's workers prepare too); this file holds one
//! test so that nothing else allocates meanwhile.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

use std::time::{Duration, Instant};

use planner::joint::StageTimes;
use planner::{ObstacleScope, Planner, PlannerConfig, RefineConfig, Weights, Workspace};

struct Counting;

static BYTES: AtomicU64 = AtomicU64::new(0);
static COUNT: AtomicU64 = AtomicU64::new(0);

// SAFETY: forwards to the system allocator; the counter is an atomic.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        BYTES.fetch_add(layout.size() as u64, Ordering::Relaxed);
        COUNT.fetch_add(1, Ordering::Relaxed);
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        BYTES.fetch_add(new_size as u64, Ordering::Relaxed);
        COUNT.fetch_add(1, Ordering::Relaxed);
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static ALLOC: Counting = Counting;

fn bytes_of(f: impl FnOnce()) -> u64 {
    let before = BYTES.load(Ordering::Relaxed);
    f();
    BYTES.load(Ordering::Relaxed) - before
}

#[test]
fn a_warm_workspace_prepares_without_reallocating_the_cycle() {
    // A synthetic family and an NGSIM episode: hundreds of obstacle poses per world.
    let mut snaps = vec![scenarios::synthetic::family("cut_in", 0).unwrap().snapshot];
    let f = &scenarios::ngsim_files()[0];
    snaps.push(scenarios::commonroad::load(f).unwrap().swap_remove(0).snapshot);
    let planner = Planner::new(PlannerConfig::default()).unwrap();
    let all = ipc_types::Behaviour::ALL;
    for snap in &snaps {
        let alone = bytes_of(|| drop(planner.prepare(snap).unwrap()));
        let mut ws = Workspace::new();
        for _ in 0..3 {
            let p = planner.prepare_in(snap, ObstacleScope::Candidates, None, all, &mut ws).unwrap();
            ws.recycle(p);
        }
        let warm = bytes_of(|| {
            let p = planner.prepare_in(snap, ObstacleScope::Candidates, None, all, &mut ws).unwrap();
            ws.recycle(p);
        });
        assert!(alone > 100_000, "preparing allocates {alone} B from nothing: too little to test anything");
        assert!(warm * 10 < alone, "a warm workspace still allocates {warm} B of the {alone} B a cold one does");

        // The whole cycle, the trajectory stage's buffers included.
        let (w, cfg) = (Weights::hand_set(), RefineConfig::default());
        let far = || Instant::now() + Duration::from_secs(3600);
        let cycle_alone = bytes_of(|| drop(planner.plan_until(snap, &w, &cfg, far(), &mut StageTimes::default())));
        for _ in 0..3 {
            let _ = planner.plan_until_in(snap, &w, &cfg, far(), &mut StageTimes::default(), &mut ws);
        }
        let cycle_warm =
            bytes_of(|| drop(planner.plan_until_in(snap, &w, &cfg, far(), &mut StageTimes::default(), &mut ws)));
        // The behaviour search's and the trajectory stage's buffers are kept too: without either
        // (about 110 KB and 65 KB on the paper workload) a warm cycle would fail this.
        assert!(
            cycle_warm * 16 < cycle_alone,
            "a warm workspace's cycle still allocates {cycle_warm} B of the {cycle_alone} B a cold one does"
        );
        eprintln!("prepare: {alone} -> {warm} B; whole cycle: {cycle_alone} -> {cycle_warm} B");

        // As the service plans (in its pool, handing each plan back once it is sent): a warm
        // cycle on one thread allocates nothing at all. What is left is rayon's: its queue of
        // jobs sent into the pool takes a new 1.5 KB block every 63 jobs (one job per cycle
        // here), so at most two in 64 cycles. On two threads, each cycle also boxes two jobs of a
        // hundred-odd bytes: the search's helper, spawned so that it may outlive the answer
        // (`Planner::plan_until_in_then`).
        for threads in [1, 2] {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            // A workspace of its own: the one above was warmed on the global pool's threads.
            let mut ws = Workspace::new();
            let mut cycle = || {
                let p =
                    pool.install(|| planner.plan_until_in(snap, &w, &cfg, far(), &mut StageTimes::default(), &mut ws));
                ws.recycle_plan(p.unwrap());
            };
            // Warm up with one of the pool's two threads held busy, as a descheduled vCPU would
            // be: the other then does every task of the search, and the second worker's buffers
            // are never touched. The cycles counted below, with both threads free, must still not
            // allocate: each worker's buffers are sized before the search, not when first needed.
            let (hold, started) = (Arc::new(AtomicBool::new(threads > 1)), Arc::new(AtomicBool::new(threads == 1)));
            if threads > 1 {
                let (h, st) = (hold.clone(), started.clone());
                pool.spawn(move || {
                    st.store(true, Ordering::SeqCst);
                    while h.load(Ordering::SeqCst) {
                        std::thread::yield_now();
                    }
                });
            }
            while !started.load(Ordering::SeqCst) {
                std::thread::yield_now();
            }
            for _ in 0..3 {
                cycle();
            }
            hold.store(false, Ordering::SeqCst);
            const CYCLES: u64 = 64;
            let (before, bytes_before) = (COUNT.load(Ordering::Relaxed), BYTES.load(Ordering::Relaxed));
            for _ in 0..CYCLES {
                cycle();
            }
            let count = COUNT.load(Ordering::Relaxed) - before;
            let bytes = BYTES.load(Ordering::Relaxed) - bytes_before;
            eprintln!("{threads} thread(s): {count} allocations, {bytes} B in {CYCLES} warm cycles");
            // Two jobs per cycle on two threads: the helper's ordering estimates and its tasks.
            let (jobs, job_bytes) = if threads == 1 { (0, 0) } else { (2 * CYCLES, 2 * CYCLES * 256) };
            assert!(
                count <= jobs + CYCLES / 32,
                "{count} allocations in {CYCLES} warm cycles on {threads} thread(s): some cycle allocates"
            );
            assert!(bytes <= job_bytes + 2 * 2048, "{bytes} B in {CYCLES} warm cycles on {threads} thread(s)");
        }
    }
}
