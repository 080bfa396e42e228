//! Talking to a running `planner-service`: the library an autonomy stack embeds.
//!
//! ```no_run
//! use std::time::Duration;
//! use client::PlannerClient;
//! # fn lanes() -> ipc_types::Lane { ipc_types::Lane::default() }
//! let client = PlannerClient::connect("my-planner")?;
//! let mut request = client.request()?;
//! request.ego(ipc_types::EgoState { v: 10.0, ..Default::default() }, (4.5, 1.8), 0);
//! request.lane(&lanes())?;
//! let answer = request.plan(Duration::from_millis(20))?;
//! println!("{:?}", answer.plan().behaviour());
//! # Ok::<(), client::ClientError>(())
//! ```
//!
//! A request is written straight into shared memory loaned from iceoryx2 ([`Request`] fills it
//! in place) and the answer is read where the service wrote it ([`PlanAnswer`]): nothing is
//! serialised or copied on the way. The snapshot is validated here with the service's own rules
//! before it is sent, so a caller learns of bad input at once ([`ClientError::Invalid`]).
//!
//! A service that dies is noticed when an answer is overdue: the client then runs iceoryx2's
//! dead-node clean-up and reports [`ClientError::ServiceGone`]; once a new service is up under
//! the same name, the same client plans again.

#![warn(missing_docs)]

use std::fmt::Debug;
use std::time::{Duration, Instant};

use iceoryx2::pending_response::PendingResponse;
use iceoryx2::prelude::ZeroCopySend;
use iceoryx2::response::Response;
use ipc_types::{
    CapacityError, Crosswalk, EgoState, LAYOUT_VERSION, Lane, Obstacle, Plan, PlanOutcome, PlanRequest, PlanResponse,
    Snapshot, SnapshotError, StopLine, TrafficSignal, WeightsOp, WeightsOutcome, WeightsRequest, WeightsResponse,
    monotonic_ns, read_reason, zeroed_in_place,
};
use planner::Weights;
use transport::{
    Ipc, IpcListener, IpcNode, IpcNotifier, ListenerIdHeader, Names, PlanClientPort, PlanResponseSample,
    TransportError, WeightsClientPort,
};

/// Keeping this process's pages in memory, as `planner-service --lock-memory` does for the
/// service: [`lock_memory`] (`mlockall`) at the start of a control loop, so that no page of it
/// is paged out and read back from disk mid-cycle; [`LockMemoryError`] says what the machine
/// refused.
pub use transport::sched::{LockMemoryError, lock_memory};

