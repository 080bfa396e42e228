use planner::{Planner, Weights};
#[test]
fn cut() {
    let (snap, cfg) = bench::workloads::paper();
    let planner = Planner::new(cfg.clone()).unwrap();
    let pr = planner.prepare(&snap).unwrap();
    let _ = Weights::hand_set();
    for set in &pr.sets {
        let w = &set.world;
        let n = cfg.steps();
        let stride = set.lon.stride;
        let (mut cut, mut total) = (0, 0);
        for i in 0..=n {
            let smax = (0..set.lon.len()).map(|li| set.lon.s[li * stride + i]).fold(f64::MIN, f64::max);
            let vmax = (0..set.lon.len()).map(|li| set.lon.v[li * stride + i]).fold(f64::MIN, f64::max);
            let head = vmax * vmax / (2.0 * cfg.costs.headway_ego_brake)
                + vmax * cfg.costs.headway_reaction_time
                + cfg.costs.headway_min_gap;
            let margin = w.ego_half_length + w.max_reach + head.max(15.0) + 10.0;
            for &ix in w.step_order(i) {
                total += 1;
                if w.entries[ix as usize].fs > smax + margin {
                    cut += 1;
                }
            }
        }
        eprintln!("{:?}: {cut} of {total} entries beyond reach", w.behaviour);
    }
}
