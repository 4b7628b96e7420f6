//! `bilateral eval --through-processes` and `--parity`: an evaluation's trials in real time
//! through the real processes (device, control, inference, logger under the supervisor `up`
//! uses), each in the world the virtual-time trial of the same seed draws
//! ([`eval::conditions::draw`]: the ruler's placement, friction, the slave's plant, the encoder
//! noise and the start pose, written into the trial's config file), measured from its episode
//! as the virtual-time trial is from its ticks ([`eval::episode_trace`]). The policy's latency
//! is the processes' own; the command's moment is the same in both (`control::policy_schedule`).

use anyhow::Context;
use eval::suite::TrialRunner;
use eval::trial::{TrialOutcome, TrialSettings};
use rig::supervisor::{Env, Supervisor};
use rig::topology::{Plan, Topology};
use shared::shutdown::Shutdown;
use shared::Config;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// Runs model trials through the processes, one bench per trial under a prefix of its own.
pub struct Processes {
    /// Where each trial's config, episode and service log go.
    dir: PathBuf,
    /// Trials run so far (numbers the prefixes and files).
    count: u64,
    /// The prefix every trial's own starts with.
    prefix: String,
    /// Raised on SIGINT/SIGTERM: the trial running stops, and the evaluation with it.
    shutdown: Shutdown,
}

impl Processes {
    /// A runner keeping its trials' files in `dir`, under prefixes starting with `prefix`.
    pub fn new(dir: &Path, prefix: &str, shutdown: Shutdown) -> anyhow::Result<Self> {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
        Ok(Self {
            dir: dir.to_path_buf(),
            count: 0,
            prefix: format!("{prefix}eval{}_", std::process::id()),
            shutdown,
        })
    }

    fn trial(
        &mut self,
        base: &Config,
        model: &Path,
        angle_deg: f64,
        seed: u64,
        settings: &TrialSettings,
    ) -> anyhow::Result<TrialOutcome> {
        self.count += 1;
        let (mut config, _start, draws) =
            eval::conditions::draw(base, &settings.conditions, angle_deg, seed);
        let prefix = format!("{}{}_", self.prefix, self.count);
        config.runtime.prefix = prefix.clone();
        // The trial's commands expire as the evaluation's do.
        config.inference.expiry_s = settings.conditions.expiry_s;
        config.validate()?;
        let name = format!(
            "trial-{}-{angle_deg}deg-seed{seed}",
            eval::suite::family(model)
        );
        let config_path = self.dir.join(format!("{name}.toml"));
        std::fs::write(&config_path, toml::to_string(&config)?)
            .with_context(|| format!("cannot write {}", config_path.display()))?;
        let episode_path = self.dir.join(format!("{name}.mcap"));
        let _ = std::fs::remove_file(&episode_path);
        let log = self.dir.join(format!("{name}.log"));
        let (model, mode) = crate::autonomous::model_and_mode_of(model)?;
        let ticks = (settings.seconds / config.control.period_s).round() as u64;
        let plan = Plan {
            mode,
            // The world, the start pose and the noise are the trial's, in its config.
            seed: None,
            angle: None,
            out: Some(&self.dir),
            episode: Some((&name, ticks)),
            model: Some(&model),
            view: false,
        };
        let mut bench = Supervisor::start(
            Topology::local(&plan),
            Env::local(&prefix, Some(&config_path), Some(&log)),
        )
        .with_context(|| format!("service logs in {}", log.display()))?;
        // Bounded: the episode's length and a generous margin for a loaded host.
        let limit = Instant::now() + Duration::from_secs_f64(settings.seconds + 30.0);
        let gave_up = bench.supervise_until(&self.shutdown, || {
            episode_path.exists() || Instant::now() >= limit
        });
        let restarts = bench.restarts_text();
        bench.stop();
        shared::ipc::remove_prefix_files(&prefix);
        if let Some(reason) = gave_up {
            anyhow::bail!("{reason} (service logs in {})", log.display());
        }
        if self.shutdown.requested() {
            anyhow::bail!("interrupted");
        }
        let episode = logger::reader::read_episode(&episode_path).with_context(|| {
            format!(
                "the trial was not recorded in {} (service logs in {}{})",
                episode_path.display(),
                log.display(),
                if restarts.is_empty() {
                    String::new()
                } else {
                    format!("; {restarts}")
                }
            )
        })?;
        let mut o = eval::episode_trace::outcome(&config, &episode, seed);
        o.angle_deg = angle_deg;
        o.draws = Some(draws);
        Ok(o)
    }
}

impl TrialRunner for Processes {
    fn run(
        &mut self,
        base: &Config,
        model: &Path,
        angle_deg: f64,
        seed: u64,
        settings: &TrialSettings,
    ) -> Result<TrialOutcome, eval::suite::TrialError> {
        // The whole chain of causes in one message: the suite's error shows it as the reason.
        self.trial(base, model, angle_deg, seed, settings)
            .map_err(|e| format!("{e:#}").into())
    }
}
