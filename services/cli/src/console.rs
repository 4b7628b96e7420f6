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

use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::ipc;
use rig::process::Service;
use rig::supervisor::Supervisor;
use shared::frames::{Health, TimingStats};
use shared::health_state::{service_name, ServiceState};
use shared::ipc::{Ipc, IpcError, HEALTH};
use std::collections::BTreeMap;
use std::io::{IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::{Duration, Instant};

/// How often the live lines are redrawn on a terminal.
pub const REFRESH: Duration = Duration::from_millis(250);
/// How often the plain lines are printed without a terminal (and once more at the end).
pub const PLAIN_EVERY: Duration = Duration::from_secs(10);
/// A service whose newest health frame is older than this is shown as silent (its health
/// comes at 10 Hz; it is down, stopped, or being started again).
pub const SILENT_AFTER: Duration = Duration::from_secs(1);

/// Turns the terminal's line wrapping off: a line wider than the terminal is cut at its edge
/// instead of taking two lines, which would throw off the count the cursor goes up by.
const NO_WRAP: &str = "\x1b[?7l";
/// Turns line wrapping back on.
const WRAP: &str = "\x1b[?7h";

/// What one live line shows of a service.
#[derive(Debug, Clone, PartialEq)]
pub struct Row {
    /// The service's name (`device`, `control`, ...).
    pub service: &'static str,
    /// Its state in words ([`ServiceState`]), or `starting`, or how long it
    /// has been silent.
    pub state: String,
    /// Ticks (or steps) since it started, from its newest health frame (count).
    pub ticks: u64,
    /// Ticks missed since it started (count).
    pub missed: u64,
    /// Lateness over its last health window, median and p99 (us); `None` if it does not
    /// time one.
    pub lateness_us: Option<(f64, f64)>,
    /// How many times the supervisor started it again (count).
    pub restarts: u32,
}

/// The row of `service`, from its newest health frame and how long ago that came (`None`
/// before the first), and its restarts.
pub fn row(service: Service, newest: Option<(&Health, Duration)>, restarts: u32) -> Row {
    let us = |s: &TimingStats| {
        (s.max_ns != 0).then(|| (s.median_ns as f64 / 1e3, s.p99_ns as f64 / 1e3))
    };
    let (state, ticks, missed, lateness_us) = match newest {
        None => ("starting".to_owned(), 0, 0, None),
        Some((h, age)) => {
            let state = if age > SILENT_AFTER {
                format!("no health for {:.1} s", age.as_secs_f64())
            } else {
                ServiceState::of_health(h).to_string()
            };
            (state, h.ticks, h.missed_ticks, us(&h.lateness))
        }
    };
    Row {
        service: service_name(service.health_id()),
        state,
        ticks,
        missed,
        lateness_us,
        restarts,
    }
}

fn line(r: &Row) -> String {
    let lateness = r
        .lateness_us
        .map_or("-".to_owned(), |(m, p)| format!("{m:.0}/{p:.0}"));
    // The state last: the one field of any length is the one a narrow terminal cuts.
    format!(
        "{:<9} ticks {:>7}  missed {:>3}  lateness {:>9} us  restarts {}  {}",
        r.service, r.ticks, r.missed, lateness, r.restarts, r.state
    )
}

/// The live lines: one per row, each ending in a newline.
pub fn render(rows: &[Row]) -> String {
    rows.iter().map(|r| line(r) + "\n").collect()
}

/// The plain lines printed without a terminal: one per row, each saying which command and
/// how long into the run (`up 10 s: device ...`).
pub fn plain(command: &str, elapsed: Duration, rows: &[Row]) -> String {
    let s = elapsed.as_secs_f64();
    rows.iter()
        .map(|r| format!("{command} {s:.0} s: {}\n", line(r)))
        .collect()
}

/// Redraws a block of lines in place: the text that, written to a terminal after the block
/// it drew last (the cursor at the start of the line below it), replaces that block.
#[derive(Debug, Default)]
pub struct Frame {
    height: usize,
}

impl Frame {
    /// A frame that has drawn nothing yet.
    pub fn new() -> Self {
        Self::default()
    }

    /// How many lines the block it drew last has.
    pub fn height(&self) -> usize {
        self.height
    }

    /// The text that replaces the last block with `body` (lines ending in newlines): up over
    /// the old block, each line cleared and written, then the rest of the screen cleared (a
    /// taller old block, a `^C`), wrapping off meanwhile.
    pub fn draw(&mut self, body: &str) -> String {
        let mut out = String::new();
        if self.height > 0 {
            out.push_str(&format!("\x1b[{}A", self.height));
        }
        out.push_str(NO_WRAP);
        let mut height = 0;
        for l in body.lines() {
            out.push_str("\r\x1b[2K");
            out.push_str(l);
            out.push('\n');
            height += 1;
        }
        out.push_str("\x1b[J");
        out.push_str(WRAP);
        self.height = height;
        out
    }

    /// The text that erases the last block and leaves the cursor where it began, for lines
    /// to be printed there before the next [`Frame::draw`].
    pub fn clear(&mut self) -> String {
        let h = std::mem::take(&mut self.height);
        if h == 0 {
            String::new()
        } else {
            format!("\x1b[{h}A\r\x1b[J")
        }
    }
}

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
            hold_logs();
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
                let notes = take_held();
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
            release_logs();
        }
    }
}

