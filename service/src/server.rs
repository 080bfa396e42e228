//! The planning thread: plan requests in, answers out, within each request's budget.
//!
//! A request is read where the client wrote it (shared memory) and answered into a loaned
//! response. Requests that arrive while one is planned wait in arrival order, at most
//! [`Settings::queue`] of them and [`Settings::per_client`] per client (so one client cannot
//! starve the others); beyond that they are answered `Busy` at once, and a request whose own
//! deadline has passed, or whose budget was spent waiting, `Expired`. The budget counts from
//! receipt: the planner is given what is left of it less [`Settings::reserve_us`] for
//! answering, and is anytime (`planner::Planner::plan_until`).
//!
//! The request path — receive, check, queue, answer, hand the record to the log — allocates
//! nothing in the steady state (`tests/no_alloc.rs`); the planning step is a parameter
//! ([`PlanStep`]) so that path can be measured on its own.

use std::collections::VecDeque;
use std::fmt::Write as _;
use std::sync::Arc;
use std::time::{Duration, Instant};

use hdrhistogram::Histogram;
use ipc_types::{
    CopyUsed, LAYOUT_VERSION, Plan, PlanOutcome, PlanResponse, ReasonWriter, Snapshot, monotonic_ns, zeroed_in_place,
};
use planner::Weights;
use transport::{
    IpcListener, IpcNode, IpcNotifier, Names, PlanActiveRequest, PlanServerPort, PlanService, TransportError,
};

use crate::log::LogHandle;
use crate::store::WeightsStore;