/// Why a request got no plan.
#[derive(Debug, thiserror::Error)]
pub enum ClientError {
    /// The service's ports could not be opened or made.
    #[error("connecting: {0}")]
    Connect(#[from] TransportError),
    /// The snapshot is malformed: found here, before sending.
    #[error("invalid snapshot: {0}")]
    Invalid(#[from] SnapshotError),
    /// More items than the snapshot holds.
    #[error("{what}: {source}")]
    Capacity {
        /// Which list overflowed.
        what: &'static str,
        /// Its capacity.
        source: CapacityError,
    },
    /// The service refused the request as malformed.
    #[error("rejected by the service: {0}")]
    Rejected(String),
    /// The service was busy (its queue was full).
    #[error("the service is busy: {0}")]
    Busy(String),
    /// The request's deadline or budget passed before it was planned.
    #[error("expired: {0}")]
    Expired(String),
    /// The service could not plan.
    #[error("planning failed: {0}")]
    Failed(String),
    /// The budget ended before the service had a plan.
    #[error("no plan within the budget: {0}")]
    Late(String),
    /// No answer within the client's timeout, and the service still seems there.
    #[error("no answer within {0:?}")]
    Timeout(Duration),
    /// No service is there, or it died (its node was cleaned up).
    #[error("no service answers under `{0}`")]
    ServiceGone(String),
    /// iceoryx2 could not loan or send.
    #[error("shared memory: {0}")]
    Transfer(String),
    /// The answer is not one this client can read.
    #[error("unreadable answer: {0}")]
    Protocol(String),
}

/// How a client waits for its answers.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Wait {
    /// Sleep on the service's wake-up event (no core burnt).
    #[default]
    Events,
    /// Busy-poll (lowest latency, one core kept busy while waiting).
    Spin,
    /// Sleep on the event until `tail` before the request's deadline, then busy-poll until the
    /// answer or `tail` past the deadline (then sleep again), at the cost of up to `tail` of one
    /// core per request (about 2 × `tail` when an answer is late). For hosts where waking a
    /// sleeping client is slow: on a 2-vCPU KVM guest it took 0.1–0.3 ms off the answer's way
    /// back (`bench/README.md`). Answers to weights requests, which have no deadline, are
    /// waited for on events.
    EventsThenSpin {
        /// How long before the deadline to start polling.
        tail: Duration,
    },
}

/// Options of a [`PlannerClient`] or [`WeightsClient`].
#[derive(Debug, Clone)]
pub struct Options {
    /// Sleep on an event until the answer comes (the default), or busy-poll for it.
    pub wait: Wait,
    /// The client's own timeout on top of a request's budget: the answer is given up on after
    /// `2 × budget + slack`.
    pub slack: Duration,
    /// Name of this client's node (as iceoryx2 lists it).
    pub node_name: String,
}

impl Default for Options {
    fn default() -> Self {
        Options { wait: Wait::Events, slack: Duration::from_millis(20), node_name: "planner-client".into() }
    }
}

/// A client's node and the listener the service wakes it on.
struct Endpoint {
    names: Names,
    wait: Wait,
    slack: Duration,
    listener: IpcListener,
    listener_id: ListenerIdHeader,
    node: IpcNode,
}

impl Endpoint {
    fn new(name: &str, opts: &Options) -> Result<Self, ClientError> {
        let names = Names::new(name)?;
        let node = transport::node(&opts.node_name)?;
        let to_clients = transport::events(&node, &names.to_clients)?;
        let listener = transport::listener(&to_clients, &names.to_clients)?;
        let listener_id = listener.id().value();
        Ok(Endpoint { names, wait: opts.wait, slack: opts.slack, listener, listener_id, node })
    }

    /// Waits for the one answer of `pending` until `timeout`; past `overdue` without one, runs
    /// the dead-node clean-up (every 5 ms) to find out whether the service is still there.
    /// `deadline_ns` (on [`monotonic_ns`]; 0: none) is when the answer is due, for
    /// [`Wait::EventsThenSpin`].
    fn await_answer<Req, Resp>(
        &self,
        pending: &PendingResponse<Ipc, Req, ListenerIdHeader, Resp, ()>,
        overdue: Duration,
        timeout: Duration,
        deadline_ns: u64,
    ) -> Result<Response<Ipc, Resp, ()>, ClientError>
    where
        Req: Debug + ZeroCopySend,
        Resp: Debug + ZeroCopySend,
    {
        // Durations past a century are a century: `Instant + Duration` panics on overflow.
        const FAR: Duration = Duration::from_secs(100 * 365 * 86_400);
        let start = Instant::now();
        let end = start + timeout.min(FAR);
        let mut next_check = start + overdue.min(FAR);
        let spin_window = match self.wait {
            Wait::EventsThenSpin { tail } if deadline_ns != 0 => {
                // The deadline on this process's `Instant` clock (both are CLOCK_MONOTONIC).
                let due = start + Duration::from_nanos(deadline_ns.saturating_sub(monotonic_ns())).min(FAR);
                let tail = tail.min(FAR);
                Some((due.checked_sub(tail).unwrap_or(start), due + tail))
            }
            _ => None,
        };
        loop {
            match pending.receive() {
                Ok(Some(r)) => return Ok(r),
                Ok(None) => {}
                Err(e) => return Err(ClientError::Transfer(format!("{e:?}"))),
            }
            let now = Instant::now();
            if now >= next_check {
                transport::clean_up_dead_nodes(&self.node);
                if !pending.is_connected() {
                    // The server also drops its side right after answering: an answer may have
                    // landed since the last look.
                    if let Ok(Some(r)) = pending.receive() {
                        return Ok(r);
                    }
                    return Err(ClientError::ServiceGone(self.names.base.clone()));
                }
                next_check = now + Duration::from_millis(5);
            }
            if now >= end {
                return Err(ClientError::Timeout(timeout));
            }
            let in_window = spin_window.is_some_and(|(from, to)| now >= from && now < to);
            let until = next_check.min(end);
            match spin_window {
                _ if self.wait == Wait::Spin || in_window => std::hint::spin_loop(),
                // Sleeps that end on time, so that the window opens when it should (a timed
                // wait on the listener oversleeps by up to two scheduler ticks).
                Some((from, _)) => {
                    let until = if from > now { until.min(from) } else { until };
                    transport::wait_precisely(
                        &self.listener,
                        until.saturating_duration_since(now).min(transport::POLL),
                    );
                }
                None => {
                    let _ = self.listener.timed_wait(|_| {}, until.saturating_duration_since(now).min(transport::POLL));
                }
            }
        }
    }
}

// `request_with` initialises the header fields one by one: all of `PlanRequest` but the snapshot.
const _: () = assert!(
    core::mem::size_of::<PlanRequest>() == 32 + core::mem::size_of::<Snapshot>(),
    "PlanRequest gained a field: initialise it in PlannerClient::request_with"
);

/// A connection to the plan service of a running `planner-service`.
pub struct PlannerClient {
    port: PlanClientPort,
    to_server: IpcNotifier,
    _services: (transport::PlanService, transport::EventService, transport::EventService),
    endpoint: Endpoint,
}

impl PlannerClient {
    /// Connects to the service named `name` (its plan service is opened, or created and left
    /// for the service to serve: a client may start first).
    pub fn connect(name: &str) -> Result<Self, ClientError> {
        Self::connect_with(name, &Options::default())
    }

