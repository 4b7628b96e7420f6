//! Teleoperation with master and slave on two machines, in virtual time: each arm has its own
//! [`SideController`] (its half of the 4-channel law), and the two exchange [`RemoteArm`]s
//! through a [`DelayedLink`] in each direction that delays (constant plus jitter), loses and
//! cuts reports as configured, drawn from a seed. Deterministic for a seed, like the rest of
//! the harness, so that the delay's effect and its compensation can be studied tick by tick.

use crate::metrics::{Metrics, Report};
use crate::Tick;
use control::split_law::{LinkState, Side, SideController, SideOutput};
use device::sim::operator::Phase;
use device::sim::{Driver, Simulator};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use shared::clock::{Clock, VirtualClock};
use shared::config::DelayCompensation;
use shared::frames::{ControlMode, ControlState, FrameHeader, RemoteArm, TorqueCommand};
use shared::units::nanos_from_seconds;
use shared::Config;

/// One direction of the network between the two sides.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct LinkSettings {
    /// Constant one-way delay (ms).
    pub delay_ms: f64,
    /// Extra delay drawn uniformly from 0 to this per report (ms); reports may overtake.
    pub jitter_ms: f64,
    /// Probability that a report is lost.
    pub loss: f64,
    /// Reports sent within this window of virtual time are all lost: (from, to) in s.
    pub outage_s: Option<(f64, f64)>,
}

impl LinkSettings {
    /// A link without delay, loss or outage: reports arrive in the tick they were sent.
    pub const INSTANT: Self = Self {
        delay_ms: 0.0,
        jitter_ms: 0.0,
        loss: 0.0,
        outage_s: None,
    };

    /// A constant delay of `delay_ms` one way.
    pub fn delay(delay_ms: f64) -> Self {
        Self {
            delay_ms,
            ..Self::INSTANT
        }
    }

    /// Checks the values; the error names the bad one.
    pub fn validate(&self) -> Result<(), LinkError> {
        let within = |what, value: f64, range: std::ops::RangeInclusive<f64>| {
            if value.is_finite() && range.contains(&value) {
                Ok(())
            } else {
                Err(LinkError {
                    what,
                    value,
                    range: format!("0..={} ms", range.end()),
                })
            }
        };
        within("delay", self.delay_ms, 0.0..=1000.0)?;
        within("jitter", self.jitter_ms, 0.0..=1000.0)?;
        if !(self.loss.is_finite() && (0.0..1.0).contains(&self.loss)) {
            return Err(LinkError {
                what: "loss",
                value: self.loss,
                range: "0..1".into(),
            });
        }
        Ok(())
    }
}

/// A link setting out of its range.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{what} must be within {range}, got {value}")]
pub struct LinkError {
    /// The setting (`delay`, `jitter`, `loss`).
    pub what: &'static str,
    /// Its value.
    pub value: f64,
    /// Its range, in words.
    pub range: String,
}

/// Reports in flight in one direction, delivered when their time comes.
#[derive(Debug, Clone)]
pub struct DelayedLink {
    settings: LinkSettings,
    rng: ChaCha8Rng,
    in_flight: Vec<(u64, RemoteArm)>,
    sent: u64,
    lost: u64,
}

impl DelayedLink {
    /// A link with `settings`, its jitter and losses drawn with `seed`.
    pub fn new(settings: LinkSettings, seed: u64) -> Self {
        Self {
            settings,
            rng: ChaCha8Rng::seed_from_u64(seed),
            in_flight: Vec::new(),
            sent: 0,
            lost: 0,
        }
    }

