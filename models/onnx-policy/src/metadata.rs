//! The policy metadata every exported model carries (JSON in the ONNX file's `metadata_props`
//! under [`METADATA_KEY`]): the model kind, the frame schema version, the policy period and
//! horizon, and each input's and output's name, unit and min-max range; the graph's input and
//! output names; and [`InputMap`], which reads a model's inputs out of a control state by their
//! names (`slave.angle[0]`, `slave.reaction_torque[2]`, ...), so a model that takes fewer
//! inputs (the position-only ablation) runs through the same code.

use serde::{Deserialize, Serialize};
use shared::frames::{ArmState, ControlState};

/// A named quantity of the policy's input or output, with its unit and min-max range.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Signal {
    /// Name, e.g. `slave.angle[0]`.
    pub name: String,
    /// SI unit, e.g. `rad`.
    pub unit: String,
    /// Value that normalises to 0.
    pub min: f64,
    /// Value that normalises to 1.
    pub max: f64,
}

impl Signal {
    /// `(x - min) / (max - min)`.
    pub fn normalise(&self, x: f64) -> f64 {
        (x - self.min) / (self.max - self.min)
    }

    /// `min + y (max - min)`.
    pub fn denormalise(&self, y: f64) -> f64 {
        self.min + y * (self.max - self.min)
    }
}

/// What the inference process must know to run a model; stored in the ONNX file's
/// `metadata_props` (key [`METADATA_KEY`], JSON).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PolicyMetadata {
    /// 1: slave torque reference; 2: master angle/velocity/torque command.
    pub model_kind: u32,
    /// Frame schema version of the data it was trained on.
    pub schema_version: u32,
    /// Period at which it is stepped (s); 0.02 by default.
    pub policy_period_s: f64,
    /// How far ahead its outputs are (s); 0.02 by default.
    pub horizon_s: f64,
    /// Whether each input is the mean of the control states over the policy period ending at
    /// the step (as in training), rather than the newest state alone.
    #[serde(default)]
    pub input_mean_over_period: bool,
    /// Inputs, in order, with normalisation ranges.
    pub inputs: Vec<Signal>,
    /// Outputs, in order, with normalisation ranges.
    pub outputs: Vec<Signal>,
    /// SHA-256 of the training data (episode files, sorted by name), hex.
    pub data_hash: String,
    /// Hidden units per layer and layer count, repeated for checks.
    pub hidden_size: usize,
    /// LSTM layers.
    pub num_layers: usize,
}

/// Key of the JSON metadata in the ONNX file's `metadata_props`.
pub const METADATA_KEY: &str = "bilateral.policy";

/// Names of the ONNX graph's inputs and outputs.
pub mod names {
    /// Input: one step, [1, 1, input_size], normalised.
    pub const X: &str = "x";
    /// Input: hidden state, [layers, 1, hidden].
    pub const H0: &str = "initial_h";
    /// Input: cell state, [layers, 1, hidden].
    pub const C0: &str = "initial_c";
    /// Output: [1, output_size], normalised.
    pub const Y: &str = "y";
    /// Output: hidden state after the step, [layers, 1, hidden].
    pub const H1: &str = "h_out";
    /// Output: cell state after the step, [layers, 1, hidden].
    pub const C1: &str = "c_out";
}

/// Which field of a control state one input reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Pick {
    Master(Quantity, usize),
    Slave(Quantity, usize),
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Quantity {
    Angle,
    Velocity,
    ReactionTorque,
    TorqueReference,
}

impl Quantity {
    fn of(self, a: &ArmState) -> &[f64; 3] {
        match self {
            Self::Angle => &a.angle,
            Self::Velocity => &a.velocity,
            Self::ReactionTorque => &a.reaction_torque,
            Self::TorqueReference => &a.torque_reference,
        }
    }
}

/// Why an input signal's name names no field of a control state.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("input '{name}' is not ARM.QUANTITY[J] with ARM master or slave, QUANTITY angle, velocity, reaction_torque or torque_reference and J 0, 1 or 2")]
pub struct UnknownInput {
    /// The name.
    pub name: String,
}

/// Reads a model's inputs, in its order, out of a control state (SI units, not normalised).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct InputMap {
    picks: Vec<Pick>,
}

impl InputMap {
    /// The map for `inputs`, or the first name that names no field.
    pub fn new(inputs: &[Signal]) -> Result<Self, UnknownInput> {
        let picks = inputs
            .iter()
            .map(|s| {
                parse(&s.name).ok_or_else(|| UnknownInput {
                    name: s.name.clone(),
                })
            })
            .collect::<Result<_, _>>()?;
        Ok(Self { picks })
    }

    /// Inputs the map reads.
    pub fn len(&self) -> usize {
        self.picks.len()
    }

    /// Whether it reads none.
    pub fn is_empty(&self) -> bool {
        self.picks.is_empty()
    }

    /// Writes the inputs of `state` into `out` (length [`InputMap::len`]; extra values are left).
    pub fn read(&self, state: &ControlState, out: &mut [f64]) {
        for (o, pick) in out.iter_mut().zip(&self.picks) {
            *o = match *pick {
                Pick::Master(q, j) => q.of(&state.master)[j],
                Pick::Slave(q, j) => q.of(&state.slave)[j],
            };
        }
    }
}

fn parse(name: &str) -> Option<Pick> {
    let (arm, rest) = name.split_once('.')?;
    let (quantity, joint) = rest.strip_suffix(']')?.split_once('[')?;
    let j: usize = joint.parse().ok().filter(|j| *j < 3)?;
    let q = match quantity {
        "angle" => Quantity::Angle,
        "velocity" => Quantity::Velocity,
        "reaction_torque" => Quantity::ReactionTorque,
        "torque_reference" => Quantity::TorqueReference,
        _ => return None,
    };
    match arm {
        "master" => Some(Pick::Master(q, j)),
        "slave" => Some(Pick::Slave(q, j)),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn signals_normalise_and_back() {
        let s = Signal {
            name: "a".into(),
            unit: "rad".into(),
            min: -0.5,
            max: 0.5,
        };
        assert_eq!(s.normalise(0.0), 0.5);
        assert!((s.denormalise(s.normalise(0.123)) - 0.123).abs() < 1e-15);
    }

    fn signal(name: &str) -> Signal {
        Signal {
            name: name.into(),
            unit: "rad".into(),
            min: 0.0,
            max: 1.0,
        }
    }

    #[test]
    fn inputs_are_read_by_name() {
        let mut s = ControlState::default();
        s.slave.angle = [0.1, 0.2, 0.3];
        s.slave.velocity = [1.0, 2.0, 3.0];
        s.slave.reaction_torque = [-0.01, -0.02, -0.03];
        s.master.angle = [9.0, 8.0, 7.0];
        let names = [
            "slave.velocity[2]",
            "slave.angle[0]",
            "slave.reaction_torque[1]",
            "master.angle[1]",
        ];
        let map = InputMap::new(&names.map(signal)).unwrap();
        let mut out = [0.0; 4];
        map.read(&s, &mut out);
        assert_eq!(out, [3.0, 0.1, -0.02, 8.0]);
        assert_eq!(map.len(), 4);
    }

    #[test]
    fn a_name_that_is_no_field_is_refused() {
        for bad in [
            "slave.angle[3]",
            "slave.angle",
            "elbow.angle[0]",
            "slave.force[0]",
            "slave.angle[x]",
        ] {
            let e = InputMap::new(&[signal("slave.angle[0]"), signal(bad)]).unwrap_err();
            assert_eq!(e.name, bad);
        }
    }
}
