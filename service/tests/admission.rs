//! Admission: while one request is planned the others wait in order, at most `queue` of them and
//! `per_client` from any one client; beyond that the answer is `Busy` at once, and a request past
//! its client's deadline, or whose budget ran out while it waited, is `Expired` without being
//! planned. A client that floods the service cannot keep another client's request out.
//!
//! The planning step is a stand-in that takes 40 ms, so that requests pile up behind it; the
//! clients are raw iceoryx2 ports that send several requests without waiting for answers.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::thread;
use std::time::{Duration, Instant};

use ipc_types::{Plan, PlanOutcome, PlanResponse, Snapshot, monotonic_ns, read_reason, zeroed_in_place};
use planner::Weights;
use service::server::{PlanStep, Planned, Server, Settings};
use service::store::WeightsStore;
use transport::{Names, PlanPendingResponse};

const STEP: Duration = Duration::from_millis(40);

/// Takes `STEP` per plan, counts the plans begun and records the order it planned sequence
/// numbers in.
struct Slow {
    begun: Arc<AtomicU64>,
    order: Arc<Mutex<Vec<u64>>>,
}

/// Waits until the service has begun `n` plans (so the next requests pile up behind one).
fn until_begun(begun: &AtomicU64, n: u64) {
    let give_up = Instant::now() + Duration::from_secs(10);
    while begun.load(Ordering::SeqCst) < n {
        assert!(Instant::now() < give_up, "the service never began plan {n}");
        thread::sleep(Duration::from_millis(1));
    }
}

impl PlanStep for Slow {
    fn plan<T>(
        &mut self,
        snapshot: &Snapshot,
        w: &Weights,
        _: Instant,
        out: &mut Plan,
        answer: impl FnOnce(&Plan, Planned) -> T,
    ) -> T {
        self.begun.fetch_add(1, Ordering::SeqCst);
        thread::sleep(STEP);
        if let Ok(mut order) = self.order.lock() {
            order.push(snapshot.sequence);
        }
        *out = Plan { sequence: snapshot.sequence, weights_version: w.version, ..Plan::default() };
        answer(out, Ok(()).into())
    }
}

/// A client port of its own (one per thread: `ipc` ports stay on the thread that made them).
struct Raw {
    port: transport::PlanClientPort,
    to_server: transport::IpcNotifier,
    _services: (transport::PlanService, transport::EventService),
    _node: transport::IpcNode,
}

impl Raw {
    fn new(names: &Names, who: &str) -> Raw {
        let node = transport::node(who).unwrap();
        let plan = transport::plan_service(&node, names).unwrap();
        let port = plan.client_builder().create().unwrap();
        let events = transport::events(&node, &names.plan_to_server).unwrap();
        let to_server = transport::notifier(&events, &names.plan_to_server).unwrap();
        Raw { port, to_server, _services: (plan, events), _node: node }
    }

    /// Sends a request without waiting for its answer.
    fn send(&self, snapshot: &Snapshot, sequence: u64, budget_us: u64, deadline_ns: u64) -> (u64, PlanPendingResponse) {
        let mut sample = self.port.loan_uninit().unwrap();
        let r = zeroed_in_place(sample.payload_mut());
        r.snapshot = *snapshot;
        r.snapshot.sequence = sequence;
        r.init(budget_us);
        r.deadline_ns = deadline_ns;
        // SAFETY: zeroed in place, then written.
        let pending = unsafe { sample.assume_init() }.send().unwrap();
        self.to_server.notify().unwrap();
        (sequence, pending)
    }
}

/// Waits for each pending request's answer: (sequence, outcome, reason, sent_ns).
fn answers(pending: Vec<(u64, PlanPendingResponse)>) -> Vec<(u64, PlanOutcome, String, u64)> {
    let give_up = Instant::now() + Duration::from_secs(10);
    pending
        .into_iter()
        .map(|(seq, p)| {
            loop {
                if let Some(r) = p.receive().unwrap() {
                    let r: &PlanResponse = r.payload();
                    break (seq, PlanOutcome::from_code(r.outcome).unwrap(), read_reason(&r.reason), r.sent_ns);
                }
                assert!(Instant::now() < give_up, "no answer to request {seq}");
                thread::sleep(Duration::from_millis(1));
            }
        })
        .collect()
}

