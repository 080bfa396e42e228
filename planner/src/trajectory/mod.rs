//! The trajectory stage (paper Section IV-B–D): fit controls of the bicycle model to the
//! behaviour stage's choice, then refine them on the same cost.

pub mod dynamics;
pub mod real;
