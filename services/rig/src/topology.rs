//! The running system as data. A [`Topology`] lists the nodes a run starts, each a service
//! binary with its arguments, the side of a rig it runs on (the lab's iceoryx2 prefix, or the
//! far side's in a rig of two machines), what must be ready before it starts, and the
//! arguments it is started again with; every service binary says how the operating system
//! schedules it and how long its watchdog is ([`Service::scheduling`], [`Service::watchdog`]).
//! `up`, `record`, the fault matrix, chaos, the two-machine rigs and the benchmarks build their
//! run here and start it through [`crate::supervisor::Supervisor::start`]; the systemd units are
//! held to [`Topology::deployment`] by a test (`tests/systemd.rs`). Pure: building a topology
//! starts nothing.

use crate::process::{Launch, Service};
use shared::config::RuntimeConfig;
use shared::frames::ControlMode;
use std::path::Path;
use std::time::Duration;

/// Which machine of a rig a node runs on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Side {
    /// The lab: the slave arm and the logger (the only side of a run on one machine).
    Lab,
    /// The far side of a rig of two machines (the policy's GPU host, or the master's arm),
    /// under a prefix of its own.
    Far,
}

/// Delay and loss of the user-space wire between the namespaces of a rig, per direction.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WireSpec {
    /// Mean one-way delay.
    pub delay: Duration,
    /// Each packet's delay is drawn uniformly within `delay ± jitter` (and never before the
    /// packet ahead of it: the wire keeps the order, as a queue does).
    pub jitter: Duration,
    /// Probability that a packet is dropped (0..1).
    pub loss: f64,
    /// Seed of the draws.
    pub seed: u64,
}

/// How the far side of a rig of two machines is reached (the lab crate starts it:
/// `lab::remote::RemoteRig`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum RemoteLink {
    /// Both sides on this machine, the bridges over 127.0.0.1.
    Loopback {
        /// The far side's `CLOCK_MONOTONIC` minus the lab's (ns).
        clock_offset_ns: i64,
    },
    /// The far side in a network namespace of its own (`lab::netlab`), over the veth pair (no
    /// `wire`) or the user-space wire with delay and loss.
    Namespaces {
        /// Delay and loss, if the bridges go through the wire.
        wire: Option<WireSpec>,
        /// The far side's `CLOCK_MONOTONIC` minus the lab's (ns).
        clock_offset_ns: i64,
    },
    /// Only the lab side: the far side is another machine, the lab bridge as `[bridge]` says.
    Peer,
}

/// The CPU a real-time loop is pinned to, as the configuration names it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LoopCpu {
    /// `runtime.device_cpu`.
    Device,
    /// `runtime.control_cpu`.
    Control,
}

impl LoopCpu {
    /// The configuration key.
    pub fn key(self) -> &'static str {
        match self {
            LoopCpu::Device => "runtime.device_cpu",
            LoopCpu::Control => "runtime.control_cpu",
        }
    }

    /// The CPU `runtime` names (absent: not pinned).
    pub fn of(self, runtime: &RuntimeConfig) -> Option<usize> {
        match self {
            LoopCpu::Device => runtime.device_cpu,
            LoopCpu::Control => runtime.control_cpu,
        }
    }
}

/// How the operating system runs a service's process.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Scheduling {
    /// A 1 kHz loop: SCHED_FIFO at `runtime.realtime_priority`, memory locked, pinned to the
    /// CPU `cpu` names.
    Loop {
        /// Its CPU.
        cpu: LoopCpu,
    },
    /// Normal scheduling at this nice value, off the device's CPU (on control's: the loop's
    /// SCHED_FIFO priority preempts it).
    Normal {
        /// Its nice value.
        nice: i8,
    },
}

impl Service {
    /// How the operating system runs it. The loops pin and raise themselves from the
    /// configuration (`shared::realtime`); a deployment also says so in its unit.
    pub fn scheduling(self) -> Scheduling {
        match self {
            Service::Device => Scheduling::Loop {
                cpu: LoopCpu::Device,
            },
            Service::Control => Scheduling::Loop {
                cpu: LoopCpu::Control,
            },
            // A slow model must never take the control core, nor the viewer the others.
            Service::Inference => Scheduling::Normal { nice: 5 },
            Service::View => Scheduling::Normal { nice: 10 },
            Service::Logger | Service::Bridge => Scheduling::Normal { nice: 0 },
        }
    }

