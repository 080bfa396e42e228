//! Wire types shared by the planner service, its clients, the learner and the logs.
//!
//! Every type that crosses a process boundary is `#[repr(C)]`, fixed-size and
//! [`ZeroCopySend`](iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend), so iceoryx2 can
//! hand it over in shared memory without copies or serialisation; serde derives exist for logs.
//! Nothing here plans: see the `planner` crate.

mod bounded;
mod plan;
mod snapshot;
mod sub_cost;
mod validate;

pub use bounded::{Bounded, CapacityError};
pub use plan::*;
pub use snapshot::*;
pub use sub_cost::*;
pub use validate::*;
