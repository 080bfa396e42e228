//! The SDV's state as both stages cost it: `[x, y, θ, κ, v, a, κ̇]`, the layout of
//! [`ipc_types::EgoState`] and of the trajectory stage's bicycle model.

use ipc_types::EgoState;

/// `[x, y, θ, κ, v, a, κ̇]`.
pub type State = [f64; 7];

/// Indices of the state components.
pub const X: usize = 0;
pub const Y: usize = 1;
pub const TH: usize = 2;
pub const K: usize = 3;
pub const V: usize = 4;
pub const A: usize = 5;
pub const KD: usize = 6;

pub fn state_of(e: &EgoState) -> State {
    e.as_array()
}

pub fn ego_of(s: &State) -> EgoState {
    EgoState { x: s[X], y: s[Y], theta: s[TH], kappa: s[K], v: s[V], a: s[A], kappa_dot: s[KD] }
}
