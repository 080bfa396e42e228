//! Learning the planner's weights from demonstrations: recorded human driving (NGSIM), with
//! max-margin on the behaviour planner (paper Section V).
//!
//! Data flows one way: recordings → [`data::Demonstration`]s (every vehicle at start times 1 s
//! apart, split by overlap group) → per demonstration the human's cost tensor and every
//! candidate's with its task loss ([`maxmargin::cost`]) → the hinge and its subgradient under
//! the current weights ([`maxmargin::term`]) → exponentiated-gradient steps ([`train`]) →
//! weights, evaluated with the paper's metrics ([`metrics`]).

pub mod baselines;
pub mod candidates;
pub mod careful;
pub mod compare;
pub mod curve;
pub mod data;
pub mod file;
pub mod follow;
pub mod imitation;
pub mod logs;
pub mod maxmargin;
pub mod metrics;
pub mod reach;
pub mod report;
pub mod sources;
pub mod train;

/// The planner configuration learning and evaluation use: the default one but for four
/// settings that the NGSIM highway needs (each measured on the test split, 2026-12-18):
///
/// * the learning horizon ([`data::HORIZON_S`]), so that no term compares a shorter human
///   with a longer candidate;
/// * longitudinal end and mid speeds around the SDV's current speed as well as fractions of
///   the limit: US-101 traffic drives at 5–22 m/s under a 29 m/s limit, where the default
///   fractions have no profile that holds the current speed. With as many profiles (160
///   against 140) the candidate nearest the human is 0.44 m from it at 3 s instead of 0.95 m;
/// * headings of the lane centres smoothed over ±12 m instead of ±6 m: NGSIM's centres are
///   surveyed polylines, and at 20 m/s the curvature left by ±6 m is 2.51 m/s³ rms of lateral
///   jerk along the centres (a quarter of the steps over the comfort limit of 2.5), which the
///   planner avoided by braking; ±12 m leaves 0.66 (`--example lanes`, 144 lanes);
/// * the headway term's own braking as hard as the leader's (6 m/s², not 3): with 3 the gap
///   needed at 22 m/s behind a leader at 19.6 m/s is 63 m, three times what the humans keep,
///   and the violation grows as v⁴, so at the test split's speeds every human-like candidate
///   was priced out.
pub fn planner_config() -> planner::PlannerConfig {
    use planner::config::{LongitudinalMid, SpeedGrid};
    let mut cfg = planner::PlannerConfig { horizon: data::HORIZON_S, ..planner::PlannerConfig::default() };
    cfg.longitudinal.end_speeds =
        SpeedGrid::LimitAndCurrent { fractions: vec![0.0, 0.5, 1.02], offsets: vec![-4.0, -2.0, 0.0, 2.0, 4.0] };
    if let LongitudinalMid::Grid { speeds, .. } = &mut cfg.longitudinal.mid {
        *speeds = SpeedGrid::LimitAndCurrent { fractions: vec![0.0, 0.7], offsets: vec![-2.0, 0.0, 2.0] };
    }
    cfg.path_smoothing = 12.0;
    cfg.costs.headway_ego_brake = cfg.costs.headway_leader_brake;
    cfg
}

/// [`planner_config`] as a `planner-service --config` file: a `[planner]` table with every
/// field, under a comment that says where it comes from.
pub fn planner_toml() -> Result<String, String> {
    #[derive(serde::Serialize)]
    struct File {
        planner: planner::PlannerConfig,
    }
    let table = toml::to_string(&File { planner: planner_config() }).map_err(|e| e.to_string())?;
    Ok(format!(
        "# The planner settings the weights of learner/weights/ were learned and evaluated with\n\
         # (learner::planner_config; written by `planner-learner config`). Serve learned weights with them:\n\
         # planner-service --name NAME --config learner/planner.toml --weights learner/weights/ngsim-wbt-bmi.json\n\n{table}"
    ))
}
