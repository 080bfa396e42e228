//! `bench latency`: `planner-service` and this process as its client, separate processes on the
//! machine's cores; round trips of real requests, next to the in-process planning time of the
//! same requests and iceoryx2's own request-response + event floor, all in one run.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread;
use std::time::{Duration, Instant};

use client::{ClientError, PlannerClient, WeightsClient};
use hdrhistogram::Histogram;
use ipc_types::{LAYOUT_VERSION, PlanOutcome, Snapshot};
use planner::{Planner, PlannerConfig, RefineConfig, Weights};
use serde::Serialize;

/// One row of `bench latency`.
#[derive(Debug, Serialize)]
pub struct Row {
    pub stage: &'static str,
    pub workload: String,
    /// `event` or `spin` (how the service and the client wait), or `tail`: the service waits on
    /// events, the client on events until `client_tail_us` before the deadline and then polls
    /// ([`client::Wait::EventsThenSpin`]).
    pub mode: &'static str,
    /// The client's polling stretch before the deadline in `tail` mode, µs (0 otherwise).
    pub client_tail_us: u64,
    pub budget_ms: f64,
    pub swaps_hz: f64,
    /// The service slowed by a CPU hog on its core.
    pub hog: bool,
    /// The hog's turns of work and sleep, µs (0: it never sleeps; see [`hog`]).
    pub hog_duty_us: u64,
    /// Planning threads of the service.
    pub service_threads: usize,
    /// Whether the service logged every request (as deployed).
    pub log: bool,
    /// Whether the service persisted accepted weights (as deployed).
    pub persist: bool,
    /// The planning threads' `SCHED_FIFO` priority (`--rt-priority`; 0: the normal scheduler).
    pub service_rt_priority: u8,
    /// The service started with `--lock-memory`.
    pub service_lock_memory: bool,
    /// Requests per second (0: back to back).
    pub rate_hz: f64,
    pub reps: usize,
    pub p50_ms: f64,
    pub p90_ms: f64,
    pub p99_ms: f64,
    pub p999_ms: f64,
    pub max_ms: f64,
    /// The same requests planned in this process (the planner alone, as many threads as the
    /// service, not slowed by the hog), ms.
    pub inprocess_p50_ms: f64,
    pub inprocess_p99_ms: f64,
    pub inprocess_max_ms: f64,
    /// Round trip less the time inside the service (receipt to send, its clock): the transport.
    pub overhead_p50_us: f64,
    pub overhead_p99_us: f64,
    /// The two legs of it: from the client's send to the service's receipt, and from the
    /// service's send to the client having the answer (the host's monotonic clock, shared).
    pub to_service_p99_us: f64,
    pub to_client_p99_us: f64,
    /// Answers later than the budget on the service's clock.
    pub misses: u64,
    /// Round trips longer than the budget + 0.5 ms.
    pub late_round_trips: u64,
    /// Answers other than a plan (for `empty`: every one, it is refused at validation).
    pub refused: u64,
    /// Plans whose budget cut work (`Plan::cut` non-zero).
    pub cut: u64,
    /// Requests with no answer within the client's timeout (2 × budget + its slack): counted in
    /// the round trips at the time given up after, and in `late_round_trips`; the row goes on.
    pub unanswered: u64,
    /// Time the hypervisor ran something else on this machine's vCPUs during the row (steal in
    /// `/proc/stat`, summed over vCPUs), ms: stalls no program in the guest can prevent.
    pub steal_ms: f64,
    /// Major page faults of the service's planning thread while it planned, summed over the
    /// row's answers: each a read from disk it slept through.
    pub major_faults: u64,
}

/// Steal time so far, summed over vCPUs, ms (`/proc/stat`, in USER_HZ = 100 ticks/s).
pub fn steal_ms() -> f64 {
    let Ok(stat) = std::fs::read_to_string("/proc/stat") else { return f64::NAN };
    stat.lines()
        .next()
        .and_then(|l| l.split_whitespace().nth(8))
        .and_then(|v| v.parse::<f64>().ok())
        .map_or(f64::NAN, |ticks| ticks * 10.0)
}

/// How often this machine stops a busy thread: one spinning thread per core for `secs`, each
/// recording the gaps between consecutive clock reads.
#[derive(Debug, Serialize)]
pub struct Stalls {
    pub stage: &'static str,
    pub threads: usize,
    pub seconds: f64,
    /// Gaps longer than 0.5, 1, 2 and 4 ms, per minute per thread.
    pub over_05ms_per_min: f64,
    pub over_1ms_per_min: f64,
    pub over_2ms_per_min: f64,
    pub over_4ms_per_min: f64,
    pub worst_ms: f64,
    pub steal_ms: f64,
}

