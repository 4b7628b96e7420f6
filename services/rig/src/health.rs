//! The services' health topic seen from outside: the newest frame of each service, the
//! readiness wait before the device is started, and a service's state in words.

use crate::process::SuperviseError;
use shared::frames::{service_id, ControlMode, Health};
use shared::ipc::{Ipc, IpcError, HEALTH};
use std::collections::BTreeMap;
use std::time::{Duration, Instant};

/// The service name of a health frame's service id.
pub fn service_name(id: u32) -> &'static str {
    match id {
        service_id::DEVICE => "device",
        service_id::CONTROL => "control",
        service_id::INFERENCE => "inference",
        service_id::LOGGER => "logger",
        service_id::BRIDGE => "bridge",
        service_id::VIEW => "view",
        _ => "unknown",
    }
}

/// Listens to the health topic under `prefix` for `window` (or until every id in `until` has
/// reported) and returns the newest frame per service.
pub fn collect(
    prefix: &str,
    window: Duration,
    until: &[u32],
) -> Result<BTreeMap<u32, Health>, IpcError> {
    let ipc = Ipc::open(prefix, "status")?;
    let sub = ipc.recording(HEALTH)?;
    let start = Instant::now();
    let mut newest = BTreeMap::new();
    while start.elapsed() < window {
        while let Ok(Some(sample)) = sub.receive() {
            let h: Health = *sample.payload();
            newest.insert(h.service, h);
        }
        if !until.is_empty() && until.iter().all(|id| newest.contains_key(id)) {
            break;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    Ok(newest)
}

/// Waits until every service in `ids` publishes health, or fails naming those that did not.
pub fn wait_ready(prefix: &str, ids: &[u32], timeout: Duration) -> Result<(), SuperviseError> {
    let seen = collect(prefix, timeout, ids)?;
    let missing: Vec<&str> = ids
        .iter()
        .filter(|id| !seen.contains_key(id))
        .map(|id| service_name(*id))
        .collect();
    if missing.is_empty() {
        Ok(())
    } else {
        Err(SuperviseError::NotReady {
            missing: missing.join(", "),
            seconds: timeout.as_secs_f64(),
        })
    }
}

/// A service's state in words, from its health frame.
pub fn describe_state(h: &Health) -> String {
    match h.service {
        service_id::CONTROL => {
            ControlMode::from_u32(h.state).map_or("?".into(), |m| m.name().into())
        }
        service_id::DEVICE => device::service::describe_status(h.state),
        service_id::LOGGER => {
            if h.state == 1 {
                "recording".into()
            } else {
                "idle".into()
            }
        }
        service_id::INFERENCE => inference::service::describe_state(h.state),
        service_id::BRIDGE => bridge::service::describe_state(h.state),
        service_id::VIEW => view::service::describe_state(h.state),
        _ => h.state.to_string(),
    }
}
