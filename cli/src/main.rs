//! `planner`: a thin command line over the `planner` and `scenarios` crates, and the
//! planning service's demo (`service` and `client`).

mod svg;

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::{Parser, Subcommand};
use ipc_types::{CostFamily, EgoState, SubCost};

use planner::{JointPlan, Planner, PlannerConfig, Prepared, RefineConfig, Weights};
use scenarios::{Episode, commonroad, synthetic};

/// Writes a line to stdout; a closed pipe (`| head`) ends the command quietly instead of panicking.
macro_rules! say {
    ($($t:tt)*) => {{
        use std::io::Write as _;
        if writeln!(std::io::stdout(), $($t)*).is_err() {
            std::process::exit(0);
        }
    }};
}

// After `say!`, which it uses.
mod learn_demo;
mod service_demo;

#[derive(Parser)]
#[command(name = "planner", about = "Jointly learnable behaviour and trajectory planner")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Plan one scenario and print the chosen behaviour and its sub-cost breakdown.
    Plan {
        /// A built-in family (see `planner list`) or a CommonRoad file (.xml or .xml.gz).
        #[arg(long)]
        scenario: String,
        /// Seed of a built-in family.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Which episode of a CommonRoad file: its index, a vehicle (`vehicle-476`: from 1 s
        /// into its recorded drive, as the demo names it `vehicle-476@10`), or a vehicle at
        /// any recorded step (`vehicle-476@30`).
        #[arg(long, default_value = "0")]
        episode: String,
        /// The same as `--episode`, by vehicle id.
        #[arg(long, conflicts_with = "episode")]
        vehicle: Option<u32>,
        /// Write a picture of the cycle here.
        #[arg(long)]
        svg: Option<PathBuf>,
        /// A JSON weight file (see `planner weights`); the hand-set weights otherwise.
        #[arg(long)]
        weights: Option<PathBuf>,
        /// A `planner-service --config` file whose `[planner]` table to plan with (e.g.
        /// `learner/planner.toml`, the settings the learned weights were learned with); the
        /// default planner configuration otherwise.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Print the plan as one JSON object (the wire plan's `Plan::to_json`) instead of the
        /// report: behaviour, statuses, costs, sub-costs, trajectory, timings, weights version.
        #[arg(long)]
        json: bool,
    },
    /// Start the planning service, plan every built-in scenario and a sample of NGSIM episodes
    /// through it (one row each, checked against the same plan made here), hot-swap the weights
    /// halfway, print the latency summary, learn weights from NGSIM drives with a short
    /// schedule and push them into the service (the test split before and after), stop the
    /// service; pictures of each episode.
    /// `--in-process`: plan here without the service, with the comfort of τ* and the refined
    /// trajectory side by side and a per-family summary.
    Demo {
        /// Plan in this process only (no service).
        #[arg(long)]
        in_process: bool,
        /// Each request's budget, ms (the service's answer is due within it).
        #[arg(long, default_value_t = 50.0)]
        budget_ms: f64,
        #[arg(long, default_value = "out/demo")]
        out: PathBuf,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Synthetic seeds to run, from `--seed` on.
        #[arg(long, default_value_t = 1)]
        seeds: u64,
        /// NGSIM files to sample.
        #[arg(long, default_value_t = 4)]
        ngsim_files: usize,
        /// Episodes to take from each NGSIM file, spread over its vehicles; 0 takes every one.
        #[arg(long, default_value_t = 2)]
        per_file: usize,
        /// Print the table only; write no pictures.
        #[arg(long)]
        no_pictures: bool,
        /// A JSON weight file (see `planner weights`); the hand-set weights otherwise.
        #[arg(long)]
        weights: Option<PathBuf>,
        /// NGSIM training drives for the learning step (0: no learning step).
        #[arg(long, default_value_t = 256)]
        learn: usize,
        /// Epochs of the learning step (the first of max-margin alone).
        #[arg(long, default_value_t = 4)]
        learn_epochs: usize,
    },
    /// Run the planning service (the same as `planner-service`, with its flags).
    Serve(service::Cli),
    /// Print the hand-set weights as a JSON weight file, keyed by sub-cost name.
    Weights,
    /// List the built-in scenario families.
    List,
    /// Print the table of the 30 sub-costs (the one in planner/README.md).
    SubCosts,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Plan { scenario, seed, episode, vehicle, svg, weights, config, json } => {
            let which = vehicle.map_or(episode, |v| format!("vehicle-{v}"));
            let cfg = match &config {
                Some(p) => service::config::planner_config_of(p).map_err(|e| e.to_string()),
                None => Ok(PlannerConfig::default()),
            };
            cfg.and_then(|cfg| {
                load_weights(weights.as_deref())
                    .and_then(|w| plan(&scenario, seed, &which, svg.as_deref(), &w, cfg, json))
            })
        }
        Command::Demo {
            in_process,
            budget_ms,
            out,
            seed,
            seeds,
            ngsim_files,
            per_file,
            no_pictures,
            weights,
            learn,
            learn_epochs,
        } => {
            let sample = Sample { seeds: seed..seed + seeds.max(1), ngsim_files, per_file };
            let pictures = (!no_pictures).then_some(out.as_path());
            load_weights(weights.as_deref()).and_then(|w| {
                if in_process {
                    demo(pictures, &sample, &w)
                } else if !(budget_ms.is_finite() && budget_ms > 0.0) {
                    Err(format!("--budget-ms {budget_ms} must be positive"))
                } else {
                    let episodes = sample.episodes();
                    service_demo::run(&service_demo::Settings {
                        episodes: &episodes,
                        weights: &w,
                        weights_file: weights.as_deref(),
                        dir: &service_demo::dir(&out),
                        pictures,
                        budget: std::time::Duration::from_secs_f64(budget_ms / 1e3),
                        learn: (learn > 0).then_some((learn, learn_epochs.max(1))),
                    })
                }
            })
        }
        Command::Serve(cli) => return service_demo::serve(cli),
        Command::Weights => {
            say!("{}", Weights::hand_set().to_json());
            Ok(())
        }
        Command::SubCosts => {
            say!("{}", planner::docs::sub_cost_table().trim_end());
            Ok(())
        }
        Command::List => {
            for f in synthetic::FAMILIES {
                say!("{f}");
            }
            Ok(())
        }
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}

