//! The plan: what the planner answers with.

use bytemuck::{Pod, Zeroable};
use iceoryx2_bb_derive_macros::ZeroCopySend;
use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;
use serde::{Deserialize, Serialize};

use crate::snapshot::{Behaviour, EgoState, UnknownCode};
use crate::{Bounded, NUM_SUB_COSTS};

/// Trajectory states per plan, at [`PLAN_DT`]: 10 s plus the current state.
pub const MAX_PLAN_STEPS: usize = 101;
/// Time between plan states, seconds.
pub const PLAN_DT: f64 = 0.1;

/// [`Plan::cut`]: the behaviour stage's search stopped at the deadline before it had considered
/// every candidate; the plan is the best one costed so far.
pub const CUT_SEARCH: u8 = 1;
/// [`Plan::cut`]: the refinement stopped at the deadline (status `budget`, or an earlier iterate).
pub const CUT_REFINEMENT: u8 = 2;
/// [`Plan::cut`]: no time was left for the refinement (status `no_time`).
pub const CUT_NO_REFINEMENT: u8 = 4;

#[repr(u8)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum PlanStatus {
    /// A feasible, collision-free (by the overlap sub-costs) trajectory.
    Ok = 0,
    /// Every candidate broke a feasibility limit; the least-cost one is returned anyway.
    NoFeasibleCandidate = 1,
    /// The chosen trajectory overlaps an obstacle's prediction (non-zero overlap sub-cost).
    Colliding = 2,
}

impl PlanStatus {
    pub const ALL: [PlanStatus; 3] = [PlanStatus::Ok, PlanStatus::NoFeasibleCandidate, PlanStatus::Colliding];

    pub fn name(self) -> &'static str {
        match self {
            PlanStatus::Ok => "ok",
            PlanStatus::NoFeasibleCandidate => "no_feasible_candidate",
            PlanStatus::Colliding => "colliding",
        }
    }

    pub fn from_code(value: u8) -> Result<Self, UnknownCode> {
        match value {
            0 => Ok(PlanStatus::Ok),
            1 => Ok(PlanStatus::NoFeasibleCandidate),
            2 => Ok(PlanStatus::Colliding),
            _ => Err(UnknownCode { what: "plan status", value }),
        }
    }
}

/// What the trajectory stage did with the behaviour stage's trajectory `τ*`.
#[repr(u8)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum RefinementStatus {
    /// Only the behaviour stage ran; the trajectory is `τ*`.
    NotRun = 0,
    /// Refined until the optimiser converged.
    Converged = 1,
    /// Refined until the time budget ran out; the best iterate is returned.
    Budget = 2,
    /// Refined for the configured number of iterations.
    MaxIterations = 3,
    /// Refined until the line search could not decrease the cost further.
    Stalled = 4,
    /// The refined trajectory cost more than `τ*` (by either stage's cost): `τ*` is returned.
    RejectedCost = 5,
    /// The refined trajectory broke a vehicle limit: `τ*` is returned.
    RejectedLimits = 6,
    /// The refined trajectory overlapped an obstacle that `τ*` did not, or left its side by more
    /// than the tolerance: `τ*` is returned.
    RejectedObstacle = 7,
    /// The last iterate failed a check, an earlier iterate of the refinement passed them all and
    /// is returned.
    EarlierIterate = 8,
    /// Not run: what was left of the budget after the behaviour stage was less than the
    /// trajectory stage needs at least (its set-up and checks); the trajectory is `τ*`.
    NoTime = 9,
}

impl RefinementStatus {
    pub const ALL: [RefinementStatus; 10] = [
        RefinementStatus::NotRun,
        RefinementStatus::Converged,
        RefinementStatus::Budget,
        RefinementStatus::MaxIterations,
        RefinementStatus::Stalled,
        RefinementStatus::RejectedCost,
        RefinementStatus::RejectedLimits,
        RefinementStatus::RejectedObstacle,
        RefinementStatus::EarlierIterate,
        RefinementStatus::NoTime,
    ];

    pub fn from_code(value: u8) -> Result<Self, UnknownCode> {
        Self::ALL.get(value as usize).copied().ok_or(UnknownCode { what: "refinement status", value })
    }

    /// Whether the returned trajectory is the refined one (not `τ*`).
    pub fn refined(self) -> bool {
        matches!(self, Self::Converged | Self::Budget | Self::MaxIterations | Self::Stalled | Self::EarlierIterate)
    }

    pub fn name(self) -> &'static str {
        match self {
            Self::NotRun => "not_run",
            Self::Converged => "converged",
            Self::Budget => "budget",
            Self::MaxIterations => "max_iterations",
            Self::Stalled => "stalled",
            Self::RejectedCost => "rejected_cost",
            Self::RejectedLimits => "rejected_limits",
            Self::RejectedObstacle => "rejected_obstacle",
            Self::EarlierIterate => "earlier_iterate",
            Self::NoTime => "no_time",
        }
    }
}

/// Wall time of each pipeline stage, microseconds.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, Pod, Zeroable, ZeroCopySend, Serialize, Deserialize)]
pub struct StageTimings {
    /// Reference paths and the per-behaviour world (obstacles in Frenet, yield points).
    pub prepare_us: f64,
    /// Candidate generation, Γ⁻¹, pruning, costing and argmin.
    pub behaviour_us: f64,
    /// Continuous refinement (0 until the trajectory stage runs).
    pub trajectory_us: f64,
    pub total_us: f64,
}

