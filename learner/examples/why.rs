//! Why the behaviour planner prefers its choice to the candidate nearest the human over the
//! recorded future: their weighted sub-costs side by side.
//! `cargo run --release -p learner --example why -- FILE.xml.gz VEHICLE STEP WEIGHTS.json`.

fn main() -> Result<(), String> {
    let a: Vec<String> = std::env::args().collect();
    let [_, file, vehicle, step, weights] = &a[..] else {
        return Err("usage: why FILE VEHICLE STEP WEIGHTS".into());
    };
    let rec = scenarios::commonroad::Recording::load(std::path::Path::new(file)).map_err(|e| e.to_string())?;
    let ep = rec
        .episode(vehicle.parse().map_err(|_| "vehicle")?, step.parse().map_err(|_| "step")?)
        .ok_or("no such episode")?;
    let text = std::fs::read_to_string(weights).map_err(|e| e.to_string())?;
    let w = planner::Weights::from_json(&text).map_err(|e| e.to_string())?;
    let planner = planner::Planner::new(learner::planner_config()).map_err(|e| e.to_string())?;
    let prepared = planner.prepare_with(&ep.snapshot, planner::ObstacleScope::All).map_err(|e| e.to_string())?;
    let all = prepared.all_costs();
    let human = ep.human.as_deref().unwrap_or(&[]);
    let steps = human.len().min(31);
    let (mut best, mut nearest) = ((f64::INFINITY, 0), (f64::INFINITY, 0));
    for (i, id) in all.ids.iter().enumerate() {
        if !all.feasible[i] {
            continue;
        }
        let c: f64 = w.weighted_sub_costs(id.behaviour.index(), all.tensor(i)).iter().sum();
        if c < best.0 {
            best = (c, i);
        }
        let t = prepared.trajectory(*id);
        let d: f64 = (0..steps).map(|k| (t[k].x - human[k].x).hypot(t[k].y - human[k].y)).sum::<f64>() / steps as f64;
        if d < nearest.0 {
            nearest = (d, i);
        }
    }
    let (b, n) = (best.1, nearest.1);
    let wb = w.weighted_sub_costs(all.ids[b].behaviour.index(), all.tensor(b));
    let wn = w.weighted_sub_costs(all.ids[n].behaviour.index(), all.tensor(n));
    let (tb, tn) = (prepared.trajectory(all.ids[b]), prepared.trajectory(all.ids[n]));
    println!(
        "{} choice {:?} v@3s {:.1} | nearest {:?} (mean gap {:.2} m) v@3s {:.1} | human v@3s {:.1}",
        ep.name,
        all.ids[b],
        tb[30].v,
        all.ids[n],
        nearest.0,
        tn[30].v,
        human.get(30).map_or(f64::NAN, |h| h.v)
    );
    println!("total choice {:.2} nearest {:.2}", wb.iter().sum::<f64>(), wn.iter().sum::<f64>());
    for k in ipc_types::SubCost::ALL {
        let i = k.index();
        if (wb[i] - wn[i]).abs() > 0.05 {
            println!("  {:28} choice {:9.2} nearest {:9.2}", k.name(), wb[i], wn[i]);
        }
    }
    if std::env::var_os("WHY_STEPS").is_some() {
        let ego = ep.snapshot.ego;
        println!("ego v {:.2} a {:.2} κ {:+.5}", ego.v, ego.a, ego.kappa);
        for k in 0..tb.len().min(tn.len()).min(26) {
            let lat = |t: &[ipc_types::EgoState], k: usize| t[k].v * t[k].v * t[k].kappa;
            let lj = |t: &[ipc_types::EgoState]| if k == 0 { 0.0 } else { (lat(t, k) - lat(t, k - 1)) / 0.1 };
            println!(
                "  t {:.1} choice v {:5.2} κ {:+.5} lat {:+.2} lj {:+6.2} | nearest v {:5.2} κ {:+.5} lat {:+.2} lj {:+6.2} | human κ {:+.5}",
                k as f64 * 0.1,
                tb[k].v,
                tb[k].kappa,
                lat(&tb, k),
                lj(&tb),
                tn[k].v,
                tn[k].kappa,
                lat(&tn, k),
                lj(&tn),
                human.get(k).map_or(f64::NAN, |h| h.kappa)
            );
        }
    }
    Ok(())
}
