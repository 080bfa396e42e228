//! The trajectory stage (paper Section IV-B–D). So far: the control-driven bicycle model that
//! the fitter and the refinement will optimise over. Fitting, refinement and the learning
//! derivatives are the next issue's work.

pub mod dynamics;
