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
#[serde(deny_unknown_fields)]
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
#[serde(deny_unknown_fields)]
pub struct PolicyMetadata {
    /// Version of this record's layout ([`METADATA_VERSION`]; 1 when absent, as in every file
    /// written before it was named).
    #[serde(
        default = "metadata_version",
        skip_serializing_if = "is_metadata_version"
    )]
    pub metadata_version: u32,
    /// 1: slave torque reference; 2: master angle/velocity/torque command; 3: a chunk of
    /// master commands from a window of steps (layout 2, with `chunk`).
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
    /// LSTM layers (model 3: encoder layers).
    pub num_layers: usize,
    /// Model 3 only (layout 2): the input window and the output chunk, in policy steps.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub chunk: Option<ChunkShape>,
}

/// The window a chunked policy (model 3) reads and the chunk it writes, in policy steps: its
/// graph takes `x` [1, window_steps, inputs], the newest step last, and gives `y`
/// [1, chunk_steps, outputs], row `k` the command `k + 1` policy periods after the newest input.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ChunkShape {
    /// Policy steps of input (H).
    pub window_steps: usize,
    /// Policy steps of output (K).
    pub chunk_steps: usize,
}

/// Key of the JSON metadata in the ONNX file's `metadata_props`.
pub const METADATA_KEY: &str = "bilateral.policy";

/// The layout version of [`PolicyMetadata`] the LSTMs (kinds 1 and 2) are written in, and the
/// one assumed when a record names none; the committed JSON schema
/// `models/onnx-policy/schema/bilateral.policy.v1.json` describes it.
pub const METADATA_VERSION: u32 = 1;

/// The layout that adds model 3 and its `chunk` (`bilateral.policy.v2.json`); this runtime
/// reads both.
pub const CHUNKED_METADATA_VERSION: u32 = 2;

/// The layout a record of `kind` is written in.
pub fn metadata_version_for(kind: u32) -> u32 {
    if kind == 3 {
        CHUNKED_METADATA_VERSION
    } else {
        METADATA_VERSION
    }
}

/// The committed JSON schema of the metadata record (layout 1), for outsiders' validators.
pub const SCHEMA_JSON: &str = include_str!("../schema/bilateral.policy.v1.json");

/// The committed JSON schema of layout 2 (model 3's records).
pub const SCHEMA_V2_JSON: &str = include_str!("../schema/bilateral.policy.v2.json");

fn metadata_version() -> u32 {
    METADATA_VERSION
}

fn is_metadata_version(v: &u32) -> bool {
    *v == METADATA_VERSION
}

/// The output names a model of `kind` must have, in order: model 1 the slave's torque
/// reference, models 2 and 3 the master's angle, velocity and reaction torque (model 3 once per
/// chunk step); `None` for another kind.
pub fn kind_outputs(kind: u32) -> Option<Vec<String>> {
    let quantities: &[&str] = match kind {
        1 => &["slave.torque_reference"],
        2 | 3 => &["master.angle", "master.velocity", "master.reaction_torque"],
        _ => return None,
    };
    Some(
        quantities
            .iter()
            .flat_map(|q| (0..3).map(move |j| format!("{q}[{j}]")))
            .collect(),
    )
}

/// The SI unit a signal called `name` must carry, or `None` if the name is no field of a
/// control state.
pub fn unit_of(name: &str) -> Option<&'static str> {
    parse(name).map(|p| match p {
        Pick::Master(q, _) | Pick::Slave(q, _) => q.unit(),
    })
}

/// One way a metadata record breaks the policy contract (docs/policies.md), beyond input names
/// that name no field ([`UnknownInput`]); each says how to fix it ([`ContractProblem::fix`]).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ContractProblem {
    /// The record's layout version is neither [`METADATA_VERSION`] nor
    /// [`CHUNKED_METADATA_VERSION`].
    #[error("metadata_version is {0}, this runtime reads {METADATA_VERSION} and {CHUNKED_METADATA_VERSION}")]
    MetadataVersion(u32),
    /// The kind is not 1, 2 or 3.
    #[error("model_kind is {0}, not 1 (slave torque reference), 2 (master command) or 3 (chunked master commands)")]
    UnknownKind(u32),
    /// A model 3 record without `chunk` or in layout 1, or an LSTM's with `chunk`.
    #[error("{0}")]
    Chunk(&'static str),
    /// The outputs are not the kind's, in its order.
    #[error("{}", outputs_mismatch(*kind, expected, found))]
    Outputs {
        /// The kind.
        kind: u32,
        /// The kind's names.
        expected: Vec<String>,
        /// The file's names.
        found: Vec<String>,
    },
    /// A signal's unit is not its quantity's SI unit.
    #[error("{side} '{name}' is in '{found}', but the runtime's value is in '{expected}'")]
    Unit {
        /// "input" or "output".
        side: &'static str,
        /// The signal.
        name: String,
        /// The file's unit.
        found: String,
        /// The runtime's.
        expected: &'static str,
    },
    /// A signal's range is not finite with min < max.
    #[error("{side} '{name}' has the range [{min}, {max}], not finite with min < max")]
    Range {
        /// "input" or "output".
        side: &'static str,
        /// The signal.
        name: String,
        /// Its min.
        min: f64,
        /// Its max.
        max: f64,
    },
    /// No inputs.
    #[error("the model lists no inputs")]
    NoInputs,
    /// The period is not a positive finite number of seconds, or the horizon is negative.
    #[error("{field} is {value} s")]
    Timing {
        /// `policy_period_s` or `horizon_s`.
        field: &'static str,
        /// The value.
        value: f64,
    },
    /// The LSTM state has no size.
    #[error("{field} is 0")]
    StateSize {
        /// `hidden_size` or `num_layers`.
        field: &'static str,
    },
}

