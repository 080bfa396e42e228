//! The weights `w` of `f = wᵀc`, in the paper's three layouts, all views of one tensor.

use ipc_types::{NUM_BEHAVIOURS, NUM_SUB_COSTS, NUM_TIME_BUCKETS, SubCost, WeightsMessage};
use serde::{Deserialize, Serialize};

/// Entries of one behaviour's weights (and of one candidate's cost tensor): sub-cost × bucket.
pub const TENSOR_LEN: usize = NUM_SUB_COSTS * NUM_TIME_BUCKETS;

/// Where sub-cost `k` of bucket `t` lives in a cost tensor or a behaviour's weights. Tensors are
/// bucket-major (`[t][k]`) so that the costing loop writes each finished bucket as one
/// contiguous row.
#[inline(always)]
pub const fn tensor_index(k: usize, t: usize) -> usize {
    t * NUM_SUB_COSTS + k
}

/// Which entries of the full `3 × 30 × 21` tensor are free parameters.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum WeightLayout {
    /// `w`: 30 values shared by every behaviour and time bucket.
    Global,
    /// `w_b`: 3 × 30, shared over time buckets.
    PerBehaviour,
    /// `w_b^t`: 3 × 30 × 21.
    PerBehaviourTime,
}

impl WeightLayout {
    pub const fn parameter_count(self) -> usize {
        match self {
            WeightLayout::Global => NUM_SUB_COSTS,
            WeightLayout::PerBehaviour => NUM_BEHAVIOURS * NUM_SUB_COSTS,
            WeightLayout::PerBehaviourTime => NUM_BEHAVIOURS * TENSOR_LEN,
        }
    }

    /// The parameter that full-tensor entry `(b, k, t)` is tied to.
    pub const fn parameter_index(self, b: usize, k: usize, t: usize) -> usize {
        match self {
            WeightLayout::Global => k,
            WeightLayout::PerBehaviour => b * NUM_SUB_COSTS + k,
            WeightLayout::PerBehaviourTime => b * TENSOR_LEN + k * NUM_TIME_BUCKETS + t,
        }
    }
}

impl WeightLayout {
    /// The layout's code in a [`WeightsMessage`].
    pub const fn code(self) -> u8 {
        match self {
            WeightLayout::Global => ipc_types::LAYOUT_GLOBAL,
            WeightLayout::PerBehaviour => ipc_types::LAYOUT_PER_BEHAVIOUR,
            WeightLayout::PerBehaviourTime => ipc_types::LAYOUT_PER_BEHAVIOUR_TIME,
        }
    }

