//! Reading an ONNX file's bytes back into a [`ModelProto`](super::proto::ModelProto), telling a
//! file that is not ONNX at all from one that was cut short, and reading the policy metadata.
//!
//! Protobuf has no magic number, so the top level of the message is walked first: every ONNX
//! writer (protobuf serialises fields in number order) starts with `ir_version` (field 1); a
//! file whose top-level fields are well-formed until a field runs past the end was truncated;
//! anything else is not an ONNX model.

use prost::Message;

use super::proto::ModelProto;
use crate::metadata::{PolicyMetadata, METADATA_KEY};

/// Why bytes are not a usable ONNX model.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ReadError {
    /// The bytes are not an ONNX `ModelProto`.
    #[error("not an ONNX model: {0}")]
    NotOnnx(String),
    /// The bytes start as an ONNX model but end in the middle of it.
    #[error("truncated ONNX model: {0}")]
    Truncated(String),
}

/// Why a model has no usable policy metadata.
#[derive(Debug, thiserror::Error)]
pub enum MetadataError {
    /// No `metadata_props` entry with key [`METADATA_KEY`].
    #[error(
        "no metadata_props entry '{METADATA_KEY}' (not exported by this project, or stripped)"
    )]
    Missing,
    /// The entry is not valid [`PolicyMetadata`] JSON.
    #[error("metadata_props '{METADATA_KEY}' is not valid policy metadata JSON: {0}")]
    Invalid(#[from] serde_json::Error),
}

enum Varint {
    Value(u64),
    /// The buffer ended inside the varint.
    End,
    /// Longer than 10 bytes.
    Bad,
}

fn varint(b: &[u8], pos: &mut usize) -> Varint {
    let mut v = 0u64;
    for shift in 0..10 {
        let Some(&byte) = b.get(*pos) else {
            return Varint::End;
        };
        *pos += 1;
        v |= u64::from(byte & 0x7f) << (7 * shift);
        if byte & 0x80 == 0 {
            return Varint::Value(v);
        }
    }
    Varint::Bad
}

/// Wire type of the `ModelProto` fields (0 varint, 2 length-delimited), `None` if unknown.
fn model_field_wire_type(field: u64) -> Option<u64> {
    match field {
        1 | 5 => Some(0),
        2 | 3 | 4 | 6 | 7 | 8 | 14 | 20 | 25 => Some(2),
        _ => None,
    }
}

/// Walks the top-level fields of `b` as a `ModelProto`.
fn check_structure(b: &[u8]) -> Result<(), ReadError> {
    use ReadError::{NotOnnx, Truncated};
    if b.is_empty() {
        return Err(NotOnnx("the file is empty".into()));
    }
    if b[0] != 0x08 {
        return Err(NotOnnx(format!(
            "it does not start with the ir_version field (first byte 0x{:02x}, expected 0x08)",
            b[0]
        )));
    }
    let (mut pos, mut has_graph) = (0usize, false);
    while pos < b.len() {
        let at = pos;
        let tag = match varint(b, &mut pos) {
            Varint::Value(t) => t,
            Varint::End => {
                return Err(Truncated(format!(
                    "the file ends inside a field tag at byte {at}"
                )))
            }
            Varint::Bad => return Err(NotOnnx(format!("malformed field tag at byte {at}"))),
        };
        let (field, wire) = (tag >> 3, tag & 7);
        if field == 0 || field > u64::from(u32::MAX >> 3) {
            return Err(NotOnnx(format!(
                "invalid field number {field} at byte {at}"
            )));
        }
        if let Some(expected) = model_field_wire_type(field) {
            if expected != wire {
                return Err(NotOnnx(format!(
                    "field {field} at byte {at} has wire type {wire}, ONNX's has {expected}"
                )));
            }
        }
        has_graph |= field == 7;
        let skip = match wire {
            0 => match varint(b, &mut pos) {
                Varint::Value(_) => 0,
                Varint::End => {
                    return Err(Truncated(format!(
                        "the file ends inside field {field} at byte {at}"
                    )))
                }
                Varint::Bad => {
                    return Err(NotOnnx(format!(
                        "malformed varint in field {field} at byte {at}"
                    )))
                }
            },
            1 => 8,
            5 => 4,
            2 => match varint(b, &mut pos) {
                Varint::Value(n) => n,
                Varint::End => {
                    return Err(Truncated(format!(
                        "the file ends inside the length of field {field} at byte {at}"
                    )))
                }
                Varint::Bad => {
                    return Err(NotOnnx(format!(
                        "malformed length of field {field} at byte {at}"
                    )))
                }
            },
            _ => return Err(NotOnnx(format!("invalid wire type {wire} at byte {at}"))),
        };
        let left = (b.len() - pos) as u64;
        if skip > left {
            return Err(Truncated(format!(
                "field {field} at byte {at} needs {skip} bytes but the file ends after {left} (file is {} bytes)",
                b.len()
            )));
        }
        pos += skip as usize;
    }
    if !has_graph {
        return Err(NotOnnx("it has no graph".into()));
    }
    Ok(())
}

/// Decodes `bytes` as an ONNX model, telling "not ONNX" from "truncated".
pub fn read_model(bytes: &[u8]) -> Result<ModelProto, ReadError> {
    check_structure(bytes)?;
    ModelProto::decode(bytes)
        .map_err(|e| ReadError::NotOnnx(format!("protobuf decoding failed: {e}")))
}

/// The [`PolicyMetadata`] stored in `model`'s `metadata_props`.
pub fn policy_metadata(model: &ModelProto) -> Result<PolicyMetadata, MetadataError> {
    let entry = model
        .metadata_props
        .iter()
        .find(|p| p.key.as_deref() == Some(METADATA_KEY))
        .ok_or(MetadataError::Missing)?;
    Ok(serde_json::from_str(entry.value.as_deref().unwrap_or(""))?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn structure_is_classified() {
        assert!(matches!(check_structure(b""), Err(ReadError::NotOnnx(_))));
        assert!(matches!(
            check_structure(b"hello"),
            Err(ReadError::NotOnnx(_))
        ));
        // ir_version 8, then field 7 (graph) claiming 5 bytes with 2 present.
        assert!(matches!(
            check_structure(&[0x08, 0x08, 0x3a, 0x05, 0, 0]),
            Err(ReadError::Truncated(_))
        ));
        assert!(matches!(
            check_structure(&[0x08, 0x08]),
            Err(ReadError::NotOnnx(_))
        ));
        assert_eq!(check_structure(&[0x08, 0x08, 0x3a, 0x00]), Ok(()));
        // ir_version as a length-delimited field.
        assert!(matches!(
            check_structure(&[0x08, 0x08, 0x0a, 0x00]),
            Err(ReadError::NotOnnx(_))
        ));
    }
}