    /// Sends `report` at `now_ns`.
    pub fn send(&mut self, now_ns: u64, report: RemoteArm) {
        self.sent += 1;
        let s = &self.settings;
        let in_outage = s.outage_s.is_some_and(|(from, to)| {
            let t = now_ns as f64 * 1e-9;
            t >= from && t < to
        });
        let lost = s.loss > 0.0 && self.rng.gen::<f64>() < s.loss;
        if in_outage || lost {
            self.lost += 1;
            return;
        }
        let jitter = if s.jitter_ms > 0.0 {
            self.rng.gen::<f64>() * s.jitter_ms
        } else {
            0.0
        };
        let due = now_ns + nanos_from_seconds((s.delay_ms + jitter) * 1e-3);
        self.in_flight.push((due, report));
    }

    /// The reports due at `now_ns`, in the order they were sent.
    pub fn deliver(&mut self, now_ns: u64, mut to: impl FnMut(&RemoteArm)) {
        let mut k = 0;
        while k < self.in_flight.len() {
            if self.in_flight[k].0 <= now_ns {
                let (_, r) = self.in_flight.remove(k);
                to(&r);
            } else {
                k += 1;
            }
        }
    }

    /// Reports sent and reports lost so far.
    pub fn counts(&self) -> (u64, u64) {
        (self.sent, self.lost)
    }
}

/// One tick of the split run: the usual [`Tick`] plus both sides' own outputs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SplitTick {
    /// The tick as the metrics and the CSV see it (control state of both arms).
    pub tick: Tick,
    /// The master side's output.
    pub master: SideOutput,
    /// The slave side's output.
    pub slave: SideOutput,
}

/// The simulator with master and slave each under its own side controller, joined by a
/// delayed link in each direction.
#[derive(Debug, Clone)]
pub struct SplitHarness {
    sim: Simulator,
    master: SideController,
    slave: SideController,
    to_slave: DelayedLink,
    to_master: DelayedLink,
    clock: VirtualClock,
    period_ns: u64,
    seq: u64,
    applied: TorqueCommand,
}

impl SplitHarness {
    /// Both sides on `config` (gains, `[control.remote]`), the master moved by `driver`, each
    /// direction of the link with `link` (losses and jitter drawn with `link_seed`).
    pub fn new(config: &Config, driver: Driver, link: LinkSettings, link_seed: u64) -> Self {
        let period = config.control.period_s;
        Self {
            sim: Simulator::new(&config.simulator, period, driver),
            master: SideController::new(Side::Master, &config.control),
            slave: SideController::new(Side::Slave, &config.control),
            to_slave: DelayedLink::new(link, link_seed),
            to_master: DelayedLink::new(link, link_seed ^ 0x5a5a_5a5a),
            clock: VirtualClock::new(),
            period_ns: nanos_from_seconds(period),
            seq: 0,
            applied: TorqueCommand::default(),
        }
    }

    /// The simulator.
    pub fn simulator(&self) -> &Simulator {
        &self.sim
    }

    /// Reports sent and lost, master to slave and slave to master.
    pub fn link_counts(&self) -> ((u64, u64), (u64, u64)) {
        (self.to_slave.counts(), self.to_master.counts())
    }

    /// One tick: both sides read their arm and send their report, the link delivers what is
    /// due, both sides compute their torque, the simulator applies them for one period.
    pub fn step(&mut self) -> SplitTick {
        let seq = self.seq;
        self.seq += 1;
        let now = self.clock.now();
        let reading = self.sim.read();
        if let Some(r) = self.master.observe(&reading.master_angle, now) {
            self.to_slave.send(now, r);
        }
        if let Some(r) = self.slave.observe(&reading.slave_angle, now) {
            self.to_master.send(now, r);
        }
        let (master, slave) = (&mut self.master, &mut self.slave);
        self.to_slave.deliver(now, |r| {
            slave.receive(r);
        });
        self.to_master.deliver(now, |r| {
            master.receive(r);
        });
        let m = self.master.command();
        let s = self.slave.command();
        self.sim.write(m.motor, s.motor);

        let header = FrameHeader::new(seq, now);
        let sample = crate::device_sample(seq, now, &reading, &self.applied);
        let command = TorqueCommand {
            header,
            sample_seq: seq,
            master_torque: m.motor,
            slave_torque: s.motor,
        };
        self.applied = command;
        let both_up = m.link == LinkState::Up && s.link == LinkState::Up;
        let state = ControlState {
            header,
            sample_seq: seq,
            policy_seq: u64::MAX,
            mode: if both_up {
                ControlMode::Teleoperation as u32
            } else {
                ControlMode::SafeHold as u32
            },
            flags: m.flags | s.flags,
            master: m.arm_state(),
            slave: s.arm_state(),
        };
        self.clock.advance(self.period_ns);
        SplitTick {
            tick: Tick {
                time_s: self.sim.time_s(),
                sample,
                command,
                state,
                truth: self.sim.truth(seq, self.clock.now()),
                phase: self.sim.phase().unwrap_or(Phase::Hold),
            },
            master: m,
            slave: s,
        }
    }
}

