//! Per-behaviour obstacle pools and their per-profile windows: which entries each step of a
//! candidate can be charged for, found once per behaviour and cut by `s` per profile.

use crate::config::{CostClass, PlannerConfig};
use crate::costs::Discs;
use crate::path::PathPoint;
use crate::world::BehaviourWorld;

use super::{BehaviourSet, LatProfiles, LonProfiles};

/// Per step of one behaviour, the obstacle entries (indices into the world's entries, in `fs`
/// order) inside the lateral band that any of its candidates could be charged for: `prox` for
/// overlap and safety distance, `lead` for headway. Built once per behaviour; each longitudinal
/// profile then only cuts an `s` window out of them ([`Near`]).
#[derive(Debug, Default, Clone)]
pub struct Pools {
    prox: Vec<u32>,
    prox_fs: Vec<f64>,
    prox_off: Vec<u32>,
    lead: Vec<u32>,
    lead_fs: Vec<f64>,
    lead_off: Vec<u32>,
    /// How far behind or ahead in `s` an entry can still touch or crowd the SDV.
    back: f64,
}

impl Pools {
    pub(super) fn build(
        w: &BehaviourWorld,
        lon: &LonProfiles,
        lat: &LatProfiles,
        cfg: &PlannerConfig,
        discs: &Discs,
        spare: Pools,
    ) -> Self {
        let p = &cfg.costs;
        let (d_lo, d_hi) = (lat.d_lo, lat.d_hi);
        // The SDV's circles reach at most this far across the path, at the steepest heading.
        let slope_sin = lat.max_slope / (1.0 + lat.max_slope * lat.max_slope).sqrt();
        let reach_e = discs.centre_reach();
        let ego_lat = reach_e * slope_sin.min(1.0) + discs.radius;
        // Fastest the SDV's circles move in a step: a padded speed bound plus the rotation sweep
        // of a feasible candidate (yaw rate vκ ≤ √(κ_max·a_lat,max)).
        let v_max = lon.v.iter().fold(0.0f64, |a, b| a.max(*b)) * 1.2 + 1.0;
        let max_turn = (cfg.limits.max_curvature * cfg.limits.max_lateral_acceleration).sqrt() * cfg.dt;
        let ego_sweep = v_max * cfg.dt + reach_e * max_turn;
        let back = reach_e + discs.radius + w.max_reach + w.max_safety.max(w.max_sweep + ego_sweep) + 4.0;
        // The last cycle's buffers, emptied (a `Workspace` hands them over).
        let mut pools = Pools { back, ..spare };
        pools.prox.clear();
        pools.prox_fs.clear();
        pools.prox_off.clear();
        pools.lead.clear();
        pools.lead_fs.clear();
        pools.lead_off.clear();
        for k in 0..lon.stride {
            pools.prox_off.push(pools.prox.len() as u32);
            pools.lead_off.push(pools.lead.len() as u32);
            for &ix in w.step_order(k) {
                let x = &w.entries[ix as usize];
                // As the obstacle family's own prefilter, with the largest SDV sweep of a step.
                let lat_prox = ego_lat + x.lat_extent + p.safety(x.class).max(ego_sweep + x.sweep) + 0.2;
                if x.fd >= d_lo - lat_prox && x.fd <= d_hi + lat_prox {
                    pools.prox.push(ix);
                    pools.prox_fs.push(x.fs);
                }
                let lat_hw = w.ego_half_width + x.half_width + p.headway_lateral_fade;
                if x.class != CostClass::Pedestrian && x.fd > d_lo - lat_hw && x.fd < d_hi + lat_hw {
                    pools.lead.push(ix);
                    pools.lead_fs.push(x.fs);
                }
            }
        }
        pools.prox_off.push(pools.prox.len() as u32);
        pools.lead_off.push(pools.lead.len() as u32);
        pools
    }
}

/// For one longitudinal profile: the path point of each step (shared by all its lateral
/// profiles) and, per step, the `s` window of each pool that can matter at the profile's `s`.
/// Filled lazily, step by step, as candidates need them: a screened-out candidate touches few.
#[derive(Debug, Default, Clone)]
pub struct Near {
    li: usize,
    filled: Vec<bool>,
    pub(super) points: Vec<PathPoint>,
    prox: Vec<(u32, u32)>,
    lead: Vec<(u32, u32)>,
}

impl Near {
    pub(super) fn prox<'p>(&self, pools: &'p Pools, i: usize) -> &'p [u32] {
        let (lo, hi) = self.prox[i];
        &pools.prox[lo as usize..hi as usize]
    }
    pub(super) fn lead<'p>(&self, pools: &'p Pools, i: usize) -> &'p [u32] {
        let (lo, hi) = self.lead[i];
        &pools.lead[lo as usize..hi as usize]
    }

    /// Room for `steps` steps, so that a later [`Near::reset`] to that many allocates nothing.
    pub(super) fn reserve(&mut self, steps: usize) {
        self.filled.reserve(steps.saturating_sub(self.filled.len()));
        self.points.reserve(steps.saturating_sub(self.points.len()));
        self.prox.reserve(steps.saturating_sub(self.prox.len()));
        self.lead.reserve(steps.saturating_sub(self.lead.len()));
    }

    /// Starts over for longitudinal profile `li`.
    pub(super) fn reset(&mut self, set: &BehaviourSet, li: usize) {
        let st = set.lon.stride;
        let zero = PathPoint { x: 0.0, y: 0.0, theta: 0.0, cos: 1.0, sin: 0.0, kappa: 0.0 };
        self.li = li;
        self.filled.clear();
        self.filled.resize(st, false);
        self.points.resize(st, zero);
        self.prox.resize(st, (0, 0));
        self.lead.resize(st, (0, 0));
    }

    #[inline]
    pub(super) fn ensure(&mut self, set: &BehaviourSet, cfg: &PlannerConfig, k: usize) {
        if self.filled[k] {
            return;
        }
        self.filled[k] = true;
        let w = &set.world;
        let pools = &set.pools;
        let st = set.lon.stride;
        let s = set.lon.s[self.li * st + k];
        self.points[k] = w.path.eval(s);
        // Cartesian speed can exceed ṡ off the path on a curve: pad it for the headway reach.
        let v = set.lon.v[self.li * st + k].max(0.0) * 1.2 + 1.0;
        let fwd = cfg.costs.required_gap(v, 0.0) + w.ego_half_length + w.max_reach;
        let window = |fs: &[f64], off: &[u32], from: f64, to: f64| {
            let (o0, o1) = (off[k] as usize, off[k + 1] as usize);
            let step = &fs[o0..o1];
            let lo = step.partition_point(|x| *x < from);
            let hi = step.partition_point(|x| *x <= to).max(lo);
            ((o0 + lo) as u32, (o0 + hi) as u32)
        };
        self.prox[k] = window(&pools.prox_fs, &pools.prox_off, s - pools.back, s + pools.back);
        self.lead[k] = window(&pools.lead_fs, &pools.lead_off, s, s + fwd);
    }
}
