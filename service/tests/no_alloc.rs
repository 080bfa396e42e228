//! The service's own request path — receive, check, queue, answer in a loaned response, hand the
//! record to the log — allocates nothing in the steady state. The planning step is replaced by
//! one that writes a ready plan (the planner's own work is not this path), and a counting global
//! allocator counts the serving thread's allocations only.
//!
//! iceoryx2 0.10 itself allocates twice per request on the server side (an `Arc` in
//! `Server::receive`, an `Rc` in `ActiveRequest::loan_uninit`), so the test measures a bare
//! iceoryx2 loop (receive, loan, send, wake) in the same run and asserts that the service's path
//! allocates exactly as often: not once more.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use ipc_types::{Plan, Snapshot};
use planner::Weights;
use service::log::{Limits, LogHandle, LogReader, Position};
use service::server::{PlanStep, Planned, Server, Settings};
use service::store::WeightsStore;

struct Counting;

thread_local! {
    static COUNT: Cell<u64> = const { Cell::new(0) };
}

// SAFETY: forwards to the system allocator; the counter is a plain thread-local cell.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let _ = COUNT.try_with(|c| c.set(c.get() + 1));
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        let _ = COUNT.try_with(|c| c.set(c.get() + 1));
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static ALLOC: Counting = Counting;

fn allocations() -> u64 {
    COUNT.with(|c| c.get())
}

/// Writes a plan made once beforehand, echoing the request's sequence.
struct Ready(Box<Plan>);

impl PlanStep for Ready {
    fn plan<T>(
        &mut self,
        snapshot: &Snapshot,
        w: &Weights,
        _: Instant,
        out: &mut Plan,
        answer: impl FnOnce(&Plan, Planned) -> T,
    ) -> T {
        *out = *self.0;
        out.sequence = snapshot.sequence;
        out.weights_version = w.version;
        answer(out, Ok(()).into())
    }
}

/// Allocations per request of iceoryx2's own receive → loan → send → wake, with a client on
/// another thread.
fn bare_iceoryx2_allocations_per_request(snapshot: &Snapshot) -> f64 {
    let name = format!("no-alloc-bare-{}", std::process::id());
    let names = transport::Names::new(&name).unwrap();
    let node = transport::node("bare-server").unwrap();
    let plan = transport::plan_service(&node, &names).unwrap();
    let server = plan.server_builder().create().unwrap();
    let to_server = transport::events(&node, &names.plan_to_server).unwrap();
    let listener = transport::listener(&to_server, &names.plan_to_server).unwrap();
    let to_clients = transport::events(&node, &names.to_clients).unwrap();
    let notifier = transport::notifier(&to_clients, &names.to_clients).unwrap();
    let n = 300u64;
    let client = {
        let (name, sequence) = (name.clone(), snapshot.sequence);
        std::thread::spawn(move || {
            let snapshot = scenarios::synthetic::family("cut_in", 0).unwrap().snapshot;
            assert_eq!(snapshot.sequence, sequence);
            let c = client::PlannerClient::connect(&name).unwrap();
            for i in 0..n {
                let mut r = c.request().unwrap();
                r.set_snapshot(&snapshot);
                r.ids(i, 1);
                assert_eq!(r.plan(Duration::from_millis(500)).unwrap().plan().sequence, i);
            }
        })
    };
    let (mut served, mut before) = (0, 0);
    while served < n {
        if served == 50 {
            before = allocations();
        }
        match server.receive().unwrap() {
            Some(req) => {
                let mut resp = req.loan_uninit().unwrap();
                let p = ipc_types::zeroed_in_place(resp.payload_mut());
                p.layout_version = ipc_types::LAYOUT_VERSION;
                p.plan.sequence = req.payload().snapshot.sequence;
                // SAFETY: zeroed in place.
                unsafe { resp.assume_init() }.send().unwrap();
                transport::wake(&notifier, *req.user_header());
                served += 1;
            }
            None => {
                let _ = listener.timed_wait(|_| {}, Duration::from_millis(5));
            }
        }
    }
    let per = (allocations() - before) as f64 / (n - 50) as f64;
    client.join().unwrap();
    per
}