    /// How long it may go without feeding its watchdog before it is taken as hung (systemd's
    /// `WatchdogSec`): the loops feed theirs only while on time.
    pub fn watchdog(self) -> Duration {
        match self {
            Service::Device | Service::Control => Duration::from_secs(1),
            _ => Duration::from_secs(2),
        }
    }
}

/// The topics of a split teleoperation that carry one arm's state to the other side.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ArmTopic {
    /// The master's arm ([`shared::ipc::MASTER_ARM`]).
    Master,
    /// The slave's arm ([`shared::ipc::SLAVE_ARM`]).
    Slave,
}

impl ArmTopic {
    /// The topic.
    pub fn topic(self) -> shared::ipc::Topic<shared::frames::RemoteArm> {
        match self {
            ArmTopic::Master => shared::ipc::MASTER_ARM,
            ArmTopic::Slave => shared::ipc::SLAVE_ARM,
        }
    }
}

/// What must be true before a node starts.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Ready {
    /// The node named `node` publishes its health under `on`'s prefix: on its own side once
    /// it is up, on the other side once the bridges carry it too.
    Health {
        /// The node.
        node: &'static str,
        /// Where its health is read.
        on: Side,
    },
    /// The health of `service` run by another machine arrives in the lab through the bridges
    /// (a rig whose far side is not started here).
    Elsewhere {
        /// The far machine's service.
        service: Service,
    },
    /// A frame of one arm's state from the node named `from` arrives under `on`'s prefix (the
    /// master's arm in the lab, through the bridges).
    Frame {
        /// Which arm's topic.
        topic: ArmTopic,
        /// The node that publishes it.
        from: &'static str,
        /// Where it is read.
        on: Side,
    },
}

impl Ready {
    /// The health of the node named `node`, read under `on`'s prefix.
    pub fn health(node: &'static str, on: Side) -> Self {
        Ready::Health { node, on }
    }

    /// The node of this topology whose start this waits on (none for another machine's).
    pub fn node(&self) -> Option<&'static str> {
        match self {
            Ready::Health { node, .. } | Ready::Frame { from: node, .. } => Some(node),
            Ready::Elsewhere { .. } => None,
        }
    }
}

/// One process of a run.
#[derive(Debug, Clone, PartialEq)]
pub struct Node {
    /// Its name in this topology (unique): the service's short name on the lab side
    /// (`device`, `control`, `bridge`, ...), `far-` before it on the far side.
    pub name: &'static str,
    /// Which binary.
    pub service: Service,
    /// Which side's prefix and configuration it runs under.
    pub side: Side,
    /// Its arguments after `--prefix P --config F`.
    pub args: Vec<String>,
    /// Its arguments when the supervisor starts it again (the logger's without the episode it
    /// was recording, which is not restarted over).
    pub restart_args: Vec<String>,
    /// Extra environment variables.
    pub env: Vec<(String, String)>,
    /// What must be ready before it starts.
    pub after: Vec<Ready>,
}

impl Node {
    /// A lab-side node of `service`, named after it, with `args` (the same on a restart) and
    /// nothing to wait for.
    pub fn new(service: Service, args: &[&str]) -> Self {
        let args: Vec<String> = args.iter().map(|s| s.to_string()).collect();
        Self {
            name: short_name(service),
            service,
            side: Side::Lab,
            restart_args: args.clone(),
            args,
            env: Vec::new(),
            after: Vec::new(),
        }
    }

    /// The same node on the far side, named `far-...`.
    pub fn far(mut self) -> Self {
        self.side = Side::Far;
        self.name = far_name(self.service);
        self
    }

    /// The same node with `more` arguments, on its first start and on restarts.
    pub fn with_args(mut self, more: &[&str]) -> Self {
        for a in more {
            self.args.push(a.to_string());
            self.restart_args.push(a.to_string());
        }
        self
    }

    /// How it is started the first time.
    pub fn launch(&self) -> Launch {
        Launch {
            service: self.service,
            args: self.args.clone(),
            env: self.env.clone(),
        }
    }

    /// How it is started again after a failure.
    pub fn restart_launch(&self) -> Launch {
        Launch {
            service: self.service,
            args: self.restart_args.clone(),
            env: self.env.clone(),
        }
    }
}

