//! `bilateral`'s own log lines (a restart, a warning): written to stderr at once, or, while
//! a live console is shown, held and printed above its block whole lines at a time, so the
//! block stays whole at the bottom of the terminal.

use std::io::{IsTerminal, Write};
use std::sync::Mutex;

/// `bilateral`'s own log lines while they are held (`None`: written to stderr at once).
static HELD: Mutex<Option<Vec<u8>>> = Mutex::new(None);

pub(super) fn hold() {
    let mut held = HELD.lock().unwrap_or_else(|e| e.into_inner());
    held.get_or_insert_with(Vec::new);
}

/// The complete lines held so far (a partial last line stays held).
pub(super) fn take() -> Vec<u8> {
    let mut held = HELD.lock().unwrap_or_else(|e| e.into_inner());
    let Some(buf) = held.as_mut() else {
        return Vec::new();
    };
    match buf.iter().rposition(|&b| b == b'\n') {
        Some(end) => buf.drain(..=end).collect(),
        None => Vec::new(),
    }
}

pub(super) fn release() {
    let rest = HELD.lock().unwrap_or_else(|e| e.into_inner()).take();
    if let Some(rest) = rest.filter(|r| !r.is_empty()) {
        let mut err = std::io::stderr().lock();
        let _ = err.write_all(&rest);
        let _ = err.flush();
    }
}

/// The writer of `bilateral`'s own log lines: stderr, or the held lines while a live console
/// is shown.
struct Routed;

impl Write for Routed {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let mut held = HELD.lock().unwrap_or_else(|e| e.into_inner());
        match held.as_mut() {
            Some(h) => {
                h.extend_from_slice(buf);
                Ok(buf.len())
            }
            None => {
                drop(held);
                std::io::stderr().write(buf)
            }
        }
    }

    fn flush(&mut self) -> std::io::Result<()> {
        std::io::stderr().flush()
    }
}

/// `bilateral`'s logging: as every service's ([`shared::process::init_logging`]: `RUST_LOG`,
/// default `info`, to stderr, colour only on a terminal), but written at once, through the
/// console's hold while its live lines are shown.
pub fn init_logging() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(|| Routed)
        .with_ansi(std::io::stderr().is_terminal())
        .with_target(false)
        .try_init();
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn held_log_lines_come_out_whole_lines_at_a_time() {
        hold();
        let mut w = Routed;
        w.write_all(b"one\ntw").unwrap();
        assert_eq!(take(), b"one\n");
        assert_eq!(take(), b"");
        w.write_all(b"o\n").unwrap();
        assert_eq!(take(), b"two\n");
        *HELD.lock().unwrap() = None;
    }
}
