//! Stage latencies, median and p99 (p99.9 for budgets) over many cycles, with optional JSON output:
//!
//! - `bench behaviour --workload peer|paper`: the behaviour stage on 1 and 2 threads;
//! - `bench trajectory --workload paper`: the trajectory stage (fitter, refinement, and
//!   refinement under time budgets) on one thread, after one behaviour-stage plan.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use bench::{latency, workloads};
use clap::{Parser, Subcommand};
use planner::{Planner, PlannerConfig, PruneMode, Weights};
use serde::Serialize;

/// Writes a line to stdout; a closed pipe (`| head`) ends the command quietly instead of panicking.
macro_rules! say {
    ($($t:tt)*) => {{
        use std::io::Write as _;
        if writeln!(std::io::stdout(), $($t)*).is_err() {
            std::process::exit(0);
        }
    }};
}

#[derive(Parser)]
#[command(name = "bench", about = "Planner latency benchmarks")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// The behaviour stage: snapshot validation, paths, worlds, candidates, costs and argmin.
    Behaviour {
        /// `peer` (the peer planners' workload) or `paper`.
        #[arg(long, default_value = "peer")]
        workload: String,
        /// Thread counts to run, comma separated.
        #[arg(long, value_delimiter = ',', default_value = "1,2")]
        threads: Vec<usize>,
        #[arg(long, default_value_t = 300)]
        reps: usize,
        /// For `paper`: `bounded` (the planning path: pruning and branch and bound), `full`
        /// (every candidate fully costed), or both.
        #[arg(long, value_delimiter = ',', default_value = "bounded,full")]
        modes: Vec<String>,
        /// Write the results as a JSON list here.
        #[arg(long)]
        json: Option<PathBuf>,
    },
    /// The service: round trips with planner-service as a separate process, next to in-process
    /// planning and iceoryx2's own floor.
    Latency(LatencyArgs),
    /// (for `latency`) an iceoryx2 echo server.
    #[command(hide = true)]
    Echo {
        #[arg(long)]
        name: String,
        #[arg(long)]
        spin: bool,
        #[arg(long, default_value_t = 0)]
        think_us: u64,
    },
    /// (for `latency --hog`) busy work.
    /// The planner alone with a deadline, in this process (pin it with taskset to slow it).
    #[command(hide = true)]
    Inproc {
        #[arg(long, default_value = "paper")]
        workload: String,
        #[arg(long, default_value_t = 10.0)]
        budget_ms: f64,
        #[arg(long, default_value_t = 500)]
        reps: usize,
        #[arg(long, default_value_t = 1)]
        threads: usize,
    },
    #[command(hide = true)]
    Hog {
        #[arg(long, default_value_t = 0)]
        duty_us: u64,
    },
    /// The trajectory stage: fit, refinement to convergence, and refinement under budgets.
    Trajectory {
        #[arg(long, default_value = "paper")]
        workload: String,
        /// Unconstrained runs (to convergence).
        #[arg(long, default_value_t = 300)]
        reps: usize,
        /// Budgets to run under, ms, comma separated.
        #[arg(long, value_delimiter = ',', num_args = 0.., default_value = "0.5,1,2")]
        budgets: Vec<f64>,
        /// Runs per budget (p99.9 needs thousands).
        #[arg(long, default_value_t = 3000)]
        budget_reps: usize,
        #[arg(long)]
        json: Option<PathBuf>,
    },
}