    /// [`connect`](Self::connect) with explicit [`Options`] (spin waiting, timeout slack, node name).
    pub fn connect_with(name: &str, opts: &Options) -> Result<Self, ClientError> {
        let endpoint = Endpoint::new(name, opts)?;
        let names = &endpoint.names;
        let plan = transport::plan_service(&endpoint.node, names)?;
        let port = plan.client_builder().create().map_err(|e| transport::port_err(&names.plan, e))?;
        let to_server_service = transport::events(&endpoint.node, &names.plan_to_server)?;
        let to_server = transport::notifier(&to_server_service, &names.plan_to_server)?;
        let to_clients = transport::events(&endpoint.node, &names.to_clients)?;
        Ok(PlannerClient { port, to_server, _services: (plan, to_server_service, to_clients), endpoint })
    }

    /// A request in loaned shared memory: an empty snapshot (zeroed, with this layout version)
    /// for the caller to fill in place.
    pub fn request(&self) -> Result<Request<'_>, ClientError> {
        let mut sample = self.port.loan_uninit().map_err(|e| ClientError::Transfer(format!("{e:?}")))?;
        zeroed_in_place(sample.payload_mut()).init(0);
        // SAFETY: `zeroed_in_place` initialised every byte of the payload.
        let mut sample = unsafe { sample.assume_init() };
        *sample.user_header_mut() = self.endpoint.listener_id;
        Ok(Request { sample, client: self })
    }

    /// A request holding a copy of `snapshot`: one copy into the loaned memory (no zeroing
    /// first), for a snapshot the caller already has.
    pub fn request_with(&self, snapshot: &Snapshot) -> Result<Request<'_>, ClientError> {
        let mut sample = self.port.loan_uninit().map_err(|e| ClientError::Transfer(format!("{e:?}")))?;
        let slot = sample.payload_mut().as_mut_ptr();
        // SAFETY: `slot` points to the loaned, writable payload. Writing the header fields and
        // copying the whole snapshot (`Pod`, no padding) initialises every byte of it.
        let mut sample = unsafe {
            core::ptr::addr_of_mut!((*slot).layout_version).write(LAYOUT_VERSION);
            core::ptr::addr_of_mut!((*slot)._pad).write(0);
            core::ptr::addr_of_mut!((*slot).budget_us).write(0);
            core::ptr::addr_of_mut!((*slot).deadline_ns).write(0);
            core::ptr::addr_of_mut!((*slot).stream).write(0);
            core::ptr::copy_nonoverlapping(snapshot, core::ptr::addr_of_mut!((*slot).snapshot), 1);
            sample.assume_init()
        };
        *sample.user_header_mut() = self.endpoint.listener_id;
        Ok(Request { sample, client: self })
    }

    /// Plans `snapshot` (copied once into shared memory) within `budget`.
    pub fn plan_snapshot(&self, snapshot: &Snapshot, budget: Duration) -> Result<PlanAnswer, ClientError> {
        self.request_with(snapshot)?.plan(budget)
    }
}