/// The planner's answer to one snapshot.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable, ZeroCopySend, Serialize, Deserialize)]
pub struct Plan {
    /// [`LAYOUT_VERSION`](crate::LAYOUT_VERSION) of the writer.
    pub layout_version: u32,
    pub _pad0: u32,
    /// The snapshot's sequence number.
    pub sequence: u64,
    /// Version of the weights the plan was made with.
    pub weights_version: u64,
    /// [`Behaviour`] code.
    pub behaviour: u8,
    /// [`PlanStatus`] code.
    pub status: u8,
    /// [`RefinementStatus`] code.
    pub refinement: u8,
    /// What a deadline cut: [`CUT_SEARCH`], [`CUT_REFINEMENT`], [`CUT_NO_REFINEMENT`] (bits).
    pub cut: u8,
    pub _pad: [u8; 4],
    /// Candidates sampled over all allowed behaviours.
    pub candidates_evaluated: u32,
    /// Of those, candidates whose longitudinal profile is within the limits (the rest are never
    /// costed). Counted before costing, so it does not depend on pruning or thread count.
    pub candidates_feasible: u32,
    /// Candidates costed in full (the search's bounds ruled the others out early). Like the
    /// timings, it depends on the thread count; the plan does not.
    pub candidates_costed: u32,
    pub _pad1: u32,
    /// `wᵀc` of the returned trajectory, as the behaviour stage costs it.
    pub total_cost: f64,
    /// `wᵀc` of the behaviour stage's choice `τ*` (equal to `total_cost` unless refined).
    pub coarse_cost: f64,
    /// Weighted-sum inputs: each sub-cost summed over the horizon (unweighted), indexed by `SubCost`.
    pub sub_costs: [f64; NUM_SUB_COSTS],
    pub trajectory: Bounded<EgoState, MAX_PLAN_STEPS>,
    pub timings: StageTimings,
}

impl Default for Plan {
    /// An empty plan of this [`LAYOUT_VERSION`](crate::LAYOUT_VERSION).
    fn default() -> Self {
        Plan { layout_version: crate::LAYOUT_VERSION, ..Zeroable::zeroed() }
    }
}

impl Plan {
    /// An empty plan of this [`LAYOUT_VERSION`](crate::LAYOUT_VERSION) on the heap.
    pub fn new_boxed() -> Box<Plan> {
        let mut p: Box<Plan> = bytemuck::zeroed_box();
        p.layout_version = crate::LAYOUT_VERSION;
        p
    }

    pub fn behaviour(&self) -> Result<Behaviour, UnknownCode> {
        Behaviour::from_code(self.behaviour)
    }
    pub fn status(&self) -> Result<PlanStatus, UnknownCode> {
        PlanStatus::from_code(self.status)
    }
    pub fn refinement(&self) -> Result<RefinementStatus, UnknownCode> {
        RefinementStatus::from_code(self.refinement)
    }
}

impl Plan {
    /// The plan as one JSON object, for tools and scripts: codes as names, sub-costs keyed by
    /// name. Numbers are written so that they read back to the same bits, so two programs'
    /// plans can be compared exactly (all but `timings`, which are wall times, and
    /// `candidates_costed`).
    pub fn to_json(&self) -> serde_json::Value {
        let name_or_code = |r: Result<&'static str, UnknownCode>, code: u8| match r {
            Ok(n) => serde_json::Value::from(n),
            Err(_) => serde_json::Value::from(code),
        };
        let sub_costs: serde_json::Map<String, serde_json::Value> =
            crate::SubCost::ALL.iter().map(|k| (k.name().to_string(), self.sub_costs[k.index()].into())).collect();
        let trajectory: Vec<serde_json::Value> = self
            .trajectory
            .as_slice()
            .iter()
            .map(|s| {
                serde_json::json!({
                    "x": s.x, "y": s.y, "theta": s.theta, "kappa": s.kappa, "v": s.v, "a": s.a,
                    "kappa_dot": s.kappa_dot,
                })
            })
            .collect();
        serde_json::json!({
            "layout_version": self.layout_version,
            "sequence": self.sequence,
            "weights_version": self.weights_version,
            "behaviour": name_or_code(self.behaviour().map(Behaviour::name), self.behaviour),
            "status": name_or_code(self.status().map(PlanStatus::name), self.status),
            "refinement": name_or_code(self.refinement().map(RefinementStatus::name), self.refinement),
            "cut": {
                "search": self.cut & CUT_SEARCH != 0,
                "refinement": self.cut & CUT_REFINEMENT != 0,
                "no_refinement": self.cut & CUT_NO_REFINEMENT != 0,
            },
            "candidates": self.candidates_evaluated,
            "candidates_feasible": self.candidates_feasible,
            "candidates_costed": self.candidates_costed,
            "total_cost": self.total_cost,
            "coarse_cost": self.coarse_cost,
            "sub_costs": sub_costs,
            "trajectory": trajectory,
            "timings": {
                "prepare_us": self.timings.prepare_us,
                "behaviour_us": self.timings.behaviour_us,
                "trajectory_us": self.timings.trajectory_us,
                "total_us": self.timings.total_us,
            },
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn refinement_codes_round_trip_and_unknown_ones_are_errors() {
        for s in RefinementStatus::ALL {
            assert_eq!(RefinementStatus::from_code(s as u8), Ok(s));
        }
        assert!(RefinementStatus::from_code(RefinementStatus::ALL.len() as u8).is_err());
        assert!(RefinementStatus::from_code(255).is_err());
        let refined: Vec<_> = RefinementStatus::ALL.iter().filter(|s| s.refined()).map(|s| s.name()).collect();
        assert_eq!(refined, ["converged", "budget", "max_iterations", "stalled", "earlier_iterate"]);
    }
}