#[test]
fn the_request_path_allocates_nothing() {
    let name = format!("no-alloc-{}", std::process::id());
    let dir = std::env::temp_dir().join(&name);
    let _ = std::fs::remove_dir_all(&dir);
    let names = transport::Names::new(&name).unwrap();
    let (store, _, _) = WeightsStore::open(None, None).unwrap();
    let log = LogHandle::start(&dir, Limits::default()).unwrap();
    let mut server = Server::new(&names, Settings::default(), Arc::new(store), Some(log)).unwrap();
    let ep = scenarios::synthetic::family("cut_in", 0).unwrap();
    let plan = planner::Planner::new(planner::PlannerConfig::default())
        .unwrap()
        .plan_joint(&ep.snapshot, &Weights::hand_set(), &planner::RefineConfig::default())
        .unwrap()
        .to_wire(0);
    let mut step = Ready(plan);

    const WARM: u64 = 100;
    const MEASURED: u64 = 500;
    let done = Arc::new(AtomicBool::new(false));
    let client = {
        let (name, done, snapshot) = (name.clone(), done.clone(), ep.snapshot.clone());
        std::thread::spawn(move || {
            let c = client::PlannerClient::connect(&name).unwrap();
            for i in 0..WARM + MEASURED {
                let mut r = c.request().unwrap();
                r.set_snapshot(&snapshot);
                r.ids(i, 1);
                let a = r.plan(Duration::from_millis(500)).unwrap();
                assert_eq!(a.plan().sequence, i);
            }
            done.store(true, Ordering::Relaxed);
        })
    };
    let mut served = 0;
    let mut before = None;
    while !done.load(Ordering::Relaxed) || served < WARM + MEASURED {
        if served == WARM && before.is_none() {
            before = Some(allocations());
        }
        if server.poll(&mut step) {
            served += 1;
        } else {
            server.wait(Duration::from_millis(5));
        }
        if served >= WARM + MEASURED {
            break;
        }
    }
    let during = allocations() - before.unwrap_or(0);
    client.join().unwrap();
    assert_eq!(served, WARM + MEASURED);
    let bare = bare_iceoryx2_allocations_per_request(&ep.snapshot);
    let ours = during as f64 / MEASURED as f64;
    eprintln!("allocations per request: the service's path {ours}, bare iceoryx2 {bare}");
    assert!(bare <= 2.0, "iceoryx2 itself allocates {bare} times per request (2 in 0.10)");
    assert_eq!(ours, bare, "the service's path allocates {ours} times per request, iceoryx2 alone {bare}");
    // And the records were handed over: every served request is in the log or counted as
    // dropped (the queue was full: its writer did not run in time on a loaded machine, and
    // planning never waits for it).
    let log = server.take_log().unwrap();
    let dropped = log.counters().dropped.load(Ordering::Relaxed);
    log.close();
    let records = LogReader::new(&dir, Position::default()).read_to_end().unwrap();
    eprintln!("{} records logged, {dropped} dropped", records.len());
    assert_eq!(records.len() as u64 + dropped, WARM + MEASURED);
    assert!(!records.is_empty());
    drop(server);
    let _ = std::fs::remove_dir_all(&dir);
}

/// The planning step reads its thread's scheduler times before and after each plan
/// (`PlannerStep`, outside the ready plan of the test above): that read allocates nothing either.
#[test]
fn reading_the_planning_threads_times_allocates_nothing() {
    let readable = transport::sched::ThreadTimes::now().is_some();
    let before = allocations();
    let mut read = 0;
    for _ in 0..100 {
        read += usize::from(transport::sched::ThreadTimes::now().is_some());
    }
    assert_eq!(allocations() - before, 0, "allocations in 100 reads ({read} of them read)");
    // It means something only where the kernel keeps the times (Linux with schedstat).
    assert_eq!(read, if readable { 100 } else { 0 });
    assert!(readable || !std::path::Path::new("/proc/thread-self/schedstat").exists());
}
