//! `planner demo`: the planner as a service, end to end. Starts `planner serve` (the service,
//! in a process of its own), plans every episode through the client library with a deadline,
//! pushes new weights halfway, checks each plan against the same plan made in this process,
//! prints one row per episode and a latency summary, learns weights from NGSIM drives with a
//! short schedule and pushes them into the service (before/after on the test split), then
//! stops the service with SIGTERM.

use std::io::{BufRead, BufReader, Read};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use client::{PlannerClient, WeightsClient};
use hdrhistogram::Histogram;
use ipc_types::{EgoState, Plan, SubCost};
use planner::{Planner, PlannerConfig, Weights};
use scenarios::Episode;

/// What the demo needs to know.
pub struct Settings<'a> {
    pub episodes: &'a [Episode],
    pub weights: &'a Weights,
    /// The file `weights` came from, given to the service too.
    pub weights_file: Option<&'a Path>,
    /// Where the service keeps its state and episode log.
    pub dir: &'a Path,
    /// Where to draw a picture of each episode (from the same plan made in this process).
    pub pictures: Option<&'a Path>,
    pub budget: Duration,
    /// The learning step: (training drives, epochs), or none.
    pub learn: Option<(usize, usize)>,
}

/// The service child, stopped with SIGTERM (and waited for) on drop.
struct Served {
    child: Child,
    stderr: Option<std::thread::JoinHandle<String>>,
}

impl Served {
    fn start(name: &str, dir: &Path, weights: Option<&Path>) -> Result<Self, String> {
        let exe = std::env::current_exe().map_err(|e| format!("this program's path: {e}"))?;
        let mut cmd = Command::new(exe);
        if let Some(w) = weights {
            cmd.arg("serve").arg("--weights").arg(w);
        } else {
            cmd.arg("serve");
        }
        let mut child = cmd
            .args(["--name", name, "--stats-every", "3600"])
            .arg(format!("--exit-with-parent={}", std::process::id()))
            .arg("--state-dir")
            .arg(dir.join("state"))
            .arg("--log-dir")
            .arg(dir.join("log"))
            .env("RUST_LOG", std::env::var("RUST_LOG").unwrap_or_else(|_| "info".into()))
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .map_err(|e| format!("starting the service: {e}"))?;
        // Its log lines, kept for the end.
        let stderr = child.stderr.take().map(|mut e| {
            std::thread::spawn(move || {
                let mut s = String::new();
                let _ = e.read_to_string(&mut s);
                s
            })
        });
        let stdout = child.stdout.take().ok_or("the service has no stdout")?;
        let ready =
            BufReader::new(stdout).lines().map_while(Result::ok).any(|l| l.starts_with("planner-service ready"));
        let mut s = Served { child, stderr };
        if !ready {
            let log = s.stop().map(|(_, log)| log).unwrap_or_default();
            return Err(format!("the service exited before it was ready:\n{log}"));
        }
        Ok(s)
    }

    /// SIGTERM, then its exit status and what it logged.
    fn stop(&mut self) -> Result<(std::process::ExitStatus, String), String> {
        let pid = rustix::process::Pid::from_raw(self.child.id() as i32).ok_or("no pid")?;
        rustix::process::kill_process(pid, rustix::process::Signal::TERM).map_err(|e| format!("SIGTERM: {e}"))?;
        let status = self.child.wait().map_err(|e| e.to_string())?;
        let log = self.stderr.take().and_then(|h| h.join().ok()).unwrap_or_default();
        Ok((status, log))
    }
}

impl Drop for Served {
    fn drop(&mut self) {
        if self.stderr.is_some() {
            let _ = self.stop();
        }
    }
}

/// Mean |jerk| and mean |lateral acceleration| of states 0.1 s apart (as the trajectory stage
/// reports them).
fn comfort(states: &[EgoState], dt: f64) -> (f64, f64) {
    let n = states.len().saturating_sub(1).max(1) as f64;
    let jerk = states.windows(2).map(|w| ((w[1].a - w[0].a) / dt).abs()).sum::<f64>() / n;
    let lat = states.iter().skip(1).map(|s| (s.v * s.v * s.kappa).abs()).sum::<f64>() / n;
    (jerk, lat)
}

