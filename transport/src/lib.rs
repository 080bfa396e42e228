//! The iceoryx2 services between `planner-service` and its clients, set up the same way on both
//! sides (iceoryx2 refuses to open a service whose settings differ from its creator's).
//!
//! Under a base name `NAME` there are four services:
//!
//! * `NAME/plan` — request-response, [`PlanRequest`] → [`PlanResponse`], the request's user
//!   header the client's listener id (so the server wakes only that client);
//! * `NAME/weights` — request-response, [`WeightsRequest`] → [`WeightsResponse`], likewise;
//! * `NAME/plan/to-server` and `NAME/weights/to-server` — events a client sends after a request,
//!   which wake the service's planning and weights threads;
//! * `NAME/to-clients` — events the service sends after a response, one listener per client.
//!
//! Request-response has no wake-up of its own in iceoryx2 0.10 (only a listener can wait), hence
//! the events. Every port here is of `ipc::Service`: single-threaded ports, one thread each.

pub mod sched;

use std::time::Duration;

use iceoryx2::node::Node;
use iceoryx2::port::client::Client;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::server::Server;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::{event, request_response};
use ipc_types::{PlanRequest, PlanResponse, WeightsRequest, WeightsResponse};

/// The iceoryx2 service flavour: inter-process, ports single-threaded.
pub type Ipc = ipc::Service;
/// What a request carries besides its payload: the sender's listener id.
pub type ListenerIdHeader = u128;

pub type PlanService = request_response::PortFactory<Ipc, PlanRequest, ListenerIdHeader, PlanResponse, ()>;
pub type PlanClientPort = Client<Ipc, PlanRequest, ListenerIdHeader, PlanResponse, ()>;
pub type PlanServerPort = Server<Ipc, PlanRequest, ListenerIdHeader, PlanResponse, ()>;
pub type WeightsService = request_response::PortFactory<Ipc, WeightsRequest, ListenerIdHeader, WeightsResponse, ()>;
pub type WeightsClientPort = Client<Ipc, WeightsRequest, ListenerIdHeader, WeightsResponse, ()>;
pub type WeightsServerPort = Server<Ipc, WeightsRequest, ListenerIdHeader, WeightsResponse, ()>;
pub type PlanActiveRequest =
    iceoryx2::active_request::ActiveRequest<Ipc, PlanRequest, ListenerIdHeader, PlanResponse, ()>;
pub type PlanPendingResponse =
    iceoryx2::pending_response::PendingResponse<Ipc, PlanRequest, ListenerIdHeader, PlanResponse, ()>;
pub type PlanResponseSample = iceoryx2::response::Response<Ipc, PlanResponse, ()>;
pub type WeightsActiveRequest =
    iceoryx2::active_request::ActiveRequest<Ipc, WeightsRequest, ListenerIdHeader, WeightsResponse, ()>;
pub type WeightsPendingResponse =
    iceoryx2::pending_response::PendingResponse<Ipc, WeightsRequest, ListenerIdHeader, WeightsResponse, ()>;
pub type WeightsResponseSample = iceoryx2::response::Response<Ipc, WeightsResponse, ()>;
pub type EventService = event::PortFactory<Ipc>;
pub type IpcNode = Node<Ipc>;
pub type IpcListener = Listener<Ipc>;
pub type IpcNotifier = Notifier<Ipc>;

/// Clients one service serves at once.
pub const MAX_CLIENTS: usize = 16;
/// Requests one client may have in flight (sent, not yet answered).
pub const MAX_ACTIVE_REQUESTS_PER_CLIENT: usize = 4;

/// Why a service could not be set up.
#[derive(Debug, thiserror::Error)]
pub enum TransportError {
    #[error("`{name}` is not a usable service name: {reason}")]
    Name { name: String, reason: String },
    #[error("iceoryx2 node: {0}")]
    Node(String),
    #[error("service `{name}`: {reason}")]
    Service { name: String, reason: String },
    #[error("port on `{name}`: {reason}")]
    Port { name: String, reason: String },
}