/// Why the planning thread could not start.
#[derive(Debug, thiserror::Error)]
pub enum ServerError {
    #[error(transparent)]
    Transport(#[from] TransportError),
    #[error("latency histogram: {0}")]
    Histogram(#[from] hdrhistogram::CreationError),
}

/// How the planning thread serves.
#[derive(Debug, Clone)]
pub struct Settings {
    /// Requests that may wait while one is planned.
    pub queue: usize,
    /// Of those, from one client.
    pub per_client: usize,
    /// The budget of a request that gives none, µs.
    pub default_budget_us: u64,
    /// The largest budget honoured, µs.
    pub max_budget_us: u64,
    /// Kept back from each budget for answering, µs.
    pub reserve_us: u64,
    /// Busy-poll instead of waiting on events.
    pub spin: bool,
}

impl Default for Settings {
    fn default() -> Self {
        Settings {
            queue: 8,
            per_client: 2,
            default_budget_us: 20_000,
            max_budget_us: 1_000_000,
            reserve_us: 250,
            spin: false,
        }
    }
}

/// Why planning produced no plan.
#[derive(Debug)]
pub enum PlanFailure {
    /// The snapshot is malformed (the client's fault).
    Invalid(planner::PlanError),
    /// No plan could be made.
    Failed(planner::PlanError),
    /// No plan could be made by the deadline.
    Late(planner::PlanError),
}

/// What a planning step did: the plan's fate (the plan itself is in the step's `out`) and the
/// planning thread's scheduler times while it planned.
#[derive(Debug)]
pub struct Planned {
    pub result: Result<(), PlanFailure>,
    /// Zero where the step does not measure them.
    pub thread_times: transport::sched::ThreadTimes,
}

impl From<Result<(), PlanFailure>> for Planned {
    /// Without scheduler times.
    fn from(result: Result<(), PlanFailure>) -> Self {
        Planned { result, thread_times: transport::sched::ThreadTimes::default() }
    }
}

/// The planning step: plans `snapshot` with `weights` by `deadline` into `out` (every field),
/// and hands `out` and what became of the plan to `answer` as soon as the plan is made, before
/// any clean-up of its own; returns what `answer` returns.
pub trait PlanStep {
    fn plan<T>(
        &mut self,
        snapshot: &Snapshot,
        weights: &Weights,
        deadline: Instant,
        out: &mut Plan,
        answer: impl FnOnce(&Plan, Planned) -> T,
    ) -> T;
}

/// The planner on its own thread pool, with what it learned of the trajectory stage's cost and
/// the planning thread's workspace (the cycle's buffers, refilled request after request).
pub struct PlannerStep {
    pub planner: planner::Planner,
    pub pool: std::sync::Arc<rayon::ThreadPool>,
    pub refine: planner::RefineConfig,
    pub times: planner::joint::StageTimes,
    pub workspace: planner::Workspace,
    /// `--rt-priority`: the serving thread stays at it, the others are raised for each plan.
    pub rt: Option<Realtime>,
}

/// The planning threads' real-time priority. The serving thread keeps it throughout: between
/// requests it blocks on its listener. The pool's other threads (`helpers`) hold it only while
/// a plan is made: a rayon worker out of work spins for a while before it sleeps, and at a
/// real-time priority that spinning keeps every normal thread off its core, the client waiting
/// for this answer among them (`bench/README.md`). While they plan, the kernel's own threads
/// cannot take their cores from them.
#[derive(Debug, Clone)]
pub struct Realtime {
    pub priority: u8,
    /// Thread ids of the pool's threads (from [`transport::sched::thread_id`]); the serving
    /// thread takes its own out ([`Realtime::serve_from_here`]).
    pub helpers: Vec<i32>,
}

impl Realtime {
    /// Called on the serving thread: keeps it real-time and lowers the others until a plan.
    pub fn serve_from_here(&mut self) {
        let me = transport::sched::thread_id();
        self.helpers.retain(|&t| t != me);
        self.set_helpers(None);
    }

    /// Raises (`Some`) or lowers (`None`) the helpers; no heap. A refusal (the permission was
    /// checked at start, so it should not come) leaves them as they were: they still plan.
    fn set_helpers(&self, priority: Option<u8>) {
        for &t in &self.helpers {
            if let Err(e) = transport::sched::set_priority_of(t, priority) {
                tracing::warn!("planning thread {t}: {e}");
            }
        }
    }
}

impl PlanStep for PlannerStep {
    fn plan<T>(
        &mut self,
        snapshot: &Snapshot,
        weights: &Weights,
        deadline: Instant,
        out: &mut Plan,
        answer: impl FnOnce(&Plan, Planned) -> T,
    ) -> T {
        let (planner, refine, times, ws, rt) =
            (&self.planner, &self.refine, &mut self.times, &mut self.workspace, &self.rt);
        if let Some(rt) = rt {
            rt.set_helpers(Some(rt.priority));
        }
        let finish = |joint: Result<planner::JointPlan, planner::PlanError>, thread_times| {
            // Before the answer is sent: the client may be woken on a helper's core.
            if let Some(rt) = rt {
                rt.set_helpers(None);
            }
            let (result, joint) = match joint {
                Ok(j) => {
                    let _span = tracing::debug_span!("wire").entered();
                    j.write_wire(snapshot.sequence, out);
                    (Ok(()), Some(j))
                }
                Err(e @ planner::PlanError::InvalidSnapshot(_)) => (Err(PlanFailure::Invalid(e)), None),
                Err(e @ planner::PlanError::Deadline(_)) => (Err(PlanFailure::Late(e)), None),
                Err(e) => (Err(PlanFailure::Failed(e)), None),
            };
            (answer(out, Planned { result, thread_times }), joint)
        };
        let times_since = |before: Option<transport::sched::ThreadTimes>| {
            before.zip(transport::sched::ThreadTimes::now()).map(|(a, b)| b.since(a)).unwrap_or_default()
        };
        let (answered, joint) = if self.pool.current_thread_index().is_some() {
            // On one of the pool's threads (the service's serving thread is one): the answer
            // goes out from inside the plan, before the pool's other threads are waited for. One
            // that the kernel stopped in a task of the search then delays the next request's
            // start, not this answer.
            let before = transport::sched::ThreadTimes::now();
            planner.plan_until_in_then(snapshot, weights, refine, deadline, times, ws, |joint| {
                finish(joint, times_since(before))
            })
        } else {
            // Elsewhere: planned in the pool (its times read on its thread), answered here.
            let (joint, thread_times) = self.pool.install(|| {
                let before = transport::sched::ThreadTimes::now();
                let joint = planner.plan_until_in(snapshot, weights, refine, deadline, times, ws);
                (joint, times_since(before))
            });
            finish(joint, thread_times)
        };
        // Its vectors are the next plan's.
        if let Some(j) = joint {
            ws.recycle_plan(j);
        }
        answered
    }
}

/// Counts of one stats interval (and of the whole run, for the final line).
#[derive(Debug, Clone, Default)]
pub struct Counts {
    pub requests: u64,
    pub planned: u64,
    pub busy: u64,
    pub expired: u64,
    pub invalid: u64,
    pub failed: u64,
    pub late: u64,
    /// Answers sent after their budget.
    pub misses: u64,
    /// Answers that could not be sent (the client had gone).
    pub unsent: u64,
    /// Major page faults of the serving thread while it planned (each a read from disk).
    pub major_faults: u64,
}

/// Latencies and counts, reset by each stats line.
pub struct Stats {
    pub counts: Counts,
    pub total: Counts,
    /// Receipt to answer, µs.
    pub latency: Histogram<u64>,
}

impl Stats {
    fn new() -> Result<Self, hdrhistogram::CreationError> {
        // Bounds fixed up front (1 µs to 60 s): recording never allocates.
        let latency = Histogram::new_with_bounds(1, 60_000_000, 3)?;
        Ok(Stats { counts: Counts::default(), total: Counts::default(), latency })
    }
}

struct Waiting {
    request: PlanActiveRequest,
    received: Instant,
    received_ns: u64,
}

/// The planning thread's ports and state.
pub struct Server {
    settings: Settings,
    // Ports drop before the node that owns them.
    server: PlanServerPort,
    listener: IpcListener,
    to_clients: IpcNotifier,
    _plan: PlanService,
    _events: (transport::EventService, transport::EventService),
    node: IpcNode,
    store: Arc<WeightsStore>,
    log: Option<LogHandle>,
    queue: VecDeque<Waiting>,
    scratch: Box<Plan>,
    pub stats: Stats,
}

impl Server {
    /// Creates the plan service's ports under `names` (opening the services if they exist).
    pub fn new(
        names: &Names,
        settings: Settings,
        store: Arc<WeightsStore>,
        log: Option<LogHandle>,
    ) -> Result<Self, ServerError> {
        let node = transport::node("planner-service")?;
        let plan = transport::plan_service(&node, names)?;
        let server = plan.server_builder().create().map_err(|e| transport::port_err(&names.plan, e))?;
        let to_server = transport::events(&node, &names.plan_to_server)?;
        let listener = transport::listener(&to_server, &names.plan_to_server)?;
        let to_clients_service = transport::events(&node, &names.to_clients)?;
        let to_clients = transport::notifier(&to_clients_service, &names.to_clients)?;
        let queue = VecDeque::with_capacity(settings.queue + 1);
        Ok(Server {
            settings,
            server,
            listener,
            to_clients,
            _plan: plan,
            _events: (to_server, to_clients_service),
            node,
            store,
            log,
            queue,
            scratch: Plan::new_boxed(),
            stats: Stats::new()?,
        })
    }

    pub fn node(&self) -> &IpcNode {
        &self.node
    }

    pub fn log(&self) -> Option<&LogHandle> {
        self.log.as_ref()
    }

    /// Takes the log out (to close it on shutdown).
    pub fn take_log(&mut self) -> Option<LogHandle> {
        self.log.take()
    }

    /// Waits for a request to arrive (events) or spins once, up to `timeout`.
    pub fn wait(&self, timeout: Duration) {
        if self.settings.spin || !self.queue.is_empty() {
            std::hint::spin_loop();
        } else if let Err(e) = self.listener.timed_wait(|_| {}, timeout) {
            // A signal (SIGTERM: the caller's loop sees its flag next) interrupts the wait.
            if !matches!(e, iceoryx2::port::listener::ListenerWaitError::InterruptSignal) {
                tracing::warn!("waiting on events: {e:?}");
                std::thread::sleep(timeout.min(Duration::from_millis(10)));
            }
        }
    }

    /// Receives everything that has arrived and serves the oldest waiting request, if any.
    /// Returns whether it served one.
    pub fn poll(&mut self, step: &mut impl PlanStep) -> bool {
        self.receive_all();
        let Some(w) = self.queue.pop_front() else { return false };
        self.serve(w, step);
        true
    }

    /// Answers every waiting request `Busy` (on shutdown).
    pub fn refuse_waiting(&mut self, why: &str) {
        self.receive_all();
        while let Some(w) = self.queue.pop_front() {
            self.refuse(&w.request, w.received_ns, PlanOutcome::Busy, format_args!("{why}"));
        }
    }

    fn receive_all(&mut self) {
        loop {
            match self.server.receive() {
                Ok(Some(request)) => self.admit(request),
                Ok(None) => break,
                Err(e) => {
                    tracing::warn!("receiving a plan request: {e:?}");
                    break;
                }
            }
        }
    }

    /// Checks a new request and queues it, or answers at once.
    fn admit(&mut self, request: PlanActiveRequest) {
        let received = Instant::now();
        let received_ns = monotonic_ns();
        let r = request.payload();
        self.stats.counts.requests += 1;
        if r.layout_version != LAYOUT_VERSION {
            let v = r.layout_version;
            self.refuse(
                &request,
                received_ns,
                PlanOutcome::Invalid,
                format_args!("request layout version {v}, this service speaks {LAYOUT_VERSION}"),
            );
        } else if r.deadline_ns != 0 && received_ns >= r.deadline_ns {
            let late = (received_ns - r.deadline_ns) / 1000;
            self.refuse(
                &request,
                received_ns,
                PlanOutcome::Expired,
                format_args!("received {late} µs after the client's deadline"),
            );
        } else if self.queue.len() >= self.settings.queue {
            let n = self.queue.len();
            self.refuse(&request, received_ns, PlanOutcome::Busy, format_args!("{n} requests are waiting already"));
        } else if self.queue.iter().filter(|w| w.request.origin() == request.origin()).count()
            >= self.settings.per_client
        {
            let n = self.settings.per_client;
            self.refuse(
                &request,
                received_ns,
                PlanOutcome::Busy,
                format_args!("this client has {n} requests waiting already"),
            );
        } else {
            self.queue.push_back(Waiting { request, received, received_ns });
        }
    }

    fn budget(&self, r: &ipc_types::PlanRequest) -> u64 {
        let b = if r.budget_us == 0 { self.settings.default_budget_us } else { r.budget_us };
        b.min(self.settings.max_budget_us)
    }

    fn serve(&mut self, w: Waiting, step: &mut impl PlanStep) {
        let r = w.request.payload();
        let budget_us = self.budget(r);
        // The budget from receipt, or the client's deadline if that is sooner (it counts the
        // time the request spent in shared memory before this thread got to it).
        let mut allowed_ns = budget_us.saturating_mul(1000);
        if r.deadline_ns != 0 {
            allowed_ns = allowed_ns.min(r.deadline_ns.saturating_sub(w.received_ns));
        }
        let _span =
            tracing::debug_span!("request", stream = r.stream, budget_us, allowed_us = allowed_ns / 1000).entered();
        let end = w.received + Duration::from_nanos(allowed_ns);
        let deadline = end.checked_sub(Duration::from_micros(self.settings.reserve_us)).unwrap_or(w.received);
        if Instant::now() >= deadline {
            let waited = w.received.elapsed().as_micros();
            self.refuse(
                &w.request,
                w.received_ns,
                PlanOutcome::Expired,
                format_args!(
                    "no time left of the budget of {budget_us} µs or the client's deadline ({waited} µs waited)"
                ),
            );
            return;
        }
        // Malformed input is refused here, without waking the planner's threads.
        if let Err(e) = r.snapshot.validate() {
            self.refuse(&w.request, w.received_ns, PlanOutcome::Invalid, format_args!("invalid snapshot: {e}"));
            return;
        }
        // The log writer works now, while the answer is milliseconds away (see `log`).
        if let Some(log) = &self.log {
            log.kick();
        }
        // One version of the weights for the whole plan.
        let weights = self.store.load();
        let Server { scratch, stats, to_clients, .. } = self;
        let (outcome, sent) = {
            let _span = tracing::debug_span!("plan", weights = weights.version).entered();
            step.plan(&r.snapshot, &weights, deadline, scratch, |plan, planned| {
                let Planned { result: planned, thread_times } = planned;
                let outcome = match &planned {
                    Ok(()) => PlanOutcome::Planned,
                    Err(PlanFailure::Invalid(_)) => PlanOutcome::Invalid,
                    Err(PlanFailure::Failed(_)) => PlanOutcome::Failed,
                    Err(PlanFailure::Late(_)) => PlanOutcome::Late,
                };
                let answer = Answer { request: &w.request, received_ns: w.received_ns, outcome, times: thread_times };
                let sent = respond(stats, to_clients, answer, Some(plan), |reason| match &planned {
                    Ok(()) => Ok(()),
                    Err(PlanFailure::Invalid(e) | PlanFailure::Failed(e) | PlanFailure::Late(e)) => {
                        write!(reason, "{e}")
                    }
                });
                (outcome, sent.unwrap_or_else(monotonic_ns))
            })
        };
        let service_us = sent.saturating_sub(w.received_ns) / 1000;
        let _ = self.stats.latency.record(service_us.max(1));
        if sent.saturating_sub(w.received_ns) > allowed_ns {
            self.stats.counts.misses += 1;
        }
        tracing::debug!(outcome = outcome.name(), service_us, "answered");
        if let Some(log) = &self.log {
            let (scratch, stream) = (&self.scratch, r.stream);
            log.enqueue(|slot| {
                slot.header = crate::log::RecordHeader {
                    stream,
                    received_ns: w.received_ns,
                    budget_us,
                    outcome: outcome.code(),
                    service_us: service_us as f64,
                };
                // The items in use only (a few KiB, not the whole ~340 KiB): the next request
                // is received that much sooner.
                r.snapshot.copy_used_to(&mut slot.snapshot);
                if outcome == PlanOutcome::Planned {
                    slot.plan = **scratch;
                } else {
                    slot.plan = Plan::default();
                }
            });
        }
    }

    /// Answers at once with `outcome` and a reason.
    fn refuse(
        &mut self,
        request: &PlanActiveRequest,
        received_ns: u64,
        outcome: PlanOutcome,
        why: std::fmt::Arguments,
    ) {
        let times = transport::sched::ThreadTimes::default();
        let answer = Answer { request, received_ns, outcome, times };
        respond(&mut self.stats, &self.to_clients, answer, None, |reason| reason.write_fmt(why));
    }

    /// The stats line of the interval since the last one; resets the interval.
    pub fn stats_line(&mut self, weights_version: u64) -> String {
        let c = &self.stats.counts;
        let h = &self.stats.latency;
        let ms = |v: u64| v as f64 / 1000.0;
        let (written, dropped) = self.log.as_ref().map_or((0, 0), |l| {
            let k = l.counters();
            (k.written.load(std::sync::atomic::Ordering::Relaxed), k.dropped.load(std::sync::atomic::Ordering::Relaxed))
        });
        let line = format!(
            "requests {} (planned {}, busy {}, expired {}, late {}, invalid {}, failed {}, unsent {}) p50 {:.3} ms p99 {:.3} ms max {:.3} ms, deadline misses {}, major faults in plans {} (in the process {}), weights v{}, log written {} dropped {}",
            c.requests,
            c.planned,
            c.busy,
            c.expired,
            c.late,
            c.invalid,
            c.failed,
            c.unsent,
            ms(h.value_at_quantile(0.5)),
            ms(h.value_at_quantile(0.99)),
            ms(h.max()),
            c.misses,
            c.major_faults,
            transport::sched::process_major_faults().unwrap_or(0),
            weights_version,
            written,
            dropped
        );
        let t = &mut self.stats.total;
        t.requests += c.requests;
        t.planned += c.planned;
        t.busy += c.busy;
        t.expired += c.expired;
        t.invalid += c.invalid;
        t.failed += c.failed;
        t.late += c.late;
        t.misses += c.misses;
        t.unsent += c.unsent;
        t.major_faults += c.major_faults;
        self.stats.counts = Counts::default();
        self.stats.latency.reset();
        line
    }
}

/// A response to write: to which request, received when, with what outcome and the planning
/// thread's times (zero for a request not planned).
struct Answer<'a> {
    request: &'a PlanActiveRequest,
    received_ns: u64,
    outcome: PlanOutcome,
    times: transport::sched::ThreadTimes,
}

/// Writes and sends the response in place: `plan` for `Planned`, the reason otherwise; then
/// wakes the client. Returns when it was sent. (A function of the server's parts, not a method:
/// the planning step calls it while the server's scratch plan is lent to it.)
fn respond(
    stats: &mut Stats,
    to_clients: &IpcNotifier,
    a: Answer,
    plan: Option<&Plan>,
    reason: impl FnOnce(&mut ReasonWriter) -> std::fmt::Result,
) -> Option<u64> {
    let Answer { request, received_ns, outcome, times } = a;
    let c = match outcome {
        PlanOutcome::Planned => &mut stats.counts.planned,
        PlanOutcome::Busy => &mut stats.counts.busy,
        PlanOutcome::Expired => &mut stats.counts.expired,
        PlanOutcome::Invalid => &mut stats.counts.invalid,
        PlanOutcome::Failed => &mut stats.counts.failed,
        PlanOutcome::Late => &mut stats.counts.late,
    };
    *c += 1;
    stats.counts.major_faults += times.major_faults;
    let mut response = match request.loan_uninit() {
        Ok(r) => r,
        Err(e) => {
            tracing::warn!("loaning a response: {e:?}");
            stats.counts.unsent += 1;
            return None;
        }
    };
    let p: &mut PlanResponse = zeroed_in_place(response.payload_mut());
    p.layout_version = LAYOUT_VERSION;
    p.outcome = outcome.code();
    p.received_ns = received_ns;
    (p.planner_cpu_ns, p.planner_waited_ns) = (times.cpu_ns, times.waited_ns);
    p.planner_major_faults = times.major_faults;
    match plan {
        Some(plan) if outcome == PlanOutcome::Planned => p.plan = *plan,
        _ => {
            let _ = reason(&mut ReasonWriter::new(&mut p.reason));
        }
    }
    let sent_ns = monotonic_ns();
    p.sent_ns = sent_ns;
    // SAFETY: `zeroed_in_place` initialised every byte of the payload.
    let response = unsafe { response.assume_init() };
    if let Err(e) = response.send() {
        tracing::debug!("sending a response: {e:?}");
        stats.counts.unsent += 1;
        return None;
    }
    transport::wake(to_clients, *request.user_header());
    Some(sent_ns)
}

#[cfg(test)]
mod tests {
    use super::*;
    use transport::sched::{priority_of, set_priority_of, set_realtime, thread_id};

