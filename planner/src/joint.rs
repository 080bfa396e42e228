//! Both stages together: the behaviour stage's argmin, then the trajectory stage on it.

use ipc_types::{Plan, PlanStatus, Snapshot};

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
    /// The status of the trajectory that is sent: a refinement is within the vehicle's limits
    /// (refinement rejects any that is not), so it is colliding if it overlaps an obstacle and
    /// feasible otherwise, whatever `τ*` was; an unrefined answer is `τ*`, with its status.
    pub fn status(&self) -> PlanStatus {
        let t = &self.trajectory;
        if !t.status.refined() {
            self.behaviour.status
        } else if t.refined.overlap > 0.0 {
            PlanStatus::Colliding
        } else {
            PlanStatus::Ok
        }
    }

    /// The wire form for snapshot `sequence`: the returned trajectory with its behaviour-stage
    /// sub-costs and total and its status, `τ*`'s total as the coarse cost, the refinement's
    /// status, and the version of the weights both stages used.
    pub fn to_wire(&self, sequence: u64) -> Box<Plan> {
        let mut p = self.behaviour.to_wire(sequence);
        p.status = self.status() as u8;
        p.refinement = self.trajectory.status as u8;
        p.sub_costs = sum_over_time(&self.trajectory.tensor);
        p.total_cost = self.trajectory.returned().behaviour_cost;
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