/// The lab-side node name of a service.
pub fn short_name(service: Service) -> &'static str {
    match service {
        Service::Device => "device",
        Service::Control => "control",
        Service::Logger => "logger",
        Service::Inference => "inference",
        Service::Bridge => "bridge",
        Service::View => "view",
    }
}

/// The far-side node name of a service.
pub fn far_name(service: Service) -> &'static str {
    match service {
        Service::Device => "far-device",
        Service::Control => "far-control",
        Service::Logger => "far-logger",
        Service::Inference => "far-inference",
        Service::Bridge => "far-bridge",
        Service::View => "far-view",
    }
}

/// What a run on one machine asks for.
#[derive(Debug, Clone, Copy)]
pub struct Plan<'a> {
    /// Control mode.
    pub mode: ControlMode,
    /// Seed of the simulated operator's demonstration (or of the start point).
    pub seed: Option<u64>,
    /// Ruler inclination (degrees).
    pub angle: Option<f64>,
    /// Directory of the logger's episodes.
    pub out: Option<&'a Path>,
    /// Episode to record at once, with its length in device samples (0: until stopped).
    pub episode: Option<(&'a str, u64)>,
    /// Policy for an autonomous or assisted run: adds the inference process; nobody holds the
    /// master (the virtual corrector does in an assisted run).
    pub model: Option<&'a Path>,
    /// Adds the live viewer (`bilateral-view`).
    pub view: bool,
}

impl Default for Plan<'_> {
    fn default() -> Self {
        Self {
            mode: ControlMode::Teleoperation,
            seed: None,
            angle: None,
            out: None,
            episode: None,
            model: None,
            view: false,
        }
    }
}

/// Why a topology cannot be started.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum TopologyError {
    /// It has no node.
    #[error("the topology has no node")]
    Empty,
    /// Two nodes have one name.
    #[error("two nodes are named {0:?}")]
    DuplicateName(&'static str),
    /// A node waits on a node that is not in it.
    #[error("{node} waits on {missing}, which is not in the topology")]
    UnknownNode {
        /// The waiting node.
        node: &'static str,
        /// The name it waits on.
        missing: &'static str,
    },
    /// Nodes wait on each other in a circle, so none of them could start.
    #[error("{0} wait on each other: none of them could start")]
    Cycle(String),
}

/// The processes of a run, in the order they are declared (the start order within a wave).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Topology {
    /// Its nodes.
    pub nodes: Vec<Node>,
}

impl Topology {
    /// A run on one machine: the logger, control, inference (with a model), the viewer (if
    /// asked for) and the device, which starts the clock and so starts last, once every other
    /// node reports its health (then no sample goes unanswered or unrecorded).
    pub fn local(plan: &Plan) -> Self {
        let mut logger = Node::new(Service::Logger, &[]);
        if let Some(out) = plan.out {
            logger = logger.with_args(&["--out", &out.display().to_string()]);
        }
        if let Some((name, ticks)) = plan.episode {
            // Only the first start records it.
            logger.args.extend([
                "--episode".into(),
                name.into(),
                "--ticks".into(),
                ticks.to_string(),
            ]);
        }
        let control = Node::new(Service::Control, &["--mode", plan.mode.arg()]);
        let mut device = Node::new(Service::Device, &[]);
        if let Some(seed) = plan.seed {
            device = device.with_args(&["--seed", &seed.to_string()]);
        }
        if let Some(angle) = plan.angle {
            device = device.with_args(&["--angle", &angle.to_string()]);
        }
        let mut nodes = vec![logger, control];
        if let Some(model) = plan.model {
            nodes.push(Node::new(
                Service::Inference,
                &["--model", &model.display().to_string()],
            ));
            // Assisted runs: the corrector holds the master; autonomous ones: nobody does.
            device = device.with_args(&[if plan.mode == ControlMode::Assist {
                "--corrector"
            } else {
                "--nobody"
            }]);
        }
        if plan.view {
            let mut view = Node::new(Service::View, &[]);
            if let Some(angle) = plan.angle {
                view = view.with_args(&["--angle", &angle.to_string()]);
            }
            nodes.push(view);
        }
        device.after = nodes
            .iter()
            .map(|n| Ready::health(n.name, Side::Lab))
            .collect();
        nodes.push(device);
        Self { nodes }
    }