fn load_weights(path: Option<&Path>) -> Result<Weights, String> {
    let Some(path) = path else { return Ok(Weights::hand_set()) };
    let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
    Weights::from_json(&text).map_err(|e| format!("{}: {e}", path.display()))
}

fn load(scenario: &str, seed: u64, episode: &str) -> Result<Episode, String> {
    scenarios::find(scenario, seed, episode)
}

struct Outcome {
    prepared: Prepared,
    joint: JointPlan,
}

fn run(planner: &Planner, weights: &Weights, ep: &Episode) -> Result<Outcome, String> {
    let prepared = planner.prepare(&ep.snapshot).map_err(|e| format!("{}: {e}", ep.name))?;
    let joint = prepared.plan_joint(weights, &RefineConfig::default()).map_err(|e| format!("{}: {e}", ep.name))?;
    Ok(Outcome { prepared, joint })
}

fn picture(ep: &Episode, o: &Outcome, path: &Path) -> Result<(), String> {
    // Every 7th candidate keeps the file small while showing the spread of the grid.
    let cands: Vec<Vec<EgoState>> = o
        .prepared
        .sets
        .iter()
        .flat_map(|set| {
            let b = set.world.behaviour;
            (0..set.lon.len()).flat_map(move |li| (0..set.lat.params.len()).map(move |lj| (b, li, lj)))
        })
        .enumerate()
        .filter(|(i, _)| i % 7 == 0)
        .map(|(_, (behaviour, li, lj))| {
            o.prepared.trajectory(planner::CandidateId { behaviour, lon: li as u32, lat: lj as u32 })
        })
        .collect();
    let (b, t) = (&o.joint.behaviour, &o.joint.trajectory);
    let pic = svg::Picture {
        snapshot: &ep.snapshot,
        candidates: cands,
        chosen: &b.trajectory,
        refined: t.status.refined().then_some(t.trajectory.as_slice()),
        human: ep.human.as_deref(),
        title: format!(
            "{} — {} — cost {:.1} → {:.1} ({})",
            ep.name,
            b.id.behaviour.name(),
            t.coarse.cost,
            t.returned().cost,
            t.status.name()
        ),
    };
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    }
    std::fs::write(path, pic.render()).map_err(|e| format!("{}: {e}", path.display()))
}

