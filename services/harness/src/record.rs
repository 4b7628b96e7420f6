//! Recording a teleoperation demonstration in virtual time into an episode file of exactly the
//! format the logger writes in real time (same channels, schemas, summary keys; `clock` says
//! `virtual-time`). Health frames, which only running services publish, are absent.

use crate::metrics::Report;
use crate::teleop;
use logger::episode::{summary_metadata, EpisodeError, EpisodeFile, SummaryFacts, WriterSettings};
use shared::units::nanos_from_seconds;
use shared::Config;
use std::path::{Path, PathBuf};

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
        let t = tick.sample.header.stamp_ns;
        let w = file.writer();
        let result = w
            .write(&tick.sample, t)
            .and_then(|_| w.write(&tick.truth, t))
            .and_then(|_| w.write(&tick.command, t))
            .and_then(|_| w.write(&tick.state, t));
        if let Err(e) = result {
            failure = Some(e);
        }
    });
    if let Some(e) = failure {
        return Err(e);
    }
    let ticks = (seconds / config.control.period_s).round() as u64;
    let facts = SummaryFacts {
        name: name.to_owned(),
        ticks_requested: ticks,
        first_device_seq: Some(0),
        started_ns: 0,
        stopped_ns: ticks * nanos_from_seconds(config.control.period_s),
        clock: "virtual-time",
        ..SummaryFacts::default()
    };
    let meta = summary_metadata(&facts, |c| file.count(c));
    Ok((file.finish(meta)?, report))
}
