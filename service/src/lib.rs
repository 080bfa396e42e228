//! `planner-service`: the planner as the long-running process an autonomy stack talks to.
//!
//! ```text
//! client ──PlanRequest (shared memory)──▶ Server (planning thread) ──PlanStep: planner::plan_until──▶ PlanResponse
//!                                            │  weights: WeightsStore::load (one atomic load)
//!                                            └─ record ──▶ LogHandle (lock-free slots) ──▶ writer thread ──▶ segments
//! learner/client ──WeightsRequest──▶ weights thread ──validate, persist──▶ WeightsStore::replace
//! SIGHUP ──▶ weights thread re-reads the weights file;  SIGINT/SIGTERM ──▶ finish, flush, exit 0
//! ```

pub mod config;
pub mod log;
pub mod server;
pub mod store;
pub mod weights;

use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

pub use config::{Cli, Config, ConfigError};

use server::{PlannerStep, Server};
use store::WeightsStore;

/// What a `planner-service` binary does with its parsed flags: logging to stderr (`RUST_LOG`,
/// `info` by default), then [`run`]. Exit code 2 for settings that cannot be used.
pub fn main_with(cli: Cli) -> ExitCode {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    let ansi = std::io::IsTerminal::is_terminal(&std::io::stderr());
    tracing_subscriber::fmt().with_env_filter(filter).with_writer(std::io::stderr).with_ansi(ansi).init();
    match Config::from_cli(cli) {
        Ok(cfg) => run(cfg),
        Err(e) => {
            eprintln!("planner-service: {e}");
            ExitCode::from(2)
        }
    }
}

/// Runs the service until SIGINT or SIGTERM. Exit codes: 0 after a clean stop, 1 if it could
/// not start (the reason is printed).
pub fn run(cfg: Config) -> ExitCode {
    match serve(cfg) {
        Ok(()) => ExitCode::SUCCESS,
        Err(why) => {
            // Once: through the log where it shows errors, on stderr where `RUST_LOG` hides them.
            if tracing::enabled!(tracing::Level::ERROR) {
                tracing::error!("{why}");
            } else {
                eprintln!("planner-service: {why}");
            }
            ExitCode::FAILURE
        }
    }
}

/// The kernel sends SIGTERM (handled as above) when the parent dies. A parent that died before
/// the request was made is found by its pid: the one given (`--exit-with-parent=PID`), else
/// the one read just before the request (a parent that died before this process got that far
/// is then not seen: its pid is already the adopter's). Returns whether it is gone already:
/// then nothing is started.
fn exit_with_parent(expected: Option<u32>) -> Result<bool, String> {
    use rustix::process::{Pid, Signal, getppid, set_parent_process_death_signal};
    let before = getppid();
    set_parent_process_death_signal(Some(Signal::TERM)).map_err(|e| format!("--exit-with-parent: {e}"))?;
    let now = getppid();
    let expected = match expected {
        Some(pid) => Pid::from_raw(pid as i32),
        None => before,
    };
    if now != expected {
        tracing::warn!(
            "--exit-with-parent: the process that started this one ({}) is gone already (parent now {}): stopping",
            Pid::as_raw(expected),
            Pid::as_raw(now)
        );
    }
    Ok(now != expected)
}

