//! The frames of run-time model swaps: [`ModelRequest`] (`bilateral model load` to the inference
//! process) and [`ModelStatus`] (the inference process's answer and its running model, published
//! on every change and kept as the topic's history, so `bilateral model show` reads it at any
//! time). Paths and reasons travel as zero-padded UTF-8 in fixed arrays, so the frames stay
//! fixed-size plain data like every other frame.

use crate::frames::FrameHeader;
use crate::units::Nanos;
use bytemuck::{Pod, Zeroable};
use iceoryx2::prelude::ZeroCopySend;

/// Bytes of a path in a frame.
pub const PATH_BYTES: usize = 256;
/// Bytes of a reason in a frame.
pub const REASON_BYTES: usize = 384;

/// Values of [`ModelStatus::result`].
pub mod model_result {
    /// No request handled yet (the status describes the model loaded at start, if any).
    pub const NONE: u32 = 0;
    /// The request's model was checked and is running.
    pub const LOADED: u32 = 1;
    /// The request's model was refused; the running model (if any) is unchanged.
    pub const REJECTED: u32 = 2;
}

/// Asks the inference process to load a model.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, Pod, Zeroable)]
#[type_name("bilateral.ModelRequest.v1")]
pub struct ModelRequest {
    /// Sequence number, timestamp, schema version.
    pub header: FrameHeader,
    /// Chosen by the caller to recognise its answer (identifier).
    pub request_id: u64,
    /// Absolute path of the ONNX file, UTF-8, zero-padded (text).
    pub path: [u8; PATH_BYTES],
}

impl ModelRequest {
    /// A request to load `path` (at most [`PATH_BYTES`] bytes).
    pub fn load(stamp_ns: Nanos, request_id: u64, path: &str) -> Result<Self, TextFieldError> {
        Ok(Self {
            header: FrameHeader::new(request_id, stamp_ns),
            request_id,
            path: to_fixed(path, "path")?,
        })
    }

    /// The requested path.
    pub fn path(&self) -> &str {
        from_fixed(&self.path)
    }
}

/// The inference process's running model and the outcome of the last request.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, Pod, Zeroable)]
#[type_name("bilateral.ModelStatus.v1")]
pub struct ModelStatus {
    /// Sequence number, timestamp, schema version.
    pub header: FrameHeader,
    /// `request_id` of the last request handled; 0 before any (identifier).
    pub request_id: u64,
    /// Identity of the running model, as in `PolicyCommand::model_hash`; 0: none (identity).
    pub model_hash: u64,
    /// Monotonic time the running model started (ns).
    pub since_ns: Nanos,
    /// Wall-clock time the running model started, since the Unix epoch (ms).
    pub since_unix_ms: u64,
    /// Kind of the running model (`frames::model_kind`), 0: none (enumeration).
    pub model_kind: u32,
    /// One of [`model_result`], for `request_id` (enumeration).
    pub result: u32,
    /// The running model's file, UTF-8, zero-padded (text).
    pub path: [u8; PATH_BYTES],
    /// Why the last request was refused, UTF-8, zero-padded; empty otherwise (text).
    pub reason: [u8; REASON_BYTES],
}

impl Default for ModelStatus {
    fn default() -> Self {
        Self {
            header: FrameHeader::default(),
            request_id: 0,
            model_hash: 0,
            since_ns: 0,
            since_unix_ms: 0,
            model_kind: 0,
            result: model_result::NONE,
            path: [0; PATH_BYTES],
            reason: [0; REASON_BYTES],
        }
    }
}

impl ModelStatus {
    /// The running model's file.
    pub fn path(&self) -> &str {
        from_fixed(&self.path)
    }

    /// The reason of a refusal.
    pub fn reason(&self) -> &str {
        from_fixed(&self.reason)
    }

    /// Sets the reason, cut at [`REASON_BYTES`] on a character boundary.
    pub fn set_reason(&mut self, reason: &str) {
        self.reason = truncated(reason);
    }

    /// Sets the path, cut at [`PATH_BYTES`] on a character boundary.
    pub fn set_path(&mut self, path: &str) {
        self.path = truncated(path);
    }
}

/// A text that cannot go into a frame's fixed-size field.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum TextFieldError {
    /// Longer than the field.
    #[error("{what} is {len} bytes, at most {max} fit in a frame: {text}")]
    TooLong {
        /// Which field.
        what: &'static str,
        /// Its length (bytes).
        len: usize,
        /// The field's size (bytes).
        max: usize,
        /// The text.
        text: String,
    },
    /// Contains a NUL byte, which ends the field's text.
    #[error("{what} contains a NUL byte")]
    Nul {
        /// Which field.
        what: &'static str,
    },
}

fn to_fixed<const N: usize>(text: &str, what: &'static str) -> Result<[u8; N], TextFieldError> {
    if text.len() > N {
        return Err(TextFieldError::TooLong {
            what,
            len: text.len(),
            max: N,
            text: text.to_owned(),
        });
    }
    if text.contains('\0') {
        return Err(TextFieldError::Nul { what });
    }
    let mut out = [0u8; N];
    out[..text.len()].copy_from_slice(text.as_bytes());
    Ok(out)
}

fn truncated<const N: usize>(text: &str) -> [u8; N] {
    let mut end = text.len().min(N);
    while !text.is_char_boundary(end) {
        end -= 1;
    }
    let mut out = [0u8; N];
    out[..end].copy_from_slice(&text.as_bytes()[..end]);
    out
}

fn from_fixed(bytes: &[u8]) -> &str {
    let end = bytes.iter().position(|b| *b == 0).unwrap_or(bytes.len());
    match std::str::from_utf8(&bytes[..end]) {
        Ok(s) => s,
        // Cut inside a character by a foreign writer: keep the valid part.
        Err(e) => std::str::from_utf8(&bytes[..e.valid_up_to()]).unwrap_or(""),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::mem::size_of;

    #[test]
    fn requests_carry_their_path() {
        let r = ModelRequest::load(5, 42, "/srv/models/model2.onnx").unwrap();
        assert_eq!((r.path(), r.request_id), ("/srv/models/model2.onnx", 42));
        assert!(ModelRequest::load(5, 1, &"x".repeat(PATH_BYTES + 1)).is_err());
        assert!(ModelRequest::load(5, 1, "a\0b").is_err());
    }

    #[test]
    fn long_reasons_are_cut_on_a_character_boundary() {
        let mut s = ModelStatus::default();
        s.set_reason(&"é".repeat(REASON_BYTES));
        assert_eq!(s.reason().len(), REASON_BYTES);
        assert!(s.reason().chars().all(|c| c == 'é'));
        s.set_reason("not ONNX");
        assert_eq!(s.reason(), "not ONNX");
    }

    #[test]
    fn layouts_have_no_padding() {
        assert_eq!(size_of::<ModelRequest>(), 24 + 8 + PATH_BYTES);
        assert_eq!(
            size_of::<ModelStatus>(),
            24 + 4 * 8 + 2 * 4 + PATH_BYTES + REASON_BYTES
        );
    }
}