/// The kind's outputs against the file's, in words: how many, or which positions differ.
fn outputs_mismatch(kind: u32, expected: &[String], found: &[String]) -> String {
    let want = match kind {
        1 => "slave.torque_reference[0..2]",
        3 => "master.angle[0..2], master.velocity[0..2], master.reaction_torque[0..2] (per chunk step)",
        _ => "master.angle[0..2], master.velocity[0..2], master.reaction_torque[0..2]",
    };
    if found.len() != expected.len() {
        return format!(
            "{} outputs, but a model {kind} outputs {} ({want}, in that order)",
            found.len(),
            expected.len()
        );
    }
    let wrong: Vec<String> = found
        .iter()
        .zip(expected)
        .enumerate()
        .filter(|(_, (f, e))| f != e)
        .map(|(i, (f, e))| format!("output {i} is '{f}', not '{e}'"))
        .collect();
    format!(
        "{}: a model {kind} outputs {want}, in that order",
        wrong.join(", ")
    )
}

impl ContractProblem {
    /// What to change so that the file conforms.
    pub fn fix(&self) -> String {
        match self {
            Self::MetadataVersion(_) => format!("write the record in layout {METADATA_VERSION} (models/onnx-policy/schema/bilateral.policy.v1.json), or {CHUNKED_METADATA_VERSION} for model 3 (bilateral.policy.v2.json)"),
            Self::UnknownKind(_) => "set model_kind to 1, 2 or 3, with that kind's outputs".into(),
            Self::Chunk(_) => "a model 3 record is layout 2 (metadata_version 2) with chunk {window_steps, chunk_steps}, both at least 1; a model 1 or 2 record has no chunk".into(),
            Self::Outputs { .. } => "name y's values as the kind's outputs, in that order, with the network's outputs in the same order".into(),
            Self::Unit { expected, .. } => format!("convert the range to {expected} (the network must see the values in {expected}) and write unit '{expected}'"),
            Self::Range { .. } => "give the values that normalise to 0 (min) and 1 (max), finite, with min < max".into(),
            Self::NoInputs => "list x's values as control-state fields (`slave.angle[0]`, ...)".into(),
            Self::Timing { field: "policy_period_s", .. } => "set policy_period_s to the period the policy was trained at, in seconds (0.02 by default)".into(),
            Self::Timing { .. } => "set horizon_s to how far ahead of its input the outputs are, in seconds, 0 or more".into(),
            Self::StateSize { .. } => "set hidden_size and num_layers to the LSTM state's [num_layers, 1, hidden_size]".into(),
        }
    }
}

