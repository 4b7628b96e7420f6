//! `[bridge]`: the zenoh bridge between this machine's shared memory and another machine's
//! (`bilateral-bridge`, README "Policy on a GPU host"). The defaults are the lab PC's side:
//! it exports the control states and model requests and imports the policy commands, the
//! inference process's model status and health. The policy host's bridge swaps the lists.

use super::ConfigError;
use serde::{Deserialize, Serialize};

/// Topics a bridge can forward, by their name in `bridge.export` / `bridge.import`, and
/// whether they may be imported. Motor torques and episode requests are never taken from
/// the network.
pub const BRIDGEABLE_TOPICS: &[(&str, bool)] = &[
    ("control_state", true),
    ("policy_command", true),
    ("health", true),
    ("model_request", true),
    ("model_status", true),
    ("device_sample", true),
    ("sim_truth", true),
    ("torque_command", false),
    ("episode_request", false),
    ("master_arm", true),
    ("slave_arm", true),
];

/// The zenoh bridge.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BridgeConfig {
    /// zenoh session mode: `peer` (the two bridges connect directly) or `client` (through a
    /// zenoh router given in `connect`).
    pub mode: String,
    /// zenoh endpoints to listen on, e.g. `["tcp/0.0.0.0:7447"]` (only TCP is built in).
    pub listen: Vec<String>,
    /// zenoh endpoints to connect to, e.g. `["tcp/192.0.2.10:7447"]`; retried until they
    /// answer, and again whenever the connection is lost.
    pub connect: Vec<String>,
    /// First part of every zenoh key: both bridges of one deployment use the same, two
    /// deployments on one network use different ones. The schema version and the topic
    /// follow (`bilateral/lab/v1/control/state`).
    pub key_prefix: String,
    /// Topics taken from this machine's shared memory and published on zenoh
    /// (see [`BRIDGEABLE_TOPICS`]).
    pub export: Vec<String>,
    /// Topics taken from zenoh and published into this machine's shared memory.
    pub import: Vec<String>,
    /// Longest time after the control state it answers that an imported policy command may
    /// be used, in this machine's clock (s). The expiry control sees is the stamp of that
    /// state plus the shorter of this and the command's own lifetime.
    pub command_max_age_s: f64,
    /// How often the bridge looks for new frames in shared memory (s); imported frames are
    /// published as soon as they arrive.
    pub poll_period_s: f64,
    /// Frames each hand-over queue between shared memory and zenoh holds; when one is full
    /// the newest frame is dropped and counted, nothing waits.
    pub queue_frames: usize,
}

impl Default for BridgeConfig {
    fn default() -> Self {
        Self {
            mode: "peer".into(),
            listen: Vec::new(),
            connect: Vec::new(),
            key_prefix: "bilateral/lab".into(),
            export: vec!["control_state".into(), "model_request".into()],
            import: vec![
                "policy_command".into(),
                "model_status".into(),
                "health".into(),
            ],
            command_max_age_s: 0.06,
            poll_period_s: 0.0005,
            queue_frames: 1024,
        }
    }
}

fn invalid(key: &str, reason: String) -> Result<(), ConfigError> {
    Err(ConfigError::Invalid {
        origin: None,
        key: format!("bridge.{key}"),
        reason,
    })
}

impl BridgeConfig {
    /// Checks every value; the error names the key (`bridge.connect`).
    pub fn validate(&self) -> Result<(), ConfigError> {
        if !["peer", "client"].contains(&self.mode.as_str()) {
            return invalid(
                "mode",
                format!("must be \"peer\" or \"client\", got {:?}", self.mode),
            );
        }
        if self.mode == "client" && self.connect.is_empty() {
            return invalid(
                "connect",
                "a client must connect to at least one router".into(),
            );
        }
        for (key, list) in [("listen", &self.listen), ("connect", &self.connect)] {
            for e in list {
                check_endpoint(key, e)?;
            }
        }
        check_key_prefix(&self.key_prefix)?;
        for (key, list) in [("export", &self.export), ("import", &self.import)] {
            for (i, name) in list.iter().enumerate() {
                match BRIDGEABLE_TOPICS.iter().find(|(n, _)| n == name) {
                    None => {
                        let known: Vec<&str> = BRIDGEABLE_TOPICS.iter().map(|(n, _)| *n).collect();
                        return invalid(
                            key,
                            format!("unknown topic {name:?}; known: {}", known.join(", ")),
                        );
                    }
                    Some((_, false)) if key == "import" => {
                        return invalid(key, format!("{name:?} is never taken from the network"));
                    }
                    _ => {}
                }
                if list[..i].contains(name) {
                    return invalid(key, format!("{name:?} is listed twice"));
                }
            }
        }
        if let Some(both) = self.export.iter().find(|t| self.import.contains(t)) {
            return invalid(
                "import",
                format!("{both:?} is also exported: a topic goes one way only, or it would loop"),
            );
        }
        let has = |list: &[String], t: &str| list.iter().any(|x| x == t);
        if has(&self.import, "policy_command") && !has(&self.export, "control_state") {
            return invalid(
                "export",
                "importing policy_command needs control_state exported: a command's age is \
                 judged by the control state it answers"
                    .into(),
            );
        }
        if has(&self.export, "policy_command") && !has(&self.import, "control_state") {
            return invalid(
                "import",
                "exporting policy_command needs control_state imported: each command carries \
                 the identity of the state it answers"
                    .into(),
            );
        }
        let a = self.command_max_age_s;
        if !(a.is_finite() && a > 0.0 && a <= 1.0) {
            return invalid(
                "command_max_age_s",
                format!("must be above 0 and at most 1 s, got {a}"),
            );
        }
        let p = self.poll_period_s;
        if !(p.is_finite() && (1e-4..=0.01).contains(&p)) {
            return invalid(
                "poll_period_s",
                format!("must be within 0.0001..=0.01 s, got {p}"),
            );
        }
        if !(16..=65536).contains(&self.queue_frames) {
            return invalid(
                "queue_frames",
                format!("must be 16..=65536, got {}", self.queue_frames),
            );
        }
        Ok(())
    }
}