#[derive(clap::Args)]
struct LatencyArgs {
    /// `empty` (refused at validation: the transport floor of the service), `peer`, `paper`.
    #[arg(long, value_delimiter = ',', default_value = "empty,peer,paper")]
    workloads: Vec<String>,
    /// `event` (both sides sleep on iceoryx2 events), `spin` (both busy-poll) and/or `tail`
    /// (the service sleeps on events, the client too until `--tail-us` before the deadline,
    /// then busy-polls).
    #[arg(long, value_delimiter = ',', default_value = "event,spin")]
    modes: Vec<String>,
    /// The client's polling stretch before the deadline in `tail` mode, µs.
    #[arg(long, default_value_t = 1000)]
    tail_us: u64,
    /// Budgets of the requests, ms.
    #[arg(long, value_delimiter = ',', default_value = "5,10,20")]
    budgets: Vec<f64>,
    /// Weight swaps per second pushed while measuring (0: none).
    #[arg(long, value_delimiter = ',', default_value = "0,100")]
    swaps: Vec<f64>,
    /// Requests per row (p99.9 needs a thousand or more).
    #[arg(long, default_value_t = 2000)]
    reps: usize,
    /// Slow the service 2×: pinned to core 0 with one planning thread, beside a CPU hog pinned
    /// there too; this process on core 1.
    #[arg(long)]
    hog: bool,
    /// The hog works and sleeps in turns of this many µs (half the core in fine turns: a core
    /// about half as fast); 0: it never sleeps, and the service loses its core for whole
    /// scheduler ticks at a time.
    #[arg(long, default_value_t = 100)]
    hog_duty_us: u64,
    /// Planning threads of the service (default: 1 in spin mode or with the hog, else 2).
    #[arg(long)]
    service_threads: Option<usize>,
    /// Start the service without its episode log (what logging costs; deployed, it logs).
    #[arg(long)]
    no_log: bool,
    /// Start the service without a state dir: accepted weights are not persisted (what the fsync
    /// per version costs; deployed, they are).
    #[arg(long)]
    no_persist: bool,
    /// Start the service with its planning threads under `SCHED_FIFO` at this priority
    /// (`planner-service --rt-priority`; not with spin mode). Not with `--hog` either: a
    /// real-time planner is not slowed by a normal-priority hog.
    #[arg(long)]
    service_rt_priority: Option<u8>,
    /// Start the service with `--lock-memory` (no page of it paged out).
    #[arg(long)]
    service_lock_memory: bool,
    /// Requests per second in the table's rows, each sent on its tick (0: back to back, each
    /// as soon as the last is answered, which keeps the service busy all the time).
    #[arg(long, default_value_t = 0.0)]
    rate: f64,
    /// Instead of the table: the paper workload at 100 Hz with a 10 ms budget for this many
    /// minutes, with the service's resident memory at start (after 30 s) and at the end.
    #[arg(long)]
    soak: Option<f64>,
    /// Seconds of the stall probe run first (one spinning thread per core, timing the gaps the
    /// machine leaves between its clock reads); 0 skips it.
    #[arg(long, default_value_t = 10.0)]
    stall_probe: f64,
    /// Print every round trip later than budget + 0.5 ms with the plan's stage times.
    #[arg(long)]
    show_late: bool,
    #[arg(long)]
    json: Option<PathBuf>,
}

#[derive(Serialize)]
struct Row {
    stage: &'static str,
    workload: String,
    mode: &'static str,
    threads: usize,
    /// Whether the cycles refilled a workspace kept from cycle to cycle (as the service's do)
    /// rather than allocating their buffers afresh.
    workspace: bool,
    candidates: usize,
    reps: usize,
    median_ms: f64,
    p99_ms: f64,
    mean_ms: f64,
    min_ms: f64,
    prepare_median_ms: f64,
    /// Candidates sampled (and considered by the search) per second of the median cycle.
    considered_per_s: f64,
    /// Median over the cycles of the candidates costed in full (all 30 sub-costs, whole
    /// horizon): every one in `full` mode, the few the bounds could not rule out in `bounded`.
    fully_costed_median: f64,
    behaviour: String,
}

/// One way of running the behaviour stage's cycles: their times and the last plan.
#[derive(Default)]
struct Run {
    times: Vec<f64>,
    prep: Vec<f64>,
    costed: Vec<f64>,
    last: Option<planner::BehaviourPlan>,
}

fn percentile(sorted: &[f64], q: f64) -> f64 {
    let i = ((sorted.len() as f64 - 1.0) * q).round() as usize;
    sorted[i.min(sorted.len() - 1)]
}

fn main() -> ExitCode {
    let command = Cli::parse().command;
    if matches!(command, Command::Echo { .. } | Command::Hog { .. } | Command::Inproc { .. }) {
        // A helper this bench started: it goes when the bench goes, even when the bench is
        // killed (a hog or echo server left behind would skew every later measurement).
        let _ = rustix::process::set_parent_process_death_signal(Some(rustix::process::Signal::KILL));
    }
    match command {
        Command::Behaviour { workload, threads, reps, modes, json } => behaviour(workload, threads, reps, modes, json),
        Command::Trajectory { workload, reps, budgets, budget_reps, json } => {
            trajectory(workload, reps, budgets, budget_reps, json)
        }
        Command::Latency(args) => match latency_cmd(&args) {
            Ok(()) => ExitCode::SUCCESS,
            Err(e) => {
                eprintln!("error: {e}");
                ExitCode::FAILURE
            }
        },
        Command::Echo { name, spin, think_us } => {
            match latency::echo(&name, spin, std::time::Duration::from_micros(think_us)) {
                Ok(()) => ExitCode::SUCCESS,
                Err(e) => {
                    eprintln!("error: {e}");
                    ExitCode::FAILURE
                }
            }
        }
        Command::Hog { duty_us } => latency::hog(duty_us),
        Command::Inproc { workload, budget_ms, reps, threads } => {
            let Some((snapshot, config)) = workloads::by_name(&workload) else {
                eprintln!("unknown workload `{workload}`");
                return ExitCode::FAILURE;
            };
            let budget = std::time::Duration::from_secs_f64(budget_ms / 1e3);
            match latency::in_process(&snapshot, &config, budget, reps, threads) {
                Ok(r) => {
                    say!(
                        "in-process {workload} budget {budget_ms} ms threads {threads}: p50 {:.3} p99 {:.3} max {:.3} ms",
                        r.p50_ms,
                        r.p99_ms,
                        r.max_ms
                    );
                    ExitCode::SUCCESS
                }
                Err(e) => {
                    eprintln!("error: {e}");
                    ExitCode::FAILURE
                }
            }
        }
    }
}