pub fn stall_probe(threads: usize, secs: f64) -> Stalls {
    let steal0 = steal_ms();
    let handles: Vec<_> = (0..threads)
        .map(|_| {
            thread::spawn(move || {
                let start = Instant::now();
                let mut last = start;
                let (mut counts, mut worst) = ([0u64; 4], Duration::ZERO);
                while start.elapsed().as_secs_f64() < secs {
                    let now = Instant::now();
                    let gap = now - last;
                    last = now;
                    for (c, limit_us) in counts.iter_mut().zip([500, 1000, 2000, 4000]) {
                        *c += u64::from(gap > Duration::from_micros(limit_us));
                    }
                    worst = worst.max(gap);
                }
                (counts, worst)
            })
        })
        .collect();
    let (mut counts, mut worst) = ([0u64; 4], Duration::ZERO);
    for h in handles {
        if let Ok((c, w)) = h.join() {
            for (a, b) in counts.iter_mut().zip(c) {
                *a += b;
            }
            worst = worst.max(w);
        }
    }
    let per_min = |c: u64| c as f64 / threads as f64 / (secs / 60.0);
    Stalls {
        stage: "stalls",
        threads,
        seconds: secs,
        over_05ms_per_min: per_min(counts[0]),
        over_1ms_per_min: per_min(counts[1]),
        over_2ms_per_min: per_min(counts[2]),
        over_4ms_per_min: per_min(counts[3]),
        worst_ms: worst.as_secs_f64() * 1e3,
        steal_ms: steal_ms() - steal0,
    }
}

/// What one latency row needs.
pub struct Case<'a> {
    pub workload: &'a str,
    pub snapshot: &'a Snapshot,
    pub config: &'a PlannerConfig,
    pub budget: Duration,
    /// How the service runs (spin, pinned beside the hog, threads, log, persistence).
    pub launch: Launch,
    pub swaps_hz: f64,
    pub reps: usize,
    /// Print each round trip later than budget + 0.5 ms with the plan's stage times.
    pub show_late: bool,
    /// The hog's turns, µs (see [`hog`]).
    pub hog_duty_us: u64,
    /// `Some(tail)`: the client polls for the last `tail` before the deadline (the service
    /// waits on events; `launch.spin` is false).
    pub client_tail: Option<Duration>,
    /// Requests per second, each sent on its tick (0: each as soon as the last is answered).
    pub rate_hz: f64,
}

impl Case<'_> {
    fn mode(&self) -> &'static str {
        if self.client_tail.is_some() { "tail" } else { mode(self.launch.spin) }
    }
}

/// A row's `mode`: how the service and the client wait.
fn mode(spin: bool) -> &'static str {
    if spin { "spin" } else { "event" }
}

/// A client that waits as the service does: busy-polling beside a spinning one, else on events.
fn client_options(spin: bool) -> client::Options {
    client::Options { wait: if spin { client::Wait::Spin } else { client::Wait::Events }, ..Default::default() }
}

fn hist() -> Histogram<u64> {
    // 1 µs .. 60 s at three significant figures: valid bounds, cannot fail.
    Histogram::new_with_bounds(1, 60_000_000, 3).unwrap_or_else(|_| unreachable!("valid histogram bounds"))
}

fn ms(h: &Histogram<u64>, q: f64) -> f64 {
    h.value_at_quantile(q) as f64 / 1e3
}

/// A binary next to this one (the workspace's target directory).
pub fn sibling(name: &str) -> Result<PathBuf, String> {
    let exe = std::env::current_exe().map_err(|e| e.to_string())?;
    let path = exe.parent().map(|d| d.join(name)).ok_or("no directory")?;
    if path.exists() {
        Ok(path)
    } else {
        Err(format!("{} not found: cargo build --release --workspace", path.display()))
    }
}

/// How a [`ServiceProcess`] runs.
#[derive(Debug, Clone, Copy)]
pub struct Launch {
    /// `--spin`: busy-poll for requests.
    pub spin: bool,
    /// Pinned to core 0 (beside the hog).
    pub hog: bool,
    /// Planning threads.
    pub threads: usize,
    /// Every request logged (`--log-dir`), as deployed.
    pub log: bool,
    /// Accepted weights persisted (`--state-dir`: an fsync per version), as deployed.
    pub persist: bool,
    /// `--rt-priority` of the planning threads (`None`: the normal scheduler, as by default).
    pub rt_priority: Option<u8>,
    /// `--lock-memory`: no page of the service paged out.
    pub lock_memory: bool,
}

impl Launch {
    /// As deployed: logging, [`ServiceProcess::threads`] planning threads.
    pub fn deployed(spin: bool, hog: bool) -> Self {
        Launch {
            spin,
            hog,
            threads: ServiceProcess::threads(spin, hog),
            log: true,
            persist: true,
            rt_priority: None,
            lock_memory: false,
        }
    }
}

/// Where one bench process keeps its services' state, logs and configs: one directory per
/// bench, named by its pid, so that [`sweep_stale_runs`] can tell a killed bench's leftovers
/// (its pid gone) from a running bench's.
pub fn run_dir(base: &Path, pid: u32) -> PathBuf {
    base.join(format!("planner-bench.{pid}"))
}

