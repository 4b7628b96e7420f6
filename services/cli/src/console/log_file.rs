//! Where a run's output goes ([`Output`]: live lines, plain lines or `--verbose`), and the
//! file the services' logs go to in the run's directory.

use std::io::{IsTerminal, Write};
use std::path::{Path, PathBuf};

/// Where a run's output goes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Output {
    /// A terminal: the live lines, the service logs in a file.
    Live,
    /// No terminal: plain lines every 10 s and at the end, the service logs in a file.
    Plain,
    /// `--verbose`: no console, the service logs on the terminal.
    Verbose,
}

impl Output {
    /// [`Output::Verbose`] if asked for, else [`Output::Live`] if standard output is a
    /// terminal (and `TERM` is not `dumb`), else [`Output::Plain`].
    pub fn choose(verbose: bool) -> Self {
        let dumb = std::env::var("TERM").is_ok_and(|t| t == "dumb");
        if verbose {
            Output::Verbose
        } else if std::io::stdout().is_terminal() && !dumb {
            Output::Live
        } else {
            Output::Plain
        }
    }

    /// The services' log file, if they log to one ([`open_log`]).
    pub fn log_file(self, dir: &Path, name: &str, run: &str) -> anyhow::Result<Option<PathBuf>> {
        if self == Output::Verbose {
            return Ok(None);
        }
        Ok(Some(open_log(dir, name, run)?))
    }
}

/// Opens `dir/name` for the services' logs (`dir` created if need be; an existing file is
/// appended to) and writes a line that says which run's logs follow.
pub fn open_log(dir: &Path, name: &str, run: &str) -> anyhow::Result<PathBuf> {
    let path = dir.join(name);
    let unix = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    std::fs::create_dir_all(dir)
        .and_then(|()| {
            std::fs::OpenOptions::new()
                .create(true)
                .append(true)
                .open(&path)
        })
        .and_then(|mut f| writeln!(f, "== {run}, started at unix time {unix} =="))
        .map_err(|e| {
            crate::error::CliError::resource(format!(
                "cannot write the service log {}: {e}",
                path.display()
            ))
        })?;
    Ok(path)
}

/// `result`, its error saying where the services' logs are (if in a file): for a bench that
/// did not start, whose reason is in them.
pub fn pointing_to_log<T>(
    result: Result<T, rig::process::SuperviseError>,
    log: Option<&Path>,
) -> anyhow::Result<T> {
    match (result, log) {
        (Ok(v), _) => Ok(v),
        (Err(e), None) => Err(e.into()),
        (Err(e), Some(log)) => {
            Err(anyhow::Error::from(e).context(format!("the services' logs: {}", log.display())))
        }
    }
}

/// The first of `base.log`, `base-2.log`, ... that is not in `dir`.
pub fn free_log_name(dir: &Path, base: &str) -> String {
    std::iter::once(format!("{base}.log"))
        .chain((2..).map(|n| format!("{base}-{n}.log")))
        .find(|n| !dir.join(n).exists())
        .unwrap_or_else(|| format!("{base}.log"))
}
