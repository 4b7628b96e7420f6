//! The timing of a 1 kHz loop as the transport benchmarks measure it: round trip, period
//! error, lateness, missed deadlines (judged as the timing witness judges its own) and
//! unanswered ticks.

use shared::timing::Window;
use std::time::Duration;

/// Time each transport runs before it is measured (page faults, first connections).
pub const WARM_UP: Duration = Duration::from_secs(1);

/// Timing of one transport.
#[derive(Debug, Clone, Default)]
pub struct LoopTiming {
    /// Sensor read to command received (ns).
    pub round_trip: Window,
    /// |period - nominal| (ns).
    pub period_error: Window,
    /// Wake-up after the deadline (ns).
    pub lateness: Window,
    /// Ticks measured.
    pub ticks: u64,
    /// Deadlines missed: woken more than [`shared::witness::LATE_NS`] late, or skipped.
    pub missed: u64,
    /// Ticks whose command did not arrive in time.
    pub unanswered: u64,
}

impl LoopTiming {
    /// Counts one tick woken at `wake` for `deadline` (the previous one `previous_deadline`).
    pub fn add_tick(
        &mut self,
        previous_deadline: Option<u64>,
        deadline: u64,
        wake: u64,
        period: u64,
    ) {
        let late = wake.saturating_sub(deadline);
        self.lateness.record(late);
        if late > shared::witness::LATE_NS {
            self.missed += 1;
        }
        if let Some(p) = previous_deadline {
            self.missed += shared::witness::skipped_between(p, deadline, period);
            self.period_error
                .record((deadline - p + late).abs_diff(period));
        }
        self.ticks += 1;
    }
}
