//! Heap allocations of one planning cycle (behaviour and trajectory stage, 50 ms budget), on
//! the peer and paper workloads, from nothing and in a workspace kept from cycle to cycle with
//! the plan handed back (as the service plans): `cargo run --release -p bench --example
//! allocations`. Counted by a global allocator over every thread, rayon's included.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use planner::joint::StageTimes;
use planner::{Planner, RefineConfig, Weights, Workspace};

struct Counting;

static COUNT: AtomicU64 = AtomicU64::new(0);
static BYTES: AtomicU64 = AtomicU64::new(0);

// SAFETY: forwards to the system allocator; the counters are atomics.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        COUNT.fetch_add(1, Ordering::Relaxed);
        BYTES.fetch_add(layout.size() as u64, Ordering::Relaxed);
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        COUNT.fetch_add(1, Ordering::Relaxed);
        BYTES.fetch_add(new_size as u64, Ordering::Relaxed);
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static ALLOC: Counting = Counting;

const CYCLES: u64 = 200;

fn main() -> Result<(), String> {
    // As the service plans: each cycle inside a 2-thread pool, from outside it.
    let pool = rayon::ThreadPoolBuilder::new().num_threads(2).build().map_err(|e| e.to_string())?;
    for name in ["peer", "paper"] {
        let (snap, cfg) = bench::workloads::by_name(name).ok_or("no such workload")?;
        let planner = Planner::new(cfg).map_err(|e| e.to_string())?;
        let (w, rc) = (Weights::hand_set(), RefineConfig::default());
        for with_workspace in [false, true] {
            let (mut times, mut ws) = (StageTimes::default(), Workspace::new());
            let mut cycle = || {
                let deadline = Instant::now() + Duration::from_millis(50);
                pool.install(|| {
                    if with_workspace {
                        // As the service does: the plan's vectors go back once it is on the wire.
                        planner.plan_until_in(&snap, &w, &rc, deadline, &mut times, &mut ws).map(|p| ws.recycle_plan(p))
                    } else {
                        planner.plan_until(&snap, &w, &rc, deadline, &mut times).map(drop)
                    }
                })
            };
            for _ in 0..3 {
                cycle().map_err(|e| e.to_string())?;
            }
            let (n0, b0) = (COUNT.load(Ordering::Relaxed), BYTES.load(Ordering::Relaxed));
            for _ in 0..CYCLES {
                cycle().map_err(|e| e.to_string())?;
            }
            let (n1, b1) = (COUNT.load(Ordering::Relaxed), BYTES.load(Ordering::Relaxed));
            println!(
                "{name:<5} {:<14} {:>7.1} allocations, {:>8.1} KiB per cycle ({} in {CYCLES} cycles)",
                if with_workspace { "workspace" } else { "from nothing" },
                (n1 - n0) as f64 / CYCLES as f64,
                (b1 - b0) as f64 / CYCLES as f64 / 1024.0,
                n1 - n0
            );
        }
    }
    Ok(())
}
