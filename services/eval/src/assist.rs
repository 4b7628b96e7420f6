//! Correction rounds in virtual time (DAgger with a virtual operator): assisted runs of a
//! policy ([`crate::trial::Pilot::Assist`]) with the virtual corrector on the master, each
//! written as a correction episode in the logger's format (device samples, ground truth, torque
//! commands, control states with their `OPERATOR_INTERVENED` spans, and the policy commands or
//! chunks as they reached control), for `bilateral train --corrections`.
//!
//! A run in which the corrector never took over teaches nothing (the data set refuses it), so
//! it is reported and not written.

use crate::conditions::Conditions;
use crate::trial::{run_trial_observed, Pilot, TrialObserver, TrialOutcome, TrialSettings};
use control::chunk_blend::Chunk;
use harness::record::{finish_virtual_time, write_tick};
use inference::PolicyRunner;
use logger::episode::{EpisodeError, EpisodeFile, WriterSettings};
use shared::frames::{control_flags, PolicyCommand};
use shared::Config;
use std::path::{Path, PathBuf};

/// Why a correction round failed.
#[derive(Debug, thiserror::Error)]
pub enum AssistError {
    /// The policy.
    #[error(transparent)]
    Step(#[from] inference::StepError),
    /// Writing an episode.
    #[error(transparent)]
    Episode(#[from] EpisodeError),
}

/// One assisted run.
#[derive(Debug, Clone, PartialEq)]
pub struct AssistedRun {
    /// What it did (with its interventions and takeovers).
    pub outcome: TrialOutcome,
    /// Ticks the controller marked as the operator's correction.
    pub marked_ticks: u64,
    /// The correction episode written, none if the corrector never took over.
    pub episode: Option<PathBuf>,
}

/// Writes a trial as an episode as it runs; the first write error is kept and ends the writing.
struct Recorder {
    file: EpisodeFile,
    failure: Option<EpisodeError>,
    marked: u64,
}

impl Recorder {
    fn write(&mut self, f: impl FnOnce(&mut EpisodeFile) -> Result<(), EpisodeError>) {
        if self.failure.is_none() {
            self.failure = f(&mut self.file).err();
        }
    }
}

impl TrialObserver for Recorder {
    fn tick(&mut self, tick: &harness::Tick) {
        if tick.state.flags & control_flags::OPERATOR_INTERVENED != 0 {
            self.marked += 1;
        }
        self.write(|file| write_tick(file, tick));
    }

    fn command(&mut self, command: &PolicyCommand, arrival_ns: u64) {
        self.write(|file| file.writer().write(command, arrival_ns));
    }

    fn chunk(&mut self, chunk: &Chunk, arrival_ns: u64) {
        self.write(|file| file.writer().write(chunk, arrival_ns));
    }
}

/// Runs `runner` assisted at `angle_deg` with `seed` under `conditions` for `seconds`, and
/// writes the run as episode `name` in `dir` if the corrector took over (else removes it).
#[allow(clippy::too_many_arguments)]
pub fn assisted_run(
    config: &Config,
    runner: &mut PolicyRunner,
    angle_deg: f64,
    seed: u64,
    conditions: Conditions,
    seconds: f64,
    dir: &Path,
    name: &str,
) -> Result<AssistedRun, AssistError> {
    let settings = WriterSettings::from_config(&config.logger);
    let mut recorder = Recorder {
        file: EpisodeFile::create(dir, name, settings)?,
        failure: None,
        marked: 0,
    };
    let trial = TrialSettings {
        seconds,
        conditions,
    };
    let outcome = run_trial_observed(
        config,
        Pilot::Assist(runner),
        angle_deg,
        seed,
        &trial,
        &mut recorder,
    )?;
    if let Some(e) = recorder.failure {
        return Err(e.into());
    }
    let written = finish_virtual_time(recorder.file, name, seconds, config.control.period_s)?;
    let episode = if recorder.marked > 0 {
        Some(written)
    } else {
        let _ = std::fs::remove_file(&written);
        None
    };
    Ok(AssistedRun {
        outcome,
        marked_ticks: recorder.marked,
        episode,
    })
}
