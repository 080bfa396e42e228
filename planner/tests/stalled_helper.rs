//! A helper thread that stops in the middle of a task of the behaviour search (as a vCPU does
//! when the kernel gives its core to one of its own threads for milliseconds) does not hold up
//! the answer: past its deadline the search goes on without it, with what the helper found up
//! to then, and the plan is handed on while the helper is still stopped. The helper is stopped
//! for real, by a signal whose handler waits until the test lets it go, and it is let go only
//! once the answer has come (or after ten seconds, which fails the test). Nothing here is timed
//! except the spread of the moments the signal is sent.

use std::sync::atomic::{AtomicBool, AtomicI32, AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use planner::{Planner, PlannerConfig, Weights};
use scenarios::synthetic;

/// Whether a thread that takes the signal stays in its handler.
static HOLD: AtomicBool = AtomicBool::new(false);
/// Set while a thread is in the handler.
static STOPPED: AtomicBool = AtomicBool::new(false);
/// Signals handled to the end.
static HANDLED: AtomicUsize = AtomicUsize::new(0);

extern "C" fn stop_here(_: libc::c_int) {
    STOPPED.store(true, Ordering::SeqCst);
    while HOLD.load(Ordering::SeqCst) {
        let ts = libc::timespec { tv_sec: 0, tv_nsec: 100_000 };
        // SAFETY: nanosleep is async-signal-safe; a null remainder is allowed.
        unsafe { libc::nanosleep(&ts, std::ptr::null_mut()) };
    }
    STOPPED.store(false, Ordering::SeqCst);
    HANDLED.fetch_add(1, Ordering::SeqCst);
}

fn gettid() -> i32 {
    // SAFETY: gettid takes no arguments and cannot fail.
    unsafe { libc::syscall(libc::SYS_gettid) as i32 }
}

/// A thread's time on a CPU so far (`/proc/<pid>/task/<tid>/schedstat`).
fn on_cpu(tid: i32) -> Duration {
    let path = format!("/proc/self/task/{tid}/schedstat");
    let text = std::fs::read_to_string(&path).unwrap();
    Duration::from_nanos(text.split_whitespace().next().unwrap().parse().unwrap())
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

    // Without branch and bound every task costs all its candidates, so what the search costed
    // says whose results it used. Each task is one longitudinal profile with every lateral one:
    // its best feasible total, and the most candidates any task has.
    let all = prepared.all_costs();
    let mut task_best: std::collections::BTreeMap<(usize, u32), f64> = Default::default();
    let mut per_task: std::collections::BTreeMap<(usize, u32), usize> = Default::default();
    for (i, id) in all.ids.iter().enumerate() {
        let key = (id.behaviour.index(), id.lon);
        *per_task.entry(key).or_default() += 1;
        if all.feasible[i] {
            let total = w.dot(id.behaviour.index(), all.tensor(i));
            let e = task_best.entry(key).or_insert(f64::INFINITY);
            *e = e.min(total);
        }
    }
    let widest = per_task.values().copied().max().unwrap_or(0);
    let argmin_task = (full.id.behaviour.index(), full.id.lon);
    // The best any task but the argmin's has: an answer that used every task but the one the
    // helper was stopped in is at least this good.
    let runner_up = task_best.iter().filter(|(k, _)| **k != argmin_task).map(|(_, v)| *v).fold(f64::INFINITY, f64::min);

    let trials: u32 = if branch_and_bound { 60 } else { 20 };
    let handled_before = HANDLED.load(Ordering::SeqCst);
    let serving = AtomicUsize::new(usize::MAX);
    let (mut stopped_before_answer, mut cut, mut used_the_helpers) = (0, 0, 0);
    for trial in 0..trials {
        HOLD.store(true, Ordering::SeqCst);
        STOPPED.store(false, Ordering::SeqCst);
        serving.store(usize::MAX, Ordering::SeqCst);
        let answered = AtomicBool::new(false);
        // Without branch and bound, room for this thread to cost every task the helper has not
        // taken (the search alone takes about twice the 2-thread time), so that what it
        // answers shows whether the helper's results went into it.
        let deadline = Instant::now() + search * if branch_and_bound { 2 } else { 6 };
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
            let helper = tids[1 - serving.load(Ordering::SeqCst)].load(Ordering::SeqCst);
            if branch_and_bound {
                std::thread::sleep(search.mul_f64(at));
            } else {
                // When the helper has been on a CPU for that share of the search (rather than
                // after that much time), so that it has done its part of the search when
                // stopped, however much of its core the machine gives it.
                let (t0, ran0) = (Instant::now(), on_cpu(helper));
                while on_cpu(helper) - ran0 < search.mul_f64(at)
                    && !answered.load(Ordering::SeqCst)
                    && t0.elapsed() < search * 6
                {
                    std::thread::sleep(Duration::from_micros(100));
                }
            }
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
        // The signal handled before the next trial: sent after the answer, to an idle helper,
        // it may land only now, and held there (the next trial's hold) that helper would keep
        // the pool from starting the next search (rayon counts it as awake).
        let t0 = Instant::now();
        let sent = handled_before + trial as usize + 1;
        while HANDLED.load(Ordering::SeqCst) < sent && t0.elapsed() < Duration::from_secs(10) {
            std::thread::sleep(Duration::from_millis(1));
        }
        assert_eq!(HANDLED.load(Ordering::SeqCst), sent, "trial {trial}: the signal not handled in 10 s");
        let p = plan.unwrap();
        // A real candidate, costed on its own, no better than the argmin.
        let i = all.ids.iter().position(|id| *id == p.id).unwrap();
        let total = w.dot(p.id.behaviour.index(), all.tensor(i));
        assert!((total - p.total).abs() <= 1e-9 * total.abs().max(1.0), "{total} vs {}", p.total);
        assert!(p.total >= full.total);
        assert_eq!(p.trajectory, prepared.trajectory(p.id));
        // Left behind mid-task, the helper's results up to then are in the answer: all but the
        // rest of one task was costed, and the answer is at least as good as the best of every
        // task but the argmin's (it may be the one stopped in). Without them this thread's
        // share alone was costed; this misses only when this thread ran out of time.
        if !branch_and_bound && stopped_at_answer && p.fully_costed + widest >= full.fully_costed {
            assert!(p.total <= runner_up, "trial {trial}: {} above the runner-up task's {runner_up}", p.total);
            used_the_helpers += 1;
        }
        stopped_before_answer += u32::from(stopped_at_answer);
        cut += u32::from(p.cut);
    }
    eprintln!(
        "branch and bound {branch_and_bound}, search {search:?}: the helper stopped before the answer in \
         {stopped_before_answer} of {trials}, {cut} cut, {used_the_helpers} answers with all but one task costed"
    );
    if !branch_and_bound {
        // With the helper's results dropped none is: it has finished tasks before the signal.
        assert!(
            2 * used_the_helpers >= stopped_before_answer,
            "all but one task costed in {used_the_helpers} of the {stopped_before_answer} answers made while \
             the helper was stopped"
        );
    }
    // Otherwise the signal came too late to test anything. (On a loaded machine this thread
    // wakes late for the signal: beside two CPU hogs, 26 of 60 with branch and bound.)
    assert!(stopped_before_answer >= trials / 5, "stopped before the answer in {stopped_before_answer} of {trials}");
}