/// Every way `m` breaks the contract, in the record's order (empty: none). Input names that
/// name no field are [`InputMap::new`]'s to report.
pub fn contract_problems(m: &PolicyMetadata) -> Vec<ContractProblem> {
    let mut out = Vec::new();
    if ![METADATA_VERSION, CHUNKED_METADATA_VERSION].contains(&m.metadata_version) {
        out.push(ContractProblem::MetadataVersion(m.metadata_version));
    }
    match (m.model_kind, m.chunk) {
        (3, None) => out.push(ContractProblem::Chunk(
            "model_kind is 3 but the record has no chunk",
        )),
        (3, Some(_)) if m.metadata_version < CHUNKED_METADATA_VERSION => out.push(
            ContractProblem::Chunk("model_kind 3 needs layout 2, but metadata_version is 1"),
        ),
        (3, Some(c)) if c.window_steps == 0 || c.chunk_steps == 0 => out.push(
            ContractProblem::Chunk("chunk.window_steps and chunk.chunk_steps must be at least 1"),
        ),
        (1 | 2, Some(_)) => out.push(ContractProblem::Chunk(
            "an LSTM (model_kind 1 or 2) has no chunk; the record has one",
        )),
        _ => {}
    }
    match kind_outputs(m.model_kind) {
        None => out.push(ContractProblem::UnknownKind(m.model_kind)),
        Some(expected) => {
            let found: Vec<String> = m.outputs.iter().map(|s| s.name.clone()).collect();
            if found != expected {
                out.push(ContractProblem::Outputs {
                    kind: m.model_kind,
                    expected,
                    found,
                });
            }
        }
    }
    if !(m.policy_period_s.is_finite() && m.policy_period_s > 0.0) {
        out.push(ContractProblem::Timing {
            field: "policy_period_s",
            value: m.policy_period_s,
        });
    }
    if !(m.horizon_s.is_finite() && m.horizon_s >= 0.0) {
        out.push(ContractProblem::Timing {
            field: "horizon_s",
            value: m.horizon_s,
        });
    }
    for (field, v) in [("hidden_size", m.hidden_size), ("num_layers", m.num_layers)] {
        if v == 0 {
            out.push(ContractProblem::StateSize { field });
        }
    }
    if m.inputs.is_empty() {
        out.push(ContractProblem::NoInputs);
    }
    for (side, signals) in [("input", &m.inputs), ("output", &m.outputs)] {
        for s in signals {
            if let Some(expected) = unit_of(&s.name).filter(|u| *u != s.unit) {
                out.push(ContractProblem::Unit {
                    side,
                    name: s.name.clone(),
                    found: s.unit.clone(),
                    expected,
                });
            }
            if !(s.min.is_finite() && s.max.is_finite() && s.min < s.max) {
                out.push(ContractProblem::Range {
                    side,
                    name: s.name.clone(),
                    min: s.min,
                    max: s.max,
                });
            }
        }
    }
    out
}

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
    fn unit(self) -> &'static str {
        match self {
            Self::Angle => "rad",
            Self::Velocity => "rad/s",
            Self::ReactionTorque | Self::TorqueReference => "N.m",
        }
    }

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

    fn model2_metadata() -> PolicyMetadata {
        let sig = |name: String| Signal {
            unit: unit_of(&name).unwrap().into(),
            name,
            min: -0.5,
            max: 0.5,
        };
        PolicyMetadata {
            metadata_version: METADATA_VERSION,
            model_kind: 2,
            schema_version: 1,
            policy_period_s: 0.02,
            horizon_s: 0.02,
            input_mean_over_period: true,
            inputs: ["angle", "velocity", "reaction_torque"]
                .iter()
                .flat_map(|q| (0..3).map(move |j| format!("slave.{q}[{j}]")))
                .map(sig)
                .collect(),
            outputs: kind_outputs(2).unwrap().into_iter().map(sig).collect(),
            data_hash: "test".into(),
            hidden_size: 4,
            num_layers: 1,
            chunk: None,
        }
    }

    #[test]
    fn the_committed_schema_lists_the_records_fields_and_requires_those_without_a_default() {
        let schema: serde_json::Value = serde_json::from_str(SCHEMA_JSON).unwrap();
        let record = serde_json::to_value(model2_metadata()).unwrap();
        let keys = |v: &serde_json::Value| -> Vec<String> {
            let mut k: Vec<String> = v.as_object().unwrap().keys().cloned().collect();
            k.sort();
            k
        };
        let mut written = keys(&record);
        written.push("metadata_version".into()); // not written while it is 1
        written.sort();
        assert_eq!(keys(&schema["properties"]), written);
        let mut required: Vec<String> = schema["required"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_str().unwrap().to_owned())
            .collect();
        required.sort();
        let optional = ["input_mean_over_period", "metadata_version"];
        let want: Vec<String> = written
            .into_iter()
            .filter(|k| !optional.contains(&k.as_str()))
            .collect();
        assert_eq!(required, want);
        // Every field the schema leaves optional parses when absent.
        let mut v = record.clone();
        for k in optional {
            v.as_object_mut().unwrap().remove(k);
        }
        let back: PolicyMetadata = serde_json::from_value(v).unwrap();
        assert_eq!(back.metadata_version, METADATA_VERSION);
        assert_eq!(
            keys(&schema["$defs"]["signal"]["properties"]),
            keys(&record["inputs"][0])
        );
        assert_eq!(schema["properties"]["metadata_version"]["const"], 1);
    }

    fn model3_metadata() -> PolicyMetadata {
        PolicyMetadata {
            metadata_version: CHUNKED_METADATA_VERSION,
            model_kind: 3,
            policy_period_s: 0.01,
            horizon_s: 0.01,
            chunk: Some(ChunkShape {
                window_steps: 10,
                chunk_steps: 10,
            }),
            ..model2_metadata()
        }
    }

    #[test]
    fn the_layout_2_schema_lists_a_model_3_records_fields() {
        let schema: serde_json::Value = serde_json::from_str(SCHEMA_V2_JSON).unwrap();
        let record = serde_json::to_value(model3_metadata()).unwrap();
        assert_eq!(record["metadata_version"], 2, "layout 2 is written out");
        let mut written: Vec<String> = record.as_object().unwrap().keys().cloned().collect();
        written.sort();
        let mut listed: Vec<String> = schema["properties"]
            .as_object()
            .unwrap()
            .keys()
            .cloned()
            .collect();
        listed.sort();
        assert_eq!(listed, written);
        let mut chunk: Vec<&String> = schema["properties"]["chunk"]["properties"]
            .as_object()
            .unwrap()
            .keys()
            .collect();
        chunk.sort();
        assert_eq!(chunk, ["chunk_steps", "window_steps"]);
        let back: PolicyMetadata = serde_json::from_value(record).unwrap();
        assert_eq!(back, model3_metadata());
        assert_eq!(contract_problems(&back), vec![]);
        // The LSTMs' records stay in layout 1, without chunk.
        let lstm = serde_json::to_value(model2_metadata()).unwrap();
        assert!(lstm.get("chunk").is_none() && lstm.get("metadata_version").is_none());
        assert_eq!(metadata_version_for(2), METADATA_VERSION);
        assert_eq!(metadata_version_for(3), CHUNKED_METADATA_VERSION);
    }

    #[test]
    fn a_chunk_belongs_to_model_3_in_layout_2_only() {
        type Break = fn(&mut PolicyMetadata);
        let broken: [(&str, Break); 4] = [
            ("model_kind is 3 but the record has no chunk", |m| {
                m.chunk = None
            }),
            ("model_kind 3 needs layout 2", |m| m.metadata_version = 1),
            ("must be at least 1", |m| {
                m.chunk = Some(ChunkShape {
                    window_steps: 0,
                    chunk_steps: 10,
                })
            }),
            ("an LSTM (model_kind 1 or 2) has no chunk", |m| {
                m.model_kind = 2
            }),
        ];
        for (expect, brk) in broken {
            let mut m = model3_metadata();
            brk(&mut m);
            let found = contract_problems(&m);
            assert_eq!(found.len(), 1, "{expect}: {found:?}");
            assert!(
                found[0].to_string().contains(expect),
                "{expect}: {}",
                found[0]
            );
            assert!(!found[0].fix().is_empty());
        }
    }

    #[test]
    fn an_unknown_field_is_refused_rather_than_ignored() {
        let mut v = serde_json::to_value(model2_metadata()).unwrap();
        v["input_mean_over_periods"] = true.into();
        let e = serde_json::from_value::<PolicyMetadata>(v).unwrap_err();
        assert!(e.to_string().contains("input_mean_over_periods"), "{e}");
    }

    #[test]
    fn each_contract_problem_is_found_for_its_own_reason() {
        assert_eq!(contract_problems(&model2_metadata()), vec![]);
        type Break = fn(&mut PolicyMetadata);
        let broken: [(&str, Break); 9] = [
            ("is in 'deg', but the runtime's value is in 'rad'", |m| {
                m.inputs[0].unit = "deg".into()
            }),
            ("output 'master.velocity[0]' is in 'rad'", |m| {
                m.outputs[3].unit = "rad".into()
            }),
            ("has the range [0.5, 0.5]", |m| m.inputs[4].min = 0.5),
            (
                "output 0 is 'master.velocity[0]', not 'master.angle[0]', output 3 is 'master.angle[0]', not 'master.velocity[0]': a model 2 outputs",
                |m| m.outputs.swap(0, 3),
            ),
            ("8 outputs, but a model 2 outputs 9", |m| {
                m.outputs.pop();
            }),
            ("model_kind is 4", |m| m.model_kind = 4),
            ("policy_period_s is 0 s", |m| m.policy_period_s = 0.0),
            ("hidden_size is 0", |m| m.hidden_size = 0),
            ("metadata_version is 3", |m| m.metadata_version = 3),
        ];
        for (expect, brk) in broken {
            let mut m = model2_metadata();
            brk(&mut m);
            let found = contract_problems(&m);
            assert_eq!(found.len(), 1, "{expect}: {found:?}");
            assert!(
                found[0].to_string().contains(expect),
                "{expect}: {}",
                found[0]
            );
            assert!(!found[0].fix().is_empty());
        }
    }
}
