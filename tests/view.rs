//! The live viewer as Foxglove sees it: a WebSocket client speaking the Foxglove protocol
//! connects to `bilateral-view` during a teleoperation run of the real processes, receives the
//! channel advertisements, subscribes to the control state and the scene, receives them at the
//! configured rates (by their stamps) and decodes one of each with the advertised schema; and
//! a recorded episode exported with its scene holds every channel and the drawn trace.

mod support;

use foxglove::messages::{FrameTransforms, SceneUpdate};
use logger::frame_encoding::{ProtoFrame, DESCRIPTOR_SET};
use prost::Message as _;
use rig::process::Service;
use shared::frames::{service_id, ControlState};
use shared::ipc;
use std::collections::BTreeMap;
use std::net::{SocketAddr, TcpListener};
use std::time::Duration;
use view::client::{Client, Received};
use view::feed::{SCENE_TOPIC, TRANSFORMS_TOPIC};

/// A port nobody listens on now.
fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// Stamps of consecutive messages must be at least `every_ns` apart (the thinning's promise,
/// exact whatever the host's timing); returns how many there were.
fn assert_spacing(messages: &[&Received], every_ns: u64, topic: &str) -> usize {
    for w in messages.windows(2) {
        assert!(
            w[1].log_time >= w[0].log_time + every_ns,
            "{topic}: messages {} ns apart, configured at most one per {every_ns} ns",
            w[1].log_time.saturating_sub(w[0].log_time)
        );
    }
    messages.len()
}

#[test]
fn a_foxglove_client_watches_a_teleoperation_run_live() {
    let _one = support::exclusive();
    let port = free_port();
    let mut bench = support::Bench::with_runtime(
        "view",
        &format!("\n[view]\naddress = \"127.0.0.1:{port}\"\n"),
    );
    bench.start(Service::Control, &["--mode", "teleop"]);
    bench.start(Service::View, &["--angle", "30"]);
    bench.wait_ready(&[service_id::CONTROL, service_id::VIEW]);
    bench.start(Service::Device, &["--angle", "30"]);
    bench.wait_ready(&[service_id::DEVICE]);
    let addr: SocketAddr = format!("127.0.0.1:{port}").parse().unwrap();

    // The protocol's former name is refused: the SDK's server speaks it as foxglove.sdk.v1.
    let old = Client::connect_with(addr, "foxglove.websocket.v1", Duration::from_secs(2));
    assert!(
        old.is_err(),
        "the server accepted only the former subprotocol name"
    );

    let mut client = Client::connect(addr, Duration::from_secs(15))
        .unwrap_or_else(|e| panic!("{e}\n--- log ---\n{}", bench.log_text()));
    let state_topic = ipc::CONTROL_STATE.name;
    client
        .wait_for_channels(
            &[
                state_topic,
                SCENE_TOPIC,
                TRANSFORMS_TOPIC,
                ipc::DEVICE_SAMPLE.name,
            ],
            Duration::from_secs(10),
        )
        .unwrap();
    let info = client.server_info.clone().unwrap();
    assert_eq!(info["name"], "bilateral", "{info}");
    // Every recorded topic is advertised with the episodes' protobuf schema.
    for topic in logger::episode::Channel::ALL {
        let c = client
            .channel(topic.topic())
            .unwrap_or_else(|| panic!("{} not advertised", topic.topic()));
        assert_eq!(
            (c.encoding.as_str(), c.schema_encoding.as_str()),
            ("protobuf", "protobuf")
        );
        assert_eq!(
            c.schema_name,
            format!("bilateral.episode.{}", topic.message_name())
        );
        assert_eq!(
            c.schema, DESCRIPTOR_SET,
            "{}: not the episodes' schema",
            c.topic
        );
    }
    // The advertised schema describes the message it names.
    let state = client.channel(state_topic).unwrap().clone();
    let set = prost_types::FileDescriptorSet::decode(state.schema.as_slice()).unwrap();
    let described = set.file.iter().any(|f| {
        f.package() == "bilateral.episode"
            && f.message_type.iter().any(|m| m.name() == "ControlState")
    });
    assert!(
        described,
        "the advertised FileDescriptorSet has no bilateral.episode.ControlState"
    );
    let scene = client.channel(SCENE_TOPIC).unwrap().clone();
    assert_eq!(scene.schema_name, "foxglove.SceneUpdate");

    client
        .subscribe(&[state_topic, SCENE_TOPIC, TRANSFORMS_TOPIC])
        .unwrap();
    let seconds = 3.0;
    let got = client
        .collect_for(Duration::from_secs_f64(seconds))
        .unwrap();
    let mut by_topic: BTreeMap<&str, Vec<&Received>> = BTreeMap::new();
    for m in &got {
        by_topic.entry(m.topic.as_str()).or_default().push(m);
    }
    let config = shared::Config::default();
    let rates = &config.view.rates_hz;
    let states = &by_topic.get(state_topic).cloned().unwrap_or_default();
    let scenes = &by_topic.get(SCENE_TOPIC).cloned().unwrap_or_default();
    let n_states = assert_spacing(states, (1e9 / rates.control_state) as u64, state_topic);
    // Scene messages alternate between the moving parts (at the scene rate) and, once a
    // second, the fixed ones; the moving ones are the updates with the arms.
    let decoded: Vec<(u64, SceneUpdate)> = scenes
        .iter()
        .map(|m| (m.log_time, SceneUpdate::decode(m.data.as_slice()).unwrap()))
        .collect();
    let moving: Vec<&Received> = scenes
        .iter()
        .zip(&decoded)
        .filter(|(_, (_, u))| u.entities.iter().any(|e| e.id == "arm/slave"))
        .map(|(m, _)| *m)
        .collect();
    let n_moving = assert_spacing(&moving, (1e9 / rates.scene) as u64, SCENE_TOPIC);
    // At least 40 % of the configured rate arrived (a generous bound for a loaded host; the
    // upper bound is the spacing above).
    assert!(
        n_states as f64 >= 0.4 * rates.control_state * seconds,
        "{n_states} control states in {seconds} s at {} Hz\n{}",
        rates.control_state,
        bench.log_text()
    );
    assert!(
        n_moving as f64 >= 0.4 * rates.scene * seconds,
        "{n_moving} scene updates in {seconds} s at {} Hz",
        rates.scene
    );
    // One of each, decoded with the advertised schema's message.
    let s = ControlState::decode(&states.last().unwrap().data).unwrap();
    assert_eq!(s.mode, shared::frames::ControlMode::Teleoperation as u32);
    assert!(s.header.seq > 0 && s.slave.angle.iter().all(|x| x.is_finite()));
    let ids: Vec<&str> = decoded
        .iter()
        .flat_map(|(_, u)| u.entities.iter().map(|e| e.id.as_str()))
        .collect();
    for id in [
        "arm/slave",
        "arm/master",
        "force/slave",
        "trace",
        "lab/paper",
        "lab/edge",
    ] {
        assert!(ids.contains(&id), "no scene entity {id}: {ids:?}");
    }
    let tf = by_topic
        .get(TRANSFORMS_TOPIC)
        .and_then(|t| t.last())
        .expect("transforms");
    let tf = FrameTransforms::decode(tf.data.as_slice()).unwrap();
    assert!(tf
        .transforms
        .iter()
        .any(|t| t.child_frame_id == "slave_tip"));
    client.close();
}