/// `e`, an entry of the list `key`, is a zenoh TCP endpoint `tcp/HOST:PORT` (only the TCP
/// transport is built in).
fn check_endpoint(key: &str, e: &str) -> Result<(), ConfigError> {
    let refuse = |reason: &str| invalid(key, format!("{e:?}: {reason}"));
    let Some(rest) = e.strip_prefix("tcp/") else {
        return refuse("only tcp/HOST:PORT endpoints are built in");
    };
    let Some((host, port)) = rest.rsplit_once(':') else {
        return refuse("needs a port: tcp/HOST:PORT");
    };
    if host.is_empty() {
        return refuse("needs a host: tcp/HOST:PORT");
    }
    if port.parse::<u16>().is_err() {
        return refuse(&format!("port {port:?} is not a number 0-65535"));
    }
    Ok(())
}

/// `bridge.key_prefix` is a zenoh key without wildcards or empty chunks.
fn check_key_prefix(k: &str) -> Result<(), ConfigError> {
    let refuse = |reason: &str| invalid("key_prefix", format!("{k:?}: {reason}"));
    if k.is_empty() || k.starts_with('/') || k.ends_with('/') || k.contains("//") {
        return refuse("must be chunks separated by single '/', no leading or trailing '/'");
    }
    if let Some(c) = k.chars().find(|c| "*$#?".contains(*c) || c.is_whitespace()) {
        return refuse(&format!("must not contain {c:?}"));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn refused(c: BridgeConfig, key: &str) {
        let e = c.validate().expect_err("accepted").to_string();
        assert!(e.contains(key), "{e}");
    }

    #[test]
    fn defaults_are_valid_and_bad_values_name_their_key() {
        BridgeConfig::default().validate().unwrap();
        let d = BridgeConfig::default;
        refused(
            BridgeConfig {
                mode: "router".into(),
                ..d()
            },
            "bridge.mode",
        );
        refused(
            BridgeConfig {
                mode: "client".into(),
                ..d()
            },
            "bridge.connect",
        );
        for bad in [
            "udp/1.2.3.4:7447",
            "tcp/1.2.3.4",
            "tcp/:7447",
            "tcp/h:99999",
        ] {
            refused(
                BridgeConfig {
                    connect: vec![bad.into()],
                    ..d()
                },
                "bridge.connect",
            );
        }
        for bad in ["", "/a", "a/", "a//b", "a/*", "a b"] {
            refused(
                BridgeConfig {
                    key_prefix: bad.into(),
                    ..d()
                },
                "bridge.key_prefix",
            );
        }
        refused(
            BridgeConfig {
                import: vec!["torque_command".into()],
                ..d()
            },
            "bridge.import",
        );
        refused(
            BridgeConfig {
                export: vec!["nonsense".into()],
                ..d()
            },
            "bridge.export",
        );
        refused(
            BridgeConfig {
                export: vec!["control_state".into(), "health".into()],
                ..d()
            },
            "bridge.import",
        );
        refused(
            BridgeConfig {
                export: vec![],
                ..d()
            },
            "bridge.export",
        );
        refused(
            BridgeConfig {
                export: vec!["policy_command".into()],
                import: vec![],
                ..d()
            },
            "bridge.import",
        );
        refused(
            BridgeConfig {
                command_max_age_s: 0.0,
                ..d()
            },
            "bridge.command_max_age_s",
        );
        refused(
            BridgeConfig {
                poll_period_s: 1.0,
                ..d()
            },
            "bridge.poll_period_s",
        );
        refused(
            BridgeConfig {
                queue_frames: 1,
                ..d()
            },
            "bridge.queue_frames",
        );
    }

    #[test]
    fn the_policy_hosts_lists_are_valid() {
        BridgeConfig {
            connect: vec!["tcp/192.0.2.10:7447".into()],
            export: vec![
                "policy_command".into(),
                "model_status".into(),
                "health".into(),
            ],
            import: vec!["control_state".into(), "model_request".into()],
            ..BridgeConfig::default()
        }
        .validate()
        .unwrap();
    }
}
