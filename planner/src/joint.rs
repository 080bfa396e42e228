//! Both stages together: the behaviour stage's argmin, then the trajectory stage on it.

use ipc_types::{Plan, Snapshot};

use crate::behaviour::{BehaviourPlan, PlanError, Planner, Prepared};
use crate::costs::sum_over_time;
use crate::trajectory::{RefineConfig, TrajectoryPlan, refine};
use crate::weights::Weights;

/// The answer of a full planning cycle.
#[derive(Debug, Clone)]
pub struct JointPlan {
    /// The behaviour stage's choice `τ*`.
    pub behaviour: BehaviourPlan,
    /// The trajectory stage's answer: the refined trajectory, or `τ*` and why.
    pub trajectory: TrajectoryPlan,
}

impl JointPlan {
    /// The wire form: the returned trajectory with its behaviour-stage sub-costs and total,
    /// `τ*`'s total as the coarse cost, and both statuses.
    pub fn to_wire(&self, sequence: u64, weights_version: u64, weights: &Weights) -> Box<Plan> {
        let mut p = self.behaviour.to_wire(sequence, weights_version);
        p.refinement = self.trajectory.status as u8;
        p.sub_costs = sum_over_time(&self.trajectory.tensor);
        p.total_cost = weights.dot(self.behaviour.id.behaviour.index(), &self.trajectory.tensor);
        p.coarse_cost = self.behaviour.total;
        p.trajectory = Default::default();
        for s in self.trajectory.trajectory.iter().take(ipc_types::MAX_PLAN_STEPS) {
            // Capacity is checked by `take`.
            let _ = p.trajectory.push(*s);
        }
        p.timings.trajectory_us = self.trajectory.total_us;
        p.timings.total_us = p.timings.prepare_us + p.timings.behaviour_us + p.timings.trajectory_us;
        p
    }
}

impl Prepared {
    /// The behaviour stage's argmin, then the trajectory stage on it.
    pub fn plan_joint(&self, weights: &Weights, cfg: &RefineConfig) -> Result<JointPlan, PlanError> {
        let behaviour = self.argmin(weights)?;
        let trajectory = refine(self, &behaviour, weights, cfg);
        Ok(JointPlan { behaviour, trajectory })
    }
}

impl Planner {
    /// A full planning cycle: prepare, behaviour stage, trajectory stage.
    pub fn plan_joint(&self, snap: &Snapshot, weights: &Weights, cfg: &RefineConfig) -> Result<JointPlan, PlanError> {
        self.prepare(snap)?.plan_joint(weights, cfg)
    }
}
