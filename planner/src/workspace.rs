//! The buffers one planning thread keeps from cycle to cycle, and the planner's calls that
//! plan in them.

use std::time::Instant;

use ipc_types::{Behaviour, Snapshot};

use crate::behaviour::{BehaviourPlan, Buffers, ObstacleScope, PlanError, Planner, Prepared};
use crate::trajectory::RefineScratch;
use crate::weights::Weights;

/// What a planning thread keeps from one cycle to the next, so that a cycle refills the last
/// one's buffers instead of allocating its own (a planning cycle otherwise allocates several
/// megabytes on the paper workload, and a fresh allocation of that size costs page faults on
/// the deadline's clock): the behaviour stage's paths, poses, worlds, profiles, pools,
/// projections and search buffers; the trajectory stage's problem, rollout, preconditioners,
/// L-BFGS pairs and iterates ([`RefineScratch`]); and, handed back with
/// [`Workspace::recycle_plan`], the last plan's own vectors. A warm cycle with the plan handed
/// back allocates nothing on one thread, and on more one small block per helper thread (rayon's
/// box for the search job spawned on it; `planner/tests/workspace_alloc.rs`).
///
/// Owned by the thread that plans, passed to [`crate::Planner::plan_until_in`] and
/// [`Planner::prepare_in`]; not shared. Plans made with a workspace are bit for bit the plans
/// made without one (`planner/tests/workspace.rs`), whatever it held before.
#[derive(Debug, Default)]
pub struct Workspace {
    /// The behaviour stage's.
    pub(crate) behaviour: Buffers,
    /// The trajectory stage's.
    pub(crate) refine: RefineScratch,
}

impl Workspace {
    pub fn new() -> Self {
        Self::default()
    }

    /// Keeps `prepared`'s buffers for the next cycle (its worlds' shares of the paths and poses
    /// are given up, so that those can be refilled in place).
    pub fn recycle(&mut self, prepared: Prepared) {
        self.behaviour.recycle(prepared);
    }
}

impl Planner {
    /// As [`Self::prepare_only_until`], in the buffers of `ws` (the last cycle's, handed back
    /// with [`Workspace::recycle`]): the same result, without allocating them again.
    pub fn prepare_in(
        &self,
        snap: &Snapshot,
        scope: ObstacleScope,
        deadline: Option<Instant>,
        only: &[Behaviour],
        ws: &mut Workspace,
    ) -> Result<Prepared, PlanError> {
        self.prepare_into(snap, scope, deadline, only, &mut ws.behaviour)
    }

    /// As [`Self::plan`], in the buffers of the planning thread's workspace `ws`.
    pub fn plan_in(&self, snap: &Snapshot, weights: &Weights, ws: &mut Workspace) -> Result<BehaviourPlan, PlanError> {
        let prepared = self.prepare_in(snap, ObstacleScope::Candidates, None, Behaviour::ALL, ws)?;
        let plan = prepared.argmin(weights);
        ws.recycle(prepared);
        plan
    }
}
