//! The candidate set as the learner sees it: every candidate of every behaviour, and whether a
//! cost tensor has an overlap.

use ipc_types::SubCost;
use planner::{CandidateId, Prepared, TENSOR_LEN};

/// Every candidate of every behaviour of `prepared`.
pub fn all_ids(prepared: &Prepared) -> Vec<CandidateId> {
    prepared
        .sets
        .iter()
        .flat_map(|set| {
            let b = set.world.behaviour;
            (0..set.lon.len()).flat_map(move |li| {
                (0..set.lat.params.len()).map(move |lj| CandidateId { behaviour: b, lon: li as u32, lat: lj as u32 })
            })
        })
        .collect()
}

/// Whether a tensor has an overlap in any bucket.
pub fn overlaps(t: &[f64; TENSOR_LEN]) -> bool {
    let k = [SubCost::OverlapVehicle, SubCost::OverlapPedestrian, SubCost::OverlapCyclist];
    (0..ipc_types::NUM_TIME_BUCKETS).any(|b| k.iter().any(|s| t[planner::weights::tensor_index(s.index(), b)] > 0.0))
}