fn latency_cmd(a: &LatencyArgs) -> Result<(), String> {
    if !(a.rate.is_finite() && a.rate >= 0.0) {
        return Err(format!("--rate {}: requests per second, 0 or more", a.rate));
    }
    if a.service_rt_priority.is_some() && (a.hog || a.modes.iter().any(|m| m == "spin")) {
        return Err("--service-rt-priority is for event and tail modes without --hog".into());
    }
    if a.hog {
        latency::pin_self(1);
    }
    for d in latency::sweep_stale_runs(&std::env::temp_dir()) {
        say!("removed {}, left by a bench that is no longer running", d.display());
    }
    let result = latency_rows(a);
    // Each service removed its own directory when it was stopped; this is their parent.
    let _ = std::fs::remove_dir(latency::run_dir(&std::env::temp_dir(), std::process::id()));
    result
}

fn latency_rows(a: &LatencyArgs) -> Result<(), String> {
    if let Some(minutes) = a.soak {
        return soak(minutes, a.hog, a.json.as_deref());
    }
    let mut rows: Vec<serde_json::Value> = Vec::new();
    let to_value = |r: &latency::Row| serde_json::to_value(r).map_err(|e| e.to_string());
    if a.stall_probe > 0.0 {
        let threads = std::thread::available_parallelism().map_or(2, |n| n.get());
        let s = latency::stall_probe(threads, a.stall_probe);
        say!(
            "stalls   {} spinning threads, {:.0} s: gaps > 0.5 ms {:.1}/min, > 1 ms {:.1}/min, > 2 ms {:.1}/min, > 4 ms {:.1}/min per thread, worst {:.3} ms; steal {:.0} ms",
            s.threads,
            s.seconds,
            s.over_05ms_per_min,
            s.over_1ms_per_min,
            s.over_2ms_per_min,
            s.over_4ms_per_min,
            s.worst_ms,
            s.steal_ms
        );
        rows.push(serde_json::to_value(&s).map_err(|e| e.to_string())?);
    }
    if let Some(m) = a.modes.iter().find(|m| !["event", "spin", "tail"].contains(&m.as_str())) {
        return Err(format!("unknown mode `{m}` (event, spin, tail)"));
    }
    let empty = latency::empty_world();
    // iceoryx2's own floor, answering at once and after the think time of a plan (`tail` has
    // none of its own: the echo server answers at once, long before any deadline).
    for mode in a.modes.iter().filter(|m| *m != "tail") {
        let spin = mode == "spin";
        for think in [0u64, 5000] {
            let row = latency::floor(spin, a.reps, &empty, std::time::Duration::from_micros(think))?;
            say!(
                "floor    {:<24} {:<5} p50 {:.3} ms p99 {:.3} ms p99.9 {:.3} ms max {:.3} ms | beyond the think time p50 {:.0} p99 {:.0} µs",
                row.workload,
                row.mode,
                row.p50_ms,
                row.p99_ms,
                row.p999_ms,
                row.max_ms,
                row.overhead_p50_us,
                row.overhead_p99_us
            );
            rows.push(to_value(&row)?);
        }
    }
    // The service's own path against the floor, interleaved (the empty world is refused at
    // validation: receive, check, answer, log).
    // Event mode only: in spin mode two busy-polling servers and a busy-polling client would be
    // three spinners on two cores.
    if a.workloads.iter().any(|w| w == "empty") && !a.hog {
        for mode in a.modes.iter().filter(|m| *m == "event") {
            let p = latency::paired_floor(mode == "spin", a.reps, &empty, &PlannerConfig::default())?;
            say!(
                "paired   empty vs iceoryx2 {:<5} floor p50 {:.0} p99 {:.0} µs | service p50 {:.0} p99 {:.0} µs | ratio p50 {:.2} p99 {:.2}",
                p.mode,
                p.floor_p50_us,
                p.floor_p99_us,
                p.service_p50_us,
                p.service_p99_us,
                p.ratio_p50,
                p.ratio_p99
            );
            rows.push(serde_json::to_value(&p).map_err(|e| e.to_string())?);
        }
    }
    for w in &a.workloads {
        let (snapshot, config) = match w.as_str() {
            "empty" => (latency::empty_world(), PlannerConfig::default()),
            other => workloads::by_name(other).ok_or_else(|| format!("unknown workload `{other}`"))?,
        };
        for &b in &a.budgets {
            let budget = std::time::Duration::from_secs_f64(b / 1e3);
            for mode in &a.modes {
                let threads =
                    a.service_threads.unwrap_or_else(|| latency::ServiceProcess::threads(mode == "spin", a.hog));
                let inproc = if w == "empty" {
                    latency::InProcess::NONE
                } else {
                    latency::in_process(&snapshot, &config, budget, a.reps.min(1000), threads)?
                };
                for &hz in &a.swaps {
                    let case = latency::Case {
                        workload: w,
                        snapshot: &snapshot,
                        config: &config,
                        budget,
                        launch: latency::Launch {
                            spin: mode == "spin",
                            hog: a.hog,
                            threads,
                            log: !a.no_log,
                            persist: !a.no_persist,
                            rt_priority: a.service_rt_priority,
                            lock_memory: a.service_lock_memory,
                        },
                        swaps_hz: hz,
                        reps: a.reps,
                        show_late: a.show_late,
                        hog_duty_us: a.hog_duty_us,
                        client_tail: (mode == "tail").then(|| std::time::Duration::from_micros(a.tail_us)),
                        rate_hz: a.rate,
                    };
                    let r = latency::run_case(&case, inproc)?;
                    say!(
                        "latency  {:<6} {:<5} budget {:>4} ms swaps {:>3} Hz{}: p50 {:.3} p99 {:.3} p99.9 {:.3} max {:.3} ms | in-process p50 {:.3} p99 {:.3} max {:.3} ms | transport p50 {:.0} p99 {:.0} µs (p99 there {:.0}, back {:.0}) | misses {} late {} cut {} no plan {} unanswered {} | steal {:.0} ms | major faults {}",
                        r.workload,
                        r.mode,
                        r.budget_ms,
                        r.swaps_hz,
                        if r.hog { format!(" (hog, turns of {} µs)", r.hog_duty_us) } else { String::new() },
                        r.p50_ms,
                        r.p99_ms,
                        r.p999_ms,
                        r.max_ms,
                        r.inprocess_p50_ms,
                        r.inprocess_p99_ms,
                        r.inprocess_max_ms,
                        r.overhead_p50_us,
                        r.overhead_p99_us,
                        r.to_service_p99_us,
                        r.to_client_p99_us,
                        r.misses,
                        r.late_round_trips,
                        r.cut,
                        r.refused,
                        r.unanswered,
                        r.steal_ms,
                        r.major_faults
                    );
                    rows.push(to_value(&r)?);
                    if hz > 0.0 && w != "empty" {
                        let p = latency::paired_swaps(&case)?;
                        say!(
                            "swaps    {:<6} {:<5} budget {:>4} ms, {} Hz interleaved in blocks of {}: without p50 {:.3} p99 {:.3} ms | with p50 {:.3} p99 {:.3} ms ({} versions, {} unanswered) | p99 {:+.1} %",
                            p.workload,
                            p.mode,
                            p.budget_ms,
                            p.swaps_hz,
                            latency::SWAP_BLOCK,
                            p.off_p50_ms,
                            p.off_p99_ms,
                            p.on_p50_ms,
                            p.on_p99_ms,
                            p.swaps,
                            p.unanswered,
                            p.p99_change_pct
                        );
                        rows.push(serde_json::to_value(&p).map_err(|e| e.to_string())?);
                    }
                    latency::write_rows(a.json.as_deref(), &rows)?;
                }
            }
        }
    }
    latency::write_rows(a.json.as_deref(), &rows)
}

