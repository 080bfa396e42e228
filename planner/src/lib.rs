//! The jointly learnable behaviour and trajectory planner of Sadat, Ren et al. (IROS 2019):
//! the algorithm only — no IPC, no files.
//!
//! ```text
//! Snapshot ─▶ Planner::prepare ─▶ Prepared (paths, worlds, profiles) ─▶ argmin(&Weights) ─▶ BehaviourPlan
//!                                                    └──────────────▶ all_costs() (for learning)
//! ```

pub mod behaviour;
pub mod config;
pub mod costs;
pub mod docs;
pub mod path;
pub mod poly;
pub mod trajectory;
pub mod weights;
pub mod weights_file;
pub mod world;

pub use behaviour::{BehaviourPlan, CandidateCosts, CandidateId, PlanError, Planner, Prepared};
pub use config::{PlannerConfig, PruneMode};
pub use weights::{TENSOR_LEN, WeightLayout, Weights, WeightsError};
