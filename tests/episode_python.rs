//! Episodes read from Python with the standard MCAP libraries: the snippet of
//! docs/processes.md, run as it is written there, against a demonstration recorded in virtual
//! time and against a file with a frame of every channel; the frame counts and a value it
//! decodes must equal what `logger::reader` reads.

use logger::episode::{EpisodeWriter, WriterSettings};
use logger::reader::{read_episode, read_episode_bytes, Episode};
use shared::frames::{FrameHeader, Health, PolicyCommand};
use shared::Config;
use std::collections::BTreeMap;
use std::io::Cursor;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// The Python block of docs/processes.md that uses `mcap_protobuf`.
fn snippet() -> String {
    let doc =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("../docs/processes.md"))
            .expect("docs/processes.md");
    doc.split("```python\n")
        .skip(1)
        .map(|b| b.split("```").next().expect("a closed block"))
        .find(|b| b.contains("mcap_protobuf"))
        .expect("docs/processes.md shows reading an episode with mcap_protobuf")
        .to_owned()
}

/// Runs the snippet on `file`, at most 120 s; its printed JSON.
fn python(file: &Path) -> serde_json::Value {
    let mut child = Command::new("python3")
        .arg("-c")
        .arg(snippet())
        .arg(file)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("python3 runs (deploy/setup.sh installs its MCAP packages)");
    let start = Instant::now();
    while child.try_wait().expect("waiting for python3").is_none() {
        if start.elapsed() > Duration::from_secs(120) {
            let _ = child.kill();
            panic!("python3 took more than 120 s");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let out = child.wait_with_output().expect("python3's output");
    assert!(
        out.status.success(),
        "the snippet failed (run deploy/setup.sh for Python's mcap and mcap-protobuf-support): {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("the snippet prints JSON")
}

fn counts_of(e: &Episode) -> BTreeMap<String, u64> {
    use logger::episode::Channel;
    let n = [
        (Channel::DeviceSample, e.device_samples.len()),
        (Channel::SimTruth, e.sim_truth.len()),
        (Channel::TorqueCommand, e.torque_commands.len()),
        (Channel::ControlState, e.control_states.len()),
        (Channel::PolicyCommand, e.policy_commands.len()),
        (Channel::Health, e.health.len()),
        (Channel::PolicyChunk, e.policy_chunks.len()),
    ];
    n.into_iter()
        .filter(|(_, k)| *k > 0)
        .map(|(c, k)| (c.topic().to_owned(), k as u64))
        .collect()
}

fn python_counts(v: &serde_json::Value) -> BTreeMap<String, u64> {
    v["counts"]
        .as_object()
        .expect("counts")
        .iter()
        .map(|(k, n)| (k.clone(), n.as_u64().expect("a count")))
        .collect()
}

#[test]
fn python_reads_a_recorded_demonstration_as_the_reader_does() {
    let dir = tempfile::tempdir().unwrap();
    let config = Config::default();
    let (path, _) = harness::record::record_episode(&config, 1, 3.0, dir.path(), "py").unwrap();
    let e = read_episode(&path).unwrap();
    assert_eq!(e.control_states.len(), 3000);
    let v = python(&path);
    assert_eq!(python_counts(&v), counts_of(&e));
    // The same 32-bit floats, widened the same way.
    let last: Vec<f64> = v["last_slave_reaction_torque"]
        .as_array()
        .expect("a torque")
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    let want = e.control_states.last().unwrap().slave.reaction_torque;
    assert_eq!(last, want.to_vec());
    assert!(
        want.iter().any(|t| *t != 0.0),
        "a demonstration presses on the ruler"
    );
}

#[test]
fn python_reads_health_and_policy_commands_too() {
    let settings = WriterSettings::from_config(&Config::default().logger);
    let mut w = EpisodeWriter::new(Cursor::new(Vec::new()), settings, "mem").unwrap();
    for k in 0..7u64 {
        let h = Health {
            header: FrameHeader::new(k, k * 100_000_000),
            service: 2,
            ticks: 100 * k,
            ..Health::default()
        };
        w.write(&h, k).unwrap();
    }
    for k in 0..5u64 {
        let c = PolicyCommand {
            header: FrameHeader::new(k, k * 20_000_000),
            model_kind: 2,
            model_hash: u64::MAX - k,
            values: [0.25; 9],
            ..PolicyCommand::default()
        };
        w.write(&c, k).unwrap();
    }
    let bytes = w.finish(BTreeMap::new()).unwrap().into_inner();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("all.mcap");
    std::fs::write(&path, &bytes).unwrap();
    let e = read_episode_bytes(&bytes, "mem").unwrap();
    assert_eq!(e.policy_commands[4].model_hash, u64::MAX - 4);
    let v = python(&path);
    assert_eq!(python_counts(&v), counts_of(&e));
    assert_eq!(counts_of(&e).values().sum::<u64>(), 12);
}
