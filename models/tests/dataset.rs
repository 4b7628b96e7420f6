//! The data set reader on real episodes (recorded in virtual time) and on broken ones.

use logger::episode::{EpisodeWriter, WriterSettings};
use models::dataset::{self, DatasetError, ModelKind};
use shared::frames::{ControlState, DeviceSample, FrameHeader};
use shared::Config;
use std::io::Cursor;
use std::path::Path;

const SETTINGS: WriterSettings = WriterSettings {
    chunk_size_bytes: 65536,
    zstd_level: 3,
    encoding: logger::episode::Encoding::Protobuf,
};

fn record(dir: &Path, angle: f64, seed: u64, seconds: f64) {
    let mut c = Config::default();
    c.simulator.world.ruler_angle_deg = angle;
    let name = format!("demo_{angle}deg_seed{seed}");
    harness::record::record_episode(&c, seed, seconds, dir, &name).unwrap();
}

#[test]
fn sequences_are_sampled_at_the_policy_period_with_targets_one_horizon_ahead() {
    let dir = tempfile::tempdir().unwrap();
    record(dir.path(), 0.0, 1, 10.0);
    record(dir.path(), 30.0, 2, 10.0);
    let config = Config::default();
    for kind in [ModelKind::TorqueReference, ModelKind::MasterCommand] {
        let set = dataset::load(dir.path(), kind, &config).unwrap();
        assert_eq!(set.train.len(), 1);
        let v = &set.validation;
        // Ticks 0..9999, the first 5 s dropped, one step per 20 ms: steps at 5.00, 5.02, ...,
        // 9.96 s, whose targets are 20 ms later (the step at 9.98 s would need tick 10 000).
        assert_eq!(v.inputs.len(), 249);
        assert_eq!(v.inputs[0].len(), 9);
        assert_eq!(v.targets[0].len(), kind.output_size());
        // Horizon = period, so each target is the next step's current value.
        for k in 0..v.inputs.len() - 1 {
            assert_eq!(v.targets[k], v.current[k + 1]);
        }
        assert_eq!(set.data_hash.len(), 64);
    }
}

fn write_episode(path: &Path, states: &[ControlState], samples: bool) {
    let mut w = EpisodeWriter::new(Cursor::new(Vec::new()), SETTINGS, "test").unwrap();
    for s in states {
        if samples {
            w.write(
                &DeviceSample {
                    header: FrameHeader::new(s.sample_seq, 0),
                    ..DeviceSample::default()
                },
                0,
            )
            .unwrap();
        }
        w.write(s, 0).unwrap();
    }
    std::fs::write(path, w.finish(Default::default()).unwrap().into_inner()).unwrap();
}

fn states(n: u64) -> Vec<ControlState> {
    (0..n)
        .map(|i| ControlState {
            header: FrameHeader::new(i, i * 1_000_000),
            sample_seq: i,
            ..ControlState::default()
        })
        .collect()
}

#[test]
fn broken_episodes_are_refused_with_their_reason() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bad.mcap");
    let check = |e: DatasetError, word: &str| {
        let msg = e.to_string();
        assert!(msg.contains(word) && msg.contains("bad.mcap"), "{msg}");
    };

    let mut gap = states(6000);
    gap.remove(3000);
    write_episode(&path, &gap, true);
    check(dataset::checked_states(&path).unwrap_err(), "gap");

    let mut missed = states(6000);
    for s in missed.iter_mut().skip(4000) {
        s.sample_seq += 1; // control skipped a device tick
    }
    write_episode(&path, &missed, true);
    check(dataset::checked_states(&path).unwrap_err(), "missed ticks");

    let mut old = states(6000);
    old[10].header.schema_version = 99;
    write_episode(&path, &old, true);
    check(
        dataset::checked_states(&path).unwrap_err(),
        "schema version 99",
    );

    write_episode(&path, &[], true);
    check(
        dataset::checked_states(&path).unwrap_err(),
        "bilateral/control/state",
    );

    write_episode(&path, &states(6000), true);
    let bytes = std::fs::read(&path).unwrap();
    std::fs::write(&path, &bytes[..bytes.len() / 2]).unwrap();
    check(dataset::checked_states(&path).unwrap_err(), "cut short");

    std::fs::write(&path, b"not an episode").unwrap();
    check(
        dataset::checked_states(&path).unwrap_err(),
        "not an MCAP file",
    );

    write_episode(&path, &states(3000), true);
    let err =
        dataset::load(dir.path(), ModelKind::TorqueReference, &Config::default()).unwrap_err();
    check(err, "too short");
}
