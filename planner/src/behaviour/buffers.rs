//! The behaviour stage's buffers, kept from cycle to cycle by a [`crate::Workspace`].

use std::sync::Arc;

use ipc_types::Snapshot;

use super::{BehaviourSet, LatProfiles, LonProfiles, Pools, Prepared, SearchScratch};
use crate::world::{BehaviourWorld, ObstaclePoses, PathCache, Projected, ProjectionCut, WorldBuffers};

/// What preparing and searching refill in place instead of allocating: the lanes' reference
/// paths, kept outright while the lanes do not change ([`PathCache`]); the obstacles' poses;
/// each behaviour's world, profiles and pools; the projections and their cuts; the search's
/// per-worker buffers.
#[derive(Debug, Default)]
pub(crate) struct Buffers {
    pub paths: PathCache,
    pub poses: Arc<ObstaclePoses>,
    pub projected: Vec<Projected>,
    /// The last cycle's behaviour sets, whose buffers the next one takes.
    pub spare: Vec<SpareSet>,
    /// The (emptied) list the sets were in, and the projection cuts.
    pub sets: Vec<BehaviourSet>,
    pub cuts: Vec<ProjectionCut>,
    /// The search's.
    pub search: SearchScratch,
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

impl Buffers {
    /// Keeps `prepared`'s buffers for the next cycle (its worlds' shares of the paths and poses
    /// are given up, so that those can be refilled in place).
    pub(crate) fn recycle(&mut self, mut prepared: Prepared) {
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
