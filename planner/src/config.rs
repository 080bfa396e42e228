//! Planner configuration: sampling grids, vehicle limits and sub-cost parameters.
//! Everything is data; nothing here is a compile-time constant of the algorithm.

use ipc_types::{ObstacleClass, SubCost};
use serde::{Deserialize, Serialize};

use crate::real::Real;

/// Speeds of a grid, absolute, as fractions of the ego lane's speed limit at the SDV, or both
/// such fractions and offsets from the SDV's current speed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum SpeedGrid {
    Absolute(Vec<f64>),
    FractionOfLimit(Vec<f64>),
    /// `fractions × limit`, then `max(0, v0 + offset)` for each offset: in traffic far below the
    /// limit (NGSIM's US-101: 5–22 m/s under a 29 m/s limit) a grid of fractions alone has no
    /// candidate that holds the current speed, the one most humans drive.
    LimitAndCurrent {
        fractions: Vec<f64>,
        offsets: Vec<f64>,
    },
}

impl SpeedGrid {
    /// The grid's speeds for a lane limit `limit` and the SDV's current speed `current`.
    pub fn resolve(&self, limit: f64, current: f64) -> Vec<f64> {
        (0..self.len()).map(|i| self.at(i, limit, current)).collect()
    }

    /// How many speeds the grid has.
    pub fn len(&self) -> usize {
        match self {
            SpeedGrid::Absolute(v) | SpeedGrid::FractionOfLimit(v) => v.len(),
            SpeedGrid::LimitAndCurrent { fractions, offsets } => fractions.len() + offsets.len(),
        }
    }

    /// Whether the grid has no speed.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Speed `i` of [`Self::resolve`] (0 past the end), without building the list: the
    /// planning cycle reads the grid this way.
    pub fn at(&self, i: usize, limit: f64, current: f64) -> f64 {
        match self {
            SpeedGrid::Absolute(v) => v.get(i).copied().unwrap_or(0.0),
            SpeedGrid::FractionOfLimit(f) => f.get(i).map_or(0.0, |x| x * limit),
            SpeedGrid::LimitAndCurrent { fractions, offsets } => match fractions.get(i) {
                Some(x) => x * limit,
                None => offsets.get(i - fractions.len()).map_or(0.0, |o| (current + o).max(0.0)),
            },
        }
    }
}

/// Mid-conditions `[ṡ(t1), t1]` of the stitched longitudinal quartics.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum LongitudinalMid {
    /// The exhaustive grid `speeds × times`; pairs with `t1 ≥ T` are skipped.
    Grid { speeds: SpeedGrid, times: Vec<f64> },
    /// One mid-condition per end-condition: `t1 = T/2`, `ṡ(t1) = (ṡ(0) + ṡ(T))/2`, which makes
    /// the stitched profile close to a single quartic (as the peer planners sample).
    Halfway,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LongitudinalGrid {
    pub mid: LongitudinalMid,
    pub end_speeds: SpeedGrid,
    pub end_times: Vec<f64>,
}

/// Mid-conditions `[d(s1), s1]` of the stitched lateral quintics, and where they return to the path.
///
/// Arc lengths are given as times at the SDV's current speed (at least `min_speed`), so a lane
/// change takes as long at 30 m/s as at 10 m/s.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LateralGrid {
    /// `d(s1)`, metres from the behaviour's driving path (positive left).
    pub mid_offsets: Vec<f64>,
    /// `s1 − s0 = max(v0, min_speed) · time`.
    pub mid_times: Vec<f64>,
    /// `s_end − s1 = max(v0, min_speed) · time`.
    pub end_times: Vec<f64>,
    pub min_speed: f64,
}

/// Hard limits: a candidate that breaks any of them is infeasible.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VehicleLimits {
    pub max_acceleration: f64,
    pub max_deceleration: f64,
    pub max_curvature: f64,
    pub max_curvature_rate: f64,
    pub max_lateral_acceleration: f64,
}

/// An obstacle's class as the sub-costs split it: overlap and safety distance have one slot
/// each per class, because the acceptable clearance differs (and so should the learned weights).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum CostClass {
    /// Vehicles, and obstacles of unknown class (the cautious reading).
    #[default]
    Vehicle,
    Pedestrian,
    Cyclist,
}

impl CostClass {
    pub const ALL: [CostClass; 3] = [CostClass::Vehicle, CostClass::Pedestrian, CostClass::Cyclist];

    pub fn of(c: ObstacleClass) -> Self {
        match c {
            ObstacleClass::Vehicle | ObstacleClass::Unknown => CostClass::Vehicle,
            ObstacleClass::Pedestrian => CostClass::Pedestrian,
            ObstacleClass::Cyclist => CostClass::Cyclist,
        }
    }

    /// Position in per-class arrays ([`CostParams::safety_distance`]).
    #[inline(always)]
    pub fn index(self) -> usize {
        self as usize
    }

    /// The overlap sub-cost of this class.
    #[inline(always)]
    pub fn overlap(self) -> SubCost {
        [SubCost::OverlapVehicle, SubCost::OverlapPedestrian, SubCost::OverlapCyclist][self.index()]
    }

