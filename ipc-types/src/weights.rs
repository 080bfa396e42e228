//! The weights message: a weight vector as it travels to a running planner (the learner's push,
//! a client's `SetWeights`), fixed-size plain data like the snapshot.

use bytemuck::{Pod, Zeroable};
use iceoryx2_bb_derive_macros::ZeroCopySend;
use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;

use crate::{LAYOUT_VERSION, NUM_BEHAVIOURS, NUM_SUB_COSTS, NUM_TIME_BUCKETS};

/// Parameters of the largest layout, `w_b^t`: behaviours × sub-costs × time buckets.
pub const MAX_WEIGHT_PARAMETERS: usize = NUM_BEHAVIOURS * NUM_SUB_COSTS * NUM_TIME_BUCKETS;

/// Codes of the three weight layouts (paper V): `w`, `w_b`, `w_b^t`.
pub const LAYOUT_GLOBAL: u8 = 0;
pub const LAYOUT_PER_BEHAVIOUR: u8 = 1;
pub const LAYOUT_PER_BEHAVIOUR_TIME: u8 = 2;

/// The free parameters of a layout, in the planner's parameter order
/// (`planner::WeightLayout::parameter_index`), with the version they are published as.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable, ZeroCopySend)]
pub struct WeightsMessage {
    /// [`LAYOUT_VERSION`] of the writer.
    pub layout_version: u32,
    /// One of [`LAYOUT_GLOBAL`], [`LAYOUT_PER_BEHAVIOUR`], [`LAYOUT_PER_BEHAVIOUR_TIME`].
    pub layout: u8,
    pub _pad: [u8; 3],
    /// The version the weights are published as; a service accepts only newer ones.
    pub version: u64,
    /// Parameters in use: the layout's parameter count; the rest of `params` is ignored.
    pub count: u32,
    pub _pad1: u32,
    pub params: [f64; MAX_WEIGHT_PARAMETERS],
}

/// Why a [`WeightsMessage`] cannot be read as weights.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum WeightsMessageError {
    #[error("layout version {got}, expected {expected}")]
    LayoutVersion { got: u32, expected: u32 },
    #[error("unknown weight layout code {0}")]
    UnknownLayout(u8),
    #[error("layout code {layout} takes {expected} parameters, the message says {got}")]
    Count { layout: u8, expected: usize, got: usize },
}

impl WeightsMessage {
    /// A zeroed message of this [`LAYOUT_VERSION`] on the heap.
    pub fn new_boxed() -> Box<WeightsMessage> {
        let mut m: Box<WeightsMessage> = bytemuck::zeroed_box();
        m.layout_version = LAYOUT_VERSION;
        m
    }

    /// Parameters a layout code takes, if it is one.
    pub fn parameter_count(layout: u8) -> Option<usize> {
        match layout {
            LAYOUT_GLOBAL => Some(NUM_SUB_COSTS),
            LAYOUT_PER_BEHAVIOUR => Some(NUM_BEHAVIOURS * NUM_SUB_COSTS),
            LAYOUT_PER_BEHAVIOUR_TIME => Some(MAX_WEIGHT_PARAMETERS),
            _ => None,
        }
    }

    /// The parameters in use, after checking the header (the values themselves are the
    /// planner's to check: finite and non-negative).
    pub fn parameters(&self) -> Result<&[f64], WeightsMessageError> {
        if self.layout_version != LAYOUT_VERSION {
            return Err(WeightsMessageError::LayoutVersion { got: self.layout_version, expected: LAYOUT_VERSION });
        }
        let expected = Self::parameter_count(self.layout).ok_or(WeightsMessageError::UnknownLayout(self.layout))?;
        if self.count as usize != expected {
            return Err(WeightsMessageError::Count { layout: self.layout, expected, got: self.count as usize });
        }
        Ok(&self.params[..expected])
    }
}