impl Drop for Console {
    fn drop(&mut self) {
        self.release();
    }
}

/// `bilateral`'s own log lines while they are held (`None`: written to stderr at once).
static HELD: Mutex<Option<Vec<u8>>> = Mutex::new(None);

fn hold_logs() {
    let mut held = HELD.lock().unwrap_or_else(|e| e.into_inner());
    held.get_or_insert_with(Vec::new);
}

/// The complete lines held so far (a partial last line stays held).
fn take_held() -> Vec<u8> {
    let mut held = HELD.lock().unwrap_or_else(|e| e.into_inner());
    let Some(buf) = held.as_mut() else {
        return Vec::new();
    };
    match buf.iter().rposition(|&b| b == b'\n') {
        Some(end) => buf.drain(..=end).collect(),
        None => Vec::new(),
    }
}

fn release_logs() {
    let rest = HELD.lock().unwrap_or_else(|e| e.into_inner()).take();
    if let Some(rest) = rest.filter(|r| !r.is_empty()) {
        let mut err = std::io::stderr().lock();
        let _ = err.write_all(&rest);
        let _ = err.flush();
    }
}

/// The writer of `bilateral`'s own log lines: stderr, or the held lines while a live console
/// is shown.
struct Routed;

impl Write for Routed {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let mut held = HELD.lock().unwrap_or_else(|e| e.into_inner());
        match held.as_mut() {
            Some(h) => {
                h.extend_from_slice(buf);
                Ok(buf.len())
            }
            None => {
                drop(held);
                std::io::stderr().write(buf)
            }
        }
    }

    fn flush(&mut self) -> std::io::Result<()> {
        std::io::stderr().flush()
    }
}

