use planner::trajectory::{RefineConfig, refine};
use planner::{Planner, Weights};
#[test]
fn lim() {
    let (snap, cfg) = bench::workloads::paper();
    let planner = Planner::new(cfg).unwrap();
    let w = Weights::hand_set();
    let pr = planner.prepare(&snap).unwrap();
    let bp = pr.argmin(&w).unwrap();
    let l = &pr.config().limits;
    eprintln!("limits {:?}", l);
    let vmin = bp.trajectory.iter().map(|s| s.v).fold(f64::INFINITY, f64::min);
    let amin = bp.trajectory.iter().map(|s| s.a).fold(f64::INFINITY, f64::min);
    let kd = bp.trajectory.iter().map(|s| s.kappa_dot.abs()).fold(0.0, f64::max);
    let la = bp.trajectory.iter().map(|s| (s.v * s.v * s.kappa).abs()).fold(0.0, f64::max);
    eprintln!("coarse vmin {vmin} amin {amin} kdmax {kd} latmax {la}");
    let mut c = RefineConfig::default();
    c.barrier = false;
    let t = refine(&pr, &bp, &w, &c);
    eprintln!("refined metrics {:?}", t.refined);
    let vmin = t.trajectory.iter().map(|s| s.v).fold(f64::INFINITY, f64::min);
    let amin = t.trajectory.iter().map(|s| s.a).fold(f64::INFINITY, f64::min);
    let amax = t.trajectory.iter().map(|s| s.a).fold(-1e9, f64::max);
    let kd = t.trajectory.iter().map(|s| s.kappa_dot.abs()).fold(0.0, f64::max);
    let la = t.trajectory.iter().map(|s| (s.v * s.v * s.kappa).abs()).fold(0.0, f64::max);
    eprintln!("refined(no barrier) {:?} vmin {vmin} amin {amin} amax {amax} kdmax {kd} latmax {la}", t.status);
}