/// A plan request being filled in place in shared memory.
pub struct Request<'c> {
    sample: iceoryx2::request_mut::RequestMut<Ipc, PlanRequest, ListenerIdHeader, PlanResponse, ()>,
    client: &'c PlannerClient,
}

impl Request<'_> {
    /// The snapshot, to write directly.
    pub fn snapshot_mut(&mut self) -> &mut Snapshot {
        &mut self.sample.payload_mut().snapshot
    }

    /// Copies a whole snapshot in (a byte copy straight into shared memory).
    pub fn set_snapshot(&mut self, s: &Snapshot) {
        bytemuck::bytes_of_mut(self.snapshot_mut()).copy_from_slice(bytemuck::bytes_of(s));
    }

    /// The SDV: its state, footprint `(length, width)` and the lane it is in.
    pub fn ego(&mut self, ego: EgoState, (length, width): (f64, f64), lane: u8) -> &mut Self {
        let s = self.snapshot_mut();
        s.ego = ego;
        s.ego_length = length;
        s.ego_width = width;
        s.ego_lane = lane;
        self
    }

    /// A lane (index = order added; `ego`'s lane and neighbours refer to these indices).
    pub fn lane(&mut self, lane: &Lane) -> Result<&mut Self, ClientError> {
        self.snapshot_mut().lanes.push(*lane).map_err(|source| ClientError::Capacity { what: "lanes", source })?;
        Ok(self)
    }

    /// An obstacle with its prediction modes.
    pub fn obstacle(&mut self, ob: &Obstacle) -> Result<&mut Self, ClientError> {
        self.snapshot_mut()
            .obstacles
            .push(*ob)
            .map_err(|source| ClientError::Capacity { what: "obstacles", source })?;
        Ok(self)
    }

    /// A stop line (at a signal, or a stop sign when its `signal` is [`ipc_types::NO_SIGNAL`]).
    pub fn stop_line(&mut self, s: StopLine) -> Result<&mut Self, ClientError> {
        self.snapshot_mut()
            .stop_lines
            .push(s)
            .map_err(|source| ClientError::Capacity { what: "stop lines", source })?;
        Ok(self)
    }

    /// A traffic signal (stop lines refer to it by index).
    pub fn signal(&mut self, s: TrafficSignal) -> Result<&mut Self, ClientError> {
        self.snapshot_mut().signals.push(s).map_err(|source| ClientError::Capacity { what: "signals", source })?;
        Ok(self)
    }

    /// A crosswalk.
    pub fn crosswalk(&mut self, c: Crosswalk) -> Result<&mut Self, ClientError> {
        self.snapshot_mut()
            .crosswalks
            .push(c)
            .map_err(|source| ClientError::Capacity { what: "crosswalks", source })?;
        Ok(self)
    }

    /// The sequence number echoed in the plan, and the stream (vehicle) the service logs it under.
    pub fn ids(&mut self, sequence: u64, stream: u64) -> &mut Self {
        self.snapshot_mut().sequence = sequence;
        self.sample.payload_mut().stream = stream;
        self
    }

    /// A deadline of the caller's on [`ipc_types::monotonic_ns`] (the host's monotonic clock,
    /// the same in every process): the service answers by then, and refuses the request as
    /// expired if it gets to it later. Without one, the deadline is the moment of sending plus
    /// the budget, so time spent waiting behind other clients' requests counts.
    pub fn deadline_ns(&mut self, at: u64) -> &mut Self {
        self.sample.payload_mut().deadline_ns = at;
        self
    }

    /// Validates the snapshot (the service's own rules), sends the request with `budget` (the
    /// service answers within it, counted from now unless [`Self::deadline_ns`] set another
    /// deadline) and waits for the answer, at most `2 × budget + slack`.
    pub fn plan(self, budget: Duration) -> Result<PlanAnswer, ClientError> {
        self.sample.payload().snapshot.validate()?;
        self.send_unchecked(budget)
    }

    /// The whole request as it will be sent, header included.
    pub fn request_mut(&mut self) -> &mut PlanRequest {
        self.sample.payload_mut()
    }

    /// [`Self::plan`] without validating the snapshot here first: what a client without this
    /// library may send, for testing the service's own checks.
    pub fn send_unchecked(self, budget: Duration) -> Result<PlanAnswer, ClientError> {
        self.exchange(budget)?.into_plan()
    }

    /// Sends without validating and returns the service's answer whatever its outcome (a
    /// refusal too, with the service's receipt and send times): for tools that time the service.
    /// Fails only when no answer came.
    pub fn exchange(mut self, budget: Duration) -> Result<Answer, ClientError> {
        let budget_us = budget.as_micros().clamp(1, u64::MAX as u128) as u64;
        let request = self.sample.payload_mut();
        request.budget_us = budget_us;
        if request.deadline_ns == 0 {
            request.deadline_ns = monotonic_ns().saturating_add(budget_us.saturating_mul(1000));
        }
        // The service answers by the earlier of the two.
        let request_deadline_ns =
            request.deadline_ns.min(monotonic_ns().saturating_add(budget_us.saturating_mul(1000)));
        let c = self.client;
        let pending = self.sample.send().map_err(|e| ClientError::Transfer(format!("{e:?}")))?;
        if pending.number_of_server_connections() == 0 {
            return Err(ClientError::ServiceGone(c.endpoint.names.base.clone()));
        }
        if let Err(e) = c.to_server.notify() {
            return Err(ClientError::Transfer(format!("{e:?}")));
        }
        let timeout = budget.saturating_mul(2).saturating_add(c.endpoint.slack);
        let overdue = budget.saturating_add(Duration::from_millis(1));
        let response = c.endpoint.await_answer(&pending, overdue, timeout, request_deadline_ns)?;
        Ok(Answer { response })
    }
}

