//! Timing statistics of a loop: a histogram per quantity (period, compute time, lateness,
//! round trip) over a reporting window, summarised as median / p99 / p99.9 / max. Recording
//! never allocates (the histogram's range is fixed at creation), so it is safe in the loop.

use crate::frames::TimingStats;
use hdrhistogram::Histogram;

/// Largest value a window can hold (10 s in ns); larger values are clamped to it.
const MAX_NS: u64 = 10_000_000_000;
/// Largest value a compact window holds (1 s in ns).
const COMPACT_MAX_NS: u64 = 1_000_000_000;

/// A histogram of nanosecond values with 3 significant digits.
#[derive(Debug, Clone)]
pub struct Window {
    histogram: Histogram<u64>,
}

impl Default for Window {
    fn default() -> Self {
        Self::new()
    }
}

impl Window {
    /// An empty window (allocates its buckets once, here).
    pub fn new() -> Self {
        Self {
            histogram: Histogram::new_with_bounds(1, MAX_NS, 3).expect("valid bounds"),
        }
    }

    /// A small window for a loop's per-tick figures: up to 1 s, 2 significant digits (1 %),
    /// 24 KiB of buckets instead of [`Window::new`]'s 400 KiB, so that summarising and
    /// resetting the windows of a health period costs the loop tens of microseconds, not the
    /// 440 us measured with the full ones.
    pub fn compact() -> Self {
        Self {
            histogram: Histogram::new_with_bounds(1, COMPACT_MAX_NS, 2).expect("valid bounds"),
        }
    }

    /// Records one value (ns); values outside 1 ns up to the window's bound (10 s, or 1 s for
    /// a compact window) are clamped.
    pub fn record(&mut self, nanos: u64) {
        let high = self.histogram.high();
        let _ = self.histogram.record(nanos.clamp(1, high));
    }

    /// Number of values recorded.
    pub fn count(&self) -> u64 {
        self.histogram.len()
    }

    /// Median, p99, p99.9 and maximum; zeros when empty.
    pub fn stats(&self) -> TimingStats {
        if self.histogram.is_empty() {
            return TimingStats::default();
        }
        TimingStats {
            median_ns: self.histogram.value_at_quantile(0.5),
            p99_ns: self.histogram.value_at_quantile(0.99),
            p999_ns: self.histogram.value_at_quantile(0.999),
            max_ns: self.histogram.max(),
        }
    }

    /// Adds another window's values to this one.
    pub fn merge(&mut self, other: &Window) {
        let _ = self.histogram.add(&other.histogram);
    }

    /// Empties the window (keeps its buckets).
    pub fn reset(&mut self) {
        self.histogram.reset();
    }
}

/// Median / p99 / p99.9 / max in microseconds in fixed-width columns, for benches whose lines
/// are read one under the other.
pub fn format_us_columns(s: &TimingStats) -> String {
    format!(
        "median {:>6.1}  p99 {:>6.1}  p99.9 {:>7.1}  max {:>7.1} us",
        s.median_ns as f64 / 1e3,
        s.p99_ns as f64 / 1e3,
        s.p999_ns as f64 / 1e3,
        s.max_ns as f64 / 1e3
    )
}

/// Formats stats in microseconds for logs and tables.
pub fn format_us(s: &TimingStats) -> String {
    format!(
        "median {:.1} us, p99 {:.1} us, p99.9 {:.1} us, max {:.1} us",
        s.median_ns as f64 / 1e3,
        s.p99_ns as f64 / 1e3,
        s.p999_ns as f64 / 1e3,
        s.max_ns as f64 / 1e3
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_of_a_known_distribution() {
        let mut w = Window::new();
        for v in 1..=1000u64 {
            w.record(v * 1000);
        }
        let s = w.stats();
        assert!((s.median_ns as i64 - 500_000).abs() < 1000, "{s:?}");
        assert!((s.p99_ns as i64 - 990_000).abs() < 1000, "{s:?}");
        assert!(s.max_ns >= 1_000_000 && s.max_ns < 1_001_000);
        w.reset();
        assert_eq!(w.stats(), TimingStats::default());
    }

    #[test]
    fn a_compact_window_is_within_one_percent_and_clamps_at_one_second() {
        let mut w = Window::compact();
        for v in 1..=1000u64 {
            w.record(v * 1000);
        }
        let s = w.stats();
        assert!((s.median_ns as f64 / 500_000.0 - 1.0).abs() < 0.01, "{s:?}");
        assert!((s.p99_ns as f64 / 990_000.0 - 1.0).abs() < 0.01, "{s:?}");
        w.record(5_000_000_000);
        assert!(w.stats().max_ns <= 1_010_000_000, "{:?}", w.stats());
    }
}
