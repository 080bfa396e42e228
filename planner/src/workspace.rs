//! The buffers one planning thread keeps from cycle to cycle.

use std::sync::Arc;

use ipc_types::Snapshot;

use crate::behaviour::{BehaviourSet, LatProfiles, LonProfiles, Pools, Prepared, SearchScratch};
use crate::joint::JointPlan;
use crate::trajectory::RefineScratch;
use crate::world::{BehaviourWorld, ObstaclePoses, PathCache, Projected, ProjectionCut, WorldBuffers};

/// What a planning thread keeps from one cycle to the next, so that a cycle refills the last
/// one's buffers instead of allocating its own (a planning cycle otherwise allocates several
/// megabytes on the paper workload, and a fresh allocation of that size costs page faults on
/// the deadline's clock): the lanes' reference paths, kept outright while the lanes do not
/// change ([`PathCache`]); the obstacles' poses; each behaviour's world, profiles and pools;
/// the projections and their cuts; the search's per-worker buffers; the trajectory stage's
/// problem, rollout, preconditioners, L-BFGS pairs and iterates ([`RefineScratch`]); and, handed
/// back with [`Workspace::recycle_plan`], the last plan's own vectors. A warm cycle with the
/// plan handed back allocates nothing (`planner/tests/workspace_alloc.rs`).
///
/// Owned by the thread that plans, passed to [`crate::Planner::plan_until_in`] and
/// [`crate::Planner::prepare_in`]; not shared. Plans made with a workspace are bit for bit the
/// plans made without one (`planner/tests/workspace.rs`), whatever it held before.
#[derive(Debug, Default)]
pub struct Workspace {
    pub(crate) paths: PathCache,
    pub(crate) poses: Arc<ObstaclePoses>,
    pub(crate) projected: Vec<Projected>,
    /// The last cycle's behaviour sets, whose buffers the next one takes.
    pub(crate) spare: Vec<SpareSet>,
    /// The (emptied) list the sets were in, and the projection cuts.
    pub(crate) sets: Vec<BehaviourSet>,
    pub(crate) cuts: Vec<ProjectionCut>,
    /// The behaviour stage's search.
    pub(crate) search: SearchScratch,
    /// The trajectory stage's.
    pub(crate) refine: RefineScratch,
}

/// One behaviour set's buffers.
#[derive(Debug, Default)]
pub(crate) struct SpareSet {
    pub world: WorldBuffers,
    pub lon: LonProfiles,
    pub lat: LatProfiles,
    pub pools: Pools,
}

impl SpareSet {
    /// A behaviour set's buffers (its world gives up its shares of the paths and poses).
    pub(crate) fn of(world: BehaviourWorld, lon: LonProfiles, lat: LatProfiles, pools: Pools) -> Self {
        SpareSet { world: world.into_buffers(), lon, lat, pools }
    }
}

impl Workspace {
    pub fn new() -> Self {
        Self::default()
    }

    /// Keeps `prepared`'s buffers for the next cycle (its worlds' shares of the paths and poses
    /// are given up, so that those can be refilled in place).
    pub fn recycle(&mut self, mut prepared: Prepared) {
        self.search = prepared.take_scratch();
        self.keep_sets(std::mem::take(&mut prepared.sets));
    }

    /// Keeps the sets' buffers, and their emptied list.
    pub(crate) fn keep_sets(&mut self, mut sets: Vec<BehaviourSet>) {
        self.spare.clear();
        for set in sets.drain(..) {
            self.spare.push(SpareSet::of(set.world, set.lon, set.lat, set.pools));
        }
        self.sets = sets;
    }

    /// Keeps a plan's own vectors (its trajectories, controls and tensors) for the next cycle's
    /// plan, once the caller is done with it (the service, once it is on the wire): with it, a
    /// warm cycle allocates nothing.
    pub fn recycle_plan(&mut self, plan: JointPlan) {
        let JointPlan { behaviour, trajectory } = plan;
        self.search.keep(behaviour.tensor, behaviour.trajectory);
        self.refine.keep(trajectory);
    }
}

/// The obstacles' poses of `snapshot` up to step `n`, in `poses`' buffers when no world of the
/// last cycle still holds them.
pub(crate) fn refill_poses(poses: &mut Arc<ObstaclePoses>, snapshot: &Snapshot, n: usize) -> Arc<ObstaclePoses> {
    match Arc::get_mut(poses) {
        Some(p) => p.fill(snapshot, n),
        None => *poses = Arc::new(ObstaclePoses::of(snapshot, n)),
    }
    poses.clone()
}
