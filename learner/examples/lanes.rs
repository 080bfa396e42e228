//! How well the reference paths fit NGSIM's lane centres, and how smooth they are: over the
//! lanes of each recording's first episode, the farthest surveyed point from its path and the
//! lateral jerk a car at constant speed would feel along the paths' centres.
//! `cargo run --release -p learner --example lanes -- SMOOTHING_M SPEED FILE.xml.gz...`

fn main() -> Result<(), String> {
    let a: Vec<String> = std::env::args().collect();
    let (Some(smoothing), Some(v), files) = (
        a.get(1).and_then(|s| s.parse::<f64>().ok()),
        a.get(2).and_then(|s| s.parse::<f64>().ok()),
        a.get(3..).unwrap_or(&[]),
    ) else {
        return Err("usage: lanes SMOOTHING_M SPEED FILE...".into());
    };
    let cfg = learner::planner_config();
    let (mut worst, mut lanes, mut sq, mut steps, mut over) = (0.0f64, 0usize, 0.0, 0usize, 0usize);
    for file in files {
        let rec = scenarios::commonroad::Recording::load(std::path::Path::new(file)).map_err(|e| e.to_string())?;
        let Some(ep) = rec.vehicles().iter().find_map(|&(id, _)| rec.episode(id, 10)) else { continue };
        for lane in ep.snapshot.lanes.as_slice() {
            let pts = lane.centre.as_slice();
            let p = planner::path::ReferencePath::from_polyline(pts, cfg.path_spacing, smoothing)
                .map_err(|e| format!("{file}: {e:?}"))?;
            lanes += 1;
            for q in pts {
                worst = worst.max(p.project(q.x, q.y, None).1.abs());
            }
            // Lateral jerk v²·Δκ/Δt along the centre, every 0.1 s, past 10 m from either end
            // (where the straight extensions take over).
            let dt = 0.1;
            let mut s = 10.0;
            let mut prev = p.eval(s).kappa;
            while s + v * dt < p.length() - 10.0 {
                s += v * dt;
                let k = p.eval(s).kappa;
                let lj = v * v * (k - prev) / dt;
                sq += lj * lj;
                steps += 1;
                over += usize::from(lj.abs() > cfg.costs.comfort_lateral_jerk);
                prev = k;
            }
        }
    }
    println!(
        "smoothing ±{smoothing} m, {lanes} lanes: farthest surveyed point {worst:.3} m from its path; lateral jerk at {v} m/s along the centres rms {:.2} m/s³, {:.1} % of steps over {}",
        (sq / steps.max(1) as f64).sqrt(),
        100.0 * over as f64 / steps.max(1) as f64,
        cfg.costs.comfort_lateral_jerk
    );
    Ok(())
}