    pub fn from_code(code: u8) -> Option<Self> {
        match code {
            ipc_types::LAYOUT_GLOBAL => Some(WeightLayout::Global),
            ipc_types::LAYOUT_PER_BEHAVIOUR => Some(WeightLayout::PerBehaviour),
            ipc_types::LAYOUT_PER_BEHAVIOUR_TIME => Some(WeightLayout::PerBehaviourTime),
            _ => None,
        }
    }
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum WeightsError {
    #[error("layout {layout:?} takes {expected} parameters, got {got}")]
    Length { layout: WeightLayout, expected: usize, got: usize },
    #[error("weight {index} ({name}) = {value} must be finite and non-negative")]
    Value { index: usize, name: &'static str, value: f64 },
    #[error(transparent)]
    Message(#[from] ipc_types::WeightsMessageError),
}

/// Weights, always stored as the full `[behaviour][bucket][sub-cost]` tensor (see [`tensor_index`]).
///
/// Every way in validates ([`Weights::from_parameters`]): serde reads and writes the layout, the
/// free parameters and the version, and deserialising checks them like any other constructor,
/// since the branch-and-bound argmin is only exact for non-negative weights.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "WeightsRepr", into = "WeightsRepr")]
pub struct Weights {
    layout: WeightLayout,
    params: Vec<f64>,
    full: Vec<f64>,
    /// Bumped by whoever publishes new weights; echoed in plans.
    pub version: u64,
}

/// What a serialised [`Weights`] holds.
#[derive(Serialize, Deserialize)]
struct WeightsRepr {
    layout: WeightLayout,
    params: Vec<f64>,
    version: u64,
}

impl TryFrom<WeightsRepr> for Weights {
    type Error = WeightsError;
    fn try_from(r: WeightsRepr) -> Result<Self, WeightsError> {
        let mut w = Weights::from_parameters(r.layout, &r.params)?;
        w.version = r.version;
        Ok(w)
    }
}

impl From<Weights> for WeightsRepr {
    fn from(w: Weights) -> Self {
        WeightsRepr { layout: w.layout, params: w.params, version: w.version }
    }
}

impl Weights {
    /// From the free parameters of a layout. Weights must be finite and ≥ 0: the exponentiated-
    /// gradient learner keeps them positive, and the branch-and-bound argmin relies on it.
    pub fn from_parameters(layout: WeightLayout, params: &[f64]) -> Result<Self, WeightsError> {
        let expected = layout.parameter_count();
        if params.len() != expected {
            return Err(WeightsError::Length { layout, expected, got: params.len() });
        }
        for (i, &v) in params.iter().enumerate() {
            if !(v.is_finite() && v >= 0.0) {
                let k = match layout {
                    WeightLayout::PerBehaviourTime => (i % TENSOR_LEN) / NUM_TIME_BUCKETS,
                    _ => i % NUM_SUB_COSTS,
                };
                return Err(WeightsError::Value { index: i, name: SubCost::ALL[k].name(), value: v });
            }
        }
        let mut full = vec![0.0; NUM_BEHAVIOURS * TENSOR_LEN];
        for b in 0..NUM_BEHAVIOURS {
            for k in 0..NUM_SUB_COSTS {
                for t in 0..NUM_TIME_BUCKETS {
                    full[b * TENSOR_LEN + tensor_index(k, t)] = params[layout.parameter_index(b, k, t)];
                }
            }
        }
        Ok(Weights { layout, params: params.to_vec(), full, version: 0 })
    }

    /// From a [`WeightsMessage`], validated like any other way in; the message's version.
    pub fn from_message(m: &WeightsMessage) -> Result<Self, WeightsError> {
        let params = m.parameters()?;
        // `parameters` checked the layout code.
        let layout = WeightLayout::from_code(m.layout)
            .ok_or(WeightsError::Message(ipc_types::WeightsMessageError::UnknownLayout(m.layout)))?;
        let mut w = Weights::from_parameters(layout, params)?;
        w.version = m.version;
        Ok(w)
    }

    /// Writes these weights into a message (every field: the rest of `params` zeroed).
    pub fn write_message(&self, m: &mut WeightsMessage) {
        m.layout_version = ipc_types::LAYOUT_VERSION;
        m.layout = self.layout.code();
        m._pad = [0; 3];
        m.version = self.version;
        m.count = self.params.len() as u32;
        m._pad1 = 0;
        m.params[..self.params.len()].copy_from_slice(&self.params);
        m.params[self.params.len()..].fill(0.0);
    }

    pub fn global(w: &[f64; NUM_SUB_COSTS]) -> Result<Self, WeightsError> {
        Self::from_parameters(WeightLayout::Global, w)
    }

    pub fn layout(&self) -> WeightLayout {
        self.layout
    }

    pub fn parameters(&self) -> &[f64] {
        &self.params
    }

    /// The same weights in a finer layout (each tied value copied to its entries).
    pub fn expand_to(&self, layout: WeightLayout) -> Result<Self, WeightsError> {
        let mut params = vec![0.0; layout.parameter_count()];
        for b in 0..NUM_BEHAVIOURS {
            for k in 0..NUM_SUB_COSTS {
                for t in 0..NUM_TIME_BUCKETS {
                    params[layout.parameter_index(b, k, t)] = self.get(b, k, t);
                }
            }
        }
        let mut w = Self::from_parameters(layout, &params)?;
        w.version = self.version;
        Ok(w)
    }

    #[inline]
    pub fn get(&self, b: usize, k: usize, t: usize) -> f64 {
        self.full[b * TENSOR_LEN + tensor_index(k, t)]
    }

    /// Behaviour `b`'s weights in the layout of a cost tensor (see [`tensor_index`]).
    #[inline]
    pub fn behaviour(&self, b: usize) -> &[f64] {
        &self.full[b * TENSOR_LEN..(b + 1) * TENSOR_LEN]
    }

    /// `Σ_{k,t} w[b,k,t] c[k,t]`.
    #[inline]
    pub fn dot(&self, b: usize, tensor: &[f64; TENSOR_LEN]) -> f64 {
        self.behaviour(b).iter().zip(tensor.iter()).map(|(w, c)| w * c).sum()
    }

    /// Each sub-cost's share of [`Self::dot`]: `Σ_t w[b,k,t] c[k,t]` for every `k` (they sum to
    /// the total), so a breakdown is right in every layout, time buckets included.
    pub fn weighted_sub_costs(&self, b: usize, tensor: &[f64; TENSOR_LEN]) -> [f64; NUM_SUB_COSTS] {
        let w = self.behaviour(b);
        std::array::from_fn(|k| (0..NUM_TIME_BUCKETS).map(|t| w[tensor_index(k, t)] * tensor[tensor_index(k, t)]).sum())
    }

    /// Gradient of `f` with respect to this layout's parameters, given the cost tensor of a
    /// trajectory of behaviour `b` (`∂f/∂w[b,k,t] = c[k,t]`, summed over tied entries).
    pub fn parameter_gradient(&self, b: usize, tensor: &[f64; TENSOR_LEN]) -> Vec<f64> {
        let mut g = vec![0.0; self.layout.parameter_count()];
        for k in 0..NUM_SUB_COSTS {
            for t in 0..NUM_TIME_BUCKETS {
                g[self.layout.parameter_index(b, k, t)] += tensor[tensor_index(k, t)];
            }
        }
        g
    }

    /// Hand-set weights with which the planner drives sensibly (documented in the README).
    pub fn hand_set() -> Self {
        let mut w = [0.0; NUM_SUB_COSTS];
        for k in SubCost::ALL {
            w[k.index()] = default_weight(k);
        }
        // The defaults are finite and non-negative by construction.
        match Self::global(&w) {
            Ok(w) => w,
            Err(e) => unreachable!("hand-set weights are valid: {e}"),
        }
    }
}

impl Default for Weights {
    fn default() -> Self {
        Self::hand_set()
    }
}

/// The hand-set value of each sub-cost's weight. Per-step values are time-integrated (× dt).
pub const fn default_weight(k: SubCost) -> f64 {
    use SubCost::*;
    match k {
        OverlapVehicle | OverlapPedestrian | OverlapCyclist => 1.0e4,
        DistanceVehicle => 20.0,
        DistancePedestrian | DistanceCyclist => 40.0,
        DrivingPath => 1.0,
        LaneBoundaryLeft | LaneBoundaryRight => 200.0,
        Headway => 20.0,
        YieldPedestrian | YieldCrossingVehicle | YieldStopLine | YieldRedSignal => 500.0,
        RouteLaneChanges => 5.0,
        RouteLaneEnd => 1.0,
        CostToGo => 30.0,
        SpeedLimit => 20.0,
        Progress => 1.0,
        Jerk => 10.0,
        JerkViolation => 50.0,
        Acceleration => 0.5,
        AccelerationViolation => 20.0,
        LateralAcceleration => 2.0,
        LateralAccelerationViolation => 20.0,
        LateralJerk => 0.2,
        LateralJerkViolation => 5.0,
        Curvature => 10.0,
        Twist => 50.0,
        Wrench => 1.0,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layouts_are_views_of_one_tensor() {
        let w = Weights::hand_set();
        let pb = w.expand_to(WeightLayout::PerBehaviour).unwrap();
        let pbt = w.expand_to(WeightLayout::PerBehaviourTime).unwrap();
        for b in 0..3 {
            for k in 0..NUM_SUB_COSTS {
                for t in 0..NUM_TIME_BUCKETS {
                    assert_eq!(w.get(b, k, t), pb.get(b, k, t));
                    assert_eq!(w.get(b, k, t), pbt.get(b, k, t));
                }
            }
        }
        assert_eq!(pbt.parameters().len(), 3 * 30 * 21);
    }

    #[test]
    fn gradient_sums_tied_entries() {
        let w = Weights::hand_set();
        let mut c = [0.0; TENSOR_LEN];
        for (i, v) in c.iter_mut().enumerate() {
            *v = i as f64;
        }
        let g = w.parameter_gradient(1, &c);
        let expected: f64 = (0..NUM_TIME_BUCKETS).map(|t| tensor_index(4, t) as f64).sum();
        assert_eq!(g[4], expected);
    }

    #[test]
    fn weighted_sub_costs_use_each_bucket_weight_and_sum_to_the_total() {
        // Per-bucket weights: a breakdown by the first bucket's weight would be wrong here.
        let mut params = vec![0.0; WeightLayout::PerBehaviourTime.parameter_count()];
        for (i, p) in params.iter_mut().enumerate() {
            *p = 1.0 + (i % 7) as f64;
        }
        let w = Weights::from_parameters(WeightLayout::PerBehaviourTime, &params).unwrap();
        let mut c = [0.0; TENSOR_LEN];
        for (i, v) in c.iter_mut().enumerate() {
            *v = (i % 5) as f64 - 1.0;
        }
        let parts = w.weighted_sub_costs(2, &c);
        let k = 3;
        let by_hand: f64 = (0..NUM_TIME_BUCKETS).map(|t| w.get(2, k, t) * c[tensor_index(k, t)]).sum();
        assert_eq!(parts[k], by_hand);
        assert!((parts.iter().sum::<f64>() - w.dot(2, &c)).abs() < 1e-9);
    }

    #[test]
    fn negative_or_nan_weights_are_rejected() {
        let mut p = [1.0; NUM_SUB_COSTS];
        p[3] = -1.0;
        assert!(matches!(Weights::global(&p), Err(WeightsError::Value { index: 3, .. })));
        p[3] = f64::NAN;
        assert!(Weights::global(&p).is_err());
        assert!(Weights::from_parameters(WeightLayout::PerBehaviour, &p).is_err());
    }

    #[test]
    fn weights_cross_as_messages_and_every_way_in_validates() {
        let mut params = vec![0.0; WeightLayout::PerBehaviourTime.parameter_count()];
        for (i, p) in params.iter_mut().enumerate() {
            *p = 0.5 + (i % 11) as f64;
        }
        let mut w = Weights::from_parameters(WeightLayout::PerBehaviourTime, &params).unwrap();
        w.version = 42;
        let mut m = WeightsMessage::new_boxed();
        w.write_message(&mut m);
        let back = Weights::from_message(&m).unwrap();
        assert_eq!(back, w);
        m.params[7] = -2.0;
        assert!(matches!(Weights::from_message(&m), Err(WeightsError::Value { index: 7, .. })));
        m.layout = 7;
        assert!(matches!(Weights::from_message(&m), Err(WeightsError::Message(_))));
        // serde goes through validation too.
        let json = serde_json::to_string(&Weights::hand_set()).unwrap();
        let bad = json.replacen("10.0", "-10.0", 1);
        assert_ne!(bad, json);
        assert!(serde_json::from_str::<Weights>(&bad).is_err());
        assert_eq!(serde_json::from_str::<Weights>(&json).unwrap(), Weights::hand_set());
    }
}