/// What a split run adds to the usual report: the link and whether the loop stayed stable.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SplitReport {
    /// The teleoperation metrics, as for one controller.
    #[serde(flatten)]
    pub report: Report,
    /// Each direction's link.
    pub link: LinkSettings,
    /// The delay compensation in effect.
    pub compensation: DelayCompensation,
    /// RMS angular velocity of both arms over the last `CALM_WINDOW_S` of the run, when the
    /// operator holds still (rad/s): a stable loop is calm there.
    pub final_velocity_rms_rad_s: f64,
    /// Largest RMS of that velocity over any 1 s window of the run (rad/s).
    pub peak_velocity_rms_rad_s: f64,
    /// Whether the loop stayed stable: every torque finite and the arms calm at the end
    /// (below `CALM_RAD_S`).
    pub stable: bool,
    /// Ticks either side spent with the link lost (safe; not counting the first report's
    /// wait at the start).
    pub link_lost_ticks: u64,
    /// Reports sent and lost, master to slave.
    pub to_slave: (u64, u64),
    /// Reports sent and lost, slave to master.
    pub to_master: (u64, u64),
}

/// The window at the end of a run in which a stable loop must be calm (s).
pub const CALM_WINDOW_S: f64 = 2.0;

/// The RMS joint velocity below which the arms count as calm (rad/s).
pub const CALM_RAD_S: f64 = 0.05;

/// Runs a teleoperation demonstration drawn with `seed` for `seconds` of virtual time with
/// master and slave on two sides of `link`, calling `on_tick` after every tick.
pub fn run(
    config: &Config,
    seed: u64,
    seconds: f64,
    link: LinkSettings,
    mut on_tick: impl FnMut(&SplitTick),
) -> SplitReport {
    let driver = Driver::Operator {
        config: config.operator.clone(),
        seed,
    };
    let mut harness = SplitHarness::new(config, driver, link, seed);
    let mut metrics = Metrics::new(config);
    let period = config.control.period_s;
    let ticks = (seconds / period).round() as u64;
    let window = (1.0 / period).round() as u64;
    let calm_from = ticks.saturating_sub((CALM_WINDOW_S / period).round() as u64);
    let (mut win_sum, mut win_n, mut peak) = (0.0f64, 0u64, 0.0f64);
    let (mut calm_sum, mut calm_n) = (0.0f64, 0u64);
    let (mut finite, mut lost) = (true, 0u64);
    for k in 0..ticks {
        let t = harness.step();
        metrics.record(&t.tick);
        on_tick(&t);
        let v2: f64 = t
            .master
            .estimate
            .velocity
            .iter()
            .chain(t.slave.estimate.velocity.iter())
            .map(|v| v * v)
            .sum::<f64>()
            / 6.0;
        finite &= t.tick.command.master_torque.iter().all(|x| x.is_finite())
            && t.tick.command.slave_torque.iter().all(|x| x.is_finite())
            && v2.is_finite();
        win_sum += v2;
        win_n += 1;
        if win_n == window {
            peak = peak.max((win_sum / win_n as f64).sqrt());
            (win_sum, win_n) = (0.0, 0);
        }
        if k >= calm_from {
            calm_sum += v2;
            calm_n += 1;
        }
        if t.master.link == LinkState::Lost || t.slave.link == LinkState::Lost {
            lost += 1;
        }
    }
    let sim = harness.simulator();
    let demo = sim.operator().map(|o| *o.demonstration());
    let report = metrics.report(seed, seconds, sim.drawn_length_m(), demo);
    let final_rms = (calm_sum / calm_n.max(1) as f64).sqrt();
    let (to_slave, to_master) = harness.link_counts();
    SplitReport {
        report,
        link,
        compensation: config.control.remote.compensation,
        final_velocity_rms_rad_s: final_rms,
        peak_velocity_rms_rad_s: peak,
        stable: finite && final_rms < CALM_RAD_S,
        link_lost_ticks: lost,
        to_slave,
        to_master,
    }
}