#[test]
fn an_episode_exported_with_its_scene_holds_every_channel_and_the_trace() {
    let dir = tempfile::tempdir().unwrap();
    let mut config = shared::Config::default();
    config.simulator.world.ruler_angle_deg = 30.0;
    let (episode, _) =
        harness::record::record_episode(&config, 1, 6.0, dir.path(), "drawn").unwrap();
    let out = dir.path().join("drawn-scene.mcap");
    let done = view::replay::export(&config, &episode, &out).unwrap();
    let recorded = logger::reader::read_episode(&episode).unwrap();
    assert!(done.trace_points > 10, "a demonstration draws: {done:?}");
    let bytes = std::fs::read(&out).unwrap();
    let mut counts: BTreeMap<String, u64> = BTreeMap::new();
    let mut last_scene = None;
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        *counts.entry(m.channel.topic.clone()).or_default() += 1;
        if m.channel.topic == SCENE_TOPIC {
            last_scene = Some(m.data.to_vec());
        }
    }
    assert_eq!(
        counts[ipc::DEVICE_SAMPLE.name],
        recorded.device_samples.len() as u64
    );
    assert_eq!(
        counts[ipc::CONTROL_STATE.name],
        recorded.control_states.len() as u64
    );
    assert_eq!(counts[ipc::SIM_TRUTH.name], recorded.sim_truth.len() as u64);
    assert!(counts[TRANSFORMS_TOPIC] > 0);
    // The last scene update's trace is the drawn line, on the paper.
    let update = SceneUpdate::decode(last_scene.unwrap().as_slice()).unwrap();
    let trace = update
        .entities
        .iter()
        .find(|e| e.id == "trace")
        .expect("trace entity");
    let points: usize = trace.lines.iter().map(|l| l.points.len()).sum();
    assert_eq!(points, done.trace_points);
    let z = config.simulator.world.paper_height_m;
    for p in trace.lines.iter().flat_map(|l| &l.points) {
        assert!(
            (p.z - z).abs() < 0.003,
            "a trace point {} m from the paper",
            p.z - z
        );
    }
    // An existing file is not overwritten.
    let e = view::replay::export(&config, &episode, &out).unwrap_err();
    assert!(e.to_string().contains("drawn-scene.mcap"), "{e}");
    assert_eq!(std::fs::read(&out).unwrap(), bytes);
}

/// The message of the episodes' schema named `name` (in package `bilateral.episode`).
fn message<'a>(
    set: &'a prost_types::FileDescriptorSet,
    name: &str,
) -> Option<&'a prost_types::DescriptorProto> {
    set.file
        .iter()
        .filter(|f| f.package() == "bilateral.episode")
        .flat_map(|f| &f.message_type)
        .find(|m| m.name() == name)
}