fn hist() -> Result<Histogram<u64>, String> {
    Histogram::new_with_bounds(1, 60_000_000, 3).map_err(|e| e.to_string())
}

/// The weights pushed halfway: these with the comfort terms doubled, one version on.
fn comfort_heavier(w: &Weights) -> Result<Weights, String> {
    let layout = w.layout();
    let mut p = w.parameters().to_vec();
    let mut doubled = vec![false; p.len()];
    for k in [SubCost::Jerk, SubCost::LateralAcceleration, SubCost::LateralJerk] {
        for b in 0..ipc_types::NUM_BEHAVIOURS {
            for t in 0..ipc_types::NUM_TIME_BUCKETS {
                let i = layout.parameter_index(b, k.index(), t);
                if !doubled[i] {
                    p[i] *= 2.0;
                    doubled[i] = true;
                }
            }
        }
    }
    let mut heavier = Weights::from_parameters(layout, &p).map_err(|e| e.to_string())?;
    heavier.version = w.version + 1;
    Ok(heavier)
}

pub fn run(s: &Settings) -> Result<(), String> {
    let name = format!("planner-demo-{}", std::process::id());
    let _ = std::fs::remove_dir_all(s.dir.join("state"));
    let mut served = Served::start(&name, s.dir, s.weights_file)?;
    let client = PlannerClient::connect(&name).map_err(|e| e.to_string())?;
    let weights_client = WeightsClient::connect(&name).map_err(|e| e.to_string())?;
    // The service starts with the same weights as this process (the file, or the built-in).
    let mut current = s.weights.clone();
    let serving = weights_client.current().map_err(|e| e.to_string())?;
    if serving.version != current.version || serving.weights.parameters() != current.parameters() {
        return Err(format!("the service started with weights v{}, not v{}", serving.version, current.version));
    }
    let planner = Planner::new(PlannerConfig::default()).map_err(|e| e.to_string())?;
    say!(
        "service `{name}` (its own process), budget {} ms per request; state and episode log in {}",
        s.budget.as_millis(),
        s.dir.display()
    );
    say!(
        "{:<34} {:<12} {:<12} {:>17} {:>6} {:>6} {:>6} {:<17} {:>4} {:>4} {:>7} {:>7} {:>5}",
        "scenario",
        "behaviour",
        "expected",
        "cost τ* → plan",
        "|jerk|",
        "|lat a|",
        "L2@3s",
        "refinement",
        "cut",
        "w",
        "rtt ms",
        "svc ms",
        "same"
    );
    let (mut rtt, mut svc, mut over) = (hist()?, hist()?, hist()?);
    let (mut planned, mut same, mut cut, mut misses, mut failed) = (0u64, 0u64, 0u64, 0u64, 0u64);
    let swap_at = s.episodes.len() / 2;
    let mut pushed = None;
    for (i, ep) in s.episodes.iter().enumerate() {
        if i == swap_at {
            let heavier = comfort_heavier(&current)?;
            let v = weights_client.push(&heavier).map_err(|e| format!("pushing the weights: {e}"))?;
            say!(
                "-- weights v{v} pushed while serving: the comfort terms (jerk, lateral acceleration and jerk) doubled"
            );
            current = heavier;
            pushed = Some(v);
        }
        let mut request = client.request_with(&ep.snapshot).map_err(|e| e.to_string())?;
        request.ids(i as u64, i as u64);
        let t0 = Instant::now();
        let answer = request.plan(s.budget);
        let round = t0.elapsed();
        let a = match answer {
            Ok(a) => a,
            Err(e) => {
                failed += 1;
                say!("{:<34} no plan: {e}", ep.name);
                continue;
            }
        };
        let plan: &Plan = a.plan();
        planned += 1;
        let service_us = a.service_us();
        let _ = rtt.record((round.as_micros() as u64).max(1));
        let _ = svc.record((service_us as u64).max(1));
        let _ = over.record(((round.as_secs_f64() * 1e6 - service_us).max(1.0)) as u64);
        misses += u64::from(service_us > s.budget.as_secs_f64() * 1e6);
        cut += u64::from(plan.cut != 0);
        // The same request planned here with the version the plan reports.
        let w = if plan.weights_version == current.version { &current } else { s.weights };
        let here = crate::run(&planner, w, ep);
        // Equal unless the budget cut the service's work (then it is a different, honest plan).
        let equal = match &here {
            Ok(o) => {
                let h = o.joint.to_wire(plan.sequence);
                h.trajectory.as_slice() == plan.trajectory.as_slice()
                    && h.total_cost.to_bits() == plan.total_cost.to_bits()
            }
            Err(_) => false,
        };
        if let (Some(out), Ok(o)) = (s.pictures, &here) {
            crate::picture(ep, o, &out.join(format!("{}.svg", ep.name.replace('/', "_"))))?;
        }
        same += u64::from(equal);
        let (jerk, lat) = comfort(plan.trajectory.as_slice(), planner.config().dt);
        let l2 = ep
            .human
            .as_deref()
            .and_then(|h| crate::l2_at(plan.trajectory.as_slice(), h, 3.0))
            .map_or("-".into(), |v| format!("{v:.2}"));
        say!(
            "{:<34} {:<12} {:<12} {:>8.1} → {:>6.1} {:>6.3} {:>6.3} {:>6} {:<17} {:>4} {:>4} {:>7.2} {:>7.2} {:>5}",
            ep.name,
            plan.behaviour().map_or("?", |b| b.name()),
            ep.expected_behaviour.or(ep.human_behaviour).map_or("-", |b| b.name()),
            plan.coarse_cost,
            plan.total_cost,
            jerk,
            lat,
            l2,
            plan.refinement().map_or("?", |r| r.name()),
            if plan.cut != 0 { "yes" } else { "" },
            format!("v{}", plan.weights_version),
            round.as_secs_f64() * 1e3,
            service_us / 1e3,
            if equal {
                "yes"
            } else if plan.cut != 0 {
                "cut"
            } else {
                "NO"
            }
        );
    }
    let ms = |h: &Histogram<u64>, q: f64| h.value_at_quantile(q) as f64 / 1e3;
    say!("");
    say!(
        "{planned} plans, {failed} without a plan; {same} equal bit for bit to the plan made in this process with the version each reports; {cut} cut by the budget; {misses} answered after the budget"
    );
    if let Some(out) = s.pictures {
        say!("pictures in {}", out.display());
    }
    if let Some(v) = pushed {
        say!("weights hot-swapped once: v{} before, v{v} after", v - 1);
    }
    if !rtt.is_empty() {
        say!(
            "latency: round trip p50 {:.3} p99 {:.3} max {:.3} ms; in the service p50 {:.3} p99 {:.3} ms; transport p50 {:.0} p99 {:.0} µs",
            ms(&rtt, 0.5),
            ms(&rtt, 0.99),
            rtt.max() as f64 / 1e3,
            ms(&svc, 0.5),
            ms(&svc, 0.99),
            over.value_at_quantile(0.5) as f64,
            over.value_at_quantile(0.99) as f64
        );
    }
    if let Some((examples, epochs)) = s.learn {
        let learned = crate::learn_demo::run(&client, &weights_client, &current, examples, epochs)?;
        let serving = weights_client.current().map_err(|e| e.to_string())?.version;
        say!("the service plans with v{serving} (the learned weights: v{})", learned.version);
    }
    drop(client);
    drop(weights_client);
    let (status, log) = served.stop()?;
    for line in log.lines().filter(|l| l.contains("served ") || l.contains("log closed")) {
        say!("service: {}", line.split("service: ").last().unwrap_or(line));
    }
    say!("service stopped with SIGTERM: {status}");
    if !status.success() {
        return Err(format!("the service exited with {status}"));
    }
    if same + cut < planned {
        return Err(format!("{} plans differ from the in-process plan", planned - same - cut));
    }
    Ok(())
}

/// `planner serve`: the service itself (`planner-service`'s flags).
pub fn serve(cli: service::Cli) -> std::process::ExitCode {
    service::main_with(cli)
}

/// The directory for the service's files under the demo's output directory.
pub fn dir(out: &Path) -> PathBuf {
    out.join("service")
}