/// One cell of the delay table: a demonstration at one delay with one compensation.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DelayRow {
    /// One-way delay (ms).
    pub delay_ms: f64,
    /// Compensation of the run.
    pub compensation: DelayCompensation,
    /// The run's report.
    pub run: SplitReport,
}

/// Runs the delay table on `config` (its world as configured): for every compensation and
/// every one-way delay, one demonstration drawn with `seed` for `seconds`.
pub fn delay_table(
    config: &Config,
    seed: u64,
    seconds: f64,
    delays_ms: &[f64],
    compensations: &[DelayCompensation],
) -> Vec<DelayRow> {
    let mut rows = Vec::new();
    for &compensation in compensations {
        for &delay_ms in delays_ms {
            let mut c = config.clone();
            c.control.remote.compensation = compensation;
            let run = run(&c, seed, seconds, LinkSettings::delay(delay_ms), |_| {});
            rows.push(DelayRow {
                delay_ms,
                compensation,
                run,
            });
        }
    }
    rows
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Harness;

    /// Side by side with no delay, the two side controllers give the one controller's torques,
    /// bit for bit, over a whole demonstration with contact: with the shared nominal model and
    /// with master and slave on models of their own (each side uses its own arm's).
    #[test]
    fn split_sides_without_delay_reproduce_the_controller_exactly() {
        let mut config = Config::default();
        config.control.remote.compensation = DelayCompensation::None;
        split_sides_reproduce(&config);
        config.control.master.inertia_kg_m2 = Some([4.4e-3, 8.0e-3, 3.1e-3]);
        config.control.master.coulomb_nm = Some([0.004, 0.002, 0.0035]);
        config.control.slave.gravity_nm = Some([0.0, 0.105, 0.088]);
        config.control.slave.viscous_nms_per_rad = Some([0.016, 0.009, 0.014]);
        split_sides_reproduce(&config);
    }

    fn split_sides_reproduce(config: &Config) {
        let driver = || Driver::Operator {
            config: config.operator.clone(),
            seed: 3,
        };
        let mut one = Harness::new(config, driver(), ControlMode::Teleoperation);
        let mut split = SplitHarness::new(config, driver(), LinkSettings::INSTANT, 3);
        let mut touched = 0;
        for k in 0..8000 {
            let a = one.step(None);
            let b = split.step();
            assert_eq!(
                (a.command.master_torque, a.command.slave_torque),
                (b.tick.command.master_torque, b.tick.command.slave_torque),
                "tick {k}"
            );
            assert_eq!(a.state.master, b.tick.state.master, "tick {k}");
            assert_eq!(a.state.slave, b.tick.state.slave, "tick {k}");
            assert_eq!(b.master.link, LinkState::Up);
            touched += u64::from(a.truth.touching_edge != 0);
        }
        assert!(
            touched > 1000,
            "the run must reach the edge ({touched} ticks)"
        );
    }

    #[test]
    fn a_link_delays_by_its_delay_and_keeps_order_without_jitter() {
        let mut link = DelayedLink::new(LinkSettings::delay(5.0), 1);
        let mut got = Vec::new();
        for k in 0..20u64 {
            let now = k * 1_000_000;
            link.send(
                now,
                RemoteArm {
                    header: FrameHeader::new(k, now),
                    ..RemoteArm::default()
                },
            );
            link.deliver(now, |r| got.push((k, r.header.seq)));
        }
        assert_eq!(got.len(), 15);
        assert!(got.iter().all(|(at, seq)| at - seq == 5), "{got:?}");
    }

    #[test]
    fn a_lossy_link_loses_about_its_share_and_an_outage_everything() {
        let settings = LinkSettings {
            loss: 0.2,
            outage_s: Some((1.0, 1.5)),
            ..LinkSettings::INSTANT
        };
        let mut link = DelayedLink::new(settings, 9);
        let mut arrived = [0u64; 2];
        for k in 0..2000u64 {
            let now = k * 1_000_000;
            link.send(now, RemoteArm::default());
            let in_outage = (1000..1500).contains(&k);
            link.deliver(now, |_| arrived[usize::from(in_outage)] += 1);
        }
        assert_eq!(arrived[1], 0);
        // 1500 ticks outside the outage, 80 % of them arrive: 1200 ± 5 standard deviations.
        assert!((1200.0 - arrived[0] as f64).abs() < 5.0 * (1500.0f64 * 0.2 * 0.8).sqrt());
        assert_eq!(link.counts(), (2000, 2000 - arrived[0]));
    }

    fn thirty_degrees() -> Config {
        let mut c = Config::default();
        c.simulator.world.ruler_angle_deg = 30.0;
        c
    }

    /// The goal, on the harness: with compensation the loop is stable at 20 ms one way
    /// and draws at least 2 cm along the 30-degree ruler.
    #[test]
    fn with_compensation_twenty_ms_one_way_is_stable_and_draws_two_cm() {
        let config = thirty_degrees();
        assert_eq!(config.control.remote.compensation, DelayCompensation::Cdob);
        let r = run(&config, 1, 20.0, LinkSettings::delay(20.0), |_| {});
        assert!(r.stable, "{r:?}");
        assert!(r.report.drawn_length_m >= 0.02, "{r:?}");
        assert_eq!(
            r.link_lost_ticks, 0,
            "a link that only delays is never lost"
        );
    }

    /// The stability verdict is not a formality: a compensation tuned far too slow for a 50 ms
    /// delay (cut-off 5 rad/s, leak 1 rad/s) makes the arms oscillate, and the run says so.
    #[test]
    fn a_badly_tuned_compensation_is_found_unstable() {
        let mut config = thirty_degrees();
        config.control.remote.cdob_cutoff_rad_s = 5.0;
        config.control.remote.cdob_leak_rad_s = 1.0;
        let r = run(&config, 1, 20.0, LinkSettings::delay(50.0), |_| {});
        assert!(!r.stable, "{r:?}");
        assert!(r.final_velocity_rms_rad_s > 10.0 * CALM_RAD_S, "{r:?}");
    }

    /// How far the slave may creep in the outage's second while it holds, pressing the pencil
    /// on the paper: the one-controller safe hold creeps 12.4 mrad in joint 3 at the same moment
    /// of the same demonstration (its position hold is the law's soft Kp = 100 1/s²).
    const HOLD_CREEP_RAD: f64 = 0.02;

    /// Link loss in one direction, then in the other: both sides go safe within the timeout
    /// (plus the time the news takes to cross), the slave holds its pose, the master floats,
    /// and when the link returns both resume without a torque jump larger than the run's own
    /// tick-to-tick changes in teleoperation.
    #[test]
    fn a_lost_link_in_either_direction_makes_both_sides_safe_and_resumes_smoothly() {
        for cut_master_to_slave in [true, false] {
            let config = thirty_degrees();
            let delay_ms = 5.0;
            let (from, to) = (6.0, 7.0);
            let cut = LinkSettings {
                outage_s: Some((from, to)),
                ..LinkSettings::delay(delay_ms)
            };
            let whole = LinkSettings::delay(delay_ms);
            let driver = Driver::Operator {
                config: config.operator.clone(),
                seed: 1,
            };
            let mut h = SplitHarness::new(&config, driver, whole, 1);
            if cut_master_to_slave {
                h.to_slave = DelayedLink::new(cut, 1);
            } else {
                h.to_master = DelayedLink::new(cut, 2);
            }
            let timeout = h.master.timeout_ticks();
            let period = config.control.period_s;
            let blend = (config.control.mode_blend_s / period).round() as u64;
            let delay = (delay_ms * 1e-3 / period).round() as u64;
            let (cut_tick, back_tick) = ((from / period) as u64, (to / period) as u64);
            let mut safe_at = [None::<u64>; 2];
            let mut up_again = [None::<u64>; 2];
            let mut hold_pose = None;
            let mut largest_step_teleop = 0.0f64;
            let mut largest_step_switch = 0.0f64;
            let mut last: Option<([f64; 3], [f64; 3])> = None;
            for k in 0..9000u64 {
                let t = h.step();
                let sides = [&t.master, &t.slave];
                for (i, o) in sides.iter().enumerate() {
                    let lost = o.flags & shared::frames::control_flags::LINK_LOST != 0;
                    if k >= cut_tick && lost && safe_at[i].is_none() {
                        safe_at[i] = Some(k);
                    }
                    if k >= back_tick && !lost && up_again[i].is_none() {
                        up_again[i] = Some(k);
                    }
                }
                let now = (t.master.motor, t.slave.motor);
                if let Some((m, s)) = last {
                    let step = (0..3)
                        .map(|j| (now.0[j] - m[j]).abs().max((now.1[j] - s[j]).abs()))
                        .fold(0.0, f64::max);
                    let switching = (cut_tick..cut_tick + 3 * delay + timeout + blend + 5)
                        .contains(&k)
                        || (back_tick..back_tick + 3 * delay + blend + 5).contains(&k);
                    if switching {
                        largest_step_switch = largest_step_switch.max(step);
                    } else if (1000..cut_tick).contains(&k) {
                        largest_step_teleop = largest_step_teleop.max(step);
                    }
                }
                last = Some(now);
                // Fully safe: past the detection and the blend.
                let settled = cut_tick + 2 * delay + timeout + blend + 2;
                if (settled..back_tick).contains(&k) {
                    let pose = *hold_pose.get_or_insert(t.slave.estimate.angle);
                    for j in 0..3 {
                        assert!(
                            (t.slave.estimate.angle[j] - pose[j]).abs() < HOLD_CREEP_RAD,
                            "tick {k}: the slave must hold its pose"
                        );
                        assert_eq!(t.master.reference[j], 0.0, "the master must not push");
                    }
                    assert_eq!(t.master.link, LinkState::Lost);
                    assert_eq!(t.slave.link, LinkState::Lost);
                }
            }
            let direction = if cut_master_to_slave {
                "master->slave"
            } else {
                "slave->master"
            };
            for (i, name) in ["master", "slave"].iter().enumerate() {
                let safe =
                    safe_at[i].unwrap_or_else(|| panic!("{direction}: {name} never went safe"));
                // The silent side notices after the timeout; the other after one more crossing.
                assert!(
                    safe - cut_tick <= delay + timeout + 1 + delay + 1,
                    "{direction}: {name} safe {} ticks after the cut",
                    safe - cut_tick
                );
                let up = up_again[i].unwrap_or_else(|| panic!("{direction}: {name} never resumed"));
                assert!(
                    up - back_tick <= 3 * delay + 2,
                    "{direction}: {name} resumed late"
                );
            }
            assert!(
                largest_step_switch <= 2.0 * largest_step_teleop.max(1e-3),
                "{direction}: torque step {largest_step_switch} N·m at a switch, {largest_step_teleop} in teleoperation"
            );
        }
    }
}
