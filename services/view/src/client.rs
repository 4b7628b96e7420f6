//! A minimal client of the Foxglove WebSocket protocol (subprotocol `foxglove.sdk.v1`, the
//! protocol that was `foxglove.websocket.v1` under its current name): it connects, collects the
//! server's channel advertisements, subscribes to topics and receives their messages. Written
//! against the protocol's specification, not the server's code, so the tests and
//! `bilateral bench view` check the viewer as the Foxglove app would see it. Every wait is
//! bounded by a deadline.

use base64::Engine as _;
use std::collections::BTreeMap;
use std::net::{SocketAddr, TcpStream};
use std::time::{Duration, Instant};
use tungstenite::client::IntoClientRequest;
use tungstenite::protocol::WebSocket;
use tungstenite::Message;

/// The WebSocket subprotocol the client offers.
pub const SUBPROTOCOL: &str = "foxglove.sdk.v1";

/// Why the client failed.
#[derive(Debug, thiserror::Error)]
pub enum ClientError {
    /// No connection within the time given.
    #[error("cannot connect to ws://{addr} within {waited:?}: {last}")]
    Connect {
        /// The server.
        addr: SocketAddr,
        /// How long it tried.
        waited: Duration,
        /// The last reason.
        last: String,
    },
    /// The WebSocket failed.
    #[error("websocket: {0}")]
    WebSocket(#[from] tungstenite::Error),
    /// The server sent something that is not the protocol.
    #[error("protocol: {0}")]
    Protocol(String),
    /// A deadline passed.
    #[error("timed out waiting for {0}")]
    Timeout(String),
}

/// A channel the server advertised.
#[derive(Debug, Clone, PartialEq)]
pub struct Advertised {
    /// The server's channel id.
    pub id: u64,
    /// Topic.
    pub topic: String,
    /// Message encoding (`protobuf`, `json`).
    pub encoding: String,
    /// Schema name (the protobuf message's full name).
    pub schema_name: String,
    /// Schema encoding (`protobuf`, `jsonschema`).
    pub schema_encoding: String,
    /// The schema: for protobuf, the FileDescriptorSet (decoded from base64).
    pub schema: Vec<u8>,
}

/// A message received on a subscription.
#[derive(Debug, Clone, PartialEq)]
pub struct Received {
    /// Its topic.
    pub topic: String,
    /// The log time the server gave it (ns).
    pub log_time: u64,
    /// The encoded message.
    pub data: Vec<u8>,
}

/// A connected client.
pub struct Client {
    ws: WebSocket<TcpStream>,
    /// Server info (`serverInfo`), once received.
    pub server_info: Option<serde_json::Value>,
    /// Advertised channels by id.
    pub channels: BTreeMap<u64, Advertised>,
    subscriptions: BTreeMap<u32, String>,
    next_subscription: u32,
    /// Whether the server closed the connection.
    pub closed: bool,
}

impl std::fmt::Debug for Client {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Client")
            .field("channels", &self.channels.len())
            .finish()
    }
}

fn protocol<T>(what: impl Into<String>) -> Result<T, ClientError> {
    Err(ClientError::Protocol(what.into()))
}

impl Client {
    /// Connects to `ws://addr`, offering `subprotocols`, trying again until `within` has passed
    /// (a viewer that is still starting).
    pub fn connect_with(
        addr: SocketAddr,
        subprotocols: &str,
        within: Duration,
    ) -> Result<Self, ClientError> {
        let start = Instant::now();
        loop {
            match Self::try_connect(addr, subprotocols) {
                Ok(c) => return Ok(c),
                Err(e) if start.elapsed() >= within => {
                    return Err(ClientError::Connect {
                        addr,
                        waited: start.elapsed(),
                        last: e.to_string(),
                    })
                }
                Err(_) => std::thread::sleep(Duration::from_millis(100)),
            }
        }
    }