/// Removes the directories of [`run_dir`] under `base` whose bench is no longer running: a
/// bench killed before its services' `Drop` ran leaves its episode logs (up to 256 MiB a
/// service) behind, and the next run clears them. Returns the directories removed.
pub fn sweep_stale_runs(base: &Path) -> Vec<PathBuf> {
    let Ok(entries) = std::fs::read_dir(base) else { return Vec::new() };
    let mut removed = Vec::new();
    for e in entries.flatten() {
        let name = e.file_name();
        let Some(pid) =
            name.to_str().and_then(|n| n.strip_prefix("planner-bench.")).and_then(|p| p.parse::<u32>().ok())
        else {
            continue;
        };
        // Not this process's own, and no process of that pid: a bench that is gone.
        if pid != std::process::id()
            && !Path::new(&format!("/proc/{pid}")).exists()
            && std::fs::remove_dir_all(e.path()).is_ok()
        {
            removed.push(e.path());
        }
    }
    removed
}

/// A `planner-service` child, stopped with SIGTERM on drop.
pub struct ServiceProcess {
    pub child: Child,
    pub name: String,
    _dir: PathBuf,
}

impl ServiceProcess {
    /// One planning thread when slowed (`hog`: its one core) or busy-polling (the client spins on
    /// the other core); two otherwise.
    pub fn threads(spin: bool, hog: bool) -> usize {
        if spin || hog { 1 } else { 2 }
    }

    pub fn start(name: &str, config: &PlannerConfig, how: Launch) -> Result<Self, String> {
        let Launch { spin, hog, threads, log, persist, rt_priority, lock_memory } = how;
        let dir = run_dir(&std::env::temp_dir(), std::process::id()).join(name);
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).map_err(|e| e.to_string())?;
        #[derive(Serialize)]
        struct File<'a> {
            /// Segments of 16 MiB, 256 MiB in all: a soak rotates and drops the oldest.
            log_segment_mb: u64,
            log_total_mb: u64,
            planner: &'a PlannerConfig,
        }
        let cfg_path = dir.join("service.toml");
        std::fs::write(
            &cfg_path,
            toml::to_string(&File { log_segment_mb: 16, log_total_mb: 256, planner: config })
                .map_err(|e| e.to_string())?,
        )
        .map_err(|e| e.to_string())?;
        let exe = sibling("planner-service")?;
        let threads = threads.to_string();
        let mut cmd = if hog {
            let mut c = Command::new("taskset");
            c.arg("-c").arg("0").arg(&exe);
            c
        } else {
            Command::new(&exe)
        };
        // As deployed: accepted weights persisted (an fsync per swap), every request logged.
        // `--exit-with-parent`: a killed bench leaves no service planning beside the next run.
        cmd.args(["--name", name, "--threads", &threads, "--stats-every", "3600"])
            .arg(format!("--exit-with-parent={}", std::process::id()))
            .arg("--config")
            .arg(&cfg_path);
        if persist {
            cmd.arg("--state-dir").arg(dir.join("state"));
        }
        if log {
            cmd.arg("--log-dir").arg(dir.join("log"));
        }
        if spin {
            cmd.arg("--spin");
        }
        if let Some(p) = rt_priority {
            cmd.arg("--rt-priority").arg(p.to_string());
        }
        if lock_memory {
            cmd.arg("--lock-memory");
        }
        let mut child = cmd
            .env("RUST_LOG", std::env::var("BENCH_SERVICE_LOG").unwrap_or_else(|_| "warn".into()))
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .map_err(|e| format!("starting planner-service: {e}"))?;
        let stdout = child.stdout.take().ok_or("no stdout")?;
        let mut lines = BufReader::new(stdout).lines();
        loop {
            match lines.next() {
                Some(Ok(l)) if l.starts_with("planner-service ready") => break,
                Some(Ok(_)) => {}
                _ => return Err("planner-service exited before it was ready".into()),
            }
        }
        Ok(ServiceProcess { child, name: name.to_string(), _dir: dir })
    }

    /// Resident memory, from `/proc/PID/status`.
    pub fn resident(&self) -> Option<Resident> {
        let status = std::fs::read_to_string(format!("/proc/{}/status", self.child.id())).ok()?;
        let field = |name: &str| {
            status
                .lines()
                .find_map(|l| l.strip_prefix(name))
                .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
        };
        Some(Resident {
            rss: field("VmRSS:")?,
            anon: field("RssAnon:")?,
            file: field("RssFile:")?,
            shmem: field("RssShmem:")?,
        })
    }
}

impl Drop for ServiceProcess {
    fn drop(&mut self) {
        let _ = Command::new("kill").arg("-TERM").arg(self.child.id().to_string()).status();
        let _ = self.child.wait();
        let _ = std::fs::remove_dir_all(&self._dir);
    }
}

