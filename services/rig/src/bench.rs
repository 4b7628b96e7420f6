//! A bench's launch plan and its start and stop: which services a run needs with which
//! arguments ([`Plan`], [`launches`]), starting them in order with the readiness wait between
//! (the device, which starts the clock, last), and stopping them device first.

use crate::health::wait_ready;
use crate::process::{self, Launch, Running, Service, SuperviseError};
use std::path::Path;
use std::time::Duration;

/// How long to wait for a service to report health after it starts: a bound on a hung start,
/// generous because a loaded machine can take seconds to open a large model (the fault
/// matrix's 3x2048 LSTM took more than 10 s with both cores busy).
pub const READY_TIMEOUT: Duration = Duration::from_secs(30);
/// How long a service may take to exit after SIGTERM before it is killed.
pub const STOP_GRACE: Duration = Duration::from_secs(5);

/// What a bench runs.
#[derive(Debug, Clone, Copy, Default)]
pub struct Plan<'a> {
    /// Control mode: teleop, model1, model2, assist or hold.
    pub mode: &'a str,
    /// Seed of the simulated operator's demonstration (or of the start point).
    pub seed: Option<u64>,
    /// Ruler inclination (degrees).
    pub angle: Option<f64>,
    /// Directory of the logger's episodes.
    pub out: Option<&'a Path>,
    /// Episode to record at once, with its length in device samples (0: until stopped).
    pub episode: Option<(&'a str, u64)>,
    /// Policy for an autonomous run: adds the inference process, and nobody holds the master.
    pub model: Option<&'a Path>,
    /// Adds the live viewer (`bilateral-view`).
    pub view: bool,
}

/// The launches of a bench in start order: logger, control, inference (with a model), the
/// viewer (if asked for), device.
pub fn launches(plan: &Plan) -> Vec<Launch> {
    let mut logger = Launch::new(Service::Logger, &[]);
    if let Some(out) = plan.out {
        logger
            .args
            .extend(["--out".into(), out.display().to_string()]);
    }
    if let Some((name, ticks)) = plan.episode {
        logger.args.extend([
            "--episode".into(),
            name.into(),
            "--ticks".into(),
            ticks.to_string(),
        ]);
    }
    let control = Launch::new(Service::Control, &["--mode", plan.mode]);
    let mut device = Launch::new(Service::Device, &[]);
    if let Some(seed) = plan.seed {
        device.args.extend(["--seed".into(), seed.to_string()]);
    }
    if let Some(angle) = plan.angle {
        device.args.extend(["--angle".into(), angle.to_string()]);
    }
    let mut out = vec![logger, control];
    if let Some(model) = plan.model {
        let model = model.display().to_string();
        out.push(Launch::new(Service::Inference, &["--model", &model]));
        // Assisted runs: the corrector holds the master; autonomous ones: nobody does.
        device.args.push(if plan.mode == "assist" {
            "--corrector".into()
        } else {
            "--nobody".into()
        });
    }
    if plan.view {
        let mut view = Launch::new(Service::View, &[]);
        if let Some(angle) = plan.angle {
            view.args.extend(["--angle".into(), angle.to_string()]);
        }
        out.push(view);
    }
    out.push(device);
    out
}

/// The launches a failed service of the bench is started again with: as [`launches`], but the
/// logger idle (the episode it was recording is not restarted over).
pub fn restart_launches(plan: &Plan) -> Vec<Launch> {
    launches(&Plan {
        episode: None,
        ..*plan
    })
}

/// Starts a bench: every launch but the last, waits for their health, then the last (the
/// device, which starts the clock) and waits for its health. On failure everything started is
/// stopped again.
pub fn start_bench(
    launches: &[Launch],
    prefix: &str,
    config: Option<&Path>,
    log: Option<&Path>,
) -> Result<Vec<Running>, SuperviseError> {
    let mut running = Vec::new();
    let result = (|| {
        let (last, first) = launches.split_last().ok_or(SuperviseError::Nothing)?;
        for l in first {
            running.push(process::start(l, prefix, config, log)?);
        }
        let ids: Vec<u32> = first.iter().map(|l| l.service.health_id()).collect();
        wait_ready(prefix, &ids, READY_TIMEOUT)?;
        running.push(process::start(last, prefix, config, log)?);
        wait_ready(prefix, &[last.service.health_id()], READY_TIMEOUT)
    })();
    match result {
        Ok(()) => Ok(running),
        Err(e) => {
            stop_bench(&mut running);
            Err(e)
        }
    }
}

/// Stops the bench: device first, logger last.
pub fn stop_bench(running: &mut [Running]) {
    running.reverse();
    for (service, status) in process::stop_all(running, STOP_GRACE) {
        match status {
            Some(s) if s.success() => {}
            Some(s) => tracing::warn!("{} exited with {s}", service.binary()),
            None => tracing::warn!("{} did not report its exit", service.binary()),
        }
    }
}