/// The paper workload at 100 Hz for `minutes`: resident memory of the service after a 30 s
/// warm-up and at the end, deadline misses, latency percentiles.
fn soak(minutes: f64, hog: bool, json: Option<&std::path::Path>) -> Result<(), String> {
    use client::PlannerClient;
    let (snapshot, config) = workloads::paper();
    let name = format!("bench-soak-{}", std::process::id());
    let _hog = if hog { Some(latency::Hog::start(100)?) } else { None };
    let svc = latency::ServiceProcess::start(&name, &config, latency::Launch::deployed(false, hog))?;
    let c = PlannerClient::connect(&name).map_err(|e| e.to_string())?;
    let budget = std::time::Duration::from_millis(10);
    let mut h = hdrhistogram::Histogram::<u64>::new_with_bounds(1, 60_000_000, 3).map_err(|e| e.to_string())?;
    let (mut misses, mut no_plan, mut unanswered, mut n) = (0u64, 0u64, 0u64, 0u64);
    let start = Instant::now();
    let end = start + std::time::Duration::from_secs_f64(minutes * 60.0);
    let mut next = start;
    let mut rss_start: Option<latency::Resident> = None;
    let mut rss_samples: Vec<(f64, latency::Resident)> = Vec::new();
    let steal0 = latency::steal_ms();
    while Instant::now() < end {
        next += std::time::Duration::from_millis(10);
        let mut r = c.request_with(&snapshot).map_err(|e| e.to_string())?;
        r.ids(n, 1);
        let t0 = Instant::now();
        // Any answer counts (a `Late` one too); no answer within the client's timeout is counted
        // and the soak goes on; a service that is gone ends it.
        match r.exchange(budget) {
            Ok(a) => {
                if a.service_us() > 10_000.0 {
                    misses += 1;
                }
                if a.response().outcome != ipc_types::PlanOutcome::Planned.code() {
                    no_plan += 1;
                }
            }
            Err(client::ClientError::Timeout(_)) => unanswered += 1,
            Err(e) => return Err(format!("request {n}: {e}")),
        }
        let _ = h.record((t0.elapsed().as_micros() as u64).max(1));
        n += 1;
        if rss_start.is_none() && start.elapsed() >= std::time::Duration::from_secs(30) {
            rss_start = svc.resident();
        }
        // Resident memory every 30 s, to tell growth from the allocator's ups and downs.
        if n % 3000 == 0
            && let Some(r) = svc.resident()
        {
            rss_samples.push((start.elapsed().as_secs_f64(), r));
        }
        std::thread::sleep(next.saturating_duration_since(Instant::now()));
    }
    let rss_end = svc.resident();
    let steal = latency::steal_ms() - steal0;
    let q = |v: f64| h.value_at_quantile(v) as f64 / 1e3;
    // The parts of resident memory reported on their own: the whole and the anonymous part.
    const RSS: (&str, fn(&latency::Resident) -> u64) = ("RSS", |r| r.rss);
    const ANON: (&str, fn(&latency::Resident) -> u64) = ("anonymous", |r| r.anon);
    let pct = |(_, part): (&str, fn(&latency::Resident) -> u64)| match (rss_start, rss_end) {
        (Some(a), Some(b)) if part(&a) > 0 => Some((part(&b) as f64 / part(&a) as f64 - 1.0) * 100.0),
        _ => None,
    };
    let (growth, anon_growth) = (pct(RSS), pct(ANON));
    let shown = |g: Option<f64>| g.map_or("growth unknown".to_string(), |g| format!("{g:+.2} %"));
    say!(
        "soak {minutes} min at 100 Hz: {n} requests, misses {misses} ({:.3} %), {no_plan} without a plan, {unanswered} unanswered, round trip p50 {:.3} p99 {:.3} p99.9 {:.3} max {:.3} ms, service RSS {:?} KiB at 30 s → {:?} KiB at the end ({}; anonymous {:?} → {:?} KiB, {}; shared memory {:?} → {:?} KiB), steal {steal:.0} ms",
        misses as f64 / n.max(1) as f64 * 100.0,
        q(0.5),
        q(0.99),
        q(0.999),
        h.max() as f64 / 1e3,
        rss_start.map(|r| r.rss),
        rss_end.map(|r| r.rss),
        shown(growth),
        rss_start.map(|r| r.anon),
        rss_end.map(|r| r.anon),
        shown(anon_growth),
        rss_start.map(|r| r.shmem),
        rss_end.map(|r| r.shmem),
    );
    for (what, part) in [RSS, ANON] {
        let after: Vec<u64> = rss_samples.iter().filter(|s| s.0 >= 30.0).map(|s| part(&s.1)).collect();
        if let (Some(lo), Some(hi)) = (after.iter().min(), after.iter().max()) {
            say!(
                "service {what} after 30 s, sampled every 30 s: {} samples between {lo} and {hi} KiB ({:+.2} % of the first)",
                after.len(),
                (*hi as f64 / after[0].max(1) as f64 - 1.0) * 100.0
            );
        }
    }
    let row = serde_json::json!({
        "stage": "soak", "workload": "paper", "minutes": minutes, "requests": n, "misses": misses, "hog": hog,
        "budget_ms": 10.0,
        "no_plan": no_plan, "unanswered": unanswered,
        "p50_ms": q(0.5), "p99_ms": q(0.99), "p999_ms": q(0.999), "max_ms": h.max() as f64 / 1e3,
        "rss_start_kib": rss_start.map(|r| r.rss), "rss_end_kib": rss_end.map(|r| r.rss),
        "rss_samples_kib": rss_samples.iter().map(|(t, r)| (*t, r.rss)).collect::<Vec<_>>(), "rss_growth_pct": growth,
        "anon_start_kib": rss_start.map(|r| r.anon), "anon_end_kib": rss_end.map(|r| r.anon), "anon_growth_pct": anon_growth,
        "resident_samples": rss_samples.iter().map(|(t, r)| serde_json::json!({"t_s": t, "rss_kib": r.rss, "anon_kib": r.anon, "file_kib": r.file, "shmem_kib": r.shmem})).collect::<Vec<_>>(),
        "steal_ms": steal,
    });
    if let Some(p) = json {
        std::fs::write(p, serde_json::to_string_pretty(&row).map_err(|e| e.to_string())?).map_err(|e| e.to_string())?;
    }
    Ok(())
}

