//! A planning thread's [`Workspace`] changes where the cycle's buffers come from, never the
//! plan: a stream of different snapshots planned through one workspace gives, plan by plan, bit
//! for bit what planning each on its own gives. The stream mixes worlds of different sizes
//! (families with and without lane changes, crowded NGSIM traffic, empty roads) so that a buffer
//! left longer, shorter or uncleared by the previous cycle would show; each plan is handed back
//! and the next written into its vectors.

use std::time::{Duration, Instant};

use ipc_types::Snapshot;
use planner::joint::StageTimes;
use planner::{JointPlan, Planner, PlannerConfig, RefineConfig, Weights, Workspace};
use scenarios::{commonroad, synthetic};

fn stream() -> Vec<(String, Box<Snapshot>)> {
    let mut out: Vec<(String, Box<Snapshot>)> =
        synthetic::suite(3).into_iter().map(|e| (e.name.clone(), e.snapshot.clone())).collect();
    for f in scenarios::ngsim_files().iter().take(3) {
        for ep in commonroad::load(f).unwrap().into_iter().step_by(10).take(6) {
            out.push((ep.name.clone(), ep.snapshot.clone()));
        }
    }
    // Back and forth: each snapshot follows a larger and a smaller one.
    let back: Vec<_> = out.iter().rev().cloned().collect();
    out.extend(back);
    out
}

fn assert_same(a: &JointPlan, b: &JointPlan, name: &str) {
    assert_eq!(a.behaviour.id, b.behaviour.id, "{name}");
    assert_eq!(a.behaviour.total.to_bits(), b.behaviour.total.to_bits(), "{name}");
    let bits = |t: &[f64]| t.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(&a.behaviour.tensor[..]), bits(&b.behaviour.tensor[..]), "{name}: τ*'s tensor");
    assert_eq!(a.behaviour.trajectory, b.behaviour.trajectory, "{name}: τ*");
    assert_eq!(a.behaviour.fully_costed, b.behaviour.fully_costed, "{name}");
    assert_eq!(a.trajectory.status, b.trajectory.status, "{name}");
    assert_eq!(a.trajectory.trajectory, b.trajectory.trajectory, "{name}: refined trajectory");
    assert_eq!(bits(&a.trajectory.tensor[..]), bits(&b.trajectory.tensor[..]), "{name}: refined tensor");
}

#[test]
fn plans_through_one_workspace_equal_plans_made_alone() {
    let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
    let planner = Planner::new(PlannerConfig::default()).unwrap();
    let (w, cfg) = (Weights::hand_set(), RefineConfig::default());
    let mut ws = Workspace::new();
    let stream = stream();
    assert!(stream.len() >= 30, "{} snapshots", stream.len());
    pool.install(|| {
        for (name, snap) in &stream {
            // No deadline that could cut either plan: an hour.
            let far = || Instant::now() + Duration::from_secs(3600);
            let alone = planner.plan_until(snap, &w, &cfg, far(), &mut StageTimes::default()).unwrap();
            let shared = planner.plan_until_in(snap, &w, &cfg, far(), &mut StageTimes::default(), &mut ws).unwrap();
            assert_same(&shared, &alone, name);
            // As the service does: the next plan is written into this one's vectors.
            ws.recycle_plan(shared);
        }
    });
}

#[test]
fn prepared_worlds_through_one_workspace_equal_worlds_prepared_alone() {
    // The prepared snapshot itself, entry by entry: what the candidates are costed against.
    let planner = Planner::new(PlannerConfig::default()).unwrap();
    let mut ws = Workspace::new();
    for (name, snap) in stream() {
        let all = ipc_types::Behaviour::ALL;
        let scope = planner::ObstacleScope::Candidates;
        let alone = planner.prepare(&snap).unwrap();
        let shared = planner.prepare_in(&snap, scope, None, all, &mut ws).unwrap();
        assert_eq!(alone.sets.len(), shared.sets.len(), "{name}");
        for (a, b) in alone.sets.iter().zip(&shared.sets) {
            let (wa, wb) = (&a.world, &b.world);
            assert_eq!(wa.behaviour, wb.behaviour, "{name}");
            assert_eq!(wa.entries.len(), wb.entries.len(), "{name}: entries");
            for (x, y) in wa.entries.iter().zip(&wb.entries) {
                assert_eq!(
                    (x.fs.to_bits(), x.fd.to_bits(), x.obstacle, x.pose),
                    (y.fs.to_bits(), y.fd.to_bits(), y.obstacle, y.pose),
                    "{name}"
                );
            }
            assert_eq!(wa.order, wb.order, "{name}");
            assert_eq!(wa.offsets, wb.offsets, "{name}");
            assert_eq!(wa.coverage, wb.coverage, "{name}");
            assert_eq!(wa.yields.len(), wb.yields.len(), "{name}: yield points");
            assert_eq!(wa.max_sweep.to_bits(), wb.max_sweep.to_bits(), "{name}");
            assert_eq!(a.lon.s, b.lon.s, "{name}");
            assert_eq!(a.lon.v, b.lon.v, "{name}");
            assert_eq!(a.lon.feasible, b.lon.feasible, "{name}");
            assert_eq!(a.lon.band, b.lon.band, "{name}");
            assert_eq!(a.candidates(), b.candidates(), "{name}");
        }
        ws.recycle(shared);
    }
}
