//! Prints one demonstration's human and planned speeds and lateral offsets under a weight file,
//! then why the behaviour planner prefers its choice to the candidate nearest the human over
//! the recorded future (their weighted sub-costs side by side), and, where the human's record
//! covers the horizon, the human's own weighted sub-costs. Beside `τ*` it prints the trajectory
//! planner's refined answer (speed, and the distance to the human) and its status:
//! `cargo run --release -p learner --example inspect -- FILE.xml.gz VEHICLE STEP WEIGHTS.json`.

fn main() -> Result<(), String> {
    let a: Vec<String> = std::env::args().collect();
    let [_, file, vehicle, step, weights] = &a[..] else {
        return Err("usage: inspect FILE VEHICLE STEP WEIGHTS".into());
    };
    let rec = scenarios::commonroad::Recording::load(std::path::Path::new(file)).map_err(|e| e.to_string())?;
    let ep = rec
        .episode(vehicle.parse().map_err(|_| "vehicle")?, step.parse().map_err(|_| "step")?)
        .ok_or("no such episode")?;
    let text = std::fs::read_to_string(weights).map_err(|e| e.to_string())?;
    let w = planner::Weights::from_json(&text).map_err(|e| e.to_string())?;
    let planner = planner::Planner::new(learner::planner_config()).map_err(|e| e.to_string())?;
    let plan = planner.plan(&ep.snapshot, &w).map_err(|e| e.to_string())?;
    let human = ep.human.as_deref().unwrap_or(&[]);
    println!(
        "{} human {:?} plan {:?} limit {:.1}",
        ep.name,
        ep.human_behaviour,
        plan.id,
        ep.snapshot.lanes.as_slice()[ep.snapshot.ego_lane as usize].speed_limit_at(0.0)
    );
    let joint = planner.plan_joint(&ep.snapshot, &w, &planner::RefineConfig::default()).map_err(|e| e.to_string())?;
    let refined = &joint.trajectory.trajectory;
    println!("refined: {}", joint.trajectory.status.name());
    for k in (0..=50).step_by(5) {
        let (Some(h), Some(p)) = (human.get(k), plan.trajectory.get(k)) else { break };
        let r = refined
            .get(k)
            .map_or(String::new(), |r| format!("  refined v {:5.2} gap {:5.2} m", r.v, (h.x - r.x).hypot(h.y - r.y)));
        println!(
            "t {:.1}: human v {:5.2} a {:5.2} κ {:+.4}  plan v {:5.2} a {:5.2} κ {:+.4}  gap {:5.2} m{r}",
            k as f64 * 0.1,
            h.v,
            h.a,
            h.kappa,
            p.v,
            p.a,
            p.kappa,
            (h.x - p.x).hypot(h.y - p.y)
        );
    }
    let ego = ep.snapshot.ego;
    for o in ep.snapshot.obstacles.as_slice() {
        let Some(m) = o.modes.as_slice().first() else { continue };
        let (Some(p0), Some(p3)) = (m.state_at(0), m.state_at(30)) else { continue };
        let (dx, dy) = (p0.x - ego.x, p0.y - ego.y);
        let (s, c) = ego.theta.sin_cos();
        let (ahead, left) = (dx * c + dy * s, -dx * s + dy * c);
        if ahead.abs() < 40.0 && left.abs() < 6.0 {
            println!(
                "  obstacle {} ahead {ahead:6.1} left {left:5.1} v {:5.2} → {:5.2} (len {:.1})",
                o.id, p0.v, p3.v, o.length
            );
        }
    }
    let ws = w.weighted_sub_costs(plan.id.behaviour.index(), &plan.tensor);
    let prepared = planner.prepare_with(&ep.snapshot, planner::ObstacleScope::All).map_err(|e| e.to_string())?;
    choice_against_nearest(&prepared, &w, human, &ws);
    if let (Some(hb), Ok((ht, _))) = (
        ep.human_behaviour,
        prepared
            .cost_states(ep.human_behaviour.unwrap_or(ipc_types::Behaviour::KeepLane), &human[..human.len().min(51)]),
    ) {
        let hw = w.weighted_sub_costs(hb.index(), &ht);
        let demo = learner::data::Demonstration {
            episode: ep.clone(),
            split: learner::data::Split::Test,
            vehicle: 0,
            step: 0,
        };
        let c = match learner::maxmargin::cost_prepared(&prepared, &demo, &Default::default()) {
            Ok(c) => c,
            Err(e) => {
                println!("no human tensor: {e}");
                return Ok(());
            }
        };
        let (nb, nt, nd) = &c.candidates[c.nearest];
        let nw = w.weighted_sub_costs(nb.index(), nt);
        println!(
            "total plan {:.1} human {:.1} nearest ({nb:?}, Δ {nd:.2}) {:.1}",
            ws.iter().sum::<f64>(),
            hw.iter().sum::<f64>(),
            nw.iter().sum::<f64>()
        );
        for k in ipc_types::SubCost::ALL {
            let i = k.index();
            if (ws[i] - hw[i]).abs() > 0.5 || (nw[i] - hw[i]).abs() > 0.5 {
                println!("  {:24} plan {:10.2} human {:10.2} nearest {:10.2}", k.name(), ws[i], hw[i], nw[i]);
            }
        }
    }
    Ok(())
}

/// The weighted sub-costs of the cheapest feasible candidate (`choice`, the plan's) beside those
/// of the candidate nearest the human (mean distance over the recorded future, up to 3 s).
fn choice_against_nearest(
    prepared: &planner::Prepared,
    w: &planner::Weights,
    human: &[ipc_types::EgoState],
    choice: &[f64; ipc_types::NUM_SUB_COSTS],
) {
    let all = prepared.all_costs();
    let steps = human.len().min(31);
    if steps == 0 {
        return;
    }
    let mut nearest = (f64::INFINITY, 0);
    for (i, id) in all.ids.iter().enumerate() {
        if all.feasible[i] {
            let t = prepared.trajectory(*id);
            let d = (0..steps).map(|k| (t[k].x - human[k].x).hypot(t[k].y - human[k].y)).sum::<f64>() / steps as f64;
            if d < nearest.0 {
                nearest = (d, i);
            }
        }
    }
    let n = nearest.1;
    let wn = w.weighted_sub_costs(all.ids[n].behaviour.index(), all.tensor(n));
    println!(
        "choice {:.2} against the candidate nearest the human over {:.1} s ({:?}, {:.2} m away on average) {:.2}:",
        choice.iter().sum::<f64>(),
        steps.saturating_sub(1) as f64 * 0.1,
        all.ids[n],
        nearest.0,
        wn.iter().sum::<f64>()
    );
    for k in ipc_types::SubCost::ALL {
        let i = k.index();
        if (choice[i] - wn[i]).abs() > 0.05 {
            println!("  {:28} choice {:9.2} nearest {:9.2}", k.name(), choice[i], wn[i]);
        }
    }
}
