//! The 30 sub-costs: the single list that weight files, docs, plots and logs are keyed by.

use serde::{Deserialize, Serialize};

/// Number of sub-costs `k` in `c(τ, b, W)`.
pub const NUM_SUB_COSTS: usize = 30;
/// Number of time buckets `t` that each sub-cost is kept in over the horizon.
pub const NUM_TIME_BUCKETS: usize = 21;
/// Number of behaviours `b` (keep lane, change left, change right).
pub const NUM_BEHAVIOURS: usize = 3;

/// Families group sub-costs that share inputs; each family has one source file in `planner/src/costs/`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum CostFamily {
    Obstacle,
    Path,
    Headway,
    Yield,
    Route,
    Speed,
    Dynamics,
}

macro_rules! sub_costs {
    ($( $variant:ident = $idx:literal, $name:literal, $family:ident, $unit:literal, $section:literal, $doc:literal, $formula:literal; )*) => {
        /// One named entry of the cost vector. The discriminant is the index into every
        /// sub-cost vector, weight vector and cost tensor.
        #[repr(u8)]
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
        pub enum SubCost {
            $( #[doc = $doc] $variant = $idx, )*
        }

        impl SubCost {
            /// All sub-costs in index order.
            pub const ALL: [SubCost; NUM_SUB_COSTS] = [$( SubCost::$variant, )*];

            /// Stable snake_case name used in weight files, logs and plots.
            pub const fn name(self) -> &'static str {
                match self { $( SubCost::$variant => $name, )* }
            }
            pub const fn family(self) -> CostFamily {
                match self { $( SubCost::$variant => CostFamily::$family, )* }
            }
            /// Unit of one per-step value before the `dt` time integral.
            pub const fn unit(self) -> &'static str {
                match self { $( SubCost::$variant => $unit, )* }
            }
            /// Subsection of Sadat et al. (IROS 2019) the term comes from.
            pub const fn paper_section(self) -> &'static str {
                match self { $( SubCost::$variant => $section, )* }
            }
            pub const fn description(self) -> &'static str {
                match self { $( SubCost::$variant => $doc, )* }
            }
            /// The per-step value, before `× dt` (symbols: see the planner README).
            pub const fn formula(self) -> &'static str {
                match self { $( SubCost::$variant => $formula, )* }
            }
        }
    };
}