fn write_json<T: Serialize>(path: Option<PathBuf>, rows: &[T]) -> ExitCode {
    if let Some(path) = path {
        let text = match serde_json::to_string_pretty(rows) {
            Ok(t) => t,
            Err(e) => {
                eprintln!("error: {e}");
                return ExitCode::FAILURE;
            }
        };
        if let Err(e) = std::fs::write(&path, text) {
            eprintln!("error: {}: {e}", path.display());
            return ExitCode::FAILURE;
        }
    }
    ExitCode::SUCCESS
}

/// One row of `bench trajectory`.
#[derive(Serialize)]
struct TrajRow {
    /// `fitter`, `refine`, `trajectory` (the whole stage, unconstrained) or `budget`.
    stage: &'static str,
    workload: String,
    threads: usize,
    /// The trajectory stage refines the one chosen candidate.
    candidates: usize,
    /// Control variables optimised (2 per step).
    controls: usize,
    reps: usize,
    median_ms: f64,
    p99_ms: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    p999_ms: Option<f64>,
    max_ms: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    budget_ms: Option<f64>,
    iterations_median: f64,
    evaluations_median: f64,
    /// `f(τ*) − f(returned)`, median (0 for runs that returned `τ*`).
    cost_drop_median: f64,
    /// How the runs ended, by refinement status name.
    statuses: std::collections::BTreeMap<&'static str, usize>,
}

