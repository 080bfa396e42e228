//! `planner-client`: the client library from the command line, for people and scripts.
//!
//! Exit codes: 0 ok, 1 bad input (with the reason; usage errors too, not clap's usual 2), 2
//! service not there or died, 3 deadline missed (no plan within the budget: busy, expired,
//! late, or no answer in time).

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use clap::{Parser, Subcommand};
use client::{ClientError, PlannerClient, WeightsClient};
use hdrhistogram::Histogram;
use scenarios::commonroad::Recording;

/// Writes a line to stdout; a closed pipe ends the command quietly.
macro_rules! say {
    ($($t:tt)*) => {{
        use std::io::Write as _;
        if writeln!(std::io::stdout(), $($t)*).is_err() {
            std::process::exit(0);
        }
    }};
}

#[derive(Parser)]
#[command(name = "planner-client", about = "Talk to a running planner-service")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Plan one scenario with the service and print the plan.
    Plan {
        #[arg(long)]
        service: String,
        /// A built-in family or a CommonRoad file (.xml or .xml.gz).
        #[arg(long)]
        scenario: String,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// An episode of a CommonRoad file: its index, or `vehicle-ID`.
        #[arg(long, default_value = "0")]
        episode: String,
        #[arg(long, default_value_t = 20.0)]
        budget_ms: f64,
        /// Print the plan as one JSON object (the same as `planner plan --json`).
        #[arg(long)]
        json: bool,
    },
    /// Drive the service through recorded episodes in shadow mode: every vehicle of every file,
    /// step by step, each request's ego state the recorded human's then.
    Replay {
        #[arg(long)]
        service: String,
        #[arg(long, num_args = 1.., required = true)]
        scenario: Vec<PathBuf>,
        /// Requests per second (0: as fast as answers come).
        #[arg(long, default_value_t = 0.0)]
        rate: f64,
        #[arg(long, default_value_t = 20.0)]
        budget_ms: f64,
        /// Steps (0.1 s each) between requests of one vehicle.
        #[arg(long, default_value_t = 1)]
        every: usize,
        /// At most this many vehicles per file (0: all).
        #[arg(long, default_value_t = 0)]
        vehicles: usize,
    },
    /// Push a JSON weight file; prints the version the service accepted.
    Push {
        #[arg(long)]
        service: String,
        #[arg(long)]
        weights: PathBuf,
    },
    /// Print the service's current weights version and layout.
    Weights {
        #[arg(long)]
        service: String,
    },
}

/// A failure and its exit code.
struct Failure(u8, String);

impl From<ClientError> for Failure {
    fn from(e: ClientError) -> Self {
        let code = match &e {
            ClientError::Invalid(_)
            | ClientError::Capacity { .. }
            | ClientError::Rejected(_)
            | ClientError::Failed(_) => 1,
            ClientError::Connect(_)
            | ClientError::ServiceGone(_)
            | ClientError::Transfer(_)
            | ClientError::Protocol(_) => 2,
            ClientError::Busy(_) | ClientError::Expired(_) | ClientError::Late(_) | ClientError::Timeout(_) => 3,
        };
        Failure(code, e.to_string())
    }
}

fn budget(ms: f64) -> Result<Duration, Failure> {
    if ms.is_finite() && ms > 0.0 && ms < 1e6 {
        Ok(Duration::from_secs_f64(ms / 1e3))
    } else {
        Err(Failure(1, format!("--budget-ms {ms} must be positive")))
    }
}

fn main() -> ExitCode {
    // Usage errors are bad input (1): clap's own exit code 2 would read as "no service".
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) => {
            let _ = e.print();
            return ExitCode::from(u8::from(e.use_stderr()));
        }
    };
    let result = match cli.command {
        Command::Plan { service, scenario, seed, episode, budget_ms, json } => {
            plan(&service, &scenario, seed, &episode, budget_ms, json)
        }
        Command::Replay { service, scenario, rate, budget_ms, every, vehicles } => {
            replay(&service, &scenario, rate, budget_ms, every.max(1), vehicles)
        }
        Command::Push { service, weights } => push(&service, &weights),
        Command::Weights { service } => current(&service),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(Failure(code, why)) => {
            eprintln!("error: {why}");
            ExitCode::from(code)
        }
    }
}

