//! The inference process's model topics seen from a client: ask it to load a model and wait
//! for its answer, or read which model runs (`bilateral model`, the swap tests, the fault
//! matrix).

use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::ipc;
use shared::clock::{Clock, MonotonicClock};
use shared::ipc::{Ipc, IpcError, MODEL_REQUEST, MODEL_STATUS};
use shared::model_frames::{ModelRequest, ModelStatus};
use std::path::Path;
use std::time::{Duration, Instant};

/// Why a load request did not go out.
#[derive(Debug, thiserror::Error)]
pub enum LoadError {
    /// The path does not fit the request frame.
    #[error("the model's path: {0}")]
    Path(#[from] shared::model_frames::TextFieldError),
    /// iceoryx2 refused the send.
    #[error("cannot send the request: {0}")]
    Send(String),
}

/// The inference process's model topics, seen from a client: load requests out, status in.
pub struct ModelClient {
    statuses: Subscriber<ipc::Service, ModelStatus, ()>,
    // Kept as long as the client: a dropped publisher takes its unread frames with it.
    requests: Publisher<ipc::Service, ModelRequest, ()>,
    clock: MonotonicClock,
}

impl ModelClient {
    /// Opens both topics on `node`.
    pub fn open(node: &Ipc) -> Result<Self, IpcError> {
        Ok(Self {
            statuses: node.buffered(MODEL_STATUS, 8)?,
            requests: node.publisher(MODEL_REQUEST)?,
            clock: MonotonicClock::new(),
        })
    }

    /// Asks the running inference process to load `path` (absolute) and waits up to `timeout`
    /// for its answer; `None` if none came.
    pub fn load(&self, path: &Path, timeout: Duration) -> Result<Option<ModelStatus>, LoadError> {
        let request_id = self.clock.now().max(1);
        let request =
            ModelRequest::load(self.clock.now(), request_id, &path.display().to_string())?;
        self.requests
            .send_copy(request)
            .map_err(|e| LoadError::Send(format!("{e:?}")))?;
        Ok(self.wait(timeout, |s| s.request_id == request_id))
    }

    /// The newest status within `timeout` (the topic keeps the last one for late readers).
    pub fn status(&self, timeout: Duration) -> Option<ModelStatus> {
        self.wait(timeout, |_| true)
    }

    fn wait(
        &self,
        timeout: Duration,
        wanted: impl Fn(&ModelStatus) -> bool,
    ) -> Option<ModelStatus> {
        let start = Instant::now();
        while start.elapsed() < timeout {
            while let Ok(Some(sample)) = self.statuses.receive() {
                let s = *sample.payload();
                if wanted(&s) {
                    return Some(s);
                }
            }
            std::thread::sleep(Duration::from_micros(200));
        }
        None
    }
}