fn trajectory(workload: String, reps: usize, budgets: Vec<f64>, budget_reps: usize, json: Option<PathBuf>) -> ExitCode {
    use planner::trajectory::{RefineConfig, refine};
    let Some((snap, cfg)) = workloads::by_name(&workload) else {
        eprintln!("error: unknown workload `{workload}` (peer, paper)");
        return ExitCode::FAILURE;
    };
    let weights = Weights::hand_set();
    let planned = Planner::new(cfg).map_err(|e| e.to_string()).and_then(|p| {
        let prepared = p.prepare(&snap).map_err(|e| e.to_string())?;
        let plan = prepared.argmin(&weights).map_err(|e| e.to_string())?;
        Ok((prepared, plan))
    });
    let (prepared, plan) = match planned {
        Ok(x) => x,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::FAILURE;
        }
    };
    // One thread: the stage is sequential; keep rayon from spinning up anywhere else.
    let pool = match rayon::ThreadPoolBuilder::new().num_threads(1).build() {
        Ok(p) => p,
        Err(e) => {
            eprintln!("error: thread pool: {e}");
            return ExitCode::FAILURE;
        }
    };
    let controls = 2 * (plan.trajectory.len() - 1);
    let mut rows = Vec::new();
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        percentile(v, 0.5)
    };
    let run = |budget: Option<f64>, n: usize| {
        let rc = RefineConfig {
            budget: budget.map(|b| std::time::Duration::from_secs_f64(b / 1e3)),
            ..RefineConfig::default()
        };
        let mut runs = Runs::default();
        let mut scratch = planner::trajectory::RefineScratch::default();
        pool.install(|| {
            for r in 0..n + 5 {
                let t0 = Instant::now();
                let _ = planner::trajectory::refine_in(&prepared, &plan, &weights, &rc, &mut scratch);
                let ms_workspace = t0.elapsed().as_secs_f64() * 1e3;
                let t0 = Instant::now();
                let t = refine(&prepared, &plan, &weights, &rc);
                let ms = t0.elapsed().as_secs_f64() * 1e3;
                if r < 5 {
                    continue;
                }
                runs.wall_workspace.push(ms_workspace);
                runs.wall.push(ms);
                runs.fit.push(t.fit_us / 1e3);
                runs.refine.push(t.refine_us / 1e3);
                runs.iterations.push(t.iterations as f64);
                runs.fit_iterations.push(t.fit_iterations as f64);
                runs.evaluations.push(t.evaluations as f64);
                // What the caller got: 0 when τ* came back.
                let returned = t.returned().cost;
                runs.drop.push(t.coarse.cost - returned);
                *runs.statuses.entry(t.status.name()).or_insert(0) += 1;
            }
        });
        runs
    };
    let Runs {
        mut wall,
        mut wall_workspace,
        mut fit,
        mut refine,
        mut iterations,
        mut fit_iterations,
        mut evaluations,
        mut drop,
        statuses,
    } = run(None, reps);
    let (it_m, fit_it_m, ev_m, drop_m) =
        (median(&mut iterations), median(&mut fit_iterations), median(&mut evaluations), median(&mut drop));
    // `trajectory`: the whole stage (set-up, fit, refinement, checks), as a caller sees it.
    // The fitter's row counts the fitter's iterations; the others the refinement's.
    for (stage, v) in [
        ("fitter", &mut fit),
        ("refine", &mut refine),
        ("trajectory", &mut wall),
        ("trajectory-workspace", &mut wall_workspace),
    ] {
        let it_m = if stage == "fitter" { fit_it_m } else { it_m };
        v.sort_by(f64::total_cmp);
        let row = TrajRow {
            stage,
            workload: workload.clone(),
            threads: 1,
            candidates: 1,
            controls,
            reps,
            median_ms: percentile(v, 0.5),
            p99_ms: percentile(v, 0.99),
            p999_ms: None,
            max_ms: v[v.len() - 1],
            budget_ms: None,
            iterations_median: it_m,
            evaluations_median: ev_m,
            cost_drop_median: drop_m,
            statuses: statuses.clone(),
        };
        say!(
            "trajectory {:<6} {:<10} threads=1 median={:7.3} ms p99={:7.3} ms iterations={} evaluations={} cost drop={:.3} {:?}",
            row.workload,
            stage,
            row.median_ms,
            row.p99_ms,
            it_m,
            ev_m,
            drop_m,
            row.statuses
        );
        rows.push(row);
    }
    for b in budgets {
        let Runs { mut wall, mut iterations, mut evaluations, mut drop, statuses, .. } = run(Some(b), budget_reps);
        wall.sort_by(f64::total_cmp);
        let row = TrajRow {
            stage: "budget",
            workload: workload.clone(),
            threads: 1,
            candidates: 1,
            controls,
            reps: budget_reps,
            median_ms: percentile(&wall, 0.5),
            p99_ms: percentile(&wall, 0.99),
            p999_ms: Some(percentile(&wall, 0.999)),
            max_ms: wall[wall.len() - 1],
            budget_ms: Some(b),
            iterations_median: median(&mut iterations),
            evaluations_median: median(&mut evaluations),
            cost_drop_median: median(&mut drop),
            statuses,
        };
        say!(
            "trajectory {:<6} budget={:.2} ms median={:7.3} ms p99={:7.3} ms p99.9={:7.3} ms max={:7.3} ms iterations={} cost drop={:.3} {:?}",
            row.workload,
            b,
            row.median_ms,
            row.p99_ms,
            percentile(&wall, 0.999),
            row.max_ms,
            row.iterations_median,
            row.cost_drop_median,
            row.statuses
        );
        rows.push(row);
    }
    write_json(json, &rows)
}

