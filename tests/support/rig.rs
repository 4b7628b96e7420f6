//! A two-sided rig of its own for a test (the policy on another machine, or master and slave
//! on two): a private lab prefix and scratch directory, the services' log, the episode the lab
//! records, and nothing of either prefix left in /dev/shm however the test ends.

use ::lab::remote::{RemoteRig, RigError};
use shared::Config;
use std::path::{Path, PathBuf};
use std::time::Duration;

/// A running rig and where its files go.
pub struct Rig {
    rig: Option<RemoteRig>,
    dir: tempfile::TempDir,
    name: &'static str,
    /// The lab's prefix (the far side's begins with it).
    pub prefix: String,
}

impl Rig {
    /// Starts a rig recording the episode `name` under a prefix made of `tag` and `name`:
    /// `start` gets the bench configuration (with that prefix), the episodes' directory, the
    /// scratch directory and the log file.
    pub fn start(
        tag: &str,
        name: &'static str,
        start: impl FnOnce(&Config, &Path, &Path, &Path) -> Result<RemoteRig, RigError>,
    ) -> Self {
        let dir = tempfile::Builder::new()
            .prefix(&format!("bilateral-{tag}-{name}-"))
            .tempdir()
            .unwrap();
        let mut config = Config::parse(super::BENCH_CONFIG, None).unwrap();
        config.runtime.prefix = format!("{tag}{}_{name}_", std::process::id());
        let log = dir.path().join("services.log");
        let episodes = dir.path().join("episodes");
        let rig = start(&config, &episodes, dir.path(), &log).unwrap_or_else(|e| {
            panic!(
                "{e}\n--- service log ---\n{}",
                std::fs::read_to_string(&log).unwrap_or_default()
            )
        });
        Self {
            rig: Some(rig),
            dir,
            name,
            prefix: config.runtime.prefix,
        }
    }

    /// The running rig.
    pub fn rig(&mut self) -> &mut RemoteRig {
        self.rig.as_mut().expect("running")
    }

    /// What the services wrote.
    pub fn log_text(&self) -> String {
        std::fs::read_to_string(self.dir.path().join("services.log")).unwrap_or_default()
    }

    /// Where the lab's logger writes the episode.
    pub fn episode_path(&self) -> PathBuf {
        self.dir
            .path()
            .join("episodes")
            .join(format!("{}.mcap", self.name))
    }

    /// Waits (at most `timeout`) for the episode, stops the rig and returns the episode's path.
    pub fn stop_when_recorded(&mut self, timeout: Duration) -> PathBuf {
        let path = self.episode_path();
        let ok = super::wait_for_file(&path, timeout);
        self.rig = None;
        assert!(ok, "no episode {}\n{}", path.display(), self.log_text());
        path
    }
}

impl Drop for Rig {
    /// Stops the rig (if still running) and leaves nothing of its prefixes in /dev/shm.
    fn drop(&mut self) {
        self.rig = None;
        shared::ipc::remove_prefix_files(&self.prefix);
    }
}