    /// The safety-distance sub-cost of this class.
    #[inline(always)]
    pub fn distance(self) -> SubCost {
        [SubCost::DistanceVehicle, SubCost::DistancePedestrian, SubCost::DistanceCyclist][self.index()]
    }
}

/// Parameters of the sub-costs (the weights are separate: see [`crate::Weights`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CostParams {
    /// Circles covering the SDV footprint along its length, at least: a long SDV gets more, so
    /// that they bulge past its sides by at most [`crate::costs::obstacle::MAX_BULGE`] (0.2 m).
    pub ego_circles: usize,
    /// Safety distance by class, in [`CostClass`] order (vehicle/unknown, pedestrian,
    /// cyclist), m.
    pub safety_distance: [f64; 3],
    /// Comfortable braking of the SDV for headway, m/s².
    pub headway_ego_brake: f64,
    /// Hard braking assumed for the leader, m/s².
    pub headway_leader_brake: f64,
    pub headway_reaction_time: f64,
    pub headway_min_gap: f64,
    /// Lateral offset beyond full overlap over which the headway weight fades to 0, m.
    pub headway_lateral_fade: f64,
    /// Extra clearance kept from the corridor boundary, m.
    pub lane_boundary_margin: f64,
    /// Distance kept before a stopping point, m.
    pub stop_margin: f64,
    /// Seconds before a predicted crosswalk or conflict-zone entry that yielding starts.
    pub yield_lead_time: f64,
    /// Heading difference above which a vehicle counts as crossing, rad.
    pub crossing_heading: f64,
    /// Distance to the end of a lane below which staying in it costs, m.
    pub lane_end_threshold: f64,
    /// Comfortable deceleration for upcoming speed limits, m/s².
    pub cost_to_go_deceleration: f64,
    pub comfort_jerk: f64,
    pub comfort_acceleration: f64,
    pub comfort_deceleration: f64,
    pub comfort_lateral_acceleration: f64,
    pub comfort_lateral_jerk: f64,
}

impl CostParams {
    /// The safety distance kept to obstacles of class `c`, m.
    #[inline(always)]
    pub fn safety(&self, c: CostClass) -> f64 {
        self.safety_distance[c.index()]
    }

    /// The gap (m) the SDV at speed `v` needs behind a leader at `v_leader`: enough to stop
    /// with its own comfortable brake after the reaction time if the leader brakes hard
    /// (paper III-C). Generic so that the trajectory stage differentiates the same formula.
    #[inline(always)]
    pub fn required_gap<T: Real>(&self, v: T, v_leader: f64) -> T {
        v * v / (2.0 * self.headway_ego_brake) - v_leader * v_leader / (2.0 * self.headway_leader_brake)
            + v * self.headway_reaction_time
            + self.headway_min_gap
    }
}

/// What happens to a candidate that breaks a hard limit.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum PruneMode {
    /// Stop costing it at the first violation (the normal planning path).
    Skip,
    /// Cost it fully anyway and only mark it infeasible (for benchmarks that cost every candidate,
    /// and for learning, where infeasible candidates are still contrastive examples).
    CostAll,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlannerConfig {
    /// Planning horizon, s (at most 10 s: the plan's capacity).
    pub horizon: f64,
    /// Step between evaluated states, s (0.1 s: predictions come at that step).
    pub dt: f64,
    pub longitudinal: LongitudinalGrid,
    pub lateral: LateralGrid,
    pub limits: VehicleLimits,
    pub costs: CostParams,
    pub prune: PruneMode,
    /// Skip a candidate as soon as a lower bound on its cost exceeds the best found so far.
    /// Never changes the argmin (ties are kept), only the time.
    pub branch_and_bound: bool,
    /// Knot spacing of the reference paths, m.
    pub path_spacing: f64,
    /// Heading smoothing of the reference paths, ± m.
    pub path_smoothing: f64,
}

impl Default for PlannerConfig {
    fn default() -> Self {
        PlannerConfig {
            horizon: 10.0,
            dt: 0.1,
            longitudinal: LongitudinalGrid {
                mid: LongitudinalMid::Grid {
                    speeds: SpeedGrid::FractionOfLimit(vec![0.0, 0.4, 0.7, 0.9, 1.02]),
                    times: vec![3.0, 6.0],
                },
                end_speeds: SpeedGrid::FractionOfLimit(vec![0.0, 0.25, 0.5, 0.7, 0.85, 0.95, 1.02]),
                end_times: vec![7.0, 10.0],
            },
            lateral: LateralGrid {
                mid_offsets: vec![-0.8, -0.4, 0.0, 0.4, 0.8],
                mid_times: vec![3.0, 5.0],
                end_times: vec![3.5],
                min_speed: 4.0,
            },
            limits: VehicleLimits {
                max_acceleration: 4.0,
                max_deceleration: 8.0,
                max_curvature: 0.25,
                max_curvature_rate: 0.5,
                max_lateral_acceleration: 6.0,
            },
            costs: CostParams {
                ego_circles: 4,
                safety_distance: [1.0, 1.5, 0.8],
                headway_ego_brake: 3.0,
                headway_leader_brake: 6.0,
                headway_reaction_time: 0.5,
                headway_min_gap: 3.0,
                headway_lateral_fade: 0.5,
                lane_boundary_margin: 0.0,
                stop_margin: 1.0,
                yield_lead_time: 1.0,
                crossing_heading: 0.6,
                lane_end_threshold: 60.0,
                cost_to_go_deceleration: 2.0,
                comfort_jerk: 2.5,
                comfort_acceleration: 2.0,
                comfort_deceleration: 3.0,
                comfort_lateral_acceleration: 2.5,
                comfort_lateral_jerk: 2.5,
            },
            prune: PruneMode::Skip,
            branch_and_bound: true,
            path_spacing: 0.5,
            path_smoothing: 6.0,
        }
    }
}