    /// The serving thread takes itself out of the helpers and keeps its priority; a helper is
    /// under `SCHED_FIFO` at the priority while raised for a plan, and normal before and after.
    #[test]
    fn helpers_are_raised_for_a_plan_and_lowered_after() {
        let (tx, rx) = std::sync::mpsc::channel();
        let (done_tx, done_rx) = std::sync::mpsc::channel::<()>();
        let helper = std::thread::spawn(move || {
            let _ = tx.send(thread_id());
            let _ = done_rx.recv();
        });
        let helper_tid = rx.recv().unwrap();
        let me = thread_id();
        if let Err(e) = set_realtime(2) {
            // Not allowed here: nothing to raise (the refusal is the service's start-up error).
            assert!(matches!(e, transport::sched::RealtimeError::Refused { .. }), "{e}");
            let _ = done_tx.send(());
            helper.join().unwrap();
            return;
        }
        set_priority_of(helper_tid, Some(5)).unwrap();
        let mut rt = Realtime { priority: 3, helpers: vec![me, helper_tid] };
        rt.serve_from_here();
        assert_eq!(rt.helpers, vec![helper_tid]);
        assert_eq!(priority_of(me), Some(2), "the serving thread keeps its priority");
        assert_eq!(priority_of(helper_tid), None, "a helper is normal between plans");
        rt.set_helpers(Some(rt.priority));
        assert_eq!(priority_of(helper_tid), Some(3));
        rt.set_helpers(None);
        assert_eq!(priority_of(helper_tid), None);
        assert_eq!(priority_of(me), Some(2));
        set_priority_of(me, None).unwrap();
        let _ = done_tx.send(());
        helper.join().unwrap();
    }

