//! A helper thread that stops in the middle of a task of the behaviour search (as a vCPU does
//! when the kernel gives its core to one of its own threads for milliseconds) does not hold up
//! the answer: past its deadline the search goes on without it, and the plan is handed on
//! while the helper is still stopped. The helper is stopped for real, by a signal whose handler
//! waits until the test lets it go, and it is let go only once the answer has come (or after
//! ten seconds, which fails the test). Nothing here is timed except the spread of the moments
//! the signal is sent.

use std::sync::atomic::{AtomicBool, AtomicI32, AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use planner::{Planner, PlannerConfig, Weights};
use scenarios::synthetic;

/// Whether a thread that takes the signal stays in its handler.
static HOLD: AtomicBool = AtomicBool::new(false);
/// Set while a thread is in the handler.
static STOPPED: AtomicBool = AtomicBool::new(false);

extern "C" fn stop_here(_: libc::c_int) {
    STOPPED.store(true, Ordering::SeqCst);
    while HOLD.load(Ordering::SeqCst) {
        let ts = libc::timespec { tv_sec: 0, tv_nsec: 100_000 };
        // SAFETY: nanosleep is async-signal-safe; a null remainder is allowed.
        unsafe { libc::nanosleep(&ts, std::ptr::null_mut()) };
    }
    STOPPED.store(false, Ordering::SeqCst);
}

fn gettid() -> i32 {
    // SAFETY: gettid takes no arguments and cannot fail.
    unsafe { libc::syscall(libc::SYS_gettid) as i32 }
}

#[test]
fn a_helper_stopped_mid_search_does_not_hold_up_the_answer() {
    // SAFETY: installs a handler that only touches atomics and sleeps (async-signal-safe);
    // SIGUSR1 is sent by this test alone.
    unsafe {
        let mut sa: libc::sigaction = std::mem::zeroed();
        sa.sa_sigaction = stop_here as extern "C" fn(libc::c_int) as usize;
        sa.sa_flags = libc::SA_RESTART;
        libc::sigemptyset(&mut sa.sa_mask);
        assert_eq!(libc::sigaction(libc::SIGUSR1, &sa, std::ptr::null_mut()), 0);
    }
    static TIDS: [AtomicI32; 2] = [AtomicI32::new(0), AtomicI32::new(0)];
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .start_handler(|i| TIDS[i].store(gettid(), Ordering::SeqCst))
        .build()
        .unwrap();
    // Without branch and bound there is no ordering phase, and every candidate is costed: the
    // search is all tasks, a wide window to stop the helper in. With it (the default) the
    // helper may be stopped in an ordering estimate too.
    for branch_and_bound in [false, true] {
        stopped_mid_search(&pool, &TIDS, branch_and_bound);
    }
}

fn stopped_mid_search(pool: &rayon::ThreadPool, tids: &[AtomicI32; 2], branch_and_bound: bool) {
    let planner = Planner::new(PlannerConfig { branch_and_bound, ..PlannerConfig::default() }).unwrap();
    let ep = synthetic::family("cut_in", 0).unwrap();
    let w = Weights::hand_set();
    let prepared = pool.install(|| planner.prepare(&ep.snapshot)).unwrap();
    let full = pool.install(|| prepared.argmin(&w)).unwrap();
    let mut t = [0.0; 3].map(|_| {
        let t0 = Instant::now();
        pool.install(|| prepared.argmin(&w)).unwrap();
        t0.elapsed()
    });
    t.sort();
    let search = t[1];

    let trials: u32 = if branch_and_bound { 60 } else { 20 };
    let serving = AtomicUsize::new(usize::MAX);
    let (mut stopped_before_answer, mut cut) = (0, 0);
    for trial in 0..trials {
        HOLD.store(true, Ordering::SeqCst);
        STOPPED.store(false, Ordering::SeqCst);
        serving.store(usize::MAX, Ordering::SeqCst);
        let answered = AtomicBool::new(false);
        let deadline = Instant::now() + search * 2;
        let (plan, stopped_at_answer) = std::thread::scope(|s| {
            let planning = s.spawn(|| {
                pool.install(|| {
                    serving.store(rayon::current_thread_index().unwrap(), Ordering::SeqCst);
                    prepared.argmin_until_or_then(&w, Some(deadline), Some(deadline), |plan| {
                        let stopped = STOPPED.load(Ordering::SeqCst) && HOLD.load(Ordering::SeqCst);
                        answered.store(true, Ordering::SeqCst);
                        (plan, stopped)
                    })
                })
            });
            while serving.load(Ordering::SeqCst) == usize::MAX {
                std::thread::yield_now();
            }
            // Spread over the search's first 80 %; with branch and bound, three in four over its
            // first 20 %, where the ordering estimates are.
            let at = match (branch_and_bound, trial % 4) {
                (true, 1..) => 0.2 * f64::from(trial) / f64::from(trials),
                _ => 0.1 + 0.7 * f64::from(trial) / f64::from(trials),
            };
            std::thread::sleep(search.mul_f64(at));
            let helper = tids[1 - serving.load(Ordering::SeqCst)].load(Ordering::SeqCst);
            // SAFETY: signals a thread of this process's pool, whose handler is installed above.
            let sent = unsafe { libc::syscall(libc::SYS_tgkill, libc::getpid(), helper, libc::SIGUSR1) };
            assert_eq!(sent, 0);
            let t0 = Instant::now();
            while !answered.load(Ordering::SeqCst) && t0.elapsed() < Duration::from_secs(10) {
                std::thread::sleep(Duration::from_millis(1));
            }
            let in_time = answered.load(Ordering::SeqCst);
            HOLD.store(false, Ordering::SeqCst);
            let out = planning.join().unwrap();
            assert!(in_time, "trial {trial}: no answer in 10 s with the helper stopped");
            out
        });
        // The helper out of its handler before the next trial (it may have been stopped while
        // idle, which the search does not wait for).
        let t0 = Instant::now();
        while STOPPED.load(Ordering::SeqCst) && t0.elapsed() < Duration::from_secs(10) {
            std::thread::sleep(Duration::from_millis(1));
        }
        let p = plan.unwrap();
        // A real candidate, costed on its own, no better than the argmin.
        let all = prepared.all_costs();
        let i = all.ids.iter().position(|id| *id == p.id).unwrap();
        let total = w.dot(p.id.behaviour.index(), all.tensor(i));
        assert!((total - p.total).abs() <= 1e-9 * total.abs().max(1.0), "{total} vs {}", p.total);
        assert!(p.total >= full.total);
        assert_eq!(p.trajectory, prepared.trajectory(p.id));
        stopped_before_answer += u32::from(stopped_at_answer);
        cut += u32::from(p.cut);
    }
    eprintln!(
        "branch and bound {branch_and_bound}, search {search:?}: the helper stopped before the answer in \
         {stopped_before_answer} of {trials}, {cut} cut"
    );
    // Otherwise the signal came too late to test anything. (On a loaded machine this thread
    // wakes late for the signal: beside two CPU hogs, 26 of 60 with branch and bound.)
    assert!(stopped_before_answer >= trials / 5, "stopped before the answer in {stopped_before_answer} of {trials}");
}
