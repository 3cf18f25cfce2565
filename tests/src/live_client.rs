//! A minimal `foxglove.websocket.v1` client for the live viewer's tests and bench: the
//! handshake with the subprotocol, `serverInfo` and `advertise` as JSON, `subscribe` by channel
//! id, binary `message data` frames decoded by hand (opcode 1, u32 subscription id, u64 log
//! time, payload), as the protocol's specification states them.

use std::collections::BTreeMap;
use std::net::TcpStream;
use std::time::{Duration, Instant};

use serde_json::Value;
use tungstenite::client::IntoClientRequest;
use tungstenite::http::HeaderValue;
use tungstenite::stream::MaybeTlsStream;
use tungstenite::{Message, WebSocket};

pub const SUBPROTOCOL: &str = "foxglove.websocket.v1";

/// An advertised channel.
#[derive(Debug, Clone, PartialEq)]
pub struct Channel {
    pub id: u64,
    pub topic: String,
    pub encoding: String,
    pub schema_name: String,
    pub schema_encoding: String,
    pub schema: String,
}

/// A message on a subscription.
#[derive(Debug, Clone)]
pub struct Received {
    pub topic: String,
    pub log_time_ns: u64,
    pub payload: Vec<u8>,
}

pub struct LiveClient {
    ws: WebSocket<MaybeTlsStream<TcpStream>>,
    pub server_info: Value,
    pub channels: Vec<Channel>,
    /// subscription id -> topic
    subscriptions: BTreeMap<u32, String>,
    /// Status (and other JSON) messages seen while reading data.
    pub texts: Vec<Value>,
}

/// The `ws://` URL a viewer logged (`url=ws://HOST:PORT`), once its whole line is there.
pub fn logged_url(log: &str) -> Option<String> {
    let start = log.find("url=ws://")? + 4;
    let end = start + log[start..].find(|c: char| c.is_whitespace())?;
    Some(log[start..end].to_string())
}

/// Waits until `p` (a viewer, or a launch or replay that starts one) has logged its URL.
pub fn wait_for_url(p: &mut crate::Proc) -> String {
    let deadline = Instant::now() + Duration::from_secs(60);
    loop {
        if let Some(url) = logged_url(&p.log()) {
            return url;
        }
        assert!(Instant::now() < deadline && p.is_running(), "no viewer url in the log:\n{}", p.log());
        std::thread::sleep(Duration::from_millis(20));
    }
}

impl LiveClient {
    /// Connects, reads `serverInfo` and `advertise`.
    pub fn connect(url: &str) -> Result<Self, String> {
        Self::connect_with(url, None)
    }

    /// [`LiveClient::connect`] with the socket's receive buffer set to `receive_buffer` bytes
    /// before it connects (the kernel then cannot take much for a client that stops reading).
    pub fn connect_with(url: &str, receive_buffer: Option<usize>) -> Result<Self, String> {
        let mut request = url.into_client_request().map_err(|e| e.to_string())?;
        request.headers_mut().insert("Sec-WebSocket-Protocol", HeaderValue::from_static(SUBPROTOCOL));
        let host = request.uri().authority().map(|a| a.as_str().to_string()).ok_or("no host in the url")?;
        let addr: std::net::SocketAddr = host.parse().map_err(|e| format!("{host}: {e}"))?;
        let socket = socket2::Socket::new(socket2::Domain::for_address(addr), socket2::Type::STREAM, None)
            .map_err(|e| e.to_string())?;
        if let Some(bytes) = receive_buffer {
            socket.set_recv_buffer_size(bytes).map_err(|e| e.to_string())?;
        }
        socket.connect(&addr.into()).map_err(|e| format!("connecting to {url}: {e}"))?;
        let stream = MaybeTlsStream::Plain(TcpStream::from(socket));
        let (ws, response) = tungstenite::client(request, stream).map_err(|e| format!("handshake with {url}: {e}"))?;
        let protocol = response.headers().get("Sec-WebSocket-Protocol").and_then(|v| v.to_str().ok());
        if protocol != Some(SUBPROTOCOL) {
            return Err(format!("the server answered subprotocol {protocol:?}"));
        }
        let mut client = Self {
            ws,
            server_info: Value::Null,
            channels: Vec::new(),
            subscriptions: BTreeMap::new(),
            texts: Vec::new(),
        };
        client.set_read_timeout(Some(Duration::from_secs(30)));
        client.server_info = client.read_text()?;
        if client.server_info["op"] != "serverInfo" {
            return Err(format!("first message is not serverInfo: {}", client.server_info));
        }
        let advertise = client.read_text()?;
        if advertise["op"] != "advertise" {
            return Err(format!("second message is not advertise: {advertise}"));
        }
        for c in advertise["channels"].as_array().ok_or("advertise without channels")? {
            let s = |k: &str| c[k].as_str().unwrap_or_default().to_string();
            client.channels.push(Channel {
                id: c["id"].as_u64().ok_or("channel without id")?,
                topic: s("topic"),
                encoding: s("encoding"),
                schema_name: s("schemaName"),
                schema_encoding: s("schemaEncoding"),
                schema: s("schema"),
            });
        }
        Ok(client)
    }

