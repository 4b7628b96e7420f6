//! The range checks the commands share: an input file that must exist, a length in seconds
//! within bounds, a count of at least one, an episode name the logger takes. Each command's
//! `check` uses them before it starts anything (exit code 2, the message naming the argument).

use crate::error::CliError;
use std::path::Path;

/// A day (s): the longest a run may be asked to last.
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

/// `value` (s), given as `what`, is finite, above 0 and within `min..=max`.
pub(crate) fn seconds(what: &str, value: f64, min: f64, max: f64) -> Result<(), CliError> {
    if value.is_finite() && value >= min && value <= max && value > 0.0 {
        Ok(())
    } else {
        Err(CliError::bad_input(format!(
            "{what} must be within {min}..={max} s and above 0, got {value}"
        )))
    }
}

/// `value`, given as `what`, is at least 1.
pub(crate) fn at_least_one(what: &str, value: u64) -> Result<(), CliError> {
    if value >= 1 {
        Ok(())
    } else {
        Err(CliError::bad_input(format!(
            "{what} must be at least 1, got 0"
        )))
    }
}

/// `name` is an episode name the logger takes.
pub(crate) fn episode_name(name: &str) -> Result<(), CliError> {
    shared::frames::EpisodeRequest::start(0, 0, name, 0)
        .map(|_| ())
        .map_err(|e| CliError::bad_input(e.to_string()))
}
