//! Weight files: JSON keyed by the `SubCost` names (and behaviour names), so a file says what
//! each number weighs and survives reordering of the enum.
//!
//! ```json
//! { "layout": "Global", "version": 3, "weights": { "overlap_vehicle": 10000.0, ... } }
//! { "layout": "PerBehaviour", "version": 3, "weights": { "keep_lane": { "overlap_vehicle": 10000.0, ... }, ... } }
//! { "layout": "PerBehaviourTime", "version": 3, "weights": { "keep_lane": { "overlap_vehicle": [21 values], ... }, ... } }
//! ```

use ipc_types::{Behaviour, NUM_TIME_BUCKETS, SubCost};
use serde_json::{Map, Value, json};

use crate::weights::{WeightLayout, Weights, WeightsError};

#[derive(Debug, thiserror::Error)]
pub enum WeightsFileError {
    #[error("not valid JSON: {0}")]
    Json(#[from] serde_json::Error),
    #[error("`{0}` is missing or has the wrong type")]
    Field(String),
    #[error("unknown sub-cost `{0}`")]
    UnknownSubCost(String),
    #[error("unknown behaviour `{0}`")]
    UnknownBehaviour(String),
    #[error("sub-cost `{0}` is missing")]
    MissingSubCost(String),
    #[error("behaviour `{0}` is missing")]
    MissingBehaviour(String),
    #[error("`{name}` has {got} time buckets, expected {expected}")]
    Buckets { name: String, got: usize, expected: usize },
    #[error(transparent)]
    Weights(#[from] WeightsError),
}

impl Weights {
    /// The weights as a JSON weight file.
    pub fn to_json(&self) -> String {
        let per_k = |b: usize, k: SubCost| -> Value {
            match self.layout() {
                WeightLayout::PerBehaviourTime => {
                    Value::from((0..NUM_TIME_BUCKETS).map(|t| self.get(b, k.index(), t)).collect::<Vec<_>>())
                }
                _ => Value::from(self.get(b, k.index(), 0)),
            }
        };
        let table = |b: usize| -> Value {
            let mut m = Map::new();
            for k in SubCost::ALL {
                m.insert(k.name().to_string(), per_k(b, k));
            }
            Value::Object(m)
        };
        let weights = match self.layout() {
            WeightLayout::Global => table(0),
            _ => {
                let mut m = Map::new();
                for &b in Behaviour::ALL {
                    m.insert(b.name().to_string(), table(b.index()));
                }
                Value::Object(m)
            }
        };
        let layout = serde_json::to_value(self.layout()).unwrap_or(Value::Null);
        let doc = json!({ "layout": layout, "version": self.version, "weights": weights });
        serde_json::to_string_pretty(&doc).unwrap_or_default()
    }

    /// Reads a JSON weight file; every sub-cost (and behaviour) must be named exactly once.
    pub fn from_json(text: &str) -> Result<Weights, WeightsFileError> {
        let doc: Value = serde_json::from_str(text)?;
        let layout: WeightLayout = serde_json::from_value(doc.get("layout").cloned().unwrap_or(Value::Null))
            .map_err(|_| WeightsFileError::Field("layout".into()))?;
        let version =
            doc.get("version").and_then(Value::as_u64).ok_or_else(|| WeightsFileError::Field("version".into()))?;
        let weights =
            doc.get("weights").and_then(Value::as_object).ok_or_else(|| WeightsFileError::Field("weights".into()))?;
        let mut params = vec![0.0; layout.parameter_count()];
        let mut read_table = |b: usize, table: &Map<String, Value>| -> Result<(), WeightsFileError> {
            for name in table.keys() {
                if SubCost::from_name(name).is_none() {
                    return Err(WeightsFileError::UnknownSubCost(name.clone()));
                }
            }
            for k in SubCost::ALL {
                let v = table.get(k.name()).ok_or_else(|| WeightsFileError::MissingSubCost(k.name().into()))?;
                match layout {
                    WeightLayout::PerBehaviourTime => {
                        let arr = v.as_array().ok_or_else(|| WeightsFileError::Field(k.name().into()))?;
                        if arr.len() != NUM_TIME_BUCKETS {
                            return Err(WeightsFileError::Buckets {
                                name: k.name().into(),
                                got: arr.len(),
                                expected: NUM_TIME_BUCKETS,
                            });
                        }
                        for (t, x) in arr.iter().enumerate() {
                            params[layout.parameter_index(b, k.index(), t)] =
                                x.as_f64().ok_or_else(|| WeightsFileError::Field(k.name().into()))?;
                        }
                    }
                    _ => {
                        params[layout.parameter_index(b, k.index(), 0)] =
                            v.as_f64().ok_or_else(|| WeightsFileError::Field(k.name().into()))?;
                    }
                }
            }
            Ok(())
        };
        match layout {
            WeightLayout::Global => read_table(0, weights)?,
            _ => {
                for name in weights.keys() {
                    if !Behaviour::ALL.iter().any(|b| b.name() == name) {
                        return Err(WeightsFileError::UnknownBehaviour(name.clone()));
                    }
                }
                for &b in Behaviour::ALL {
                    let table = weights
                        .get(b.name())
                        .and_then(Value::as_object)
                        .ok_or_else(|| WeightsFileError::MissingBehaviour(b.name().into()))?;
                    read_table(b.index(), table)?;
                }
            }
        }
        let mut w = Weights::from_parameters(layout, &params)?;
        w.version = version;
        Ok(w)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_layout_round_trips_through_a_named_file() {
        let mut w = Weights::hand_set();
        w.version = 7;
        for layout in [WeightLayout::Global, WeightLayout::PerBehaviour, WeightLayout::PerBehaviourTime] {
            let mut e = w.expand_to(layout).unwrap();
            e.version = 7;
            let back = Weights::from_json(&e.to_json()).unwrap();
            assert_eq!(back, e, "{layout:?}");
        }
        assert!(w.to_json().contains("\"overlap_vehicle\": 10000.0"));
    }

    /// Learned weights have all 53 bits of their mantissas: a file must give back the very
    /// same numbers (serde_json's `float_roundtrip`; without it some come back one ulp off and
    /// plans made from a saved file differ from those made before saving).
    #[test]
    fn arbitrary_weights_round_trip_bit_for_bit() {
        let mut x = 0x9e37_79b9_7f4a_7c15_u64;
        let layout = WeightLayout::PerBehaviourTime;
        let p: Vec<f64> = (0..layout.parameter_count())
            .map(|_| {
                x ^= x << 13;
                x ^= x >> 7;
                x ^= x << 17;
                // Positive values over twelve orders of magnitude, every mantissa bit used.
                let m = (x >> 11) as f64 / (1u64 << 53) as f64;
                (m * 27.6 - 13.8).exp()
            })
            .collect();
        let w = Weights::from_parameters(layout, &p).unwrap();
        let back = Weights::from_json(&w.to_json()).unwrap();
        let bits = |w: &Weights| w.parameters().iter().map(|v| v.to_bits()).collect::<Vec<u64>>();
        assert_eq!(bits(&back), bits(&w));
    }

    #[test]
    fn bad_files_are_typed_errors() {
        let good = Weights::hand_set().to_json();
        assert!(matches!(Weights::from_json("{"), Err(WeightsFileError::Json(_))));
        let unknown = good.replacen("\"wrench\"", "\"wrenchh\"", 1);
        assert!(matches!(Weights::from_json(&unknown), Err(WeightsFileError::UnknownSubCost(n)) if n == "wrenchh"));
        let negative = good.replacen("\"progress\": 1.0", "\"progress\": -1.0", 1);
        assert!(matches!(Weights::from_json(&negative), Err(WeightsFileError::Weights(_))));
        let no_layout = good.replacen("\"layout\": \"Global\"", "\"layout\": \"Sideways\"", 1);
        assert!(matches!(Weights::from_json(&no_layout), Err(WeightsFileError::Field(f)) if f == "layout"));
    }
}
