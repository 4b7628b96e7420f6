//! An autonomous run with the policy on another machine, for a bench, the tests and
//! `bilateral up --autonomous --remote`: the lab's processes (logger, control, device) under
//! the lab prefix and the lab's bridge; the far side's bridge and inference process under a
//! prefix of their own, either on this machine over loopback, or in the far network
//! namespace of a [`NetLab`] (over its veth pair or its delaying wire) with a clock of their
//! own; or nothing on the far side at all (`peer`: a real second machine runs it).
//!
//! [`RemoteRig::start_teleop`] builds the other rig of two machines: teleoperation with the
//! master on the far side (its device and the master's half of the law) and the slave in the
//! lab (its device, the slave's half, the logger), joined by the same bridges.

use crate::netlab::{self, NetLab, NetLabError, LAB_ADDR, LAB_WIRE_ADDR};
use nix::sys::signal::Signal;
use rig::process::Running;
use rig::supervisor::{Env, Place, RestartPolicy, SideEnv, Supervisor};
use rig::topology::{Node, Plan, Side, Topology};
use shared::config::bridge::BridgeConfig;
use shared::config::TeleopSide;
use shared::frames::ControlMode;
use shared::Config;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// How the far side is reached (data of a rig's topology).
pub use rig::topology::RemoteLink;

/// Who is who in a rig.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    /// The lab's logger.
    Logger,
    /// The lab's control process.
    Control,
    /// The lab's device.
    Device,
    /// The lab's bridge.
    LabBridge,
    /// The far side's bridge.
    FarBridge,
    /// The far side's inference process.
    Inference,
    /// The far side's control process (the master's half of a split teleoperation).
    FarControl,
    /// The far side's device (the master's arm).
    FarDevice,
}

impl Role {
    /// Its node in the rig's topology.
    pub fn node(self) -> &'static str {
        match self {
            Role::Logger => "logger",
            Role::Control => "control",
            Role::Device => "device",
            Role::LabBridge => "bridge",
            Role::FarBridge => "far-bridge",
            Role::Inference => "far-inference",
            Role::FarControl => "far-control",
            Role::FarDevice => "far-device",
        }
    }
}

/// The zenoh port the lab's bridge listens on in the namespaces.
pub const PORT: u16 = 7447;

/// The processes of both sides, started and stopped through the one lifecycle
/// ([`Supervisor`], nothing restarted on its own: the tests restart by hand what they kill),
/// stopped on drop (device first) before the namespaces go.
pub struct RemoteRig {
    /// The lab's iceoryx2 prefix.
    pub lab_prefix: String,
    /// The far side's iceoryx2 prefix (unused with [`RemoteLink::Peer`]).
    pub far_prefix: String,
    /// The namespaces, with [`RemoteLink::Namespaces`].
    pub netlab: Option<NetLab>,
    link: RemoteLink,
    system: Option<Supervisor>,
}

impl std::fmt::Debug for RemoteRig {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RemoteRig")
            .field("lab_prefix", &self.lab_prefix)
            .field("far_prefix", &self.far_prefix)
            .field("link", &self.link)
            .finish()
    }
}

