//! The console of `up`, `up --autonomous` and `record`: one line per service (ticks, missed
//! ticks, lateness median/p99, restarts, and its state in words), read from the health
//! topic and the supervisor, while the services' full logs go to a file in the run's
//! directory ([`open_log`]).
//!
//! On a terminal the lines are redrawn in place four times a second ([`Frame`]: the cursor
//! goes up over the block and each line is rewritten), and `bilateral`'s own log lines (a
//! restart, a warning) are held meanwhile and printed above the block ([`init_logging`]), so
//! the block stays whole at the bottom. Without a terminal (CI, systemd, a pipe) the same lines
//! are printed plainly, without escape codes, every 10 s and once at the end. With `--verbose`
//! there is no console: the services log to the terminal as they did before it.
//!
//! The formatting ([`row`], [`render`], [`plain`]) and the redraw ([`Frame`]) are pure: they
//! return text and take the time as an argument; [`Console`] does the I/O.
//!
//! The parts: [`draw`] (the lines and their redraw, pure), [`log_file`] (where the services'
//! logs go), [`held_log`] (`bilateral`'s own log lines, held while the live lines are shown),
//! and here the [`Console`] that does the I/O and the [`SupervisedRun`] that starts a bench
//! with one, supervises it and stops it.

pub mod draw;
pub mod held_log;
pub mod log_file;

pub use draw::{plain, render, row, Frame, Row, SILENT_AFTER};
pub use held_log::init_logging;
pub use log_file::{free_log_name, open_log, pointing_to_log, Output};

use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::ipc;
use rig::process::Service;
use rig::supervisor::Supervisor;
use shared::frames::Health;
use shared::ipc::{Ipc, IpcError, HEALTH};
use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// How often the live lines are redrawn on a terminal.
pub const REFRESH: Duration = Duration::from_millis(250);
/// How often the plain lines are printed without a terminal (and once more at the end).
pub const PLAIN_EVERY: Duration = Duration::from_secs(10);
/// A bench started for a command with a console: its services under the supervisor, the
/// console showing them, and the file their logs go to.
pub struct SupervisedRun {
    /// The services.
    pub bench: Supervisor,
    /// Their live lines.
    pub console: Console,
    /// The services' log file (`None` with `--verbose`).
    pub log: Option<PathBuf>,
}

/// How [`SupervisedRun::start`] names a run's log: `dir/name`, with `header` as its first line;
/// `who` (`up`, `record`) prints its path.
#[derive(Debug, Clone, Copy)]
pub struct LogPlace<'a> {
    /// The directory.
    pub dir: &'a Path,
    /// The file's name.
    pub name: &'a str,
    /// Its first line, saying which run's logs follow.
    pub header: &'a str,
    /// The command, for the line that prints the path.
    pub who: &'static str,
}

impl SupervisedRun {
    /// Opens the run's log (as `output` says), starts `plan`'s services under `prefix`, and
    /// supervises them with the console of `output`; a bench that did not start is an error
    /// that says where its logs are.
    pub fn start(
        plan: &rig::topology::Plan,
        prefix: &str,
        config: Option<&Path>,
        output: Output,
        place: LogPlace,
    ) -> anyhow::Result<Self> {
        let log = output.log_file(place.dir, place.name, place.header)?;
        if let Some(log) = &log {
            println!("{}: service logs in {}", place.who, log.display());
        }
        let bench = pointing_to_log(
            Supervisor::start(
                rig::topology::Topology::local(plan),
                rig::supervisor::Env::local(prefix, config, log.as_deref()),
            ),
            log.as_deref(),
        )?;
        let console = Console::start(output, place.who, prefix, &bench.services())?;
        Ok(Self {
            bench,
            console,
            log,
        })
    }

    /// Supervises until `done` says so or `shutdown` is raised, the console updated as it
    /// goes; then its last lines, and every service stopped (device first). Returns the
    /// supervisor's reason if it gave up, and its restarts in words.
    pub fn run_until(
        mut self,
        shutdown: &shared::shutdown::Shutdown,
        done: impl FnMut() -> bool,
    ) -> (Option<String>, String) {
        let console = &mut self.console;
        let failed = self
            .bench
            .supervise_until_each(shutdown, done, |s| console.update(s));
        self.console.finish(&self.bench);
        self.bench.stop();
        (failed, self.bench.restarts_text())
    }
}