/// A configuration the planner cannot run with.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ConfigError {
    #[error("horizon {0} s must be in (0, 10]")]
    Horizon(f64),
    #[error("dt {0} s must be 0.1 (the prediction step)")]
    Dt(f64),
    #[error("grid `{0}` is empty")]
    EmptyGrid(&'static str),
    #[error("grid `{0}` holds a non-finite or negative value")]
    BadGridValue(&'static str),
    #[error("ego_circles must be between 1 and 8")]
    Circles,
    #[error("parameter `{0}` must be positive and finite")]
    Parameter(&'static str),
}

impl PlannerConfig {
    pub fn validate(&self) -> Result<(), ConfigError> {
        if !(self.horizon > 0.0 && self.horizon <= 10.0 + 1e-9) {
            return Err(ConfigError::Horizon(self.horizon));
        }
        if (self.dt - 0.1).abs() > 1e-12 {
            return Err(ConfigError::Dt(self.dt));
        }
        let check = |name: &'static str, v: &[f64], allow_neg: bool| {
            if v.is_empty() {
                return Err(ConfigError::EmptyGrid(name));
            }
            if v.iter().any(|x| !x.is_finite() || (!allow_neg && *x < 0.0)) {
                return Err(ConfigError::BadGridValue(name));
            }
            Ok(())
        };
        // Offsets from the current speed may be negative; fractions and absolute speeds not.
        let speeds = |g: &SpeedGrid| match g {
            SpeedGrid::Absolute(v) | SpeedGrid::FractionOfLimit(v) => v.clone(),
            SpeedGrid::LimitAndCurrent { fractions, offsets } => {
                let mut v = fractions.clone();
                v.extend(offsets.iter().map(|o| o.abs()));
                v
            }
        };
        if let LongitudinalMid::Grid { speeds: s, times } = &self.longitudinal.mid {
            check("longitudinal.mid.speeds", &speeds(s), false)?;
            check("longitudinal.mid.times", times, false)?;
        }
        check("longitudinal.end_speeds", &speeds(&self.longitudinal.end_speeds), false)?;
        check("longitudinal.end_times", &self.longitudinal.end_times, false)?;
        check("lateral.mid_offsets", &self.lateral.mid_offsets, true)?;
        check("lateral.mid_times", &self.lateral.mid_times, false)?;
        check("lateral.end_times", &self.lateral.end_times, false)?;
        if !(1..=8).contains(&self.costs.ego_circles) {
            return Err(ConfigError::Circles);
        }
        for (name, v) in [
            ("path_spacing", self.path_spacing),
            ("lateral.min_speed", self.lateral.min_speed),
            ("headway_ego_brake", self.costs.headway_ego_brake),
            ("headway_leader_brake", self.costs.headway_leader_brake),
            ("cost_to_go_deceleration", self.costs.cost_to_go_deceleration),
        ] {
            if !(v > 0.0 && v.is_finite()) {
                return Err(ConfigError::Parameter(name));
            }
        }
        Ok(())
    }

    /// Number of evaluated future steps (the state at t = 0 is given).
    pub fn steps(&self) -> usize {
        (self.horizon / self.dt).round() as usize
    }
}

#[cfg(test)]
mod tests {
    use super::SpeedGrid;

    #[test]
    fn speed_grids_read_one_by_one_give_the_listed_speeds() {
        let g = SpeedGrid::LimitAndCurrent { fractions: vec![0.5, 1.0], offsets: vec![-2.0, 3.0] };
        let (limit, current) = (20.0, 1.0);
        assert_eq!(g.len(), 4);
        // Fractions of the limit first, then the current speed's offsets, never below 0.
        assert_eq!(g.resolve(limit, current), vec![10.0, 20.0, 0.0, 4.0]);
        assert_eq!(SpeedGrid::FractionOfLimit(vec![0.25]).resolve(limit, current), vec![5.0]);
        assert_eq!(SpeedGrid::Absolute(vec![7.0, 9.0]).resolve(limit, current), vec![7.0, 9.0]);
        assert_eq!(g.at(4, limit, current), 0.0, "past the end");
    }
}
