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
    ($( $variant:ident = $idx:literal, $name:literal, $family:ident, $unit:literal, $section:literal, $doc:literal; )*) => {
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
        }
    };
}

sub_costs! {
    OverlapVehicle = 0, "overlap_vehicle", Obstacle, "1 (indicator) x probability", "III-A Obstacle",
        "SDV circles intersect a vehicle or unknown obstacle's footprint at a step or between two steps.";
    OverlapPedestrian = 1, "overlap_pedestrian", Obstacle, "1 (indicator) x probability", "III-A Obstacle",
        "SDV circles intersect a pedestrian's footprint at a step or between two steps.";
    OverlapCyclist = 2, "overlap_cyclist", Obstacle, "1 (indicator) x probability", "III-A Obstacle",
        "SDV circles intersect a cyclist's footprint at a step or between two steps.";
    DistanceVehicle = 3, "distance_vehicle", Obstacle, "m^2 m/s x probability", "III-A Obstacle",
        "Squared violation of the safety distance to a vehicle, scaled by SDV speed.";
    DistancePedestrian = 4, "distance_pedestrian", Obstacle, "m^2 m/s x probability", "III-A Obstacle",
        "Squared violation of the safety distance to a pedestrian, scaled by SDV speed.";
    DistanceCyclist = 5, "distance_cyclist", Obstacle, "m^2 m/s x probability", "III-A Obstacle",
        "Squared violation of the safety distance to a cyclist, scaled by SDV speed.";
    DrivingPath = 6, "driving_path", Path, "m^2", "III-B Driving path",
        "Squared lateral distance between the SDV and the behaviour's driving path.";
    LaneBoundaryLeft = 7, "lane_boundary_left", Path, "m^2", "III-B Lane boundary",
        "Squared distance by which the SDV footprint crosses the left corridor boundary (plus margin).";
    LaneBoundaryRight = 8, "lane_boundary_right", Path, "m^2", "III-B Lane boundary",
        "Squared distance by which the SDV footprint crosses the right corridor boundary (plus margin).";
    Headway = 9, "headway", Headway, "m^2 x probability", "III-C Headway",
        "Squared violation of the gap needed to stop comfortably if the leader brakes hard, weighted by lateral overlap with the leader.";
    YieldPedestrian = 10, "yield_pedestrian", Yield, "m^2 x probability", "III-D Yield",
        "Squared longitudinal violation of the stopping point before a crosswalk while a pedestrian is on it.";
    YieldCrossingVehicle = 11, "yield_crossing_vehicle", Yield, "m^2 x probability", "III-D Yield",
        "Squared longitudinal violation of the stopping point before a crossing vehicle's conflict zone while it occupies it.";
    YieldStopLine = 12, "yield_stop_line", Yield, "m^2", "III-D Yield",
        "Squared longitudinal violation of a stop-sign line that the SDV has not yet stopped at.";
    YieldRedSignal = 13, "yield_red_signal", Yield, "m^2", "III-D Yield",
        "Squared longitudinal violation of a stop line whose signal is red (or amber and stoppable).";
    RouteLaneChanges = 14, "route_lane_changes", Route, "lane changes", "III-E Route",
        "Number of lane changes still needed to reach the route from the lane the SDV occupies.";
    RouteLaneEnd = 15, "route_lane_end", Route, "m^2", "III-E Route",
        "Squared violation of the distance-to-lane-end threshold in the lane the SDV occupies.";
    CostToGo = 16, "cost_to_go", Speed, "(m/s^2)^2", "III-F Cost-to-go",
        "Squared violation of a comfortable deceleration by the deceleration needed for upcoming speed limits.";
    SpeedLimit = 17, "speed_limit", Speed, "(m/s)^2", "III-G Speed limit",
        "Squared excess of speed over the limit of the lane the SDV occupies.";
    Progress = 18, "progress", Speed, "m (negative: a reward)", "III-H Progress",
        "Distance travelled along the driving path, negated so that lower cost is more progress.";
    Jerk = 19, "jerk", Dynamics, "(m/s^3)^2", "III-I Dynamics",
        "Squared longitudinal jerk.";
    JerkViolation = 20, "jerk_violation", Dynamics, "(m/s^3)^2", "III-I Dynamics",
        "Squared violation of the comfortable longitudinal jerk limit.";
    Acceleration = 21, "acceleration", Dynamics, "(m/s^2)^2", "III-I Dynamics",
        "Squared longitudinal acceleration.";
    AccelerationViolation = 22, "acceleration_violation", Dynamics, "(m/s^2)^2", "III-I Dynamics",
        "Squared violation of the comfortable acceleration/deceleration limits.";
    LateralAcceleration = 23, "lateral_acceleration", Dynamics, "(m/s^2)^2", "III-I Dynamics",
        "Squared lateral acceleration v^2 kappa.";
    LateralAccelerationViolation = 24, "lateral_acceleration_violation", Dynamics, "(m/s^2)^2", "III-I Dynamics",
        "Squared violation of the comfortable lateral acceleration limit.";
    LateralJerk = 25, "lateral_jerk", Dynamics, "(m/s^3)^2", "III-I Dynamics",
        "Squared lateral jerk d(v^2 kappa)/dt.";
    LateralJerkViolation = 26, "lateral_jerk_violation", Dynamics, "(m/s^3)^2", "III-I Dynamics",
        "Squared violation of the comfortable lateral jerk limit.";
    Curvature = 27, "curvature", Dynamics, "(1/m)^2", "III-I Dynamics",
        "Squared path curvature kappa.";
    Twist = 28, "twist", Dynamics, "(1/(m s))^2", "III-I Dynamics",
        "Squared curvature rate kappa-dot.";
    Wrench = 29, "wrench", Dynamics, "(1/(m s^2))^2", "III-I Dynamics",
        "Squared curvature acceleration kappa-double-dot.";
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
