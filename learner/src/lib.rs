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

/// The planner configuration learning and evaluation use: the default one over the learning
/// horizon ([`data::HORIZON_S`]), so that no term compares a shorter human with a longer
/// candidate.
pub fn planner_config() -> planner::PlannerConfig {
    planner::PlannerConfig { horizon: data::HORIZON_S, ..planner::PlannerConfig::default() }
}