    /// Connects with [`SUBPROTOCOL`].
    pub fn connect(addr: SocketAddr, within: Duration) -> Result<Self, ClientError> {
        Self::connect_with(addr, SUBPROTOCOL, within)
    }

    fn try_connect(addr: SocketAddr, subprotocols: &str) -> Result<Self, ClientError> {
        let stream = TcpStream::connect_timeout(&addr, Duration::from_secs(2))
            .map_err(|e| ClientError::WebSocket(e.into()))?;
        stream
            .set_read_timeout(Some(Duration::from_millis(100)))
            .map_err(|e| ClientError::WebSocket(e.into()))?;
        let mut request = format!("ws://{addr}").into_client_request()?;
        request.headers_mut().insert(
            "Sec-WebSocket-Protocol",
            subprotocols
                .parse()
                .map_err(|_| ClientError::Protocol("bad subprotocol header".into()))?,
        );
        let (ws, response) = tungstenite::client(request, stream).map_err(|e| match e {
            tungstenite::HandshakeError::Failure(e) => ClientError::WebSocket(e),
            tungstenite::HandshakeError::Interrupted(_) => {
                ClientError::Protocol("handshake interrupted".into())
            }
        })?;
        let chosen = response
            .headers()
            .get("sec-websocket-protocol")
            .and_then(|v| v.to_str().ok())
            .unwrap_or_default()
            .to_owned();
        if !subprotocols.split(',').any(|s| s.trim() == chosen) {
            return protocol(format!("server chose subprotocol {chosen:?}"));
        }
        Ok(Self {
            ws,
            server_info: None,
            channels: BTreeMap::new(),
            subscriptions: BTreeMap::new(),
            next_subscription: 1,
            closed: false,
        })
    }