fn plan(
    scenario: &str,
    seed: u64,
    episode: &str,
    svg_out: Option<&Path>,
    weights: &Weights,
    cfg: PlannerConfig,
    json: bool,
) -> Result<(), String> {
    let ep = load(scenario, seed, episode)?;
    let planner = Planner::new(cfg).map_err(|e| e.to_string())?;
    let o = run(&planner, weights, &ep)?;
    if let Some(path) = svg_out {
        picture(&ep, &o, path)?;
    }
    if json {
        let wire = o.joint.to_wire(ep.snapshot.sequence);
        let text = serde_json::to_string_pretty(&wire.to_json()).map_err(|e| e.to_string())?;
        say!("{text}");
        return Ok(());
    }
    let p = &o.joint.behaviour;
    let t = &o.joint.trajectory;
    say!("scenario   {}", ep.name);
    say!("behaviour  {}  (status {:?})", p.id.behaviour.name(), p.status);
    say!("candidates {} ({} longitudinally feasible)", p.candidates, p.lon_feasible);
    say!(
        "trajectory {}: fit {} iterations, refinement {} ({} evaluations){}",
        t.status.name(),
        t.fit_iterations,
        t.iterations,
        t.evaluations,
        match t.side_tightenings {
            0 => String::new(),
            k => format!(", side penalty raised ×10 {k} time{}", if k == 1 { "" } else { "s" }),
        }
    );
    say!("{:<28} {:>12} {:>12}", "", "coarse (τ*)", "refined");
    type Metric = fn(&planner::trajectory::TrajectoryMetrics) -> f64;
    let rows: [(&str, Metric); 6] = [
        ("cost f (continuous)", |m| m.cost),
        ("cost (behaviour stage)", |m| m.behaviour_cost),
        ("mean |jerk|, m/s³", |m| m.mean_abs_jerk),
        ("mean |lat. acc.|, m/s²", |m| m.mean_abs_lateral_acceleration),
        ("side violation, m", |m| m.side_violation),
        ("overlap", |m| m.overlap),
    ];
    for (name, f) in rows {
        say!("{:<28} {:>12.3} {:>12.3}", name, f(&t.coarse), f(&t.refined));
    }
    say!(
        "time       prepare {:.2} ms, behaviour {:.2} ms, trajectory {:.2} ms (fit {:.2}, refine {:.2})",
        p.timings.prepare_us / 1e3,
        p.timings.behaviour_us / 1e3,
        t.total_us / 1e3,
        t.fit_us / 1e3,
        t.refine_us / 1e3
    );
    say!("sub-costs of the returned trajectory (behaviour-stage form):");
    say!("{:<32} {:>12} {:>10} {:>12} {:>12}", "sub-cost", "value", "weight", "weighted", "τ* weighted");
    let b = p.id.behaviour.index();
    let returned = planner::costs::sum_over_time(&t.tensor);
    let (weighted, coarse_weighted) =
        (weights.weighted_sub_costs(b, &t.tensor), weights.weighted_sub_costs(b, &p.tensor));
    for k in SubCost::ALL {
        let (v, i) = (returned[k.index()], k.index());
        // With per-bucket weights, the weight the value was charged at on average.
        let w = if v != 0.0 { weighted[i] / v } else { weights.get(b, i, 0) };
        if v != 0.0 || p.sub_costs[i] != 0.0 {
            say!("{:<32} {:>12.4} {:>10.3} {:>12.4} {:>12.4}", k.name(), v, w, weighted[i], coarse_weighted[i]);
        }
    }
    // The best of each behaviour, to see what the choice was made against.
    let all = o.prepared.all_costs();
    for set in &o.prepared.sets {
        let beh = set.world.behaviour;
        let best = (0..all.ids.len())
            .filter(|&i| all.ids[i].behaviour == beh && all.feasible[i])
            .map(|i| (weights.dot(beh.index(), all.tensor(i)), all.tensor(i)))
            .min_by(|a, b| a.0.total_cmp(&b.0));
        match best {
            Some((c, t)) => {
                let parts = weights.weighted_sub_costs(beh.index(), t);
                let mut top: Vec<(f64, SubCost)> = SubCost::ALL.iter().map(|k| (parts[k.index()], *k)).collect();
                top.sort_by(|a, b| b.0.abs().total_cmp(&a.0.abs()));
                let parts: Vec<String> = top.iter().take(4).map(|(v, k)| format!("{} {v:.1}", k.name())).collect();
                say!("best {:<13} {c:>10.2}  ({})", beh.name(), parts.join(", "));
            }
            None => say!("best {:<13} no feasible candidate", beh.name()),
        }
    }
    if let Some(path) = svg_out {
        say!("wrote {}", path.display());
    }
    Ok(())
}