#[test]
fn every_path_of_the_committed_layout_is_a_field_the_viewer_sends() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../deploy/foxglove/bilateral-layout.json");
    let layout: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    let set = prost_types::FileDescriptorSet::decode(DESCRIPTOR_SET).unwrap();
    let mut paths = Vec::new();
    for (panel, cfg) in layout["configById"].as_object().unwrap() {
        for p in cfg["paths"].as_array().into_iter().flatten() {
            paths.push((panel.clone(), p["value"].as_str().unwrap().to_owned()));
        }
        if let Some(p) = cfg["topicPath"].as_str() {
            paths.push((panel.clone(), p.to_owned()));
        }
        for topic in cfg["topics"].as_object().into_iter().flat_map(|t| t.keys()) {
            assert!(
                [SCENE_TOPIC, TRANSFORMS_TOPIC].contains(&topic.as_str()),
                "{panel} shows {topic}, which the viewer does not send"
            );
        }
    }
    assert!(
        paths.len() >= 30,
        "the plots of both arms are there: {}",
        paths.len()
    );
    for (panel, p) in &paths {
        // "topic"{filter}.field.field[index]
        let rest = p
            .strip_prefix('"')
            .unwrap_or_else(|| panic!("{panel}: {p}: topic not quoted"));
        let (topic, rest) = rest.split_once('"').unwrap();
        let channel = logger::episode::Channel::from_topic(topic)
            .unwrap_or_else(|| panic!("{panel}: {topic} is not a topic the viewer sends"));
        let rest = match rest.strip_prefix('{') {
            Some(r) => {
                let (filter, r) = r.split_once('}').unwrap();
                let field = filter.split("==").next().unwrap();
                let m = message(&set, channel.message_name()).unwrap();
                assert!(
                    m.field.iter().any(|f| f.name() == field),
                    "{panel}: filter {filter}"
                );
                r
            }
            None => rest,
        };
        let mut m = message(&set, channel.message_name()).unwrap();
        for part in rest.split('.').filter(|s| !s.is_empty()) {
            let name = part.split('[').next().unwrap();
            let f = m
                .field
                .iter()
                .find(|f| f.name() == name)
                .unwrap_or_else(|| panic!("{panel}: {p}: {} has no field {name}", m.name()));
            if let Some(t) = f.type_name.as_deref() {
                m = message(&set, t.rsplit('.').next().unwrap()).unwrap();
            }
        }
    }
}

#[test]
fn a_recorded_episode_is_served_at_its_pace_to_a_client() {
    let dir = tempfile::tempdir().unwrap();
    let mut config = shared::Config::default();
    config.simulator.world.ruler_angle_deg = 30.0;
    let (episode, _) =
        harness::record::record_episode(&config, 2, 2.0, dir.path(), "served").unwrap();
    let recorded = logger::reader::read_episode(&episode).unwrap();
    let port = free_port();
    config.view.address = format!("127.0.0.1:{port}");
    let shutdown = shared::shutdown::Shutdown::new();
    let stop = shutdown.clone();
    let (tx, rx) = std::sync::mpsc::channel();
    let server = std::thread::spawn(move || {
        // Four times the recorded pace: 0.5 s of playing.
        view::replay::serve(
            &config,
            &episode,
            config.view.socket_address().unwrap(),
            4.0,
            &stop,
            |a| tx.send(a).unwrap(),
        )
    });
    let addr = rx
        .recv_timeout(Duration::from_secs(30))
        .expect("the server listens");
    let mut client = Client::connect(addr, Duration::from_secs(10)).unwrap();
    client
        .wait_for_channels(
            &[ipc::DEVICE_SAMPLE.name, SCENE_TOPIC],
            Duration::from_secs(10),
        )
        .unwrap();
    client
        .subscribe(&[ipc::DEVICE_SAMPLE.name, SCENE_TOPIC])
        .unwrap();
    let got = client.collect_for(Duration::from_secs(4)).unwrap();
    // Bounded: the player stops on its own once the episode is played, or here.
    shutdown.request();
    let played = server.join().unwrap().unwrap();
    let frames = recorded.device_samples.len()
        + recorded.sim_truth.len()
        + recorded.torque_commands.len()
        + recorded.control_states.len()
        + recorded.policy_commands.len()
        + recorded.health.len();
    assert_eq!(played as usize, frames, "every recorded frame was played");
    let samples: Vec<&Received> = got
        .iter()
        .filter(|m| m.topic == ipc::DEVICE_SAMPLE.name)
        .collect();
    // The recorded stamps are the messages' log times, thinned to the configured rate.
    let n = assert_spacing(&samples, 10_000_000, ipc::DEVICE_SAMPLE.name);
    assert!(n >= 150, "{n} device samples of a 2 s episode at 100 Hz");
    let first = shared::frames::DeviceSample::decode(&samples[0].data).unwrap();
    assert!(recorded
        .device_samples
        .iter()
        .any(|s| s.header.seq == first.header.seq));
    assert!(got.iter().any(|m| m.topic == SCENE_TOPIC));
}