/// Why a rig of two machines could not be started or driven.
#[derive(Debug, thiserror::Error)]
pub enum RigError {
    /// The plan does not fit the rig.
    #[error("{0}")]
    Plan(&'static str),
    /// `--remote peer` with no address to listen on or connect to.
    #[error("--remote peer: set bridge.listen or bridge.connect in the config (README, \"Policy on a GPU host\")")]
    PeerUnset,
    /// No free port for the loopback link.
    #[error("no free port on 127.0.0.1: {0}")]
    Port(std::io::Error),
    /// A side's configuration is not valid.
    #[error(transparent)]
    Config(#[from] shared::ConfigError),
    /// A side's configuration could not be written.
    #[error("cannot write {path}: {source}")]
    Write {
        /// The file.
        path: PathBuf,
        /// The reason.
        source: std::io::Error,
    },
    /// The network namespaces or the wire.
    #[error(transparent)]
    NetLab(#[from] NetLabError),
    /// Starting, signalling or restarting a node.
    #[error(transparent)]
    Supervise(#[from] rig::process::SuperviseError),
    /// The rig was stopped already.
    #[error("the rig is stopped")]
    Stopped,
}

/// A free TCP port on 127.0.0.1 (the loopback bench's zenoh port).
fn free_port() -> Result<u16, RigError> {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .map_err(RigError::Port)
}

/// The network namespaces (and the wire) a `link` needs, if any.
fn netlab_for(link: &RemoteLink) -> Result<Option<NetLab>, RigError> {
    let RemoteLink::Namespaces { wire, .. } = link else {
        return Ok(None);
    };
    let mut n = NetLab::new()?;
    if let Some(w) = wire {
        n.start_wire(*w)?;
    }
    Ok(Some(n))
}

/// Writes one side's config to `path`: `base` with its `[bridge]`, its prefix and, for a split
/// teleoperation, its side; validated first.
fn write_config(
    base: &Config,
    path: &Path,
    bridge: BridgeConfig,
    prefix: &str,
    side: Option<TeleopSide>,
) -> Result<PathBuf, RigError> {
    let mut c = base.clone();
    c.bridge = bridge;
    c.runtime.prefix = prefix.to_owned();
    if let Some(side) = side {
        c.control.remote.side = side;
    }
    c.validate()?;
    std::fs::write(path, c.to_toml()).map_err(|source| RigError::Write {
        path: path.to_path_buf(),
        source,
    })?;
    Ok(path.to_path_buf())
}

/// The two sides' `[bridge]` sections for `link` (the lab listens, the far side connects).
pub fn bridge_sections(
    link: &RemoteLink,
    base: &BridgeConfig,
    key_prefix: &str,
) -> Result<(BridgeConfig, BridgeConfig), RigError> {
    let (listen, connect) = match link {
        RemoteLink::Peer if base.listen.is_empty() && base.connect.is_empty() => {
            return Err(RigError::PeerUnset)
        }
        RemoteLink::Peer => return Ok((base.clone(), base.clone())),
        RemoteLink::Loopback { .. } => {
            let port = free_port()?;
            (
                format!("tcp/127.0.0.1:{port}"),
                format!("tcp/127.0.0.1:{port}"),
            )
        }
        RemoteLink::Namespaces { wire, .. } => {
            let addr = if wire.is_some() {
                LAB_WIRE_ADDR
            } else {
                LAB_ADDR
            };
            (format!("tcp/0.0.0.0:{PORT}"), format!("tcp/{addr}:{PORT}"))
        }
    };
    let lab = BridgeConfig {
        listen: vec![listen],
        connect: vec![],
        key_prefix: key_prefix.into(),
        ..base.clone()
    };
    let far = BridgeConfig {
        listen: vec![],
        connect: vec![connect],
        key_prefix: key_prefix.into(),
        export: vec![
            "policy_command".into(),
            "model_status".into(),
            "health".into(),
        ],
        import: vec!["control_state".into(), "model_request".into()],
        ..base.clone()
    };
    Ok((lab, far))
}

impl RemoteRig {
    /// Starts both sides of `plan` (which must name a model) over `link`
    /// ([`Topology::remote_policy`]): the lab's logger, control and bridge and the far side's
    /// bridge and inference; once the far inference process's health arrives in the lab through
    /// the bridges, the device. Config files go to `dir`; the processes' output to `log` (else
    /// stderr).
    pub fn start(
        base: &Config,
        plan: &Plan,
        link: RemoteLink,
        dir: &Path,
        log: Option<&Path>,
    ) -> Result<Self, RigError> {
        plan.model
            .ok_or(RigError::Plan("a remote run needs a model"))?;
        let key_prefix = format!("bilateral/bench{}", std::process::id());
        let (lab_bridge, far_bridge) = bridge_sections(&link, &base.bridge, &key_prefix)?;
        let topology = Topology::remote_policy(plan, link == RemoteLink::Peer);
        Self::launch(
            base,
            topology,
            link,
            [
                (lab_bridge, None, "lab.toml"),
                (far_bridge, None, "far.toml"),
            ],
            dir,
            log,
        )
    }

    /// Starts a split teleoperation over `link` (not `Peer`, [`Topology::split_teleoperation`]):
    /// the far side runs the master (`control.remote.side = "master"`: its device, its half of
    /// the law, its bridge), the lab the slave (its device, its half, the bridge and the logger
    /// of `plan`, which records the demonstration as the slave side sees it). The far device
    /// starts once both controls and bridges are up; the lab's device once the master's arm
    /// arrives in the lab through the bridges. Both sides hold until each hears the other.
    pub fn start_teleop(
        base: &Config,
        plan: &Plan,
        link: RemoteLink,
        dir: &Path,
        log: Option<&Path>,
    ) -> Result<Self, RigError> {
        if link == RemoteLink::Peer {
            return Err(RigError::Plan(
                "a split teleoperation bench needs both sides here (loopback or netns)",
            ));
        }
        if plan.mode != ControlMode::Teleoperation || plan.model.is_some() {
            return Err(RigError::Plan(
                "a split teleoperation runs --mode teleop without a model",
            ));
        }
        let key_prefix = format!("bilateral/teleop{}", std::process::id());
        let (mut lab_bridge, mut far_bridge) = bridge_sections(&link, &base.bridge, &key_prefix)?;
        let names = |v: &[&str]| v.iter().map(|s| s.to_string()).collect::<Vec<_>>();
        lab_bridge.export = names(&["slave_arm"]);
        // Health stays on its side: both sides have a control and a device with the same
        // service ids, and one health stream per id is what the logger and status expect.
        lab_bridge.import = names(&["master_arm"]);
        far_bridge.export = names(&["master_arm"]);
        far_bridge.import = names(&["slave_arm"]);
        Self::launch(
            base,
            Topology::split_teleoperation(plan),
            link,
            [
                (lab_bridge, Some(TeleopSide::Slave), "slave.toml"),
                (far_bridge, Some(TeleopSide::Master), "master.toml"),
            ],
            dir,
            log,
        )
    }

    /// Writes each side's config (`[bridge]`, prefix, side) to `dir` and starts `topology`
    /// with the far side placed as `link` says.
    fn launch(
        base: &Config,
        topology: Topology,
        link: RemoteLink,
        sides: [(BridgeConfig, Option<TeleopSide>, &str); 2],
        dir: &Path,
        log: Option<&Path>,
    ) -> Result<Self, RigError> {
        let lab_prefix = base.runtime.prefix.clone();
        let far_prefix = format!("{lab_prefix}far_");
        let netlab = netlab_for(&link)?;
        let [(lab_bridge, lab_side, lab_file), (far_bridge, far_side, far_file)] = sides;
        let lab_config =
            write_config(base, &dir.join(lab_file), lab_bridge, &lab_prefix, lab_side)?;
        let far_config =
            write_config(base, &dir.join(far_file), far_bridge, &far_prefix, far_side)?;
        let env = Env {
            lab: SideEnv {
                prefix: lab_prefix.clone(),
                config: Some(lab_config),
            },
            far: Some(SideEnv {
                prefix: far_prefix.clone(),
                config: Some(far_config),
            }),
            log: log.map(Path::to_path_buf),
            place: placement(&link, netlab.as_ref()),
        };
        let system = Supervisor::start(topology, env)?.with_policy(RestartPolicy::Never);
        Ok(Self {
            lab_prefix,
            far_prefix,
            netlab,
            link,
            system: Some(system),
        })
    }

    fn system(&mut self) -> Result<&mut Supervisor, RigError> {
        self.system.as_mut().ok_or(RigError::Stopped)
    }

    /// The running process of `role`.
    pub fn running(&mut self, role: Role) -> Option<&mut Running> {
        self.system.as_mut()?.running(role.node())
    }

    /// Sends `signal` to `role`'s process.
    pub fn signal(&mut self, role: Role, signal: Signal) -> Result<(), RigError> {
        Ok(self.system()?.signal_node(role.node(), signal)?)
    }

    /// SIGKILLs `role` and waits until it is gone.
    pub fn kill(&mut self, role: Role) -> Result<(), RigError> {
        Ok(self.system()?.kill_node(role.node())?)
    }

    /// Starts `role` again (after it died or was killed).
    pub fn restart(&mut self, role: Role) -> Result<(), RigError> {
        Ok(self.system()?.restart_node(role.node())?)
    }

    /// Watches the processes until `shutdown` is raised, `done` says so, or one of them exits
    /// on its own (the reason is returned).
    pub fn supervise_until(
        &mut self,
        shutdown: &shared::shutdown::Shutdown,
        done: impl FnMut() -> bool,
    ) -> Option<String> {
        match self.system.as_mut() {
            Some(s) => s.supervise_until(shutdown, done),
            None => Some("the rig is stopped".into()),
        }
    }

    /// Stops everything: the device first, the logger last.
    pub fn stop(&mut self) {
        let start = Instant::now();
        if let Some(mut s) = self.system.take() {
            s.stop();
        }
        tracing::debug!("rig stopped in {:?} ({:?})", start.elapsed(), self.link);
    }
}

/// How `link` places a rig's nodes: in the namespaces, the lab's bridge in the lab's and every
/// far node in the far one; over loopback or the namespaces, the far nodes with the far side's
/// clock offset. `None` if nothing needs placing.
fn placement(link: &RemoteLink, netlab: Option<&NetLab>) -> Option<Place> {
    let offset = match *link {
        RemoteLink::Loopback { clock_offset_ns }
        | RemoteLink::Namespaces {
            clock_offset_ns, ..
        } => clock_offset_ns,
        RemoteLink::Peer => 0,
    };
    let (lab_ns, far_ns) = match netlab {
        Some(n) => (
            Some(n.netns(Side::Lab).to_owned()),
            Some(n.netns(Side::Far).to_owned()),
        ),
        None => (None, None),
    };
    if lab_ns.is_none() && offset == 0 {
        return None;
    }
    Some(Box::new(
        move |node: &Node, cmd: &mut std::process::Command| {
            let (ns, off) = match node.side {
                Side::Far => (far_ns.as_deref(), offset),
                Side::Lab if node.service == rig::process::Service::Bridge => {
                    (lab_ns.as_deref(), 0)
                }
                Side::Lab => (None, 0),
            };
            if ns.is_none() && off == 0 {
                return Ok(());
            }
            netlab::place(cmd, ns, off).map_err(std::io::Error::other)
        },
    ))
}

impl Drop for RemoteRig {
    fn drop(&mut self) {
        self.stop();
        shared::ipc::remove_prefix_files(&self.far_prefix);
    }
}

/// The age of the policy command control applied at each tick: from the stamp of the control
/// state the command answers to the stamp of the state of the tick that used it, both the
/// lab's device-sample times (so in the lab's clock, whatever the far side's).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct CommandAges {
    /// At every tick that used a policy command (ns).
    pub applied: Vec<u64>,
    /// At the first tick that used each command: the latency from state to command applied (ns).
    pub first_use: Vec<u64>,
    /// Ticks in an autonomous mode without a usable command (held).
    pub held: usize,
    /// Ticks whose command is not in the record.
    pub unmatched: usize,
    /// Ticks whose command answers a state that is not in the record.
    pub unknown_state: usize,
    /// Ticks whose command the record has only from more than 5 ms after the tick's sample:
    /// control ran the tick that late (behind on a stalled host) and read a command that came
    /// after the sample. Matched to the first such copy.
    pub read_late: usize,
}

/// How long after a control state's sample stamp control may read a command (its tick
/// starts after the sample's stamp).
const TICK_SLACK_NS: u64 = 5_000_000;

/// [`CommandAges`] of one control run: `states` and `commands` as recorded in the lab (the
/// commands control read, with their arrival stamps). Commands are matched to ticks by their
/// sequence number, the newest with that number that had arrived by the tick (a restarted
/// bridge numbers from 0 again).
pub fn command_ages(
    states: &[shared::frames::ControlState],
    commands: &[shared::frames::PolicyCommand],
) -> CommandAges {
    use shared::frames::control_flags;
    use std::collections::{BTreeMap, BTreeSet, HashMap};
    let stamp_of: HashMap<u64, u64> = states
        .iter()
        .map(|s| (s.header.seq, s.header.stamp_ns))
        .collect();
    let mut by_seq: BTreeMap<u64, Vec<(u64, u64)>> = BTreeMap::new();
    for c in commands {
        by_seq
            .entry(c.header.seq)
            .or_default()
            .push((c.header.stamp_ns, c.state_seq));
    }
    for v in by_seq.values_mut() {
        v.sort_unstable();
    }
    let mut out = CommandAges::default();
    let mut used = BTreeSet::new();
    for s in states {
        if s.flags & control_flags::POLICY_STALE != 0 {
            out.held += 1;
        }
        if s.policy_seq == u64::MAX {
            continue;
        }
        let t = s.header.stamp_ns;
        let copies = by_seq.get(&s.policy_seq);
        let cmd = copies
            .and_then(|v| {
                v.iter()
                    .rev()
                    .find(|(arrival, _)| *arrival <= t + TICK_SLACK_NS)
            })
            .or_else(|| {
                let late = copies?.iter().find(|(arrival, _)| *arrival > t)?;
                out.read_late += 1;
                Some(late)
            });
        let Some(&(arrival, state_seq)) = cmd else {
            out.unmatched += 1;
            continue;
        };
        let Some(answered) = stamp_of.get(&state_seq) else {
            out.unknown_state += 1;
            continue;
        };
        let age = t.saturating_sub(*answered);
        out.applied.push(age);
        if used.insert((s.policy_seq, arrival)) {
            out.first_use.push(age);
        }
    }
    out
}

/// Median, p99 and maximum of `values` (ns), in ms, for tables.
pub fn summary_ms(values: &[u64]) -> (f64, f64, f64) {
    if values.is_empty() {
        return (0.0, 0.0, 0.0);
    }
    let mut v = values.to_vec();
    v.sort_unstable();
    let at = |q: f64| v[((v.len() - 1) as f64 * q).round() as usize] as f64 / 1e6;
    (at(0.5), at(0.99), v[v.len() - 1] as f64 / 1e6)
}

/// Waits until `path` exists, at most `timeout`.
pub fn wait_for(path: &Path, timeout: Duration) -> bool {
    let start = Instant::now();
    while start.elapsed() < timeout {
        if path.exists() {
            return true;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    false
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared::frames::{control_flags, ControlState, FrameHeader, PolicyCommand};

    fn state(seq: u64, policy_seq: u64) -> ControlState {
        ControlState {
            header: FrameHeader::new(seq, 1_000_000_000 + seq * 1_000_000),
            policy_seq,
            flags: if policy_seq == u64::MAX {
                control_flags::POLICY_STALE
            } else {
                0
            },
            ..ControlState::default()
        }
    }

    fn command(seq: u64, state_seq: u64, arrival_tick: u64) -> PolicyCommand {
        PolicyCommand {
            header: FrameHeader::new(seq, 1_000_000_000 + arrival_tick * 1_000_000),
            state_seq,
            ..PolicyCommand::default()
        }
    }

    #[test]
    fn ages_are_measured_from_the_answered_state_in_the_labs_stamps() {
        // Command 0 answers state 10 and is used at ticks 22..=41; command 1 answers state 30
        // and is used from tick 42; tick 60 holds.
        let mut states: Vec<_> = (0..22).map(|k| state(k, u64::MAX)).collect();
        states.extend((22..42).map(|k| state(k, 0)));
        states.extend((42..60).map(|k| state(k, 1)));
        states.push(state(60, u64::MAX));
        let commands = [command(0, 10, 21), command(1, 30, 41)];
        let a = command_ages(&states, &commands);
        assert_eq!(a.applied.len(), 38);
        assert_eq!(a.first_use, vec![12_000_000, 12_000_000]);
        assert_eq!(*a.applied.iter().max().unwrap(), 31_000_000);
        assert_eq!((a.held, a.unmatched), (23, 0));
        let (median, _, max) = summary_ms(&a.applied);
        assert!(median > 12.0 && max == 31.0, "{median} {max}");
    }

    #[test]
    fn a_restarted_bridges_numbers_match_the_newest_arrival() {
        // Sequence number 0 twice: before and after a bridge restart.
        let states = vec![
            state(45, u64::MAX),
            state(50, 0),
            state(190, u64::MAX),
            state(200, 0),
        ];
        let commands = [command(0, 45, 49), command(0, 190, 199)];
        let a = command_ages(&states, &commands);
        assert_eq!(a.applied, vec![5_000_000, 10_000_000]);
    }

    #[test]
    fn a_tick_run_late_is_matched_to_the_command_it_read_and_counted() {
        // Tick 50's control ran 7 ms after its sample and read command 0, stamped at 56; a
        // command absent from the record stays unmatched.
        let states = vec![state(45, u64::MAX), state(50, 0), state(60, 1)];
        let commands = [command(0, 45, 56)];
        let a = command_ages(&states, &commands);
        assert_eq!(a.applied, vec![5_000_000]);
        assert_eq!((a.read_late, a.unmatched), (1, 1));
    }
}
