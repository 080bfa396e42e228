//! The candidates' profiles as struct-of-arrays: stitched quartics in time (longitudinal) and
//! stitched quintics in arc length (lateral), and the sub-costs that depend only on the
//! longitudinal profile, computed once per profile.

use ipc_types::{NUM_TIME_BUCKETS, SubCost};
use rayon::prelude::*;

use crate::config::{LongitudinalMid, PlannerConfig};
use crate::costs::{self, Sink, bucket_of};
use crate::poly::Stitched;
use crate::world::{BehaviourWorld, Coverage};

/// Sub-costs that depend only on the longitudinal profile ([`costs::longitudinal`]),
/// precomputed once per profile.
pub(super) const LON_ONLY: [SubCost; 5] = [
    SubCost::Progress,
    SubCost::YieldPedestrian,
    SubCost::YieldCrossingVehicle,
    SubCost::YieldStopLine,
    SubCost::YieldRedSignal,
];

/// One profile's [`LON_ONLY`] rows, `[row][bucket]`.
pub(super) type LonRows = [[f64; NUM_TIME_BUCKETS]; LON_ONLY.len()];

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LonParams {
    pub mid_speed: f64,
    pub mid_time: f64,
    pub end_speed: f64,
    pub end_time: f64,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LatParams {
    pub mid_offset: f64,
    pub mid_arc: f64,
    pub end_arc: f64,
}

/// Longitudinal profiles of one behaviour as struct-of-arrays: profile `i`, state `k` at
/// `i * stride + k` (k = 0..=n).
#[derive(Debug, Clone, Default)]
pub struct LonProfiles {
    pub stride: usize,
    pub params: Vec<LonParams>,
    pub s: Vec<f64>,
    pub v: Vec<f64>,
    pub a: Vec<f64>,
    pub feasible: Vec<bool>,
    /// Where the profiles are, per step ([`Coverage::of_profiles`]): the world's obstacle
    /// coverage, and how far ahead the trajectory stage looks for leaders.
    pub band: Coverage,
    /// The [`LON_ONLY`] rows of the cost tensor, `[profile][row][bucket]`.
    pub(super) base: Vec<LonRows>,
    /// Time bucket of each step.
    pub(super) buckets: Vec<u8>,
    /// Steps the screening pass visits: every step, coarse to fine (every 16th, then every 8th,
    /// 4th, 2nd, the rest) and late to early within each level, so a violation anywhere in the
    /// horizon shows within a few steps (costs tend to pile up late: braking leaders, stop points).
    pub(super) screen_order: Vec<usize>,
}

impl LonProfiles {
    pub fn len(&self) -> usize {
        self.params.len()
    }
    pub fn is_empty(&self) -> bool {
        self.params.is_empty()
    }
}

#[derive(Debug, Clone, Default)]
pub struct LatProfiles {
    pub params: Vec<LatParams>,
    pub polys: Vec<Stitched>,
    /// Range of `d` over every profile: the band that obstacles are looked for in.
    pub d_lo: f64,
    pub d_hi: f64,
    /// Largest |d'| of any profile, which bounds the SDV's heading relative to the path.
    pub max_slope: f64,
    /// The profile that returns to the path soonest with no offset (for ordering estimates).
    pub straight: usize,
}

/// The longitudinal-only sub-costs of one step, in [`LON_ONLY`] order.
struct LonRow {
    row: [f64; LON_ONLY.len()],
}

impl Sink<f64> for LonRow {
    #[inline(always)]
    fn add(&mut self, k: SubCost, value: f64, _: &[(usize, f64)]) {
        // Only progress and the yields are ever added here, in `LON_ONLY` order.
        let r = match k {
            SubCost::Progress => 0,
            SubCost::YieldPedestrian => 1,
            SubCost::YieldCrossingVehicle => 2,
            SubCost::YieldStopLine => 3,
            SubCost::YieldRedSignal => 4,
            _ => return,
        };
        self.row[r] += value;
    }
}

/// The longitudinal profiles of world `w`, in `spare`'s buffers (a [`crate::Workspace`] hands
/// over the last cycle's; their contents are not read).
pub(super) fn longitudinal_profiles(w: &BehaviourWorld, cfg: &PlannerConfig, spare: LonProfiles) -> LonProfiles {
    let LonProfiles {
        mut params,
        mut s,
        mut v,
        mut a,
        mut feasible,
        mut band,
        mut base,
        mut buckets,
        mut screen_order,
        ..
    } = spare;
    params.clear();
    base.clear();
    let n = cfg.steps();
    let stride = n + 1;
    let st = &w.start;
    let limit = w.origin.limit_at(st.s);
    let limit = if limit.is_finite() { limit } else { 30.0 };
    let ends = &cfg.longitudinal;
    // The grids' speeds one by one rather than as lists: nothing to allocate per cycle.
    let end_speeds = (0..ends.end_speeds.len()).map(|i| ends.end_speeds.at(i, limit, st.s_dot));
    for &te in &ends.end_times {
        for ve in end_speeds.clone() {
            match &ends.mid {
                LongitudinalMid::Grid { times, speeds } => {
                    for &t1 in times {
                        if t1 >= te {
                            continue;
                        }
                        for v1 in (0..speeds.len()).map(|i| speeds.at(i, limit, st.s_dot)) {
                            params.push(LonParams { mid_speed: v1, mid_time: t1, end_speed: ve, end_time: te });
                        }
                    }
                }
                LongitudinalMid::Halfway => params.push(LonParams {
                    mid_speed: (st.s_dot + ve) / 2.0,
                    mid_time: te / 2.0,
                    end_speed: ve,
                    end_time: te,
                }),
            }
        }
    }
    for x in [&mut s, &mut v, &mut a] {
        x.clear();
        x.resize(params.len() * stride, 0.0);
    }
    feasible.clear();
    feasible.resize(params.len(), true);
    let lim = &cfg.limits;
    buckets.clear();
    buckets.extend((0..stride).map(|k| if k == 0 { 0 } else { bucket_of(k, n) as u8 }));
    // Each profile is independent: fill them in parallel, each into its own slices.
    s.par_chunks_mut(stride)
        .zip(v.par_chunks_mut(stride))
        .zip(a.par_chunks_mut(stride))
        .zip(feasible.par_iter_mut())
        .zip(params.par_iter())
        .for_each(|((((s, v), a), feasible), p)| {
            let Some(poly) =
                Stitched::longitudinal(st.s, st.s_dot, st.s_ddot, p.mid_speed, p.mid_time, p.end_speed, p.end_time)
            else {
                // Never feasible; standing still keeps it out of the obstacle coverage's way.
                s.fill(st.s);
                *feasible = false;
                return;
            };
            for k in 0..stride {
                let [x, xd, xdd, _] = poly.eval(k as f64 * cfg.dt);
                s[k] = x;
                v[k] = xd;
                a[k] = xdd;
                if k > 0 && (xd < -0.05 || xdd > lim.max_acceleration || xdd < -lim.max_deceleration) {
                    *feasible = false;
                }
            }
        });
    screen_order.clear();
    for stride in [16, 8, 4, 2, 1] {
        for i in (stride..n + 1).step_by(stride).rev() {
            if !screen_order.contains(&i) {
                screen_order.push(i);
            }
        }
    }
    band.set_profiles(&s, &v, stride);
    LonProfiles { stride, params, s, v, a, feasible, band, base, buckets, screen_order }
}

/// The [`LON_ONLY`] rows of every profile: progress and the yield stopping points (which need
/// the populated world), into `base`.
pub(super) fn longitudinal_rows(w: &BehaviourWorld, cfg: &PlannerConfig, lon: &LonProfiles, base: &mut Vec<LonRows>) {
    let (n, stride) = (cfg.steps(), lon.stride);
    base.clear();
    base.resize(lon.len(), [[0.0; NUM_TIME_BUCKETS]; LON_ONLY.len()]);
    base.par_iter_mut().zip(lon.s.par_chunks(stride)).for_each(|(base, s)| {
        let mut row = LonRow { row: [0.0; LON_ONLY.len()] };
        for k in 1..=n {
            let b = lon.buckets[k] as usize;
            row.row = [0.0; LON_ONLY.len()];
            costs::longitudinal(w, cfg.dt, k, (s[k], s[k - 1]), &mut row);
            for (r, v) in row.row.iter().enumerate() {
                base[r][b] += v * cfg.dt;
            }
        }
    });
}

/// The lateral profiles, in `spare`'s buffers.
pub(super) fn lateral_profiles(w: &BehaviourWorld, cfg: &PlannerConfig, spare: LatProfiles) -> LatProfiles {
    let g = &cfg.lateral;
    let speed = w.start.s_dot.max(g.min_speed);
    let start = [w.start.d, w.start.dp, w.start.dpp];
    let LatProfiles { mut params, mut polys, .. } = spare;
    params.clear();
    polys.clear();
    for &t1 in &g.mid_times {
        for &t2 in &g.end_times {
            for &d1 in &g.mid_offsets {
                let (u1, u2) = (speed * t1, speed * (t1 + t2));
                if let Some(p) = Stitched::lateral(start, d1, u1, u2) {
                    params.push(LatParams { mid_offset: d1, mid_arc: u1, end_arc: u2 });
                    polys.push(p);
                }
            }
        }
    }
    let (mut d_lo, mut d_hi, mut max_slope) = (start[0], start[0], start[1].abs());
    for (p, q) in polys.iter().zip(&params) {
        for k in 0..=64 {
            let [d, dp, ..] = p.eval(q.end_arc * k as f64 / 64.0);
            d_lo = d_lo.min(d);
            d_hi = d_hi.max(d);
            max_slope = max_slope.max(dp.abs());
        }
    }
    let straight = (0..params.len())
        .min_by(|&a, &b| {
            let key = |i: usize| (params[i].mid_offset.abs(), params[i].mid_arc);
            key(a).partial_cmp(&key(b)).unwrap_or(std::cmp::Ordering::Equal)
        })
        .unwrap_or(0);
    LatProfiles { params, polys, d_lo, d_hi, max_slope, straight }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lon_row_slots_follow_lon_only() {
        for (r, k) in LON_ONLY.iter().enumerate() {
            let mut row = LonRow { row: [0.0; LON_ONLY.len()] };
            row.add(*k, 1.0, &[]);
            assert_eq!(row.row[r], 1.0, "{k:?}");
            assert_eq!(row.row.iter().sum::<f64>(), 1.0);
        }
        let mut row = LonRow { row: [0.0; LON_ONLY.len()] };
        row.add(SubCost::Headway, 1.0, &[]);
        assert_eq!(row.row, [0.0; LON_ONLY.len()], "stepped sub-costs are not longitudinal-only");
    }
}