    /// An autonomous run with the policy on the far side: the lab's logger, control and
    /// bridge, the far side's bridge and inference process (unless `far_is_elsewhere`: a real
    /// second machine runs them), and the lab's device once the policy's health arrives in the
    /// lab through both bridges. An idle logger is not waited for (`plan.episode` says).
    pub fn remote_policy(plan: &Plan, far_is_elsewhere: bool) -> Self {
        let mut nodes = Self::local(plan).nodes;
        let mut device = nodes.pop().expect("a local topology ends with its device");
        // On this rig the policy runs on the far side.
        let inference = nodes
            .iter()
            .position(|n| n.service == Service::Inference)
            .map(|i| nodes.remove(i).far());
        nodes.push(Node::new(Service::Bridge, &[]));
        let lab = |node| Ready::health(node, Side::Lab);
        let far = |node| Ready::health(node, Side::Far);
        device.after = vec![lab("control"), lab("bridge")];
        if plan.episode.is_some() {
            device.after.push(lab("logger"));
        }
        if !far_is_elsewhere {
            nodes.push(Node::new(Service::Bridge, &[]).far());
            if let Some(inference) = inference {
                nodes.push(inference);
                device
                    .after
                    .extend([far("far-inference"), far("far-bridge")]);
            }
        }
        // Through both bridges: the link is up and the policy answers.
        if plan.model.is_some() {
            device.after.push(if far_is_elsewhere {
                Ready::Elsewhere {
                    service: Service::Inference,
                }
            } else {
                lab("far-inference")
            });
        }
        nodes.push(device);
        Self { nodes }
    }

    /// A split teleoperation: the far side runs the master (its device and the master's half
    /// of the law, with its bridge), the lab the slave (its device, its half, the bridge and the
    /// logger of `plan`). The far device starts once both controls and bridges are up; the lab's
    /// device once the master's arm arrives in the lab through the bridges.
    pub fn split_teleoperation(plan: &Plan) -> Self {
        let local = Self::local(plan);
        let find = |s: Service| {
            local
                .nodes
                .iter()
                .find(|n| n.service == s)
                .cloned()
                .expect("a local topology has a logger, a control and a device")
        };
        let (logger, control, mut device) = (
            find(Service::Logger),
            find(Service::Control),
            find(Service::Device),
        );
        let mut far_device = device.clone().far();
        let lab = |node| Ready::health(node, Side::Lab);
        let far = |node| Ready::health(node, Side::Far);
        let mut first = vec![
            lab("control"),
            lab("bridge"),
            far("far-control"),
            far("far-bridge"),
        ];
        if plan.episode.is_some() {
            first.push(lab("logger"));
        }
        far_device.after = first;
        device.after = vec![
            far("far-device"),
            Ready::Frame {
                topic: ArmTopic::Master,
                from: "far-device",
                on: Side::Lab,
            },
        ];
        Self {
            nodes: vec![
                logger,
                control.clone(),
                Node::new(Service::Bridge, &[]),
                Node::new(Service::Bridge, &[]).far(),
                control.far(),
                far_device,
                device,
            ],
        }
    }

    /// The deployment on a lab PC (`deploy/systemd/`): every service under the installed
    /// configuration and `bilateral.env`'s arguments. Unlike a run that records from its first
    /// sample, the units start the device first (episodes are begun by hand once everything is
    /// up, and the device holds zero torque while the others come and go) and so stop it last;
    /// the policy, the bridge and the viewer after control as well. `tests/systemd.rs` holds each
    /// unit to it: its binary, scheduling, CPU, watchdog and `After=`.
    pub fn deployment() -> Self {
        let health = |node| Ready::health(node, Side::Lab);
        let node = |service, after: Vec<Ready>| Node {
            after,
            ..Node::new(service, &[])
        };
        Self {
            nodes: vec![
                node(Service::Device, vec![]),
                node(Service::Control, vec![health("device")]),
                node(Service::Logger, vec![health("device")]),
                node(
                    Service::Inference,
                    vec![health("device"), health("control")],
                ),
                node(Service::Bridge, vec![health("device"), health("control")]),
                node(Service::View, vec![health("device"), health("control")]),
            ],
        }
    }

    /// The node named `name`.
    pub fn node(&self, name: &str) -> Option<&Node> {
        self.nodes.iter().find(|n| n.name == name)
    }

    /// The node named `name`, to change.
    pub fn node_mut(&mut self, name: &str) -> Option<&mut Node> {
        self.nodes.iter_mut().find(|n| n.name == name)
    }

