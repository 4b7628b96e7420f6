//! The services' health topic seen from outside: the newest frame of each service and the
//! readiness wait before the device is started. A state in words is
//! [`shared::health_state::ServiceState`].

use crate::process::SuperviseError;
use shared::frames::Health;
use shared::health_state::service_name;
use shared::ipc::{Ipc, IpcError, HEALTH};
use std::collections::BTreeMap;
use std::time::{Duration, Instant};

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

/// Waits until a frame of `topic` is published under `prefix`, at most `timeout`; whether one
/// came.
pub fn wait_for_frame<T>(
    prefix: &str,
    topic: shared::ipc::Topic<T>,
    timeout: Duration,
) -> Result<bool, IpcError>
where
    T: std::fmt::Debug + Copy + iceoryx2::prelude::ZeroCopySend + 'static,
{
    let ipc = Ipc::open(prefix, "frame-watch")?;
    let sub = ipc.newest(topic)?;
    let start = Instant::now();
    while start.elapsed() < timeout {
        if shared::ipc::take_newest(&sub).is_some() {
            return Ok(true);
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    Ok(false)
}
