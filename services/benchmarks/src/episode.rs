//! `bilateral bench episode`: what an episode costs in each encoding. One teleoperation
//! demonstration in virtual time, its frames written through the logger's episode writer as
//! protobuf (what the logger writes) and as JSON (the earlier format), side by side in one run:
//! file size per recording (with and without the simulator's ground truth, which a hardware run
//! does not have), the writer's CPU time, the reader's time, and the largest rounding the
//! protobuf file's 32-bit floats introduced.

use logger::episode::{Encoding, EpisodeWriter, WriterSettings};
use logger::reader::{read_episode_bytes, Episode};
use shared::frames::{ControlState, DeviceSample, SimTruth, TorqueCommand};
use shared::Config;
use std::collections::BTreeMap;
use std::io::Cursor;
use std::time::Instant;

/// Arguments of `bilateral bench episode`.
#[derive(Debug, Clone, clap::Args)]
pub struct EpisodeArgs {
    /// Length of the demonstration (s of virtual time).
    #[arg(long, default_value_t = 10.0, value_parser = shared::arg_range::seconds_within(1.0, 600.0))]
    pub seconds: f64,
    /// Repetitions of each write and read; the median is reported.
    #[arg(long, default_value_t = 5)]
    pub repeat: usize,
}

/// The frames of one demonstration.
#[derive(Debug, Default)]
struct Frames {
    samples: Vec<DeviceSample>,
    truth: Vec<SimTruth>,
    commands: Vec<TorqueCommand>,
    states: Vec<ControlState>,
}

/// One encoding's figures.
#[derive(Debug, Clone, PartialEq)]
pub struct Cost {
    /// The encoding.
    pub encoding: Encoding,
    /// File size with every channel (bytes).
    pub bytes: usize,
    /// File size without the simulator's ground truth (bytes).
    pub bytes_without_truth: usize,
    /// Median CPU time of writing the file (s).
    pub write_cpu_s: f64,
    /// Median time of reading it back into frames (s).
    pub read_s: f64,
}

fn thread_cpu_s() -> f64 {
    use nix::time::{clock_gettime, ClockId};
    let t = clock_gettime(ClockId::CLOCK_THREAD_CPUTIME_ID).expect("the thread CPU clock exists");
    t.tv_sec() as f64 + t.tv_nsec() as f64 * 1e-9
}

fn write(frames: &Frames, settings: WriterSettings, truth: bool) -> anyhow::Result<Vec<u8>> {
    let mut w = EpisodeWriter::new(Cursor::new(Vec::new()), settings, "bench")?;
    for i in 0..frames.samples.len() {
        let t = frames.samples[i].header.stamp_ns;
        w.write(&frames.samples[i], t)?;
        if truth {
            w.write(&frames.truth[i], t)?;
        }
        w.write(&frames.commands[i], t)?;
        w.write(&frames.states[i], t)?;
    }
    Ok(w.finish(BTreeMap::new())?.into_inner())
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Largest absolute differences between the frames and what a file gave back: joint angle
/// (rad), torque (N·m), position (m).
fn rounding(frames: &Frames, e: &Episode) -> (f64, f64, f64) {
    let worst = |a: &[f64], b: &[f64]| {
        a.iter()
            .zip(b)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f64::max)
    };
    let mut angle: f64 = 0.0;
    let mut torque: f64 = 0.0;
    let mut position: f64 = 0.0;
    for (a, b) in frames.states.iter().zip(&e.control_states) {
        angle = angle
            .max(worst(&a.slave.angle, &b.slave.angle))
            .max(worst(&a.master.angle, &b.master.angle));
        torque = torque
            .max(worst(&a.slave.reaction_torque, &b.slave.reaction_torque))
            .max(worst(&a.slave.motor_torque, &b.slave.motor_torque))
            .max(worst(&a.master.motor_torque, &b.master.motor_torque));
    }
    for (a, b) in frames.truth.iter().zip(&e.sim_truth) {
        position = position.max(worst(&a.pencil_tip, &b.pencil_tip));
    }
    (angle, torque, position)
}

/// Runs the bench and prints its table.
pub fn run(args: &EpisodeArgs, config: &Config) -> anyhow::Result<()> {
    if !(args.seconds.is_finite() && args.seconds >= 1.0 && args.seconds <= 600.0) {
        anyhow::bail!("--seconds must be in 1..=600, got {}", args.seconds);
    }
    if !(1..=100).contains(&args.repeat) {
        anyhow::bail!("--repeat must be in 1..=100, got {}", args.repeat);
    }
    let mut frames = Frames::default();
    harness::teleop::run(config, 1, args.seconds, |tick| {
        frames.samples.push(tick.sample);
        frames.truth.push(tick.truth);
        frames.commands.push(tick.command);
        frames.states.push(tick.state);
    });
    let mut costs = Vec::new();
    let mut protobuf_episode = None;
    for encoding in [Encoding::Json, Encoding::Protobuf] {
        let settings = WriterSettings {
            encoding,
            ..WriterSettings::from_config(&config.logger)
        };
        let mut cpu = Vec::new();
        let mut file = Vec::new();
        for _ in 0..args.repeat {
            let t = thread_cpu_s();
            file = write(&frames, settings, true)?;
            cpu.push(thread_cpu_s() - t);
        }
        let mut read = Vec::new();
        let mut episode = None;
        for _ in 0..args.repeat {
            let t = Instant::now();
            episode = Some(read_episode_bytes(&file, "bench")?);
            read.push(t.elapsed().as_secs_f64());
        }
        let episode = episode.expect("read at least once");
        anyhow::ensure!(
            episode.control_states.len() == frames.states.len(),
            "{encoding:?}: {} states read back of {}",
            episode.control_states.len(),
            frames.states.len()
        );
        costs.push(Cost {
            encoding,
            bytes: file.len(),
            bytes_without_truth: write(&frames, settings, false)?.len(),
            write_cpu_s: median(cpu),
            read_s: median(read),
        });
        if encoding == Encoding::Protobuf {
            protobuf_episode = Some(episode);
        }
    }
    let json = costs[0].clone();
    println!(
        "episode of a {:.0} s teleoperation in virtual time ({} ticks, 4 channels at 1 kHz), zstd level {}, {} KiB chunks; medians of {} writes and reads:",
        args.seconds,
        frames.states.len(),
        config.logger.zstd_level,
        config.logger.chunk_size_bytes / 1024,
        args.repeat
    );
    println!("| encoding | file | ratio to JSON | without sim truth | ratio | write CPU | read |");
    println!("|---|---|---|---|---|---|---|");
    for c in &costs {
        println!(
            "| {} | {:.2} MB | {:.2}x | {:.2} MB | {:.2}x | {:.0} ms | {:.0} ms |",
            c.encoding.message_encoding(),
            c.bytes as f64 / 1e6,
            c.bytes as f64 / json.bytes as f64,
            c.bytes_without_truth as f64 / 1e6,
            c.bytes_without_truth as f64 / json.bytes_without_truth as f64,
            c.write_cpu_s * 1e3,
            c.read_s * 1e3
        );
    }
    let (angle, torque, position) = rounding(&frames, &protobuf_episode.expect("measured"));
    println!(
        "largest rounding in the protobuf file: joint angle {angle:.1e} rad, torque {torque:.1e} N·m, pencil position {position:.1e} m"
    );
    Ok(())
}