/// The service's answer to a request, any outcome, read where the service wrote it.
pub struct Answer {
    response: PlanResponseSample,
}

impl Answer {
    /// The whole response (outcome, reason, receipt and send times on the service's clock).
    pub fn response(&self) -> &PlanResponse {
        self.response.payload()
    }

    /// Microseconds from receipt to answer, on the service's clock.
    pub fn service_us(&self) -> f64 {
        let r = self.response.payload();
        r.sent_ns.saturating_sub(r.received_ns) as f64 / 1000.0
    }

    /// The plan, or the typed reason there is none.
    pub fn into_plan(self) -> Result<PlanAnswer, ClientError> {
        PlanAnswer::new(self.response)
    }
}

/// A plan, read where the service wrote it.
pub struct PlanAnswer {
    response: PlanResponseSample,
}

impl PlanAnswer {
    fn new(response: PlanResponseSample) -> Result<Self, ClientError> {
        let r = response.payload();
        if r.layout_version != LAYOUT_VERSION {
            return Err(ClientError::Protocol(format!(
                "layout version {}, this client reads {LAYOUT_VERSION}",
                r.layout_version
            )));
        }
        let why = || read_reason(&r.reason);
        match PlanOutcome::from_code(r.outcome) {
            Ok(PlanOutcome::Planned) => Ok(PlanAnswer { response }),
            Ok(PlanOutcome::Busy) => Err(ClientError::Busy(why())),
            Ok(PlanOutcome::Expired) => Err(ClientError::Expired(why())),
            Ok(PlanOutcome::Invalid) => Err(ClientError::Rejected(why())),
            Ok(PlanOutcome::Failed) => Err(ClientError::Failed(why())),
            Ok(PlanOutcome::Late) => Err(ClientError::Late(why())),
            Err(e) => Err(ClientError::Protocol(e.to_string())),
        }
    }

    /// The plan, read where the service wrote it.
    pub fn plan(&self) -> &Plan {
        &self.response.payload().plan
    }

    /// The whole response (receipt and send times on the service's clock).
    pub fn response(&self) -> &PlanResponse {
        self.response.payload()
    }

    /// Microseconds from receipt to answer, on the service's clock.
    pub fn service_us(&self) -> f64 {
        let r = self.response.payload();
        r.sent_ns.saturating_sub(r.received_ns) as f64 / 1000.0
    }
}

