//! What the trajectory stage does to the behaviour stage's choice under a weight file, over a
//! split: mean L2 to the human at 3 s of `τ*` and of the refined answer, the refined speed's
//! bias against the human's at 3 s, and which weighted sub-costs the refinement lowered and raised (mean over
//! the episodes of refined − `τ*`, both costed by the behaviour stage's tensor):
//! `cargo run --release -p learner --example stages -- WEIGHTS.json [SPLIT] [DIR] [ITERATIONS]`
//! (ITERATIONS caps the refinement's L-BFGS iterations per phase; 0: the fit alone).

use ipc_types::{NUM_SUB_COSTS, SubCost};
use learner::data::{Split, load_recordings};
use learner::metrics;
use planner::{Planner, RefineConfig, Weights};
use rayon::prelude::*;

fn main() -> Result<(), String> {
    let a: Vec<String> = std::env::args().collect();
    let weights = a.get(1).ok_or("usage: stages WEIGHTS [train|validation|test] [DIR] [ITERATIONS]")?;
    let split = match a.get(2).map(String::as_str).unwrap_or("test") {
        "train" => Split::Train,
        "validation" => Split::Validation,
        "test" => Split::Test,
        s => return Err(format!("no split {s}")),
    };
    let dir = a.get(3).map_or("data/ngsim", String::as_str);
    let text = std::fs::read_to_string(weights).map_err(|e| e.to_string())?;
    let w = Weights::from_json(&text).map_err(|e| e.to_string())?;
    let planner = Planner::new(learner::planner_config()).map_err(|e| e.to_string())?;
    let demos = load_recordings(std::path::Path::new(dir), Split::Test, learner::data::MIN_FUTURE_S, Some(split))?;
    let mut refine = RefineConfig::default();
    if let Some(n) = a.get(4) {
        refine.max_iterations = n.parse().map_err(|_| format!("ITERATIONS: not a count: {n}"))?;
    }
    let rows: Vec<([f64; 2], [f64; NUM_SUB_COSTS], f64)> = demos
        .par_iter()
        .filter_map(|d| {
            let ep = &d.episode;
            let human = ep.human.as_deref()?;
            let j = planner.plan_joint(&ep.snapshot, &w, &refine).ok()?;
            let b = j.behaviour.id.behaviour;
            let l2 = |t: &[ipc_types::EgoState]| metrics::of(t, b, ep, human, ep.human_behaviour).l2[2];
            let star = w.weighted_sub_costs(b.index(), &j.behaviour.tensor);
            let refined = w.weighted_sub_costs(b.index(), &j.trajectory.tensor);
            let delta = std::array::from_fn(|k| refined[k] - star[k]);
            let speed_gap = j.trajectory.trajectory.get(30).map_or(0.0, |s| s.v) - human.get(30).map_or(0.0, |s| s.v);
            Some(([l2(&j.behaviour.trajectory), l2(&j.trajectory.trajectory)], delta, speed_gap))
        })
        .collect();
    let n = rows.len().max(1) as f64;
    let mean = |i: usize| rows.iter().map(|r| r.0[i]).sum::<f64>() / n;
    println!("{} episodes: L2 at 3 s τ* {:.2}  refined {:.2} m", rows.len(), mean(0), mean(1));
    println!("refined speed at 3 s minus the human's: mean {:+.2} m/s", rows.iter().map(|r| r.2).sum::<f64>() / n);
    let mut d: Vec<(SubCost, f64)> =
        SubCost::ALL.iter().map(|&s| (s, rows.iter().map(|r| r.1[s.index()]).sum::<f64>() / n)).collect();
    d.sort_by(|a, b| a.1.total_cmp(&b.1));
    println!("mean weighted sub-cost, refined − τ*:");
    for (s, v) in d.iter().filter(|(_, v)| v.abs() > 1e-9) {
        println!("  {:28} {v:+.4}", s.name());
    }
    Ok(())
}