/// A process's resident memory, KiB, and its parts: anonymous (heap and stacks: where a leak
/// would show), file-backed (the binary and libraries), shared memory (iceoryx2's segments,
/// which count as their pages are first touched, up to their fixed size).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct Resident {
    pub rss: u64,
    pub anon: u64,
    pub file: u64,
    pub shmem: u64,
}

/// A CPU hog pinned to core 0 (this binary's hidden `hog` command), killed on drop.
pub struct Hog(Child);

impl Hog {
    /// `duty_us`: see [`hog`].
    pub fn start(duty_us: u64) -> Result<Self, String> {
        let exe = std::env::current_exe().map_err(|e| e.to_string())?;
        Command::new("taskset")
            .arg("-c")
            .arg("0")
            .arg(exe)
            .arg("hog")
            .arg("--duty-us")
            .arg(duty_us.to_string())
            .spawn()
            .map(Hog)
            .map_err(|e| format!("hog: {e}"))
    }
}

impl Drop for Hog {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// Pins this process (all its threads) to core `cpu`.
pub fn pin_self(cpu: usize) {
    let _ =
        Command::new("taskset").args(["-a", "-p", "-c", &cpu.to_string(), &std::process::id().to_string()]).output();
}

/// Pushes a new weights version every `1/hz` s until told to stop, while `on` (if given) is set.
/// Returns the versions pushed.
fn swapper(name: String, hz: f64, stop: Arc<AtomicBool>, on: Option<Arc<AtomicBool>>) -> thread::JoinHandle<u64> {
    thread::spawn(move || {
        let Ok(c) = WeightsClient::connect(&name) else { return 0 };
        let base = c.current().map(|c| c.version).unwrap_or(0);
        let mut w = Weights::hand_set();
        let period = Duration::from_secs_f64(1.0 / hz);
        let mut n = 0;
        let mut next = Instant::now();
        while !stop.load(Ordering::Relaxed) {
            if on.as_ref().is_none_or(|on| on.load(Ordering::Relaxed)) {
                n += 1;
                w.version = base + n;
                if c.push(&w).is_err() {
                    break;
                }
            }
            next += period;
            thread::sleep(next.saturating_duration_since(Instant::now()));
        }
        n
    })
}

/// `plan_until` of the planner alone, ms.
#[derive(Debug, Clone, Copy)]
pub struct InProcess {
    pub p50_ms: f64,
    pub p99_ms: f64,
    pub max_ms: f64,
}

impl InProcess {
    /// No planning (the empty world is refused before it).
    pub const NONE: InProcess = InProcess { p50_ms: 0.0, p99_ms: 0.0, max_ms: 0.0 };
}

/// The planner alone on the same requests with the same budget and thread count.
pub fn in_process(
    snapshot: &Snapshot,
    config: &PlannerConfig,
    budget: Duration,
    reps: usize,
    threads: usize,
) -> Result<InProcess, String> {
    let planner = Planner::new(config.clone()).map_err(|e| e.to_string())?;
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().map_err(|e| e.to_string())?;
    let w = Weights::hand_set();
    let mut h = hist();
    let mut times = planner::joint::StageTimes::default();
    // As the service plans: with a workspace kept from request to request.
    let mut ws = planner::Workspace::new();
    pool.install(|| {
        for r in 0..reps + 10 {
            let t0 = Instant::now();
            if let Ok(p) =
                planner.plan_until_in(snapshot, &w, &RefineConfig::default(), t0 + budget, &mut times, &mut ws)
            {
                ws.recycle_plan(p);
            }
            if r >= 10 {
                let _ = h.record((t0.elapsed().as_micros() as u64).max(1));
            }
        }
    });
    Ok(InProcess { p50_ms: ms(&h, 0.5), p99_ms: ms(&h, 0.99), max_ms: h.max() as f64 / 1e3 })
}

/// A fresh service for `case` (beside its hog, if it has one) and a client of it.
fn serve(case: &Case, kind: &str) -> Result<(Option<Hog>, ServiceProcess, PlannerClient), String> {
    let name = format!(
        "bench-{kind}-{}-{}-{}",
        case.workload,
        std::process::id(),
        Instant::now().elapsed().as_nanos() % 1_000_000
    );
    let hog = if case.launch.hog { Some(Hog::start(case.hog_duty_us)?) } else { None };
    let svc = ServiceProcess::start(&name, case.config, case.launch)?;
    let opts = match case.client_tail {
        Some(tail) => client::Options { wait: client::Wait::EventsThenSpin { tail }, ..Default::default() },
        None => client_options(case.launch.spin),
    };
    let c = PlannerClient::connect_with(&name, &opts).map_err(|e| e.to_string())?;
    Ok((hog, svc, c))
}

/// Runs one row against a fresh service.
pub fn run_case(case: &Case, inprocess: InProcess) -> Result<Row, String> {
    let (_hog, svc, c) = serve(case, "row")?;
    let stop = Arc::new(AtomicBool::new(false));
    let swaps = (case.swaps_hz > 0.0).then(|| swapper(svc.name.clone(), case.swaps_hz, stop.clone(), None));
    let (mut rtt, mut over, mut to_service, mut to_client) = (hist(), hist(), hist(), hist());
    let (mut misses, mut late, mut refused, mut cut, mut unanswered, mut major_faults) = (0, 0, 0, 0, 0, 0);
    let steal0 = steal_ms();
    let budget_us = case.budget.as_micros() as u64;
    let start = Instant::now();
    for i in 0..case.reps + 20 {
        if case.rate_hz > 0.0 {
            // On its tick; a tick missed (an answer later than the period) is not made up.
            let tick = start + Duration::from_secs_f64(i as f64 / case.rate_hz);
            thread::sleep(tick.saturating_duration_since(Instant::now()));
        }
        let mut r = c.request_with(case.snapshot).map_err(|e| e.to_string())?;
        r.ids(i as u64, 1);
        let client_before = transport::sched::ThreadTimes::now();
        let t0 = Instant::now();
        let sent_ns = ipc_types::monotonic_ns();
        let answer = match r.exchange(case.budget) {
            Ok(a) => a,
            // A stall of the host can hold an answer past the client's timeout: that is the
            // worst round trip of the row, not the end of the run.
            Err(ClientError::Timeout(_)) => {
                if i >= 20 {
                    unanswered += 1;
                    late += 1;
                    let _ = rtt.record((t0.elapsed().as_micros() as u64).max(1));
                    if case.show_late {
                        eprintln!("unanswered: request {i} given up after {} µs", t0.elapsed().as_micros());
                    }
                }
                continue;
            }
            Err(e) => return Err(format!("request {i}: {e}")),
        };
        let round = t0.elapsed();
        let got_ns = ipc_types::monotonic_ns();
        let client = client_before.zip(transport::sched::ThreadTimes::now()).map(|(a, b)| b.since(a));
        if i < 20 {
            continue;
        }
        // Both legs on the host's monotonic clock, which client and service share.
        let (to_service_us, to_client_us) = (
            answer.response().received_ns.saturating_sub(sent_ns) / 1000,
            got_ns.saturating_sub(answer.response().sent_ns) / 1000,
        );
        let _ = to_service.record(to_service_us.max(1));
        let _ = to_client.record(to_client_us.max(1));
        let service_us = answer.service_us();
        let planned = answer.response().outcome == PlanOutcome::Planned.code();
        major_faults += answer.response().planner_major_faults;
        let plan = &answer.response().plan;
        if !planned {
            refused += 1;
            if case.show_late && case.workload != "empty" {
                let resp = answer.response();
                eprintln!(
                    "no plan: {}; received at {} ns, sent at {} ns (CLOCK_MONOTONIC); planning thread on a CPU {} µs, waiting for one {} µs, major faults {}",
                    ipc_types::read_reason(&resp.reason),
                    resp.received_ns,
                    resp.sent_ns,
                    resp.planner_cpu_ns / 1000,
                    resp.planner_waited_ns / 1000,
                    resp.planner_major_faults
                );
            }
        } else if plan.cut != 0 {
            cut += 1;
        }
        let round_us = round.as_micros() as u64;
        let _ = rtt.record(round_us.max(1));
        let _ = over.record(((round_us as f64 - service_us).max(1.0)) as u64);
        let missed = service_us > budget_us as f64;
        misses += u64::from(missed);
        let is_late = round_us > budget_us + 500;
        late += u64::from(is_late);
        if (is_late || missed) && case.show_late {
            let t = plan.timings;
            let resp = answer.response();
            // Where the planning thread's wall time went: on a CPU, waiting behind other
            // threads of this machine, or neither (the vCPU itself held, or the thread asleep,
            // e.g. in a major fault).
            let (cpu, waited) = (resp.planner_cpu_ns / 1000, resp.planner_waited_ns / 1000);
            let held = (t.total_us as u64).saturating_sub(cpu + waited);
            let c = client.unwrap_or_default();
            eprintln!(
                "{}: round trip {round_us} µs = to the service {to_service_us} + in it {service_us:.0} (prepare {:.0}, behaviour {:.0}, trajectory {:.0}, planner total {:.0}: on a CPU {cpu}, waiting for one {waited}, neither {held}; major faults {}) + back {to_client_us} µs; client thread on a CPU {}, waiting for one {} µs, major faults {}; cut {:#x}, outcome {}; answered at {got_ns} ns (CLOCK_MONOTONIC)",
                if is_late { "late" } else { "missed" },
                t.prepare_us,
                t.behaviour_us,
                t.trajectory_us,
                t.total_us,
                resp.planner_major_faults,
                c.cpu_ns / 1000,
                c.waited_ns / 1000,
                c.major_faults,
                plan.cut,
                resp.outcome
            );
        }
    }
    stop.store(true, Ordering::Relaxed);
    if let Some(s) = swaps {
        let _ = s.join();
    }
    drop(svc);
    Ok(Row {
        stage: "latency",
        workload: case.workload.to_string(),
        mode: case.mode(),
        client_tail_us: case.client_tail.map_or(0, |t| t.as_micros() as u64),
        budget_ms: case.budget.as_secs_f64() * 1e3,
        swaps_hz: case.swaps_hz,
        hog: case.launch.hog,
        hog_duty_us: case.hog_duty_us,
        service_threads: case.launch.threads,
        log: case.launch.log,
        persist: case.launch.persist,
        service_rt_priority: case.launch.rt_priority.unwrap_or(0),
        service_lock_memory: case.launch.lock_memory,
        rate_hz: case.rate_hz,
        reps: case.reps,
        p50_ms: ms(&rtt, 0.5),
        p90_ms: ms(&rtt, 0.9),
        p99_ms: ms(&rtt, 0.99),
        p999_ms: ms(&rtt, 0.999),
        max_ms: rtt.max() as f64 / 1e3,
        inprocess_p50_ms: inprocess.p50_ms,
        inprocess_p99_ms: inprocess.p99_ms,
        inprocess_max_ms: inprocess.max_ms,
        overhead_p50_us: over.value_at_quantile(0.5) as f64,
        overhead_p99_us: over.value_at_quantile(0.99) as f64,
        to_service_p99_us: to_service.value_at_quantile(0.99) as f64,
        to_client_p99_us: to_client.value_at_quantile(0.99) as f64,
        misses,
        late_round_trips: late,
        refused,
        cut,
        unanswered,
        steal_ms: steal_ms() - steal0,
        major_faults,
    })
}

/// iceoryx2's own floor: the same request-response and event services, the same message types,
/// a server that answers at once (this binary's hidden `echo` command). Returns the row.
///
/// With `think`, the echo server busy-waits that long before each answer, as the service plans:
/// the floor of a round trip whose client sleeps as long as it does against the service.
pub fn floor(spin: bool, reps: usize, snapshot: &Snapshot, think: Duration) -> Result<Row, String> {
    let name = format!("bench-floor-{}-{}-{}", std::process::id(), mode(spin), think.as_micros());
    let exe = std::env::current_exe().map_err(|e| e.to_string())?;
    let mut cmd = Command::new(exe);
    cmd.args(["echo", "--name", &name, "--think-us", &think.as_micros().to_string()]);
    if spin {
        cmd.arg("--spin");
    }
    let mut child = cmd.stdout(Stdio::piped()).spawn().map_err(|e| e.to_string())?;
    if let Some(out) = child.stdout.take() {
        let _ = BufReader::new(out).lines().next();
    }
    let opts = client_options(spin);
    let c = PlannerClient::connect_with(&name, &opts).map_err(|e| e.to_string())?;
    let (mut rtt, mut over) = (hist(), hist());
    let steal0 = steal_ms();
    for i in 0..reps + 20 {
        let r = c.request_with(snapshot).map_err(|e| e.to_string())?;
        let t0 = Instant::now();
        let answer = r.exchange(think + Duration::from_millis(100)).map_err(|e| e.to_string())?;
        let round = t0.elapsed().as_micros() as u64;
        if i >= 20 {
            let _ = rtt.record(round.max(1));
            let _ = over.record(((round as f64 - answer.service_us()).max(1.0)) as u64);
        }
    }
    let _ = child.kill();
    let _ = child.wait();
    Ok(Row {
        stage: "floor",
        workload: if think.is_zero() {
            "iceoryx2".into()
        } else {
            format!("iceoryx2, {} µs think", think.as_micros())
        },
        mode: mode(spin),
        client_tail_us: 0,
        budget_ms: 0.0,
        swaps_hz: 0.0,
        hog: false,
        hog_duty_us: 0,
        service_threads: 0,
        log: false,
        persist: false,
        service_rt_priority: 0,
        service_lock_memory: false,
        rate_hz: 0.0,
        reps,
        p50_ms: ms(&rtt, 0.5),
        p90_ms: ms(&rtt, 0.9),
        p99_ms: ms(&rtt, 0.99),
        p999_ms: ms(&rtt, 0.999),
        max_ms: rtt.max() as f64 / 1e3,
        inprocess_p50_ms: 0.0,
        inprocess_p99_ms: 0.0,
        inprocess_max_ms: 0.0,
        overhead_p50_us: over.value_at_quantile(0.5) as f64,
        overhead_p99_us: over.value_at_quantile(0.99) as f64,
        to_service_p99_us: f64::NAN,
        to_client_p99_us: f64::NAN,
        misses: 0,
        late_round_trips: 0,
        refused: reps as u64,
        cut: 0,
        unanswered: 0,
        steal_ms: steal_ms() - steal0,
        major_faults: 0,
    })
}

/// The echo server of [`floor`]: receive, answer `Invalid` at once (as the service answers an
/// empty world, minus the validation), wake the client.
pub fn echo(name: &str, spin: bool, think: Duration) -> Result<(), String> {
    let names = transport::Names::new(name).map_err(|e| e.to_string())?;
    let node = transport::node("bench-echo").map_err(|e| e.to_string())?;
    let plan = transport::plan_service(&node, &names).map_err(|e| e.to_string())?;
    let server = plan.server_builder().create().map_err(|e| format!("{e:?}"))?;
    let to_server = transport::events(&node, &names.plan_to_server).map_err(|e| e.to_string())?;
    let listener = transport::listener(&to_server, &names.plan_to_server).map_err(|e| e.to_string())?;
    let to_clients = transport::events(&node, &names.to_clients).map_err(|e| e.to_string())?;
    let notifier = transport::notifier(&to_clients, &names.to_clients).map_err(|e| e.to_string())?;
    println!("echo ready");
    loop {
        match server.receive() {
            Ok(Some(req)) => {
                let received_ns = ipc_types::monotonic_ns();
                let t0 = Instant::now();
                while t0.elapsed() < think {
                    std::hint::spin_loop();
                }
                let Ok(mut resp) = req.loan_uninit() else { continue };
                let p = ipc_types::zeroed_in_place(resp.payload_mut());
                p.layout_version = LAYOUT_VERSION;
                p.outcome = PlanOutcome::Invalid.code();
                p.received_ns = received_ns;
                p.sent_ns = ipc_types::monotonic_ns();
                // SAFETY: zeroed in place.
                let _ = unsafe { resp.assume_init() }.send();
                transport::wake(&notifier, *req.user_header());
            }
            Ok(None) if spin => std::hint::spin_loop(),
            Ok(None) => {
                let _ = listener.timed_wait(|_| {}, Duration::from_millis(100));
            }
            Err(e) => return Err(format!("{e:?}")),
        }
    }
}

/// Busy work for [`Hog`]. With `duty_us` > 0 it works that long, then sleeps that long, over
/// and over: half of its core in turns of `duty_us`, so a neighbour runs about half as fast, as
/// on a core half as fast. With 0 it never sleeps, and a neighbour loses the CPU for whole
/// scheduler ticks (4 ms at HZ=250) at a time.
pub fn hog(duty_us: u64) -> ! {
    let mut x = 0u64;
    let duty = Duration::from_micros(duty_us);
    loop {
        let t0 = Instant::now();
        while duty.is_zero() || t0.elapsed() < duty {
            x = std::hint::black_box(x.wrapping_mul(6364136223846793005).wrapping_add(1));
        }
        thread::sleep(duty);
    }
}

/// The snapshot refused at once (no lanes): the service's own path with no planning.
pub fn empty_world() -> Box<Snapshot> {
    let mut s = Snapshot::new_boxed();
    s.ego_length = 4.5;
    s.ego_width = 1.8;
    s
}

pub fn write_rows(path: Option<&Path>, rows: &[serde_json::Value]) -> Result<(), String> {
    if let Some(p) = path {
        if let Some(dir) = p.parent() {
            let _ = std::fs::create_dir_all(dir);
        }
        let text = serde_json::to_string_pretty(rows).map_err(|e| e.to_string())?;
        std::fs::write(p, text).map_err(|e| format!("{}: {e}", p.display()))?;
    }
    Ok(())
}

/// The service against iceoryx2's own floor, interleaved so that both see the same machine:
/// `planner-service` and the echo server run side by side, and requests alternate between them
/// in blocks of 50 until each has had `reps`. The machine's wake-up latency drifts between runs
/// (on the KVM guest of `bench/README.md` the event floor's median is 5 µs in some minutes and
/// 75 µs in others), so only an interleaved ratio says what the service adds.
#[derive(Debug, Serialize)]
pub struct Paired {
    pub stage: &'static str,
    pub workload: String,
    pub mode: &'static str,
    pub reps: usize,
    pub floor_p50_us: f64,
    pub floor_p99_us: f64,
    pub service_p50_us: f64,
    pub service_p99_us: f64,
    /// Service over floor, at p50 and p99.
    pub ratio_p50: f64,
    pub ratio_p99: f64,
}

pub fn paired_floor(spin: bool, reps: usize, snapshot: &Snapshot, config: &PlannerConfig) -> Result<Paired, String> {
    let name = format!("bench-paired-{}-{}", std::process::id(), mode(spin));
    let exe = std::env::current_exe().map_err(|e| e.to_string())?;
    let mut cmd = Command::new(exe);
    cmd.args(["echo", "--name", &format!("{name}-echo")]);
    if spin {
        cmd.arg("--spin");
    }
    let mut echo = cmd.stdout(Stdio::piped()).spawn().map_err(|e| e.to_string())?;
    if let Some(out) = echo.stdout.take() {
        let _ = BufReader::new(out).lines().next();
    }
    let svc = ServiceProcess::start(&format!("{name}-svc"), config, Launch::deployed(spin, false))?;
    let opts = client_options(spin);
    let to_echo = PlannerClient::connect_with(&format!("{name}-echo"), &opts).map_err(|e| e.to_string())?;
    let to_svc = PlannerClient::connect_with(&svc.name, &opts).map_err(|e| e.to_string())?;
    let (mut floor, mut service) = (hist(), hist());
    let budget = Duration::from_millis(100);
    let mut done = 0;
    let mut warm = true;
    while done < reps {
        for (c, h) in [(&to_echo, &mut floor), (&to_svc, &mut service)] {
            for _ in 0..50 {
                let r = c.request_with(snapshot).map_err(|e| e.to_string())?;
                let t0 = Instant::now();
                r.exchange(budget).map_err(|e| e.to_string())?;
                if !warm {
                    let _ = h.record((t0.elapsed().as_micros() as u64).max(1));
                }
            }
        }
        if warm {
            warm = false;
        } else {
            done += 50;
        }
    }
    let _ = echo.kill();
    let _ = echo.wait();
    drop(svc);
    let q = |h: &Histogram<u64>, v: f64| h.value_at_quantile(v) as f64;
    Ok(Paired {
        stage: "paired",
        workload: "empty".into(),
        mode: mode(spin),
        reps,
        floor_p50_us: q(&floor, 0.5),
        floor_p99_us: q(&floor, 0.99),
        service_p50_us: q(&service, 0.5),
        service_p99_us: q(&service, 0.99),
        ratio_p50: q(&service, 0.5) / q(&floor, 0.5),
        ratio_p99: q(&service, 0.99) / q(&floor, 0.99),
    })
}

/// Weight swaps against none in one service, interleaved: requests alternate in blocks of
/// [`SWAP_BLOCK`] between swaps at `swaps_hz` and none, so that both halves see the same
/// machine. Separate rows of one configuration differ by up to ±25 % at p99 on the KVM guest
/// of `bench/README.md`; only an interleaved ratio says what the swaps add.
#[derive(Debug, Serialize)]
pub struct SwapPair {
    pub stage: &'static str,
    pub workload: String,
    pub mode: &'static str,
    pub budget_ms: f64,
    pub swaps_hz: f64,
    /// Requests in each half.
    pub reps: usize,
    /// Versions pushed (and accepted) during the swapping blocks.
    pub swaps: u64,
    pub off_p50_ms: f64,
    pub off_p99_ms: f64,
    pub on_p50_ms: f64,
    pub on_p99_ms: f64,
    /// Round-trip p99 with swaps against without, %.
    pub p99_change_pct: f64,
    /// Requests with no answer within the client's timeout (either half).
    pub unanswered: u64,
}

/// Requests per block of [`paired_swaps`].
pub const SWAP_BLOCK: usize = 100;

pub fn paired_swaps(case: &Case) -> Result<SwapPair, String> {
    let (_hog, svc, c) = serve(case, "swaps")?;
    let (stop, on) = (Arc::new(AtomicBool::new(false)), Arc::new(AtomicBool::new(false)));
    let pusher = swapper(svc.name.clone(), case.swaps_hz, stop.clone(), Some(on.clone()));
    let (mut off_h, mut on_h) = (hist(), hist());
    let mut unanswered = 0;
    const WARM: usize = 20;
    for i in 0..2 * case.reps + WARM {
        let swapping = i >= WARM && ((i - WARM) / SWAP_BLOCK) % 2 == 1;
        on.store(swapping, Ordering::Relaxed);
        let mut r = c.request_with(case.snapshot).map_err(|e| e.to_string())?;
        r.ids(i as u64, 1);
        let t0 = Instant::now();
        match r.exchange(case.budget) {
            // Counted at the time given up after, as in a row.
            Ok(_) => {}
            Err(ClientError::Timeout(_)) => unanswered += u64::from(i >= WARM),
            Err(e) => return Err(format!("request {i}: {e}")),
        }
        let us = (t0.elapsed().as_micros() as u64).max(1);
        if i >= WARM {
            let _ = if swapping { on_h.record(us) } else { off_h.record(us) };
        }
    }
    stop.store(true, Ordering::Relaxed);
    let swaps = pusher.join().unwrap_or(0);
    drop(svc);
    let (off_p99, on_p99) = (ms(&off_h, 0.99), ms(&on_h, 0.99));
    Ok(SwapPair {
        stage: "swap_pair",
        workload: case.workload.to_string(),
        mode: case.mode(),
        budget_ms: case.budget.as_secs_f64() * 1e3,
        swaps_hz: case.swaps_hz,
        reps: case.reps,
        swaps,
        off_p50_ms: ms(&off_h, 0.5),
        off_p99_ms: off_p99,
        on_p50_ms: ms(&on_h, 0.5),
        on_p99_ms: on_p99,
        p99_change_pct: 100.0 * (on_p99 / off_p99 - 1.0),
        unanswered,
    })
}
