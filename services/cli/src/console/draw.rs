//! The console's lines and their redraw, pure: [`row`] turns a service's newest health into
//! a [`Row`], [`render`] and [`plain`] into text, and [`Frame`] into the escape codes that
//! redraw a block in place; they take the time as an argument and do no I/O.

use rig::process::Service;
use shared::frames::{Health, TimingStats};
use shared::health_state::{service_name, ServiceState};
use std::time::Duration;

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
}
