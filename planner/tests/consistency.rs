//! One cost, two planners: for the same states, the trajectory stage's objective
//! (`Problem::tensor`) and the behaviour stage's costing of any trajectory
//! (`Prepared::cost_states`) agree in every slot but the overlap ones, whose forms differ on
//! purpose (`costs::OverlapForm`). The learner learns `w` by max-margin on the second and by
//! imitation through the first, so a disagreement would make a weight mean two things.
//!
//! The states are random drivable sequences: the controls of random candidates of every
//! allowed behaviour, perturbed and rolled out through the bicycle model, in every synthetic
//! family and in NGSIM episodes (where the human's recorded trajectory is checked too). The two
//! sides differ in how they find what can matter (the trajectory stage's side assignments and
//! leader lists, built around the states, against every obstacle entry of the step), so a
//! neighbour the objective misses, or a state it reads differently, shows here.

use ipc_types::{Behaviour, EgoState, NUM_SUB_COSTS, NUM_TIME_BUCKETS, SubCost};
use planner::trajectory::dynamics::{controls_from, ego_of, rollout, state_of};
use planner::trajectory::objective::Problem;
use planner::weights::tensor_index;
use planner::world::Coverage;
use planner::{CandidateId, ObstacleScope, Planner, PlannerConfig, Prepared, Weights};
use scenarios::{Episode, Rng, commonroad, synthetic};

const OVERLAP: [SubCost; 3] = [SubCost::OverlapVehicle, SubCost::OverlapPedestrian, SubCost::OverlapCyclist];

/// What the sweep compared: sequences, and per sub-cost how often it was non-zero.
#[derive(Default)]
struct Tally {
    sequences: usize,
    nonzero: [usize; NUM_SUB_COSTS],
}

/// Whether the vehicle could drive `states`: forward, within the curvature and lateral
/// acceleration limits.
fn drivable(cfg: &PlannerConfig, states: &[EgoState]) -> bool {
    let lim = &cfg.limits;
    states.iter().all(|s| {
        s.v >= 0.0 && s.kappa.abs() <= lim.max_curvature && (s.v * s.v * s.kappa).abs() <= lim.max_lateral_acceleration
    })
}

/// Compares the two tensors of `states` in behaviour `b`'s world, every non-overlap slot to 1e-9
/// relative (1e-12 absolute: values that are zero on one side may be a rounding error on the
/// other).
fn check(prepared: &Prepared, weights: &Weights, b: Behaviour, states: &[EgoState], what: &str, tally: &mut Tally) {
    let set = prepared.set(b).unwrap();
    let cfg = prepared.config();
    let pb = Problem::new(
        &set.world,
        cfg,
        *prepared.discs(),
        states,
        weights.behaviour(b.index()),
        &Coverage::everything(cfg.steps()),
    );
    let xs: Vec<[f64; 7]> = states.iter().map(state_of).collect();
    let objective = pb.tensor(&xs);
    let (behaviour, _) = prepared.cost_states(b, states).unwrap_or_else(|e| panic!("{what}: {e}"));
    for k in SubCost::ALL.iter().filter(|k| !OVERLAP.contains(k)) {
        let mut any = false;
        for t in 0..NUM_TIME_BUCKETS {
            let (a, c) = (objective[tensor_index(k.index(), t)], behaviour[tensor_index(k.index(), t)]);
            assert!(
                (a - c).abs() <= 1e-9 * a.abs().max(c.abs()) + 1e-12,
                "{what}, {b:?}: {k:?} in bucket {t}: objective {a} vs cost_states {c}"
            );
            any |= c != 0.0;
        }
        tally.nonzero[k.index()] += usize::from(any);
    }
    tally.sequences += 1;
}

/// Random drivable sequences around random candidates of every allowed behaviour of `ep`.
fn sweep(planner: &Planner, weights: &Weights, ep: &Episode, rng: &mut Rng, per_behaviour: usize, tally: &mut Tally) {
    let prepared = planner.prepare_with(&ep.snapshot, ObstacleScope::All).unwrap();
    let cfg = prepared.config();
    let x0 = state_of(&ep.snapshot.ego);
    for set in &prepared.sets {
        let b = set.world.behaviour;
        let (nl, nj) = (set.lon.len(), set.lat.params.len());
        let mut made = 0;
        for _ in 0..per_behaviour * 4 {
            if made == per_behaviour {
                break;
            }
            let id = CandidateId {
                behaviour: b,
                lon: (rng.next_u64() % nl as u64) as u32,
                lat: (rng.next_u64() % nj as u64) as u32,
            };
            let base = prepared.trajectory(id);
            // Smooth noise: a random offset per second of jerk and wrench.
            let (j, w) = (rng.range(0.2, 1.0), rng.range(1e-4, 1e-3));
            let offsets: Vec<[f64; 2]> = (0..11).map(|_| [rng.range(-j, j), rng.range(-w, w)]).collect();
            let u: Vec<[f64; 2]> = controls_from(&base, cfg.dt)
                .iter()
                .enumerate()
                .map(|(i, c)| [c[0] + offsets[i / 10][0], c[1] + offsets[i / 10][1]])
                .collect();
            let states: Vec<EgoState> = rollout(&x0, &u, cfg.dt).iter().map(ego_of).collect();
            if drivable(cfg, &states) {
                check(&prepared, weights, b, &states, &format!("{} around {id:?}", ep.name), tally);
                made += 1;
            }
        }
    }
    if let (Some(human), Some(b)) = (&ep.human, ep.human_behaviour)
        && prepared.set(b).is_some()
    {
        check(&prepared, weights, b, human, &format!("{}, the human", ep.name), tally);
    }
}

#[test]
fn the_objective_and_cost_states_agree_on_every_non_overlap_slot() {
    let planner = Planner::new(PlannerConfig::default()).unwrap();
    let weights = Weights::hand_set();
    let mut rng = Rng::new(11);
    let mut tally = Tally::default();
    for seed in 0..2 {
        for ep in synthetic::suite(seed) {
            sweep(&planner, &weights, &ep, &mut rng, 6, &mut tally);
        }
    }
    let synthetic_sequences = tally.sequences;
    for f in scenarios::ngsim_files().iter().step_by(5) {
        for ep in commonroad::load(f).unwrap().iter().step_by(9) {
            sweep(&planner, &weights, ep, &mut rng, 2, &mut tally);
        }
    }
    eprintln!(
        "{synthetic_sequences} synthetic and {} NGSIM sequences; non-zero per sub-cost: {:?}",
        tally.sequences - synthetic_sequences,
        tally.nonzero
    );
    assert!(synthetic_sequences >= 150, "{synthetic_sequences} synthetic sequences compared");
    assert!(tally.sequences - synthetic_sequences >= 60, "{} NGSIM sequences", tally.sequences - synthetic_sequences);
    // The comparison must have seen every non-overlap sub-cost at work somewhere, or it proves
    // nothing about it.
    for k in SubCost::ALL.iter().filter(|k| !OVERLAP.contains(k)) {
        assert!(tally.nonzero[k.index()] > 0, "{k:?} was zero in all {} sequences", tally.sequences);
    }
}