sub_costs! {
    OverlapVehicle = 0, "overlap_vehicle", Obstacle, "1 (indicator) x probability", "III-A Obstacle",
        "SDV rectangle intersects a vehicle or unknown obstacle's footprint at a step or between two steps.", "Σ_modes p·1[SDV box ∩ box ≠ ∅ at t or in (t−Δt, t)]";
    OverlapPedestrian = 1, "overlap_pedestrian", Obstacle, "1 (indicator) x probability", "III-A Obstacle",
        "SDV rectangle intersects a pedestrian's footprint at a step or between two steps.", "Σ_modes p·1[SDV box ∩ box ≠ ∅ at t or in (t−Δt, t)]";
    OverlapCyclist = 2, "overlap_cyclist", Obstacle, "1 (indicator) x probability", "III-A Obstacle",
        "SDV rectangle intersects a cyclist's footprint at a step or between two steps.", "Σ_modes p·1[SDV box ∩ box ≠ ∅ at t or in (t−Δt, t)]";
    DistanceVehicle = 3, "distance_vehicle", Obstacle, "m^2 m/s x probability", "III-A Obstacle",
        "Squared violation of the safety distance to a vehicle, scaled by SDV speed.", "Σ_modes p·v·max(0, d_safe − clearance)²";
    DistancePedestrian = 4, "distance_pedestrian", Obstacle, "m^2 m/s x probability", "III-A Obstacle",
        "Squared violation of the safety distance to a pedestrian, scaled by SDV speed.", "Σ_modes p·v·max(0, d_safe − clearance)²";
    DistanceCyclist = 5, "distance_cyclist", Obstacle, "m^2 m/s x probability", "III-A Obstacle",
        "Squared violation of the safety distance to a cyclist, scaled by SDV speed.", "Σ_modes p·v·max(0, d_safe − clearance)²";
    DrivingPath = 6, "driving_path", Path, "m^2", "III-B Driving path",
        "Squared lateral distance between the SDV and the behaviour's driving path.", "d²";
    LaneBoundaryLeft = 7, "lane_boundary_left", Path, "m^2", "III-B Lane boundary",
        "Squared distance by which the SDV footprint crosses the left corridor boundary (plus margin).", "max(0, d + h_lat − (b_left − m))²";
    LaneBoundaryRight = 8, "lane_boundary_right", Path, "m^2", "III-B Lane boundary",
        "Squared distance by which the SDV footprint crosses the right corridor boundary (plus margin).", "max(0, (b_right + m) − (d − h_lat))²";
    Headway = 9, "headway", Headway, "m^2 x probability", "III-C Headway",
        "Squared violation of the gap needed to stop comfortably if the leader brakes hard, weighted by lateral overlap with the leader.", "Σ_leaders ω(sep)·p·max(0, v²/2b_e − v_l²/2b_l + v·t_r + g_min − gap)²";
    YieldPedestrian = 10, "yield_pedestrian", Yield, "m^2 x probability", "III-D Yield",
        "Squared longitudinal violation of the stopping point before a crosswalk while a pedestrian is on it.", "Σ_active p·max(0, s_front − s_stop)²";
    YieldCrossingVehicle = 11, "yield_crossing_vehicle", Yield, "m^2 x probability", "III-D Yield",
        "Squared longitudinal violation of the stopping point before a crossing vehicle's conflict zone while it occupies it.", "Σ_active p·max(0, s_front − s_stop)²";
    YieldStopLine = 12, "yield_stop_line", Yield, "m^2", "III-D Yield",
        "Squared longitudinal violation of a stop-sign line that the SDV has not yet stopped at.", "Σ_active max(0, s_front − s_stop)²";
    YieldRedSignal = 13, "yield_red_signal", Yield, "m^2", "III-D Yield",
        "Squared longitudinal violation of a stop line whose signal is red (or amber and stoppable).", "Σ_active max(0, s_front − s_stop)²";
    RouteLaneChanges = 14, "route_lane_changes", Route, "lane changes", "III-E Route",
        "Number of lane changes still needed to reach the route from the lane the SDV occupies.", "|n_route(lane(d))|";
    RouteLaneEnd = 15, "route_lane_end", Route, "m^2", "III-E Route",
        "Squared violation of the distance-to-lane-end threshold in the lane the SDV occupies.", "max(0, D_end − (s_end − s_front))²";
    CostToGo = 16, "cost_to_go", Speed, "(m/s^2)^2", "III-F Cost-to-go",
        "Squared violation of a comfortable deceleration by the deceleration needed for upcoming speed limits.", "max(0, max_zones (v² − v_z²)/2(s_z − s_front) − a_ctg)²";
    SpeedLimit = 17, "speed_limit", Speed, "(m/s)^2", "III-G Speed limit",
        "Squared excess of speed over the limit of the lane the SDV occupies, or below zero (the SDV does not reverse).", "max(0, v − v_lim(lane(d), s))² + 10⁴·max(0, −v)²";
    Progress = 18, "progress", Speed, "m (negative: a reward)", "III-H Progress",
        "Distance travelled along the driving path, negated so that lower cost is more progress.", "−(s_t − s_{t−1})/Δt";
    Jerk = 19, "jerk", Dynamics, "(m/s^3)^2", "III-I Dynamics",
        "Squared longitudinal jerk.", "j², j = (a_t − a_{t−1})/Δt";
    JerkViolation = 20, "jerk_violation", Dynamics, "(m/s^3)^2", "III-I Dynamics",
        "Squared violation of the comfortable longitudinal jerk limit.", "max(0, |j| − j_c)²";
    Acceleration = 21, "acceleration", Dynamics, "(m/s^2)^2", "III-I Dynamics",
        "Squared longitudinal acceleration.", "a²";
    AccelerationViolation = 22, "acceleration_violation", Dynamics, "(m/s^2)^2", "III-I Dynamics",
        "Squared violation of the comfortable acceleration/deceleration limits.", "max(0, a − a_c)² if a ≥ 0, else max(0, −a − b_c)²";
    LateralAcceleration = 23, "lateral_acceleration", Dynamics, "(m/s^2)^2", "III-I Dynamics",
        "Squared lateral acceleration v^2 kappa.", "(v²κ)²";
    LateralAccelerationViolation = 24, "lateral_acceleration_violation", Dynamics, "(m/s^2)^2", "III-I Dynamics",
        "Squared violation of the comfortable lateral acceleration limit.", "max(0, |v²κ| − a_lat,c)²";
    LateralJerk = 25, "lateral_jerk", Dynamics, "(m/s^3)^2", "III-I Dynamics",
        "Squared lateral jerk d(v^2 kappa)/dt.", "j_lat², j_lat = ((v²κ)_t − (v²κ)_{t−1})/Δt";
    LateralJerkViolation = 26, "lateral_jerk_violation", Dynamics, "(m/s^3)^2", "III-I Dynamics",
        "Squared violation of the comfortable lateral jerk limit.", "max(0, |j_lat| − j_lat,c)²";
    Curvature = 27, "curvature", Dynamics, "(1/m)^2", "III-I Dynamics",
        "Squared path curvature kappa.", "κ²";
    Twist = 28, "twist", Dynamics, "(1/(m s))^2", "III-I Dynamics",
        "Squared curvature rate kappa-dot.", "κ̇², κ̇ = (κ_t − κ_{t−1})/Δt";
    Wrench = 29, "wrench", Dynamics, "(1/(m s^2))^2", "III-I Dynamics",
        "Squared curvature acceleration kappa-double-dot.", "κ̈², κ̈ = (κ̇_t − κ̇_{t−1})/Δt";
}

impl SubCost {
    pub const fn index(self) -> usize {
        self as usize
    }

    pub fn from_index(i: usize) -> Option<SubCost> {
        SubCost::ALL.get(i).copied()
    }

    pub fn from_name(name: &str) -> Option<SubCost> {
        SubCost::ALL.into_iter().find(|k| k.name() == name)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn indices_are_dense_and_names_unique() {
        for (i, k) in SubCost::ALL.iter().enumerate() {
            assert_eq!(k.index(), i);
            assert_eq!(SubCost::from_name(k.name()), Some(*k));
        }
        let mut names: Vec<_> = SubCost::ALL.iter().map(|k| k.name()).collect();
        names.sort_unstable();
        names.dedup();
        assert_eq!(names.len(), NUM_SUB_COSTS);
    }
}
