//! The trajectory stage (paper Section IV-B–D): fit controls of the bicycle model to the
//! behaviour stage's choice, then refine them on the same cost.

pub mod adjoint;
pub mod dynamics;
pub mod frenet;
pub mod objective;
pub mod real;