/// Pushes and queries weights of a running service.
pub struct WeightsClient {
    port: WeightsClientPort,
    to_server: IpcNotifier,
    _services: (transport::WeightsService, transport::EventService, transport::EventService),
    endpoint: Endpoint,
    /// How long a push may take (the service persists it with an fsync first).
    pub timeout: Duration,
}

/// A service's current weights.
#[derive(Debug, Clone)]
pub struct Current {
    /// The version plans are being made with.
    pub version: u64,
    /// The weights of that version.
    pub weights: Weights,
}

impl WeightsClient {
    /// Connects to the weights service of the planner service named `name`.
    pub fn connect(name: &str) -> Result<Self, ClientError> {
        Self::connect_with(name, &Options { node_name: "planner-weights-client".into(), ..Options::default() })
    }

    /// [`connect`](Self::connect) with explicit [`Options`].
    pub fn connect_with(name: &str, opts: &Options) -> Result<Self, ClientError> {
        let endpoint = Endpoint::new(name, opts)?;
        let names = &endpoint.names;
        let service = transport::weights_service(&endpoint.node, names)?;
        let port = service.client_builder().create().map_err(|e| transport::port_err(&names.weights, e))?;
        let to_server_service = transport::events(&endpoint.node, &names.weights_to_server)?;
        let to_server = transport::notifier(&to_server_service, &names.weights_to_server)?;
        let to_clients = transport::events(&endpoint.node, &names.to_clients)?;
        Ok(WeightsClient {
            port,
            to_server,
            _services: (service, to_server_service, to_clients),
            endpoint,
            timeout: Duration::from_secs(5),
        })
    }

    /// Pushes `w` (its version must be newer than the service's); the version accepted.
    pub fn push(&self, w: &Weights) -> Result<u64, ClientError> {
        let r = self.call(WeightsOp::Push, Some(w))?;
        match WeightsOutcome::from_code(r.outcome) {
            Ok(WeightsOutcome::Accepted) => Ok(r.current.version),
            Ok(WeightsOutcome::Rejected) => Err(ClientError::Rejected(read_reason(&r.reason))),
            Ok(WeightsOutcome::Current) => Err(ClientError::Protocol("a query's answer to a push".into())),
            Err(e) => Err(ClientError::Protocol(e.to_string())),
        }
    }

    /// The service's current weights.
    pub fn current(&self) -> Result<Current, ClientError> {
        let r = self.call(WeightsOp::Query, None)?;
        let weights = Weights::from_message(&r.current).map_err(|e| ClientError::Protocol(e.to_string()))?;
        Ok(Current { version: weights.version, weights })
    }

    fn call(&self, op: WeightsOp, w: Option<&Weights>) -> Result<Box<WeightsResponse>, ClientError> {
        let mut sample = self.port.loan_uninit().map_err(|e| ClientError::Transfer(format!("{e:?}")))?;
        let req: &mut WeightsRequest = zeroed_in_place(sample.payload_mut());
        req.layout_version = LAYOUT_VERSION;
        req.op = op.code();
        if let Some(w) = w {
            w.write_message(&mut req.weights);
        }
        // SAFETY: `zeroed_in_place` initialised every byte of the payload.
        let mut sample = unsafe { sample.assume_init() };
        *sample.user_header_mut() = self.endpoint.listener_id;
        let pending = sample.send().map_err(|e| ClientError::Transfer(format!("{e:?}")))?;
        if pending.number_of_server_connections() == 0 {
            return Err(ClientError::ServiceGone(self.endpoint.names.base.clone()));
        }
        self.to_server.notify().map_err(|e| ClientError::Transfer(format!("{e:?}")))?;
        let response = self.endpoint.await_answer(&pending, self.timeout / 2, self.timeout, 0)?;
        let r = response.payload();
        if r.layout_version != LAYOUT_VERSION {
            return Err(ClientError::Protocol(format!("layout version {}", r.layout_version)));
        }
        // A copy: weights answers are rare, and the caller keeps them.
        let mut out: Box<WeightsResponse> = bytemuck::zeroed_box();
        *out = *r;
        Ok(out)
    }
}