/// L2 distance between plan and human positions at `t` seconds.
fn l2_at(plan: &[EgoState], human: &[EgoState], t: f64) -> Option<f64> {
    let k = (t / 0.1).round() as usize;
    let (a, b) = (plan.get(k)?, human.get(k)?);
    Some((a.x - b.x).hypot(a.y - b.y))
}

/// The share of τ*'s positive weighted cost that comes from the obstacle and headway families
/// (overlap, safety distance, headway): near 1 where the behaviour stage found nothing safe.
fn safety_share(o: &Outcome, weights: &Weights) -> f64 {
    let p = &o.joint.behaviour;
    let b = p.id.behaviour;
    let parts = weights.weighted_sub_costs(b.index(), &p.tensor);
    let (mut safety, mut positive) = (0.0, 0.0);
    for k in SubCost::ALL {
        let v = parts[k.index()];
        if v > 0.0 {
            positive += v;
            if matches!(k.family(), CostFamily::Obstacle | CostFamily::Headway) {
                safety += v;
            }
        }
    }
    if positive > 0.0 { safety / positive } else { 0.0 }
}

/// Per scenario family: what the trajectory stage did, summed for the closing table.
#[derive(Default)]
struct FamilyStats {
    episodes: usize,
    refined: usize,
    cost: [f64; 2],
    jerk: [f64; 2],
    lat: [f64; 2],
    worst_side: f64,
    new_overlaps: usize,
    trajectory_ms: Vec<f64>,
    /// Distance to the human at 3 s, of τ* and of the returned trajectory.
    l2_3s: [Vec<f64>; 2],
}

/// Which episodes the demo plans.
struct Sample {
    seeds: std::ops::Range<u64>,
    ngsim_files: usize,
    /// Episodes per NGSIM file, evenly spread over its vehicles; 0 for all.
    per_file: usize,
}

impl Sample {
    fn episodes(&self) -> Vec<Episode> {
        let mut episodes: Vec<Episode> = self.seeds.clone().flat_map(synthetic::suite).collect();
        for f in scenarios::ngsim_files().iter().take(self.ngsim_files) {
            match commonroad::load(f) {
                Ok(eps) => {
                    let take = if self.per_file == 0 { eps.len() } else { self.per_file };
                    let step = (eps.len() / take.max(1)).max(1);
                    episodes.extend(eps.into_iter().step_by(step).take(take));
                }
                Err(e) => eprintln!("skipping {}: {e}", f.display()),
            }
        }
        episodes
    }
}