/// Per-run samples of the trajectory bench (ms, counts, cost drops) and how the runs ended.
#[derive(Default)]
struct Runs {
    wall: Vec<f64>,
    /// The same stage in a `RefineScratch` kept from run to run (as the service plans),
    /// alternating with the runs from nothing.
    wall_workspace: Vec<f64>,
    fit: Vec<f64>,
    refine: Vec<f64>,
    iterations: Vec<f64>,
    fit_iterations: Vec<f64>,
    evaluations: Vec<f64>,
    drop: Vec<f64>,
    statuses: std::collections::BTreeMap<&'static str, usize>,
}

fn behaviour(
    workload: String,
    threads: Vec<usize>,
    reps: usize,
    wanted: Vec<String>,
    json: Option<PathBuf>,
) -> ExitCode {
    let Some((snap, base_cfg)) = workloads::by_name(&workload) else {
        eprintln!("error: unknown workload `{workload}` (peer, paper)");
        return ExitCode::FAILURE;
    };
    // The peer workload is always fully costed; the paper one is run both ways.
    let modes: Vec<(&'static str, PlannerConfig)> = if workload == "peer" {
        vec![("full", base_cfg)]
    } else {
        let mut full = base_cfg.clone();
        full.prune = PruneMode::CostAll;
        full.branch_and_bound = false;
        vec![("bounded", base_cfg), ("full", full)].into_iter().filter(|(m, _)| wanted.iter().any(|w| w == m)).collect()
    };
    let weights = Weights::hand_set();
    let mut rows = Vec::new();
    for (mode, cfg) in modes {
        let planner = match Planner::new(cfg) {
            Ok(p) => p,
            Err(e) => {
                eprintln!("error: {e}");
                return ExitCode::FAILURE;
            }
        };
        for &n in &threads {
            let pool = match rayon::ThreadPoolBuilder::new().num_threads(n).build() {
                Ok(p) => p,
                Err(e) => {
                    eprintln!("error: thread pool: {e}");
                    return ExitCode::FAILURE;
                }
            };
            // Each cycle twice, alternately: from nothing, and in a workspace kept from cycle to
            // cycle (as the service plans), so that both see the same machine at the same time.
            let mut runs: [Run; 2] = Default::default();
            let mut ws = planner::Workspace::new();
            let result = pool.install(|| {
                for r in 0..reps + 10 {
                    for (k, run) in runs.iter_mut().enumerate() {
                        let t0 = Instant::now();
                        let p = if k == 0 {
                            planner.plan(&snap, &weights)?
                        } else {
                            planner.plan_in(&snap, &weights, &mut ws)?
                        };
                        let dt = t0.elapsed().as_secs_f64() * 1e3;
                        if r >= 10 {
                            run.times.push(dt);
                            run.prep.push(p.timings.prepare_us / 1e3);
                            run.costed.push(p.fully_costed as f64);
                        }
                        run.last = Some(p);
                    }
                }
                Ok::<(), planner::PlanError>(())
            });
            if let Err(e) = result {
                eprintln!("error: {e}");
                return ExitCode::FAILURE;
            }
            for (k, run) in runs.iter_mut().enumerate() {
                let (times, prep, costed) = (&mut run.times, &mut run.prep, &mut run.costed);
                times.sort_by(f64::total_cmp);
                prep.sort_by(f64::total_cmp);
                costed.sort_by(f64::total_cmp);
                let Some(plan) = run.last.as_ref() else { continue };
                let median = percentile(times, 0.5);
                let row = Row {
                    stage: "behaviour",
                    workload: workload.clone(),
                    mode,
                    threads: n,
                    workspace: k == 1,
                    candidates: plan.candidates,
                    reps,
                    median_ms: median,
                    p99_ms: percentile(times, 0.99),
                    mean_ms: times.iter().sum::<f64>() / times.len() as f64,
                    min_ms: times[0],
                    prepare_median_ms: percentile(prep, 0.5),
                    considered_per_s: plan.candidates as f64 / (median / 1e3),
                    fully_costed_median: percentile(costed, 0.5),
                    behaviour: plan.id.behaviour.name().to_string(),
                };
                say!(
                    "behaviour {:<6} {:<8} threads={} {:<9} candidates={:5} fully costed={:5.0} median={:8.3} ms p99={:8.3} ms (prepare {:.3} ms) considered/s={:>10.0} -> {}",
                    row.workload,
                    row.mode,
                    n,
                    if row.workspace { "workspace" } else { "cold" },
                    row.candidates,
                    row.fully_costed_median,
                    row.median_ms,
                    row.p99_ms,
                    row.prepare_median_ms,
                    row.considered_per_s,
                    row.behaviour
                );
                rows.push(row);
            }
        }
    }
    write_json(json, &rows)
}
