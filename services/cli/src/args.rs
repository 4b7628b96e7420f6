//! The checks the commands share that clap cannot make while parsing: an input file that must
//! exist, an episode name the logger takes. Each command's `check` uses them before it starts
//! anything (exit code 2, the message naming the argument). Ranges are clap value parsers
//! (`shared::arg_range`).

use crate::error::CliError;
use std::path::Path;

/// A day (s): the longest a run may be asked to last (`shared::arg_range::seconds_within`'s
/// bound for the commands' lengths).
pub(crate) const DAY: f64 = 86_400.0;

/// `path`, given as `what`, exists.
pub(crate) fn existing(what: &str, path: &Path) -> Result<(), CliError> {
    if path.exists() {
        Ok(())
    } else {
        Err(CliError::bad_input(format!(
            "{what} {}: no such file or directory",
            path.display()
        )))
    }
}

/// `name` is an episode name the logger takes.
pub(crate) fn episode_name(name: &str) -> Result<(), CliError> {
    shared::frames::EpisodeRequest::start(0, 0, name, 0)
        .map(|_| ())
        .map_err(|e| CliError::bad_input(e.to_string()))
}
