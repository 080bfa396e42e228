//! The weights thread: `SetWeights` pushes and queries over `NAME/weights`, and re-reading the
//! weights file on SIGHUP. It has its own node and ports (iceoryx2's `ipc` ports stay on the
//! thread that made them), so validating and persisting (an fsync) never delays planning: the
//! planning thread only ever loads the current weights from the store.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use ipc_types::{LAYOUT_VERSION, ReasonWriter, WeightsOp, WeightsOutcome, WeightsResponse, zeroed_in_place};
use planner::Weights;
use transport::{Names, TransportError, WeightsActiveRequest};

use crate::store::{WeightsStore, read_weights_file};

/// What the weights thread watches besides its requests.
pub struct Flags {
    /// Set by SIGINT and SIGTERM.
    pub stop: Arc<AtomicBool>,
    /// Set by SIGHUP; cleared when the file has been read again.
    pub reload: Arc<AtomicBool>,
}

/// Serves weights requests until `flags.stop`; re-reads `file` whenever `flags.reload` is set.
///
/// `ready` hears once the ports exist (it is dropped unheard if they cannot be made): the
/// service says it is ready only after that, so that a client's first weights request cannot
/// reach a service whose weights server is not there yet.
pub fn run(
    names: &Names,
    store: Arc<WeightsStore>,
    file: Option<PathBuf>,
    flags: Flags,
    ready: std::sync::mpsc::Sender<()>,
) -> Result<(), TransportError> {
    let node = transport::node("planner-service-weights")?;
    let service = transport::weights_service(&node, names)?;
    let server = service.server_builder().create().map_err(|e| transport::port_err(&names.weights, e))?;
    let to_server = transport::events(&node, &names.weights_to_server)?;
    let listener = transport::listener(&to_server, &names.weights_to_server)?;
    let to_clients = transport::events(&node, &names.to_clients)?;
    let notifier = transport::notifier(&to_clients, &names.to_clients)?;
    let _ = ready.send(());
    while !flags.stop.load(Ordering::Relaxed) {
        if let Err(e) = listener.timed_wait(|_| {}, Duration::from_millis(50)) {
            tracing::warn!("waiting on weights events: {e:?}");
            std::thread::sleep(Duration::from_millis(50));
        }
        loop {
            match server.receive() {
                Ok(Some(request)) => {
                    answer(&request, &store);
                    transport::wake(&notifier, *request.user_header());
                }
                Ok(None) => break,
                Err(e) => {
                    tracing::warn!("receiving a weights request: {e:?}");
                    break;
                }
            }
        }
        if flags.reload.swap(false, Ordering::Relaxed) {
            reload(file.as_deref(), &store);
        }
    }
    Ok(())
}

/// Answers one request: a push is validated and, if newer, persisted and swapped in.
fn answer(request: &WeightsActiveRequest, store: &WeightsStore) {
    let r = request.payload();
    let verdict: Result<Option<u64>, String> = if r.layout_version != LAYOUT_VERSION {
        Err(format!("request layout version {}, this service speaks {LAYOUT_VERSION}", r.layout_version))
    } else {
        match WeightsOp::from_code(r.op) {
            Ok(WeightsOp::Query) => Ok(None),
            Ok(WeightsOp::Push) => match Weights::from_message(&r.weights) {
                Ok(w) => store.replace(w).map(Some).map_err(|e| e.to_string()),
                Err(e) => Err(format!("invalid weights: {e}")),
            },
            Err(e) => Err(e.to_string()),
        }
    };
    match &verdict {
        Ok(Some(v)) => tracing::info!("weights v{v} accepted"),
        Ok(None) => {}
        Err(why) => tracing::info!("weights refused: {why}"),
    }
    let mut response = match request.loan_uninit() {
        Ok(r) => r,
        Err(e) => {
            tracing::warn!("loaning a weights response: {e:?}");
            return;
        }
    };
    let p: &mut WeightsResponse = zeroed_in_place(response.payload_mut());
    p.layout_version = LAYOUT_VERSION;
    p.outcome = match &verdict {
        Ok(Some(_)) => WeightsOutcome::Accepted,
        Ok(None) => WeightsOutcome::Current,
        Err(_) => WeightsOutcome::Rejected,
    }
    .code();
    if let Err(why) = &verdict {
        use std::fmt::Write as _;
        let _ = write!(ReasonWriter::new(&mut p.reason), "{why}");
    }
    store.load().write_message(&mut p.current);
    // SAFETY: `zeroed_in_place` initialised every byte of the payload.
    let response = unsafe { response.assume_init() };
    if let Err(e) = response.send() {
        tracing::debug!("sending a weights response: {e:?}");
    }
}

/// SIGHUP: the weights file read again, taken if valid and newer.
fn reload(file: Option<&std::path::Path>, store: &WeightsStore) {
    let Some(path) = file else {
        tracing::info!("SIGHUP: no weights file to read again");
        return;
    };
    match read_weights_file(path).map_err(|e| e.to_string()).and_then(|w| store.replace(w).map_err(|e| e.to_string())) {
        Ok(v) => tracing::info!("SIGHUP: weights v{v} from {}", path.display()),
        Err(why) => tracing::warn!("SIGHUP: {} not taken: {why}", path.display()),
    }
}