    /// The planner step answers on the thread that called it: on one of its pool's threads (as
    /// the service's serving thread is) from inside the plan, elsewhere after planning in the
    /// pool. Both answers are the same plan, bit for bit. (That the first goes out without
    /// waiting for a stopped helper is `planner/tests/stalled_helper.rs`.)
    #[test]
    fn the_step_answers_the_same_plan_on_its_pools_thread_and_elsewhere() {
        let pool = std::sync::Arc::new(rayon::ThreadPoolBuilder::new().num_threads(2).build().unwrap());
        let mut step = PlannerStep {
            planner: planner::Planner::new(planner::PlannerConfig::default()).unwrap(),
            pool: pool.clone(),
            refine: planner::RefineConfig::default(),
            times: planner::joint::StageTimes::default(),
            workspace: planner::Workspace::new(),
            rt: None,
        };
        let snap = scenarios::synthetic::family("cut_in", 0).unwrap().snapshot;
        let w = Weights::hand_set();
        let far = || Instant::now() + Duration::from_secs(60);
        let plan = |step: &mut PlannerStep| {
            let mut out = Plan::new_boxed();
            let (on_pool, planned, wire) = step.plan(&snap, &w, far(), &mut out, |p, planned| {
                (rayon::current_thread_index().is_some(), planned.result.is_ok(), *p)
            });
            assert!(planned);
            (on_pool, wire)
        };
        let (inside_on_pool, mut inside) = pool.install(|| plan(&mut step));
        let (outside_on_pool, outside) = plan(&mut step);
        // The stage times, and how many candidates the bounds let through (which bound is
        // known when depends on the scheduling), are not the plan.
        (inside.timings, inside.candidates_costed) = (outside.timings, outside.candidates_costed);
        assert!(inside_on_pool, "called on the pool's thread, answered there");
        assert!(!outside_on_pool, "called elsewhere, answered on the caller's thread");
        assert_eq!(inside.sequence, snap.sequence);
        assert_eq!(bytemuck::bytes_of(&inside), bytemuck::bytes_of(&outside));
    }
}