fn demo(out: Option<&Path>, sample: &Sample, weights: &Weights) -> Result<(), String> {
    let planner = Planner::new(PlannerConfig::default()).map_err(|e| e.to_string())?;
    let episodes = sample.episodes();
    say!(
        "{:<34} {:<12} {:<12} {:>17} {:>7} {:>13} {:>13} {:>5} {:>5} {:>5} {:<17} {:>6} {:>6}",
        "scenario",
        "behaviour",
        "expected",
        "cost τ* → refined",
        "overlap",
        "|jerk| τ*→ref",
        "|lat a| τ*→ref",
        "L2@1s",
        "L2@2s",
        "L2@3s",
        "refinement",
        "beh ms",
        "trj ms"
    );
    // (name, whether it sums over several families, figures)
    let mut stats: Vec<(String, bool, FamilyStats)> = Vec::new();
    for ep in &episodes {
        let o = match run(&planner, weights, ep) {
            Ok(o) => o,
            Err(e) => {
                say!("{:<34} error: {e}", ep.name);
                continue;
            }
        };
        let (p, t) = (&o.joint.behaviour, &o.joint.trajectory);
        let fin = t.returned();
        let family = if ep.human.is_some() { "ngsim" } else { ep.name.split('/').next().unwrap_or(&ep.name) };
        // Recorded traffic is dense: where τ* already breaks the safety rules, refinement
        // trades comfort for them, so those episodes are also summed apart.
        let groups = match (ep.human.is_some(), safety_share(&o, weights) > 0.5) {
            (false, _) => [family, "synthetic, all"],
            (true, false) => [family, "ngsim, τ* clear"],
            (true, true) => [family, "ngsim, τ* in conflict"],
        };
        for (g, group) in groups.into_iter().enumerate() {
            let st = match stats.iter_mut().find(|(f, ..)| f == group) {
                Some((.., st)) => st,
                None => {
                    stats.push((group.to_string(), g > 0, FamilyStats::default()));
                    let last = stats.len() - 1;
                    &mut stats[last].2
                }
            };
            st.episodes += 1;
            st.refined += usize::from(t.status.refined());
            st.cost[0] += t.coarse.cost;
            st.cost[1] += fin.cost;
            st.jerk[0] += t.coarse.mean_abs_jerk;
            st.jerk[1] += fin.mean_abs_jerk;
            st.lat[0] += t.coarse.mean_abs_lateral_acceleration;
            st.lat[1] += fin.mean_abs_lateral_acceleration;
            st.worst_side = st.worst_side.max(fin.side_violation - t.coarse.side_violation.max(0.0));
            st.new_overlaps += usize::from(t.coarse.overlap == 0.0 && fin.overlap > 0.0);
            st.trajectory_ms.push(t.total_us / 1e3);
            if let Some(h) = ep.human.as_deref()
                && let (Some(c), Some(r)) = (l2_at(&p.trajectory, h, 3.0), l2_at(&t.trajectory, h, 3.0))
            {
                st.l2_3s[0].push(c);
                st.l2_3s[1].push(r);
            }
        }
        let l2 = |tt| {
            ep.human.as_deref().and_then(|h| l2_at(&t.trajectory, h, tt)).map_or("-".to_string(), |v| format!("{v:.2}"))
        };
        let expected = ep.expected_behaviour.or(ep.human_behaviour).map_or("-", |b| b.name());
        say!(
            "{:<34} {:<12} {:<12} {:>8.1} → {:>6.1} {:>7.3} {:>5.2} → {:>5.2} {:>5.2} → {:>5.2} {:>5} {:>5} {:>5} {:<17} {:>6.2} {:>6.2}",
            ep.name,
            p.id.behaviour.name(),
            expected,
            t.coarse.cost,
            fin.cost,
            fin.overlap,
            t.coarse.mean_abs_jerk,
            fin.mean_abs_jerk,
            t.coarse.mean_abs_lateral_acceleration,
            fin.mean_abs_lateral_acceleration,
            l2(1.0),
            l2(2.0),
            l2(3.0),
            t.status.name(),
            (p.timings.prepare_us + p.timings.behaviour_us) / 1e3,
            t.total_us / 1e3
        );
        if let Some(out) = out {
            picture(ep, &o, &out.join(format!("{}.svg", ep.name.replace('/', "_"))))?;
        }
    }
    say!("");
    say!("per family (means over its episodes; the returned trajectory, τ* where refinement was rejected;");
    say!("side +m: worst side-assignment violation beyond τ*'s own; new ovl: overlaps τ* did not have;");
    say!("τ* in conflict: overlap, obstacle-distance and headway terms are over half of τ*'s positive cost;");
    say!("L2@3s: median distance to the human at 3 s, m):");
    say!(
        "{:<22} {:>4} {:>7} {:>19} {:>15} {:>15} {:>10} {:>8} {:>13} {:>10}",
        "family",
        "n",
        "refined",
        "cost τ* → returned",
        "|jerk|",
        "|lat acc|",
        "side +m",
        "new ovl",
        "L2@3s",
        "med ms"
    );
    // Families in the order met, then the groups that sum over several.
    stats.sort_by_key(|&(_, summary, _)| summary);
    for (family, _, st) in &mut stats {
        let n = st.episodes as f64;
        st.trajectory_ms.sort_by(f64::total_cmp);
        let l2 = st.l2_3s.each_mut().map(|v| {
            v.sort_by(f64::total_cmp);
            v.get(v.len() / 2).copied()
        });
        let l2 = match l2 {
            [Some(c), Some(r)] => format!("{c:.2} → {r:.2}"),
            _ => "-".to_string(),
        };
        say!(
            "{:<22} {:>4} {:>7} {:>8.1} → {:>8.1} {:>6.3} → {:>6.3} {:>6.3} → {:>6.3} {:>10.3} {:>8} {:>13} {:>10.2}",
            family,
            st.episodes,
            st.refined,
            st.cost[0] / n,
            st.cost[1] / n,
            st.jerk[0] / n,
            st.jerk[1] / n,
            st.lat[0] / n,
            st.lat[1] / n,
            st.worst_side,
            st.new_overlaps,
            l2,
            st.trajectory_ms[st.trajectory_ms.len() / 2]
        );
    }
    if let Some(out) = out {
        say!("pictures in {}", out.display());
    }
    Ok(())
}