    /// Retries [`LiveClient::connect`] until `deadline` (the server may still be starting).
    pub fn connect_until(url: &str, deadline: Instant) -> Result<Self, String> {
        loop {
            match Self::connect(url) {
                Ok(c) => return Ok(c),
                Err(e) if Instant::now() > deadline => return Err(e),
                Err(_) => std::thread::sleep(Duration::from_millis(20)),
            }
        }
    }

    pub fn set_read_timeout(&mut self, timeout: Option<Duration>) {
        if let MaybeTlsStream::Plain(s) = self.ws.get_ref() {
            let _ = s.set_read_timeout(timeout);
        }
    }

    fn read_text(&mut self) -> Result<Value, String> {
        loop {
            match self.ws.read().map_err(|e| e.to_string())? {
                Message::Text(t) => return serde_json::from_str(&t).map_err(|e| format!("{e}: {t}")),
                Message::Ping(_) | Message::Pong(_) => {}
                other => return Err(format!("expected text, got {other:?}")),
            }
        }
    }

    pub fn channel(&self, topic: &str) -> Option<&Channel> {
        self.channels.iter().find(|c| c.topic == topic)
    }

    /// Subscribes to `topics` (subscription id = channel id).
    pub fn subscribe(&mut self, topics: &[&str]) -> Result<(), String> {
        let mut subs = Vec::new();
        for topic in topics {
            let ch = self.channel(topic).ok_or_else(|| format!("no channel {topic}"))?.clone();
            subs.push(serde_json::json!({"id": ch.id, "channelId": ch.id}));
            self.subscriptions.insert(ch.id as u32, ch.topic);
        }
        let msg = serde_json::json!({"op": "subscribe", "subscriptions": subs});
        self.ws.send(Message::text(msg.to_string())).map_err(|e| e.to_string())
    }

    /// Every advertised topic.
    pub fn subscribe_all(&mut self) -> Result<(), String> {
        let topics: Vec<String> = self.channels.iter().map(|c| c.topic.clone()).collect();
        self.subscribe(&topics.iter().map(String::as_str).collect::<Vec<_>>())
    }

    /// The next message on a subscription; `Ok(None)` when the server closed the connection.
    pub fn next_message(&mut self) -> Result<Option<Received>, String> {
        loop {
            let msg = match self.ws.read() {
                Ok(m) => m,
                Err(tungstenite::Error::ConnectionClosed | tungstenite::Error::AlreadyClosed) => return Ok(None),
                Err(tungstenite::Error::Protocol(_)) => return Ok(None), // reset without a close frame
                Err(tungstenite::Error::Io(e)) if e.kind() == std::io::ErrorKind::ConnectionReset => return Ok(None),
                Err(e) => return Err(e.to_string()),
            };
            match msg {
                Message::Binary(b) => {
                    if b.len() < 13 || b[0] != 1 {
                        return Err(format!("not a message data frame: {} bytes, opcode {:?}", b.len(), b.first()));
                    }
                    let sub = u32::from_le_bytes(b[1..5].try_into().unwrap());
                    let topic = self.subscriptions.get(&sub).ok_or_else(|| format!("unknown subscription {sub}"))?;
                    return Ok(Some(Received {
                        topic: topic.clone(),
                        log_time_ns: u64::from_le_bytes(b[5..13].try_into().unwrap()),
                        payload: b[13..].to_vec(),
                    }));
                }
                Message::Text(t) => self.texts.push(serde_json::from_str(&t).map_err(|e| e.to_string())?),
                Message::Close(_) => return Ok(None),
                _ => {}
            }
        }
    }

    /// Closes the connection (a client leaving).
    pub fn close(mut self) {
        let _ = self.ws.close(None);
        let deadline = Instant::now() + Duration::from_secs(2);
        while Instant::now() < deadline && self.ws.read().is_ok() {}
    }
}