#[test]
fn requests_wait_in_order_up_to_a_bound_and_are_refused_at_once_beyond_it() {
    let name = format!("admission-{}", std::process::id());
    let names = Names::new(&name).unwrap();
    let (store, _, _) = WeightsStore::open(None, None).unwrap();
    let settings = Settings { queue: 3, per_client: 2, ..Settings::default() };
    let mut server = Server::new(&names, settings, Arc::new(store), None).unwrap();
    let (order, begun) = (Arc::new(Mutex::new(Vec::new())), Arc::new(AtomicU64::new(0)));
    let mut step = Slow { begun: begun.clone(), order: order.clone() };
    let snapshot = scenarios::synthetic::family("cut_in", 0).unwrap().snapshot;
    const LONG: u64 = 5_000_000;

    // Phase 1, two clients. A's first request is being planned when A floods (3 more) and B
    // sends one good request and one already past its deadline.
    let flooder = {
        let (names, snapshot, begun) = (names.clone(), snapshot.clone(), begun.clone());
        thread::spawn(move || {
            let a = Raw::new(&names, "flooder");
            let mut pending = vec![a.send(&snapshot, 100, LONG, 0)];
            until_begun(&begun, 1);
            pending.extend([101, 102, 103].map(|s| a.send(&snapshot, s, LONG, 0)));
            answers(pending)
        })
    };
    let other = {
        let (names, snapshot, begun) = (names.clone(), snapshot.clone(), begun.clone());
        thread::spawn(move || {
            let b = Raw::new(&names, "other");
            until_begun(&begun, 1);
            let pending = vec![b.send(&snapshot, 200, LONG, 0), b.send(&snapshot, 201, LONG, monotonic_ns() - 1)];
            answers(pending)
        })
    };
    let deadline = Instant::now() + Duration::from_secs(10);
    while !(flooder.is_finished() && other.is_finished()) && Instant::now() < deadline {
        if !server.poll(&mut step) {
            server.wait(Duration::from_millis(2));
        }
    }
    let a = flooder.join().unwrap();
    let b = other.join().unwrap();
    let outcome = |v: &[(u64, PlanOutcome, String, u64)], s: u64| v.iter().find(|x| x.0 == s).cloned().unwrap();

    assert_eq!(outcome(&a, 100).1, PlanOutcome::Planned);
    // A may have two waiting, not three: its third is refused, whatever order the service
    // received the two clients' requests in.
    assert_eq!((outcome(&a, 101).1, outcome(&a, 102).1), (PlanOutcome::Planned, PlanOutcome::Planned));
    let busy = outcome(&a, 103);
    assert_eq!(busy.1, PlanOutcome::Busy, "{}", busy.2);
    // B's request got in although A flooded; B's late one was refused unplanned.
    assert_eq!(outcome(&b, 200).1, PlanOutcome::Planned);
    let expired = outcome(&b, 201);
    assert_eq!(expired.1, PlanOutcome::Expired, "{}", expired.2);
    assert!(expired.2.contains("deadline"), "{}", expired.2);
    // Refusals went out at once: before the first of the waiting requests had been planned.
    let first_waiting_planned = [outcome(&a, 101).3, outcome(&a, 102).3, outcome(&b, 200).3].into_iter().min().unwrap();
    assert!(busy.3 < first_waiting_planned && expired.3 < first_waiting_planned);
    // Each client's requests were planned in the order it sent them; 201 and 103 never.
    let planned = order.lock().unwrap().clone();
    assert_eq!(planned.len(), 4, "{planned:?}");
    assert_eq!(planned[0], 100);
    let pos = |s: u64| planned.iter().position(|&x| x == s).unwrap();
    assert!(pos(101) < pos(102), "{planned:?}");

    // Phase 2: a request whose budget (20 ms, counted from receipt) runs out behind another
    // waiting request is answered `Expired` without being planned.
    order.lock().unwrap().clear();
    let waiter = {
        let (names, snapshot, begun) = (names.clone(), snapshot.clone(), begun.clone());
        thread::spawn(move || {
            let c = Raw::new(&names, "waiter");
            let mut pending = vec![c.send(&snapshot, 300, LONG, 0)];
            until_begun(&begun, 5);
            pending.push(c.send(&snapshot, 301, LONG, 0));
            pending.push(c.send(&snapshot, 302, 20_000, 0));
            answers(pending)
        })
    };
    while !waiter.is_finished() && Instant::now() < deadline + Duration::from_secs(10) {
        if !server.poll(&mut step) {
            server.wait(Duration::from_millis(2));
        }
    }
    let c = waiter.join().unwrap();
    assert_eq!((outcome(&c, 300).1, outcome(&c, 301).1), (PlanOutcome::Planned, PlanOutcome::Planned));
    let spent = outcome(&c, 302);
    assert_eq!(spent.1, PlanOutcome::Expired, "{}", spent.2);
    assert!(spent.2.contains("waited"), "{}", spent.2);
    assert_eq!(*order.lock().unwrap(), vec![300, 301]);
}
