//! `bench behaviour --workload peer|paper`: planning-cycle latency of the behaviour stage,
//! median and p99 over many cycles, on 1 and 2 threads, with optional JSON output.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use bench::workloads;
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
}

#[derive(Serialize)]
struct Row {
    stage: &'static str,
    workload: String,
    mode: &'static str,
    threads: usize,
    candidates: usize,
    reps: usize,
    median_ms: f64,
    p99_ms: f64,
    mean_ms: f64,
    min_ms: f64,
    prepare_median_ms: f64,
    cand_per_s: f64,
    behaviour: String,
}

fn percentile(sorted: &[f64], q: f64) -> f64 {
    let i = ((sorted.len() as f64 - 1.0) * q).round() as usize;
    sorted[i.min(sorted.len() - 1)]
}

fn main() -> ExitCode {
    let Command::Behaviour { workload, threads, reps, modes: wanted, json } = Cli::parse().command;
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
            let mut times = Vec::with_capacity(reps);
            let mut prep = Vec::with_capacity(reps);
            let mut last = None;
            let result = pool.install(|| {
                for r in 0..reps + 10 {
                    let t0 = Instant::now();
                    let p = planner.plan(&snap, &weights)?;
                    let dt = t0.elapsed().as_secs_f64() * 1e3;
                    if r >= 10 {
                        times.push(dt);
                        prep.push(p.timings.prepare_us / 1e3);
                    }
                    last = Some(p);
                }
                Ok::<(), planner::PlanError>(())
            });
            if let Err(e) = result {
                eprintln!("error: {e}");
                return ExitCode::FAILURE;
            }
            times.sort_by(f64::total_cmp);
            prep.sort_by(f64::total_cmp);
            let Some(plan) = last else { continue };
            let median = percentile(&times, 0.5);
            let row = Row {
                stage: "behaviour",
                workload: workload.clone(),
                mode,
                threads: n,
                candidates: plan.candidates,
                reps,
                median_ms: median,
                p99_ms: percentile(&times, 0.99),
                mean_ms: times.iter().sum::<f64>() / times.len() as f64,
                min_ms: times[0],
                prepare_median_ms: percentile(&prep, 0.5),
                cand_per_s: plan.candidates as f64 / (median / 1e3),
                behaviour: plan.id.behaviour.name().to_string(),
            };
            say!(
                "behaviour {:<6} {:<8} threads={} candidates={:5} median={:8.3} ms p99={:8.3} ms (prepare {:.3} ms) cand/s={:>10.0} -> {}",
                row.workload,
                row.mode,
                n,
                row.candidates,
                row.median_ms,
                row.p99_ms,
                row.prepare_median_ms,
                row.cand_per_s,
                row.behaviour
            );
            rows.push(row);
        }
    }
    if let Some(path) = json {
        let text = match serde_json::to_string_pretty(&rows) {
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