/// The console of one bench: its services' newest health and restarts, shown as
/// [`Output`] says.
pub struct Console {
    output: Output,
    command: &'static str,
    services: Vec<Service>,
    // The subscriber before the node it was made on: fields drop in order.
    health: Option<(Subscriber<ipc::Service, Health, ()>, Ipc)>,
    newest: BTreeMap<u32, (Health, Instant)>,
    frame: Frame,
    started: Instant,
    last_shown: Option<Instant>,
    held: bool,
}

impl Console {
    /// The console of `services` (in the order shown) under `prefix`, for `command` (`up`,
    /// `record`); with [`Output::Live`], `bilateral`'s own log lines are held from now on
    /// until [`Console::finish`] (or the console is dropped).
    pub fn start(
        output: Output,
        command: &'static str,
        prefix: &str,
        services: &[Service],
    ) -> Result<Self, IpcError> {
        let health = match output {
            Output::Verbose => None,
            _ => {
                let node = Ipc::open(prefix, "console")?;
                Some((node.recording(HEALTH)?, node))
            }
        };
        let held = output == Output::Live;
        if held {
            held_log::hold();
        }
        Ok(Self {
            output,
            command,
            services: services.to_vec(),
            health,
            newest: BTreeMap::new(),
            frame: Frame::new(),
            started: Instant::now(),
            last_shown: None,
            held,
        })
    }

    /// Takes the health frames that arrived, and shows the lines if they are due; for
    /// [`Supervisor::supervise_until_each`], after each of its looks.
    pub fn update(&mut self, supervisor: &Supervisor) {
        self.receive();
        let every = match self.output {
            Output::Verbose => return,
            Output::Live => REFRESH,
            Output::Plain => PLAIN_EVERY,
        };
        // Live lines at once; plain ones once they have something to say, not at the start.
        let due = match self.last_shown {
            Some(at) => at.elapsed() >= every,
            None => self.output == Output::Live || self.started.elapsed() >= every,
        };
        if due {
            self.show(supervisor);
        }
    }

    /// Shows the lines one last time (the final frame stays on the terminal) and lets
    /// `bilateral`'s log lines through again; call it before the services are stopped.
    pub fn finish(&mut self, supervisor: &Supervisor) {
        if self.output != Output::Verbose {
            self.receive();
            self.show(supervisor);
        }
        self.release();
    }

    fn receive(&mut self) {
        if let Some((sub, _)) = &self.health {
            while let Ok(Some(sample)) = sub.receive() {
                let h: Health = *sample.payload();
                self.newest.insert(h.service, (h, Instant::now()));
            }
        }
    }

    fn rows(&self, supervisor: &Supervisor) -> Vec<Row> {
        let restarts = supervisor.restarts();
        self.services
            .iter()
            .map(|&s| {
                let n = restarts
                    .iter()
                    .find(|(r, _)| *r == s)
                    .map_or(0, |(_, n)| *n);
                let newest = self
                    .newest
                    .get(&s.health_id())
                    .map(|(h, at)| (h, at.elapsed()));
                row(s, newest, n)
            })
            .collect()
    }

    fn show(&mut self, supervisor: &Supervisor) {
        self.last_shown = Some(Instant::now());
        let rows = self.rows(supervisor);
        let mut out = std::io::stdout().lock();
        // A closed or full standard output is no reason to stop the run: the lines are lost.
        let _ = match self.output {
            Output::Live => {
                let notes = held_log::take();
                if !notes.is_empty() {
                    let _ = out.write_all(self.frame.clear().as_bytes());
                    let _ = out.flush();
                    let mut err = std::io::stderr().lock();
                    let _ = err.write_all(&notes);
                    let _ = err.flush();
                }
                out.write_all(self.frame.draw(&render(&rows)).as_bytes())
            }
            Output::Plain => {
                out.write_all(plain(self.command, self.started.elapsed(), &rows).as_bytes())
            }
            Output::Verbose => Ok(()),
        };
        let _ = out.flush();
    }

    fn release(&mut self) {
        if std::mem::take(&mut self.held) {
            held_log::release();
        }
    }
}

impl Drop for Console {
    fn drop(&mut self) {
        self.release();
    }
}