/// The names of the four services under one base name.
#[derive(Debug, Clone)]
pub struct Names {
    pub base: String,
    pub plan: ServiceName,
    pub weights: ServiceName,
    pub plan_to_server: ServiceName,
    pub weights_to_server: ServiceName,
    pub to_clients: ServiceName,
}

impl Names {
    pub fn new(base: &str) -> Result<Self, TransportError> {
        let name = |suffix: &str| {
            let full = format!("{base}/{suffix}");
            ServiceName::new(&full).map_err(|e| TransportError::Name { name: full, reason: format!("{e:?}") })
        };
        Ok(Names {
            base: base.to_string(),
            plan: name("plan")?,
            weights: name("weights")?,
            plan_to_server: name("plan/to-server")?,
            weights_to_server: name("weights/to-server")?,
            to_clients: name("to-clients")?,
        })
    }
}

/// A node of this process, named `who` (shown by `iox2 node list`). Signals are left to the
/// program (the service handles SIGTERM, SIGINT and SIGHUP itself).
pub fn node(who: &str) -> Result<IpcNode, TransportError> {
    // iceoryx2's own log (its default is to warn that no config file was found): errors only,
    // unless IOX2_LOG_LEVEL asks for more.
    set_log_level_from_env_or(LogLevel::Error);
    let name = NodeName::new(who).map_err(|e| TransportError::Node(format!("{who}: {e:?}")))?;
    NodeBuilder::new()
        .name(&name)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Ipc>()
        .map_err(|e| TransportError::Node(format!("{e:?}")))
}

fn service_err(name: &ServiceName, e: impl std::fmt::Debug) -> TransportError {
    TransportError::Service { name: name.as_str().to_string(), reason: format!("{e:?}") }
}

/// `NAME/plan`: a snapshot is 347 KB, so the buffers are kept to what the protocol needs (each
/// port preallocates its own).
pub fn plan_service(node: &IpcNode, names: &Names) -> Result<PlanService, TransportError> {
    node.service_builder(&names.plan)
        .request_response::<PlanRequest, PlanResponse>()
        .request_user_header::<ListenerIdHeader>()
        .max_clients(MAX_CLIENTS)
        .max_servers(1)
        .max_nodes(MAX_CLIENTS + 4)
        .max_active_requests_per_client(MAX_ACTIVE_REQUESTS_PER_CLIENT)
        .max_loaned_requests(1)
        .max_response_buffer_size(1)
        .enable_fire_and_forget_requests(false)
        .open_or_create()
        .map_err(|e| service_err(&names.plan, e))
}

/// `NAME/weights`.
pub fn weights_service(node: &IpcNode, names: &Names) -> Result<WeightsService, TransportError> {
    node.service_builder(&names.weights)
        .request_response::<WeightsRequest, WeightsResponse>()
        .request_user_header::<ListenerIdHeader>()
        .max_clients(MAX_CLIENTS)
        .max_servers(1)
        .max_nodes(MAX_CLIENTS + 4)
        .max_active_requests_per_client(2)
        .max_loaned_requests(1)
        .max_response_buffer_size(1)
        .enable_fire_and_forget_requests(false)
        .open_or_create()
        .map_err(|e| service_err(&names.weights, e))
}

/// One of the event services.
pub fn events(node: &IpcNode, name: &ServiceName) -> Result<EventService, TransportError> {
    node.service_builder(name)
        .event()
        .max_listeners(MAX_CLIENTS + 4)
        .max_notifiers(2 * MAX_CLIENTS + 4)
        .max_nodes(MAX_CLIENTS + 4)
        .open_or_create()
        .map_err(|e| service_err(name, e))
}

/// A listener on `service`.
pub fn listener(service: &EventService, name: &ServiceName) -> Result<IpcListener, TransportError> {
    service.listener_builder().create().map_err(|e| port_err(name, e))
}

/// A notifier on `service`.
pub fn notifier(service: &EventService, name: &ServiceName) -> Result<IpcNotifier, TransportError> {
    service.notifier_builder().create().map_err(|e| port_err(name, e))
}

