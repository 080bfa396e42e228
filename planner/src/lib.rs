//! The jointly learnable behaviour and trajectory planner of Sadat, Ren et al. (IROS 2019):
//! the algorithm only — no IPC, no files.
//!
//! ```text
//! Snapshot ─▶ Planner::prepare ─▶ Prepared (paths, worlds, profiles) ─▶ argmin(&Weights) ─▶ BehaviourPlan (τ*)
//!                                                    └──────────────▶ all_costs() (for learning)
//! BehaviourPlan ─▶ trajectory::refine (fit, L-BFGS on the same f, checks) ─▶ TrajectoryPlan
//! Planner::plan_joint = both ─▶ JointPlan ─▶ to_wire ─▶ ipc_types::Plan
//! ```

pub mod behaviour;
pub mod config;
pub mod costs;
pub mod docs;
pub mod frenet;
pub mod joint;
pub mod path;
pub mod poly;
pub mod real;
pub mod state;
pub mod trajectory;
pub mod weights;
pub mod weights_file;
pub mod workspace;
pub mod world;

pub use behaviour::{
    BehaviourPlan, CandidateCosts, CandidateId, CostStatesError, ObstacleScope, PlanError, Planner, Prepared,
};
pub use config::{PlannerConfig, PruneMode};
pub use joint::JointPlan;
pub use trajectory::{RefineConfig, TrajectoryPlan};
pub use weights::{TENSOR_LEN, WeightLayout, Weights, WeightsError};
pub use workspace::Workspace;