/// `bilateral`'s logging: as every service's ([`shared::process::init_logging`]: `RUST_LOG`,
/// default `info`, to stderr, colour only on a terminal), but written at once, through the
/// console's hold while its live lines are shown.
pub fn init_logging() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(|| Routed)
        .with_ansi(std::io::stderr().is_terminal())
        .with_target(false)
        .try_init();
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared::frames::service_id;

    fn health(service: u32, state: u32, ticks: u64) -> Health {
        let mut h = Health {
            service,
            state,
            ticks,
            missed_ticks: 2,
            ..Health::default()
        };
        h.lateness.median_ns = 12_400;
        h.lateness.p99_ns = 48_600;
        h.lateness.max_ns = 60_000;
        h
    }

    fn rows() -> Vec<Row> {
        let fresh = Duration::from_millis(100);
        vec![
            row(Service::Logger, None, 0),
            row(
                Service::Control,
                Some((&health(service_id::CONTROL, 1, 4012), fresh)),
                0,
            ),
            row(
                Service::Device,
                Some((&health(service_id::DEVICE, 0, 4013), fresh)),
                2,
            ),
        ]
    }

    #[test]
    fn a_row_says_the_state_in_words_or_starting_or_how_long_it_is_silent() {
        let r = rows();
        assert_eq!(r[0].state, "starting");
        assert_eq!(r[0].ticks, 0);
        assert_eq!(r[0].lateness_us, None);
        let h = health(service_id::CONTROL, 1, 4012);
        assert_eq!(r[1].state, ServiceState::of_health(&h).to_string());
        assert_eq!((r[1].ticks, r[1].missed), (4012, 2));
        assert_eq!(r[1].lateness_us, Some((12.4, 48.6)));
        assert_eq!((r[2].service, r[2].restarts), ("device", 2));
        let silent = row(Service::Control, Some((&h, Duration::from_millis(2500))), 1);
        assert_eq!(silent.state, "no health for 2.5 s");
        assert_eq!(silent.ticks, 4012, "the last ticks it reported");
    }

    #[test]
    fn render_gives_one_aligned_line_per_service_without_escape_codes() {
        let text = render(&rows());
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 3);
        assert!(text.ends_with('\n'));
        assert!(!text.contains('\x1b'));
        assert_eq!(
            lines[0],
            "logger    ticks       0  missed   0  lateness         - us  restarts 0  starting"
        );
        assert!(
            lines[2].starts_with(
                "device    ticks    4013  missed   2  lateness     12/49 us  restarts 2  "
            ),
            "{}",
            lines[2]
        );
        // The fixed fields line up; only the state, last, has any length.
        let at = |l: &str| l.find("lateness").unwrap();
        assert!(lines.iter().all(|l| at(l) == at(lines[0])), "{text}");
    }

    #[test]
    fn plain_lines_name_the_command_and_the_time() {
        let text = plain("record", Duration::from_secs(10), &rows());
        assert_eq!(text.lines().count(), 3);
        assert!(text
            .lines()
            .all(|l| l.starts_with("record 10 s: ") && !l.contains('\x1b')));
        assert!(!text.contains("restarted"), "the word the result lines use");
    }

    #[test]
    fn the_first_frame_draws_below_and_the_next_ones_go_up_over_it() {
        let mut f = Frame::new();
        let first = f.draw("a\nb\nc\n");
        assert!(!first.contains("A"), "nothing to go up over: {first:?}");
        assert_eq!(
            first,
            "\x1b[?7l\r\x1b[2Ka\n\r\x1b[2Kb\n\r\x1b[2Kc\n\x1b[J\x1b[?7h"
        );
        assert_eq!(f.height(), 3);
        let second = f.draw("d\ne\nf\n");
        assert!(
            second.starts_with("\x1b[3A\x1b[?7l\r\x1b[2Kd\n"),
            "{second:?}"
        );
        assert_eq!(second.matches("\x1b[2K").count(), 3);
        // A shorter block: the old block's last line is cleared with the rest of the screen.
        let third = f.draw("g\n");
        assert!(third.starts_with("\x1b[3A") && third.contains("g\n\x1b[J"));
        assert_eq!(f.height(), 1);
    }

    #[test]
    fn clearing_goes_up_over_the_block_and_the_next_frame_draws_from_there() {
        let mut f = Frame::new();
        assert_eq!(f.clear(), "");
        f.draw("a\nb\n");
        assert_eq!(f.clear(), "\x1b[2A\r\x1b[J");
        assert_eq!(f.height(), 0);
        assert!(
            !f.draw("c\nd\n").contains("A\x1b"),
            "drawn where the old block began"
        );
    }

    #[test]
    fn held_log_lines_come_out_whole_lines_at_a_time() {
        hold_logs();
        let mut w = Routed;
        w.write_all(b"one\ntw").unwrap();
        assert_eq!(take_held(), b"one\n");
        assert_eq!(take_held(), b"");
        w.write_all(b"o\n").unwrap();
        assert_eq!(take_held(), b"two\n");
        *HELD.lock().unwrap() = None;
    }
}