    /// Reads one frame; `None` when nothing arrived within the socket's read timeout, or the
    /// server has closed the connection ([`Client::closed`]).
    fn read(&mut self) -> Result<Option<Received>, ClientError> {
        if self.closed {
            return Ok(None);
        }
        let msg = match self.ws.read() {
            Ok(m) => m,
            Err(
                tungstenite::Error::ConnectionClosed
                | tungstenite::Error::AlreadyClosed
                | tungstenite::Error::Protocol(
                    tungstenite::error::ProtocolError::ResetWithoutClosingHandshake,
                ),
            ) => {
                self.closed = true;
                return Ok(None);
            }
            Err(tungstenite::Error::Io(e))
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                ) =>
            {
                return Ok(None)
            }
            Err(e) => return Err(e.into()),
        };
        match msg {
            Message::Text(text) => {
                self.text(&text)?;
                Ok(None)
            }
            Message::Binary(data) => self.binary(&data),
            Message::Close(_) => {
                self.closed = true;
                Ok(None)
            }
            _ => Ok(None),
        }
    }

    fn text(&mut self, text: &str) -> Result<(), ClientError> {
        let v: serde_json::Value = serde_json::from_str(text)
            .map_err(|e| ClientError::Protocol(format!("text frame is not JSON: {e}")))?;
        match v["op"].as_str() {
            Some("serverInfo") => self.server_info = Some(v),
            Some("advertise") => {
                let Some(list) = v["channels"].as_array() else {
                    return protocol("advertise without channels");
                };
                for c in list {
                    let field = |k: &str| c[k].as_str().unwrap_or_default().to_owned();
                    let Some(id) = c["id"].as_u64() else {
                        return protocol(format!("advertised channel without id: {c}"));
                    };
                    let schema_encoding = field("schemaEncoding");
                    let raw = field("schema");
                    let binary_schema =
                        matches!(schema_encoding.as_str(), "protobuf" | "flatbuffer")
                            || (schema_encoding.is_empty() && field("encoding") == "protobuf");
                    let schema = if binary_schema {
                        base64::engine::general_purpose::STANDARD
                            .decode(raw.as_bytes())
                            .map_err(|e| {
                                ClientError::Protocol(format!("schema of {id} not base64: {e}"))
                            })?
                    } else {
                        raw.into_bytes()
                    };
                    self.channels.insert(
                        id,
                        Advertised {
                            id,
                            topic: field("topic"),
                            encoding: field("encoding"),
                            schema_name: field("schemaName"),
                            schema_encoding,
                            schema,
                        },
                    );
                }
            }
            Some("unadvertise") => {
                for id in v["channelIds"].as_array().into_iter().flatten() {
                    if let Some(id) = id.as_u64() {
                        self.channels.remove(&id);
                    }
                }
            }
            _ => {}
        }
        Ok(())
    }

    fn binary(&mut self, data: &[u8]) -> Result<Option<Received>, ClientError> {
        // Opcode 1: message data: subscription id (u32 LE), log time (u64 LE), payload.
        if data.first() != Some(&1) {
            return Ok(None);
        }
        if data.len() < 13 {
            return protocol(format!("message data of {} bytes", data.len()));
        }
        let sub = u32::from_le_bytes(data[1..5].try_into().expect("4 bytes"));
        let log_time = u64::from_le_bytes(data[5..13].try_into().expect("8 bytes"));
        let Some(topic) = self.subscriptions.get(&sub) else {
            return protocol(format!("message for unknown subscription {sub}"));
        };
        Ok(Some(Received {
            topic: topic.clone(),
            log_time,
            data: data[13..].to_vec(),
        }))
    }

    /// The advertised channel of `topic`.
    pub fn channel(&self, topic: &str) -> Option<&Advertised> {
        self.channels.values().find(|c| c.topic == topic)
    }

    /// Reads until the server info and every topic of `topics` are advertised, or `within`.
    pub fn wait_for_channels(
        &mut self,
        topics: &[&str],
        within: Duration,
    ) -> Result<(), ClientError> {
        let deadline = Instant::now() + within;
        while self.server_info.is_none() || topics.iter().any(|t| self.channel(t).is_none()) {
            if Instant::now() >= deadline || self.closed {
                let missing: Vec<_> = topics
                    .iter()
                    .filter(|t| self.channel(t).is_none())
                    .collect();
                return Err(ClientError::Timeout(format!(
                    "the advertisement of {missing:?} (server info: {})",
                    self.server_info.is_some()
                )));
            }
            self.read()?;
        }
        Ok(())
    }

    /// Subscribes to `topics` (advertised already).
    pub fn subscribe(&mut self, topics: &[&str]) -> Result<(), ClientError> {
        let mut subs = Vec::new();
        for topic in topics {
            let Some(channel_id) = self.channel(topic).map(|c| c.id) else {
                return protocol(format!("{topic} is not advertised"));
            };
            let id = self.next_subscription;
            self.next_subscription += 1;
            subs.push(serde_json::json!({"id": id, "channelId": channel_id}));
            self.subscriptions.insert(id, (*topic).to_owned());
        }
        let msg = serde_json::json!({"op": "subscribe", "subscriptions": subs});
        self.ws.send(Message::Text(msg.to_string().into()))?;
        Ok(())
    }

    /// The next message on a subscription, or `None` at `deadline`.
    pub fn next_message(&mut self, deadline: Instant) -> Result<Option<Received>, ClientError> {
        while Instant::now() < deadline && !self.closed {
            if let Some(m) = self.read()? {
                return Ok(Some(m));
            }
        }
        Ok(None)
    }

    /// Every message received in `duration`.
    pub fn collect_for(&mut self, duration: Duration) -> Result<Vec<Received>, ClientError> {
        let deadline = Instant::now() + duration;
        let mut out = Vec::new();
        while let Some(m) = self.next_message(deadline)? {
            out.push(m);
        }
        Ok(out)
    }

    /// Closes the connection (best effort).
    pub fn close(mut self) {
        let _ = self.ws.close(None);
        let _ = self.ws.flush();
    }
}