    /// The same topology without the nodes of `service`, and nothing waiting on them.
    pub fn without(mut self, service: Service) -> Self {
        let gone: Vec<&'static str> = self
            .nodes
            .iter()
            .filter(|n| n.service == service)
            .map(|n| n.name)
            .collect();
        self.nodes.retain(|n| n.service != service);
        for n in &mut self.nodes {
            n.after
                .retain(|r| r.node().is_none_or(|d| !gone.contains(&d)));
        }
        self
    }

    /// The names of the nodes `node` waits on, each once, in order.
    pub fn dependencies(&self, node: &Node) -> Vec<&'static str> {
        let mut out: Vec<&'static str> = Vec::new();
        for d in node.after.iter().filter_map(Ready::node) {
            if !out.contains(&d) {
                out.push(d);
            }
        }
        out
    }

    /// The start order in waves (indices into [`Topology::nodes`]): the first wave waits on
    /// nothing; each later one on nodes of earlier waves only, and starts once its nodes'
    /// conditions hold. A node never waits on one of its own wave.
    pub fn waves(&self) -> Result<Vec<Vec<usize>>, TopologyError> {
        if self.nodes.is_empty() {
            return Err(TopologyError::Empty);
        }
        for (i, n) in self.nodes.iter().enumerate() {
            if self.nodes[..i].iter().any(|m| m.name == n.name) {
                return Err(TopologyError::DuplicateName(n.name));
            }
            if let Some(missing) = n
                .after
                .iter()
                .filter_map(Ready::node)
                .find(|d| self.node(d).is_none())
            {
                return Err(TopologyError::UnknownNode {
                    node: n.name,
                    missing,
                });
            }
        }
        let mut started: Vec<&'static str> = Vec::new();
        let mut waves = Vec::new();
        while started.len() < self.nodes.len() {
            let wave: Vec<usize> = self
                .nodes
                .iter()
                .enumerate()
                .filter(|(_, n)| !started.contains(&n.name))
                .filter(|(_, n)| {
                    n.after
                        .iter()
                        .filter_map(Ready::node)
                        .all(|d| started.contains(&d))
                })
                .map(|(i, _)| i)
                .collect();
            if wave.is_empty() {
                let left: Vec<&str> = self
                    .nodes
                    .iter()
                    .filter(|n| !started.contains(&n.name))
                    .map(|n| n.name)
                    .collect();
                return Err(TopologyError::Cycle(left.join(", ")));
            }
            started.extend(wave.iter().map(|&i| self.nodes[i].name));
            waves.push(wave);
        }
        Ok(waves)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn names(t: &Topology) -> Vec<Vec<&'static str>> {
        t.waves()
            .unwrap()
            .into_iter()
            .map(|w| w.into_iter().map(|i| t.nodes[i].name).collect())
            .collect()
    }

    #[test]
    fn a_local_run_starts_the_device_last_once_the_others_report() {
        let model = Path::new("m.onnx");
        let out = Path::new("/tmp/episodes");
        let plan = Plan {
            mode: ControlMode::AutonomousModel2,
            seed: Some(7),
            angle: Some(15.0),
            out: Some(out),
            episode: Some(("e1", 5000)),
            model: Some(model),
            view: true,
        };
        let t = Topology::local(&plan);
        assert_eq!(
            names(&t),
            vec![
                vec!["logger", "control", "inference", "view"],
                vec!["device"]
            ]
        );
        let logger = t.node("logger").unwrap();
        assert_eq!(
            logger.args,
            [
                "--out",
                "/tmp/episodes",
                "--episode",
                "e1",
                "--ticks",
                "5000"
            ]
        );
        // A restarted logger is idle: the episode it was recording is not begun again.
        assert_eq!(logger.restart_args, ["--out", "/tmp/episodes"]);
        assert_eq!(t.node("control").unwrap().args, ["--mode", "model2"]);
        assert_eq!(
            t.node("device").unwrap().args,
            ["--seed", "7", "--angle", "15", "--nobody"]
        );
        assert_eq!(t.node("view").unwrap().args, ["--angle", "15"]);
        let assisted = Topology::local(&Plan {
            mode: ControlMode::Assist,
            model: Some(model),
            ..Plan::default()
        });
        assert_eq!(assisted.node("device").unwrap().args, ["--corrector"]);
        let teleop = Topology::local(&Plan::default());
        assert_eq!(
            names(&teleop),
            vec![vec!["logger", "control"], vec!["device"]]
        );
        assert_eq!(teleop.node("control").unwrap().args, ["--mode", "teleop"]);
    }

    #[test]
    fn a_remote_policy_starts_the_device_once_the_policy_answers_through_the_bridges() {
        let model = Path::new("m.onnx");
        let plan = Plan {
            mode: ControlMode::AutonomousModel2,
            model: Some(model),
            ..Plan::default()
        };
        let t = Topology::remote_policy(&plan, false);
        assert_eq!(
            names(&t),
            vec![
                vec!["logger", "control", "bridge", "far-bridge", "far-inference"],
                vec!["device"]
            ]
        );
        let device = t.node("device").unwrap();
        assert!(device.after.contains(&Ready::Health {
            node: "far-inference",
            on: Side::Lab
        }));
        // The idle logger is not waited for.
        assert!(!device.after.iter().any(|r| r.node() == Some("logger")));
        assert_eq!(t.node("far-inference").unwrap().side, Side::Far);
        // With the far side on another machine, only the lab's side runs here.
        let peer = Topology::remote_policy(&plan, true);
        assert_eq!(
            names(&peer),
            vec![vec!["logger", "control", "bridge"], vec!["device"]]
        );
        assert!(peer
            .node("device")
            .unwrap()
            .after
            .contains(&Ready::Elsewhere {
                service: Service::Inference
            }));
    }

    #[test]
    fn a_split_teleoperation_starts_the_master_then_the_slave_once_the_masters_arm_arrives() {
        let plan = Plan {
            episode: Some(("demo", 0)),
            ..Plan::default()
        };
        let t = Topology::split_teleoperation(&plan);
        assert_eq!(
            names(&t),
            vec![
                vec!["logger", "control", "bridge", "far-bridge", "far-control"],
                vec!["far-device"],
                vec!["device"]
            ]
        );
        assert!(t
            .node("far-device")
            .unwrap()
            .after
            .contains(&Ready::Health {
                node: "logger",
                on: Side::Lab
            }));
        assert!(t.node("device").unwrap().after.contains(&Ready::Frame {
            topic: ArmTopic::Master,
            from: "far-device",
            on: Side::Lab
        }));
    }

    #[test]
    fn a_topology_that_cannot_start_is_refused_naming_why() {
        assert_eq!(Topology::default().waves(), Err(TopologyError::Empty));
        let mut t = Topology::local(&Plan::default());
        t.nodes.push(Node::new(Service::Control, &[]));
        assert_eq!(t.waves(), Err(TopologyError::DuplicateName("control")));
        let mut t = Topology::local(&Plan::default());
        t.node_mut("control").unwrap().after.push(Ready::Health {
            node: "inference",
            on: Side::Lab,
        });
        assert_eq!(
            t.waves(),
            Err(TopologyError::UnknownNode {
                node: "control",
                missing: "inference"
            })
        );
        let mut t = Topology::local(&Plan::default());
        t.node_mut("logger").unwrap().after.push(Ready::Health {
            node: "device",
            on: Side::Lab,
        });
        let e = t.waves().unwrap_err();
        assert_eq!(e, TopologyError::Cycle("logger, device".into()));
        assert!(e.to_string().contains("wait on each other"), "{e}");
    }

    #[test]
    fn without_a_service_nothing_waits_on_it() {
        let t = Topology::local(&Plan {
            model: Some(Path::new("m.onnx")),
            mode: ControlMode::AutonomousModel1,
            ..Plan::default()
        })
        .without(Service::Logger);
        assert_eq!(
            names(&t),
            vec![vec!["control", "inference"], vec!["device"]]
        );
        assert!(t
            .node("device")
            .unwrap()
            .after
            .iter()
            .all(|r| r.node() != Some("logger")));
    }

    #[test]
    fn the_deployment_runs_every_service_once_with_the_device_first() {
        let t = Topology::deployment();
        assert_eq!(
            names(&t),
            vec![
                vec!["device"],
                vec!["control", "logger"],
                vec!["inference", "bridge", "view"]
            ]
        );
        assert_eq!(
            Service::Control.scheduling(),
            Scheduling::Loop {
                cpu: LoopCpu::Control
            }
        );
        assert_eq!(Service::View.scheduling(), Scheduling::Normal { nice: 10 });
    }
}
