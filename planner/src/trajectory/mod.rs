//! The trajectory stage (paper Section IV-B–D): fit controls of the bicycle model to the
//! behaviour stage's choice `τ*`, then refine them with L-BFGS on the same cost `f`.
//!
//! ```text
//! BehaviourPlan (τ*) ─▶ Problem (f around b*: side assignments, near obstacles)
//!                    ─▶ fit::Fit (track τ*) ─▶ lbfgs ─▶ refine on f ─▶ checks ─▶ TrajectoryPlan
//! adjoint: ∇_u f, ∇²f·v (dual numbers), ∂(∇_u f)/∂w — for the optimiser and the learner
//! ```

pub mod adjoint;
pub mod dynamics;
pub mod fit;
pub mod lbfgs;
pub mod objective;
pub mod precond;
pub mod refine;

pub use refine::{RefineConfig, RefineScratch, TrajectoryMetrics, TrajectoryPlan, refine, refine_in};
