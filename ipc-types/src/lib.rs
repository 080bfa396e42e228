//! Wire types shared by the planner service, its clients, the learner and the logs.
//!
//! Every type that crosses a process boundary is `#[repr(C)]`, fixed-size,
//! [`ZeroCopySend`](iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend) and
//! [`bytemuck::Pod`] (no padding, and any byte pattern is a value: what another process wrote
//! into shared memory can always be read, then validated), so iceoryx2 can hand it over without
//! copies or serialisation. Each starts with its [`LAYOUT_VERSION`]. Serde derives exist for logs.
//! Nothing here plans: see the `planner` crate.

mod bounded;
mod plan;
mod service;
mod snapshot;
mod sub_cost;
mod validate;
mod weights;

pub use bounded::{Bounded, CapacityError, CopyUsed};
pub use plan::*;
pub use service::*;
pub use snapshot::*;
pub use sub_cost::*;
pub use validate::*;
pub use weights::*;
