//! Recording a teleoperation demonstration in virtual time into an episode file of exactly the
//! format the logger writes in real time (same channels, schemas, summary keys; `clock` says
//! `virtual-time`). Health frames, which only running services publish, are absent.

use crate::metrics::Report;
use crate::teleop;
use crate::Tick;
use logger::episode::{summary_metadata, EpisodeError, EpisodeFile, SummaryFacts, WriterSettings};
use shared::units::nanos_from_seconds;
use shared::Config;
use std::path::{Path, PathBuf};

/// Writes one tick's frames (device sample, ground truth, torque command, control state, in
/// that order, each at the sample's stamp), as the logger records them.
pub fn write_tick(file: &mut EpisodeFile, tick: &Tick) -> Result<(), EpisodeError> {
    let t = tick.sample.header.stamp_ns;
    let w = file.writer();
    w.write(&tick.sample, t)?;
    w.write(&tick.truth, t)?;
    w.write(&tick.command, t)?;
    w.write(&tick.state, t)
}

/// Finishes `file`, a run of `seconds` in virtual time at control period `period_s` recorded
/// as `name`, with the summary the logger writes (`clock` = `virtual-time`).
pub fn finish_virtual_time(
    file: EpisodeFile,
    name: &str,
    seconds: f64,
    period_s: f64,
) -> Result<PathBuf, EpisodeError> {
    let ticks = (seconds / period_s).round() as u64;
    let facts = SummaryFacts {
        name: name.to_owned(),
        ticks_requested: ticks,
        first_device_seq: Some(0),
        started_ns: 0,
        stopped_ns: ticks * nanos_from_seconds(period_s),
        clock: "virtual-time",
        ..SummaryFacts::default()
    };
    let meta = summary_metadata(&facts, |c| file.count(c));
    file.finish(meta)
}

/// Runs demonstration `seed` for `seconds` and writes it as episode `name` in `dir`.
/// Returns the finished file and the run's metrics.
pub fn record_episode(
    config: &Config,
    seed: u64,
    seconds: f64,
    dir: &Path,
    name: &str,
) -> Result<(PathBuf, Report), EpisodeError> {
    let settings = WriterSettings::from_config(&config.logger);
    let mut file = EpisodeFile::create(dir, name, settings)?;
    let mut failure = None;
    let report = teleop::run(config, seed, seconds, |tick| {
        if failure.is_some() {
            return;
        }
        let result = write_tick(&mut file, tick);
        if let Err(e) = result {
            failure = Some(e);
        }
    });
    if let Some(e) = failure {
        return Err(e);
    }
    Ok((
        finish_virtual_time(file, name, seconds, config.control.period_s)?,
        report,
    ))
}