pub fn port_err(name: &ServiceName, e: impl std::fmt::Debug) -> TransportError {
    TransportError::Port { name: name.as_str().to_string(), reason: format!("{e:?}") }
}

/// Wakes the listener whose id a request carried, if it is still there: the service's answer to
/// one client wakes that client only. Returns whether it was found.
pub fn wake(notifier: &IpcNotifier, listener: ListenerIdHeader) -> bool {
    let mut found = false;
    notifier.for_each_listener(|monofier, details| {
        if details.listener_id.value() == listener {
            found = monofier.notify().is_ok();
            CallbackProgression::Stop
        } else {
            CallbackProgression::Continue
        }
    });
    found
}

/// Removes what dead nodes left behind (their ports, their share of the services): the only way
/// iceoryx2 0.10 notices that a peer died. Returns how many were cleaned up.
pub fn clean_up_dead_nodes(node: &IpcNode) -> usize {
    node.try_cleanup_dead_nodes().cleanups as usize
}

/// Waits on `listener` for up to `timeout`, to within the kernel's timer slack, and drains
/// its events. `Listener::timed_wait` cannot: iceoryx2 0.10's Linux listener is a Unix datagram
/// socket with `SO_RCVTIMEO`, which the kernel counts in scheduler ticks, so a 1 ms wait lasts
/// a tick or two (4–8 ms at HZ=250) unless an event comes. This polls the socket's descriptor
/// with `ppoll` (nanoseconds) instead. Returns whether an event came.
pub fn wait_precisely(listener: &IpcListener, timeout: Duration) -> bool {
    // SAFETY: the descriptor is the listener's own and outlives this borrow of it.
    let fd = unsafe { std::os::fd::BorrowedFd::borrow_raw(listener.file_descriptor().native_handle()) };
    let mut fds = [rustix::event::PollFd::new(&fd, rustix::event::PollFlags::IN)];
    let timeout = rustix::event::Timespec {
        tv_sec: timeout.as_secs().min(i64::MAX as u64) as i64,
        tv_nsec: i64::from(timeout.subsec_nanos()),
    };
    let ready = matches!(rustix::event::poll(&mut fds, Some(&timeout)), Ok(n) if n > 0);
    if ready {
        let _ = listener.try_wait(|_| {});
    }
    ready
}

/// How long a client waits on its listener between checks when it has nothing else to do.
pub const POLL: Duration = Duration::from_millis(20);

#[cfg(test)]
mod tests {
    use std::time::Instant;

    use super::*;

    #[test]
    fn a_precise_wait_sleeps_out_its_time_or_returns_on_an_event_and_drains_it() {
        let names = Names::new(&format!("t-precise-{}", std::process::id())).unwrap();
        let node = node("transport-test").unwrap();
        let service = events(&node, &names.to_clients).unwrap();
        let listener = listener(&service, &names.to_clients).unwrap();
        let notifier = notifier(&service, &names.to_clients).unwrap();
        // No event: it returns false, and not before its time.
        let t0 = Instant::now();
        assert!(!wait_precisely(&listener, Duration::from_millis(3)));
        assert!(t0.elapsed() >= Duration::from_millis(3));
        // An event waiting: true, and the event is consumed (the next look finds none).
        notifier.notify().unwrap();
        assert!(wait_precisely(&listener, Duration::from_secs(5)));
        assert!(!wait_precisely(&listener, Duration::ZERO));
        // An event from another thread during the wait ends it.
        let sender = std::thread::spawn({
            let names = names.to_clients;
            move || {
                let node = super::node("transport-test-2").unwrap();
                let service = events(&node, &names).unwrap();
                let n = super::notifier(&service, &names).unwrap();
                std::thread::sleep(Duration::from_millis(20));
                n.notify().unwrap();
            }
        });
        assert!(wait_precisely(&listener, Duration::from_secs(30)));
        sender.join().unwrap();
    }
}