fn plan(service: &str, scenario: &str, seed: u64, episode: &str, budget_ms: f64, json: bool) -> Result<(), Failure> {
    let ep = scenarios::find(scenario, seed, episode).map_err(|e| Failure(1, e))?;
    let b = budget(budget_ms)?;
    let c = PlannerClient::connect(service)?;
    let t0 = Instant::now();
    let answer = c.plan_snapshot(&ep.snapshot, b)?;
    let rtt = t0.elapsed();
    let p = answer.plan();
    if json {
        let text = serde_json::to_string_pretty(&p.to_json()).map_err(|e| Failure(1, e.to_string()))?;
        say!("{text}");
    } else {
        say!("scenario   {}", ep.name);
        say!(
            "behaviour  {}  status {}  refinement {}",
            p.behaviour().map_or("?", |b| b.name()),
            p.status().map_or("?", |s| s.name()),
            p.refinement().map_or("?", |r| r.name())
        );
        say!("cost       {:.3} (τ* {:.3}), weights v{}", p.total_cost, p.coarse_cost, p.weights_version);
        say!(
            "time       round trip {:.3} ms, in the service {:.3} ms",
            rtt.as_secs_f64() * 1e3,
            answer.service_us() / 1e3
        );
    }
    Ok(())
}

fn replay(
    service: &str,
    files: &[PathBuf],
    rate: f64,
    budget_ms: f64,
    every: usize,
    vehicles: usize,
) -> Result<(), Failure> {
    let b = budget(budget_ms)?;
    let c = PlannerClient::connect(service)?;
    let period = (rate > 0.0).then(|| Duration::from_secs_f64(1.0 / rate));
    let hist = || Histogram::<u64>::new_with_bounds(1, 60_000_000, 3).map_err(|e| Failure(1, e.to_string()));
    let (mut rtt, mut inside) = (hist()?, hist()?);
    // `late`: planned, but answered after the budget (counted in `planned` too); `failed`: no plan.
    let (mut planned, mut refused, mut late, mut failed) = (0u64, 0u64, 0u64, 0u64);
    let start = Instant::now();
    let mut next = Instant::now();
    for (fi, path) in files.iter().enumerate() {
        let rec = Recording::load(path).map_err(|e| Failure(1, format!("{}: {e}", path.display())))?;
        let mut list = rec.vehicles();
        if vehicles > 0 {
            list.truncate(vehicles);
        }
        for (vehicle, steps) in list {
            // One stream per recorded vehicle (the file's index in the high bits).
            let stream = ((fi as u64) << 32) | u64::from(vehicle);
            for step in (0..steps).step_by(every) {
                let Some(ep) = rec.episode(vehicle, step) else { continue };
                if let Some(p) = period {
                    std::thread::sleep(next.saturating_duration_since(Instant::now()));
                    next += p;
                }
                let mut r = c.request_with(&ep.snapshot)?;
                r.ids(ep.snapshot.sequence, stream);
                let t0 = Instant::now();
                match r.plan(b) {
                    Ok(a) => {
                        planned += 1;
                        let _ = rtt.record((t0.elapsed().as_micros() as u64).max(1));
                        let _ = inside.record((a.service_us() as u64).max(1));
                        if a.service_us() > b.as_secs_f64() * 1e6 {
                            late += 1;
                        }
                    }
                    Err(e @ (ClientError::Invalid(_) | ClientError::Rejected(_))) => {
                        refused += 1;
                        eprintln!("{}: {e}", ep.name);
                    }
                    Err(e @ (ClientError::ServiceGone(_) | ClientError::Connect(_))) => return Err(e.into()),
                    Err(e) => {
                        failed += 1;
                        eprintln!("{}: {e}", ep.name);
                    }
                }
            }
        }
    }
    let ms = |h: &Histogram<u64>, q: f64| h.value_at_quantile(q) as f64 / 1e3;
    say!(
        "{} requests in {:.1} s: {planned} planned ({late} of them after the budget), {refused} refused as invalid, {failed} without a plan",
        planned + refused + failed,
        start.elapsed().as_secs_f64()
    );
    say!(
        "round trip  p50 {:.3} ms  p99 {:.3} ms  max {:.3} ms;  in the service  p50 {:.3} ms  p99 {:.3} ms  max {:.3} ms",
        ms(&rtt, 0.5),
        ms(&rtt, 0.99),
        rtt.max() as f64 / 1e3,
        ms(&inside, 0.5),
        ms(&inside, 0.99),
        inside.max() as f64 / 1e3
    );
    if late + failed > 0 {
        let n = |k: u64, one: &str, many: &str| format!("{k} {}", if k == 1 { one } else { many });
        Err(Failure(
            3,
            format!(
                "{} after the budget, {} no plan",
                n(late, "answer came", "answers came"),
                n(failed, "request got", "requests got")
            ),
        ))
    } else {
        Ok(())
    }
}

fn push(service: &str, file: &PathBuf) -> Result<(), Failure> {
    let text = std::fs::read_to_string(file).map_err(|e| Failure(1, format!("{}: {e}", file.display())))?;
    let w = planner::Weights::from_json(&text).map_err(|e| Failure(1, format!("{}: {e}", file.display())))?;
    let v = WeightsClient::connect(service)?.push(&w)?;
    say!("accepted version {v}");
    Ok(())
}

fn current(service: &str) -> Result<(), Failure> {
    let c = WeightsClient::connect(service)?.current()?;
    say!("version {} layout {:?}", c.version, c.weights.layout());
    Ok(())
}