fn serve(cfg: Config) -> Result<(), String> {
    let stop = Arc::new(AtomicBool::new(false));
    let reload = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(sig, stop.clone()).map_err(|e| format!("signal handler: {e}"))?;
    }
    signal_hook::flag::register(signal_hook::consts::SIGHUP, reload.clone())
        .map_err(|e| format!("signal handler: {e}"))?;
    if cfg.exit_with_parent && exit_with_parent(cfg.parent_pid)? {
        return Ok(());
    }
    // Before any thread or port: what is mapped from here on is locked as it is mapped.
    if cfg.lock_memory {
        transport::sched::lock_memory().map_err(|e| format!("--lock-memory: {e}"))?;
        tracing::info!("memory locked: no page of the process is paged out");
    }
    // The planning threads first: a real-time priority this machine refuses is found before
    // anything else starts.
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(cfg.threads)
        .thread_name(|i| format!("plan-{i}"))
        .build()
        .map_err(|e| format!("thread pool: {e}"))?;
    // Every planning thread's id, for raising them while they plan (`--rt-priority`).
    let mut planning_threads = Vec::with_capacity(cfg.threads);
    for (tid, r) in pool.broadcast(|_| {
        let tid = transport::sched::thread_id();
        (tid, cfg.rt_priority.map_or(Ok(()), transport::sched::set_realtime))
    }) {
        r.map_err(|e| format!("--rt-priority: {e}"))?;
        planning_threads.push(tid);
    }
    if let Some(priority) = cfg.rt_priority {
        tracing::info!("planning threads at SCHED_FIFO priority {priority} while they plan");
    }

    let (store, origin, skipped) =
        WeightsStore::open(cfg.state_dir.as_deref(), cfg.weights.as_deref()).map_err(|e| e.to_string())?;
    for s in &skipped {
        tracing::warn!("persisted weights {} not used: {}", s.path.display(), s.reason);
    }
    let store = Arc::new(store);
    tracing::info!("weights v{} ({origin:?})", store.load().version);
    let log = match &cfg.log_dir {
        Some(dir) => Some(log::LogHandle::start(dir, cfg.log.clone()).map_err(|e| e.to_string())?),
        None => None,
    };
    let names = transport::Names::new(&cfg.name).map_err(|e| e.to_string())?;

    let (ready, weights_ready) = std::sync::mpsc::channel();
    let weights_thread = {
        let (names, store, file) = (names.clone(), store.clone(), cfg.weights.clone());
        let flags = weights::Flags { stop: stop.clone(), reload: reload.clone() };
        std::thread::Builder::new()
            .name("weights".into())
            .spawn(move || weights::run(&names, store, file, flags, ready))
            .map_err(|e| format!("weights thread: {e}"))?
    };
    // The weights ports exist before the service says it is ready (or the thread says why not).
    if weights_ready.recv().is_err() {
        return Err(match weights_thread.join() {
            Ok(Err(e)) => format!("weights service: {e}"),
            Ok(Ok(())) => "weights service: stopped before it was ready".to_string(),
            Err(_) => "weights thread panicked".to_string(),
        });
    }

    let planner = planner::Planner::new(cfg.planner.clone()).map_err(|e| format!("planner configuration: {e}"))?;
    let pool = Arc::new(pool);
    let step = PlannerStep {
        planner,
        pool: pool.clone(),
        refine: planner::RefineConfig::default(),
        times: Default::default(),
        workspace: planner::Workspace::new(),
        rt: cfg.rt_priority.map(|priority| server::Realtime { priority, helpers: planning_threads }),
    };
    // The serving loop runs on one of the planner's own threads: planning then starts there
    // without handing the work to another thread and back (iceoryx2 ports stay on the thread
    // that made them, so the server is made there too).
    let outcome = pool.install(|| serve_requests(&cfg, &names, store.clone(), log, step, &stop));
    // The weights thread stops on the same flag (set by the signal, or here on an error).
    stop.store(true, Ordering::Relaxed);
    match weights_thread.join() {
        Ok(Ok(())) => {}
        Ok(Err(e)) => tracing::warn!("weights thread: {e}"),
        Err(_) => tracing::warn!("weights thread panicked"),
    }
    outcome
}

/// The planning thread's loop: serve until `stop`, then answer what waits, flush the log.
fn serve_requests(
    cfg: &Config,
    names: &transport::Names,
    store: Arc<WeightsStore>,
    log: Option<log::LogHandle>,
    mut step: PlannerStep,
    stop: &AtomicBool,
) -> Result<(), String> {
    if let Some(rt) = &mut step.rt {
        rt.serve_from_here();
    }
    let mut server = Server::new(names, cfg.settings.clone(), store.clone(), log).map_err(|e| e.to_string())?;
    tracing::info!(
        "serving `{}` ({} planning threads, {})",
        cfg.name,
        cfg.threads,
        if cfg.settings.spin { "busy-polling" } else { "waiting on events" }
    );
    // For whoever started us: the ports exist now.
    println!("planner-service ready: {}", cfg.name);

    let every = Duration::from_secs_f64(cfg.stats_every);
    let mut next_stats = Instant::now() + every;
    while !stop.load(Ordering::Relaxed) {
        if !server.poll(&mut step) {
            server.wait(next_stats.saturating_duration_since(Instant::now()).min(Duration::from_millis(50)));
        }
        if Instant::now() >= next_stats {
            tracing::info!("{}", server.stats_line(store.load().version));
            next_stats = Instant::now() + every;
        }
    }
    tracing::info!("stopping");
    server.refuse_waiting("the service is stopping");
    tracing::info!("{}", server.stats_line(store.load().version));
    let t = server.stats.total.clone();
    if let Some(log) = server.take_log() {
        let k = log.counters();
        let (w, d) = (k.written.load(Ordering::Relaxed), k.dropped.load(Ordering::Relaxed));
        log.close();
        tracing::info!("log closed: {w} records written, {d} dropped");
    }
    tracing::info!("served {} requests ({} planned, {} deadline misses)", t.requests, t.planned, t.misses);
    Ok(())
}
