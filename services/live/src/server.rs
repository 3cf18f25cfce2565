//! The WebSocket server: accepts `foxglove.websocket.v1` clients, and per client runs a writer
//! thread (its queue -> the socket; the only thread that writes to it) and a reader thread
//! (subscribe / unsubscribe / ping -> the hub). A client whose socket does not take data blocks
//! only its own writer; its queue then drops its oldest messages.

use std::io::{self, Read, Write};
use std::net::{Shutdown, SocketAddr, TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Duration;

use foxglove::ws_protocol::client::ClientMessage;
use foxglove::ws_protocol::server::Status;
use foxglove::ws_protocol::JsonMessage;
use tungstenite::handshake::server::{ErrorResponse, Request, Response};
use tungstenite::http::{HeaderValue, StatusCode};
use tungstenite::protocol::{Role, WebSocketConfig};
use tungstenite::{Message, WebSocket};

use crate::hub::{Client, Hub};
use crate::queue::{Control, Outgoing, Pop};
use crate::LiveError;

/// The WebSocket subprotocol Foxglove speaks.
pub const SUBPROTOCOL: &str = "foxglove.websocket.v1";

/// How long a writer blocks in one socket write before it looks whether it should stop.
const WRITE_SLICE: Duration = Duration::from_millis(200);
/// How long a new connection may take to send its handshake.
const HANDSHAKE_TIMEOUT: Duration = Duration::from_secs(5);
/// How often the accept loop looks for new connections and for a stop.
const ACCEPT_POLL: Duration = Duration::from_millis(20);

/// How the server treats each connection.
#[derive(Debug, Clone, Copy, Default)]
pub struct ServerOptions {
    /// SO_SNDBUF of each client's socket (0: the kernel's own, autotuned).
    pub socket_send_buffer_bytes: usize,
}

pub struct LiveServer {
    local_addr: SocketAddr,
    hub: Arc<Hub>,
    stop: Arc<AtomicBool>,
    accept: Option<JoinHandle<()>>,
}

impl LiveServer {
    /// Listens on `addr` and serves `hub`'s channels until [`LiveServer::shutdown`] (or drop).
    pub fn start(addr: SocketAddr, hub: Arc<Hub>, options: ServerOptions) -> Result<Self, LiveError> {
        let listener = TcpListener::bind(addr).map_err(|source| match source.kind() {
            io::ErrorKind::AddrInUse => LiveError::AddressInUse { addr },
            _ => LiveError::Bind { addr, source },
        })?;
        let local_addr = listener.local_addr().map_err(|source| LiveError::Bind { addr, source })?;
        listener.set_nonblocking(true).map_err(|source| LiveError::Bind { addr, source })?;
        let stop = Arc::new(AtomicBool::new(false));
        let accept = {
            let (hub, stop) = (hub.clone(), stop.clone());
            std::thread::Builder::new()
                .name("live-accept".into())
                .spawn(move || accept_loop(listener, hub, stop, options))
                .map_err(|source| LiveError::Bind { addr, source })?
        };
        Ok(Self { local_addr, hub, stop, accept: Some(accept) })
    }

    /// The address it listens on (the port chosen when `addr` asked for port 0).
    pub fn local_addr(&self) -> SocketAddr {
        self.local_addr
    }

    pub fn hub(&self) -> &Arc<Hub> {
        &self.hub
    }

    /// Stops accepting, closes every client (each writer ends within its write slice).
    pub fn shutdown(mut self) {
        self.stop_now();
    }

    /// Gives the clients up to `grace` to take what is queued for them (the end of a finite
    /// session), then shuts down. A stalled client only makes it wait the whole grace.
    pub fn shutdown_after(self, grace: Duration) {
        let deadline = std::time::Instant::now() + grace;
        while std::time::Instant::now() < deadline && self.hub.client_stats().iter().any(|c| c.backlog_messages > 0) {
            std::thread::sleep(Duration::from_millis(10));
        }
        self.shutdown();
    }

    fn stop_now(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        self.hub.close_all();
        if let Some(accept) = self.accept.take() {
            let _ = accept.join();
        }
    }
}

impl Drop for LiveServer {
    fn drop(&mut self) {
        self.stop_now();
    }
}

fn accept_loop(listener: TcpListener, hub: Arc<Hub>, stop: Arc<AtomicBool>, options: ServerOptions) {
    let mut writers: Vec<JoinHandle<()>> = Vec::new();
    while !stop.load(Ordering::SeqCst) {
        match listener.accept() {
            Ok((stream, peer)) => {
                let (hub, stop) = (hub.clone(), stop.clone());
                match std::thread::Builder::new()
                    .name(format!("live-client-{peer}"))
                    .spawn(move || serve_connection(stream, peer, hub, stop, options))
                {
                    Ok(handle) => writers.push(handle),
                    Err(e) => tracing::warn!(%peer, "cannot start a thread for a client: {e}"),
                }
            }
            Err(e) if e.kind() == io::ErrorKind::WouldBlock => std::thread::sleep(ACCEPT_POLL),
            Err(e) => {
                tracing::warn!("accepting a connection: {e}");
                std::thread::sleep(ACCEPT_POLL);
            }
        }
        writers.retain(|w| !w.is_finished());
    }
    for w in writers {
        let _ = w.join();
    }
}

/// The handshake's answer: the Foxglove subprotocol when the client offers it, else a refusal
/// that says what this server speaks.
fn choose_subprotocol(request: &Request, mut response: Response) -> Result<Response, ErrorResponse> {
    let offered = request
        .headers()
        .get_all("Sec-WebSocket-Protocol")
        .iter()
        .filter_map(|v| v.to_str().ok())
        .flat_map(|v| v.split(','))
        .any(|p| p.trim() == SUBPROTOCOL);
    if offered {
        response.headers_mut().insert("Sec-WebSocket-Protocol", HeaderValue::from_static(SUBPROTOCOL));
        Ok(response)
    } else {
        let mut refusal = ErrorResponse::new(Some(format!("this server speaks the {SUBPROTOCOL} subprotocol only\n")));
        *refusal.status_mut() = StatusCode::BAD_REQUEST;
        Err(refusal)
    }
}

fn serve_connection(stream: TcpStream, peer: SocketAddr, hub: Arc<Hub>, stop: Arc<AtomicBool>, options: ServerOptions) {
    if options.socket_send_buffer_bytes > 0 {
        if let Err(e) = socket2::SockRef::from(&stream).set_send_buffer_size(options.socket_send_buffer_bytes) {
            tracing::debug!(%peer, "cannot bound the socket's send buffer: {e}");
        }
    }
    if let Err(e) = serve(stream, peer, &hub, &stop) {
        tracing::debug!(%peer, "client connection ended: {e}");
    }
}

fn serve(stream: TcpStream, peer: SocketAddr, hub: &Arc<Hub>, stop: &AtomicBool) -> io::Result<()> {
    stream.set_nonblocking(false)?;
    stream.set_nodelay(true)?;
    stream.set_read_timeout(Some(HANDSHAKE_TIMEOUT))?;
    stream.set_write_timeout(Some(WRITE_SLICE))?;
    let reader_stream = stream.try_clone()?;
    // Whatever the client sends after its handshake request is left to the reader's socket: it
    // cannot subscribe before it has the advertisement, which is sent after the handshake.
    let mut ws = tungstenite::accept_hdr_with_config(stream, choose_subprotocol, Some(writer_config()))
        .map_err(|e| io::Error::other(format!("handshake: {e}")))?;
    reader_stream.set_read_timeout(None)?;
    let client = match hub.connect(peer) {
        Ok(client) => client,
        Err(reason) => {
            tracing::warn!(%peer, "refused a client: {reason}");
            let _ = ws.send(Message::text(Status::error(reason.to_string()).to_string()));
            let _ = ws.close(None);
            let _ = ws.flush();
            return Ok(());
        }
    };
    tracing::info!(%peer, client = client.id, clients = hub.client_count(), "client connected");
    let reader = {
        let (hub, client) = (hub.clone(), client.clone());
        std::thread::Builder::new()
            .name(format!("live-read-{peer}"))
            .spawn(move || read_loop(reader_stream, &hub, &client))?
    };
    let result = write_loop(&mut ws, &client, stop);
    hub.disconnect(client.id);
    let _ = ws.close(None);
    let _ = ws.flush();
    // Ends the reader's blocking read too.
    let _ = ws.get_ref().shutdown(Shutdown::Both);
    let _ = reader.join();
    let c = client.queue.counters();
    tracing::info!(%peer, client = client.id, sent = c.sent, dropped = c.dropped, "client disconnected");
    result
}

/// Bytes on the wire of a server frame (unmasked) with `payload` bytes: its header and payload.
fn frame_bytes(payload: usize) -> usize {
    payload
        + match payload {
            0..=125 => 2,
            126..=65535 => 4,
            _ => 10,
        }
}

fn writer_config() -> WebSocketConfig {
    // One message at a time in tungstenite's buffer: the backlog waits in our queue, where it
    // is bounded and dropped from.
    WebSocketConfig::default().write_buffer_size(0)
}

/// The binary `message data` frame of the protocol: opcode 1, subscription id, log time, payload.
fn message_data(d: &crate::queue::DataMessage) -> Vec<u8> {
    let mut frame = Vec::with_capacity(13 + d.payload.len());
    frame.push(1);
    frame.extend_from_slice(&d.subscription_id.to_le_bytes());
    frame.extend_from_slice(&d.log_time_ns.to_le_bytes());
    frame.extend_from_slice(&d.payload);
    frame
}

fn write_loop(ws: &mut WebSocket<TcpStream>, client: &Client, stop: &AtomicBool) -> io::Result<()> {
    loop {
        let item = match client.queue.pop(WRITE_SLICE) {
            Pop::Item(item) => item,
            Pop::Empty if stop.load(Ordering::SeqCst) => return Ok(()),
            Pop::Empty => continue,
            Pop::Closed => return Ok(()),
        };
        let message = match item {
            Outgoing::Control(Control::Text(text)) => Message::text(text),
            Outgoing::Control(Control::Pong(data)) => Message::Pong(data.into()),
            Outgoing::Data(d) => Message::binary(message_data(&d)),
        };
        let wire_bytes = frame_bytes(message.len());
        let mut result = ws.write(message);
        loop {
            match result {
                Ok(()) => match ws.flush() {
                    Ok(()) => break,
                    Err(e) => result = Err(e),
                },
                // The socket took nothing within the slice (a stalled client): the frame stays in
                // tungstenite's buffer; meanwhile this client's queue drops its oldest.
                Err(tungstenite::Error::Io(e))
                    if matches!(e.kind(), io::ErrorKind::WouldBlock | io::ErrorKind::TimedOut) =>
                {
                    if stop.load(Ordering::SeqCst) || client.queue.is_closed() {
                        return Ok(());
                    }
                    result = Ok(());
                }
                Err(e) => return Err(io::Error::other(e.to_string())),
            }
        }
        client.queue.mark_sent(wire_bytes);
    }
}

/// The reader's side of the socket: reads pass through, writes are discarded, so that the
/// writer thread stays the only one writing. (tungstenite answers pings and closes by writing;
/// pongs are queued for the writer here instead, and a close ends the connection.)
struct ReadHalf(TcpStream);

impl Read for ReadHalf {
    fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
        self.0.read(buf)
    }
}

impl Write for ReadHalf {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        Ok(buf.len())
    }
    fn flush(&mut self) -> io::Result<()> {
        Ok(())
    }
}

fn read_loop(stream: TcpStream, hub: &Hub, client: &Client) {
    let mut ws = WebSocket::from_raw_socket(ReadHalf(stream), Role::Server, None);
    loop {
        match ws.read() {
            Ok(Message::Text(text)) => handle_text(hub, client, &text),
            Ok(Message::Ping(data)) => {
                client.queue.push_control(Control::Pong(data.to_vec()));
            }
            Ok(Message::Close(_)) => break,
            Ok(_) => {} // binary client messages (publishing, service calls): not offered
            Err(e) => {
                tracing::debug!(client = client.id, "reading from the client: {e}");
                break;
            }
        }
    }
    client.queue.close();
}

fn send_status(client: &Client, status: Status) {
    client.queue.push_control(Control::Text(status.to_string()));
}

fn handle_text(hub: &Hub, client: &Client, text: &str) {
    match ClientMessage::parse_json(text) {
        Ok(ClientMessage::Subscribe(subscribe)) => {
            for s in subscribe.subscriptions {
                if let Err(reason) = hub.subscribe(client, s.id, s.channel_id) {
                    send_status(client, Status::error(format!("subscribe: {reason}")));
                }
            }
        }
        Ok(ClientMessage::Unsubscribe(unsubscribe)) => {
            for id in unsubscribe.subscription_ids {
                hub.unsubscribe(client, id);
            }
        }
        Ok(other) => tracing::debug!(client = client.id, "ignoring a client message: {other:?}"),
        Err(e) => send_status(client, Status::error(format!("invalid message: {e}"))),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::queue::QueueLimits;
    use std::collections::BTreeMap;
    use std::time::Instant;
    use tungstenite::client::IntoClientRequest;

    type Ws = WebSocket<tungstenite::stream::MaybeTlsStream<TcpStream>>;

    fn server(queue_messages: usize, max_clients: usize) -> LiveServer {
        let limits = QueueLimits { messages: queue_messages, bytes: 1 << 30 };
        let hub = Hub::new(crate::live_channels().unwrap(), limits, max_clients, BTreeMap::new()).unwrap();
        LiveServer::start(
            "127.0.0.1:0".parse().unwrap(),
            Arc::new(hub),
            ServerOptions { socket_send_buffer_bytes: 1 << 16 },
        )
        .unwrap()
    }

    fn connect(addr: SocketAddr) -> Ws {
        let mut request = format!("ws://{addr}").into_client_request().unwrap();
        request.headers_mut().insert("Sec-WebSocket-Protocol", HeaderValue::from_static(SUBPROTOCOL));
        let (ws, response) = tungstenite::connect(request).unwrap();
        assert_eq!(response.headers()["Sec-WebSocket-Protocol"], SUBPROTOCOL);
        ws
    }

    fn read_json(ws: &mut Ws) -> serde_json::Value {
        match ws.read().unwrap() {
            Message::Text(t) => serde_json::from_str(&t).unwrap(),
            other => panic!("expected text, got {other:?}"),
        }
    }

    /// Reads server info and the advertisement, subscribes to `topic` as subscription 1.
    fn subscribe(ws: &mut Ws, topic: &str) {
        assert_eq!(read_json(ws)["op"], "serverInfo");
        let adv = read_json(ws);
        let id = adv["channels"].as_array().unwrap().iter().find(|c| c["topic"] == topic).unwrap()["id"].clone();
        let msg = serde_json::json!({"op": "subscribe", "subscriptions": [{"id": 1, "channelId": id}]});
        ws.send(Message::text(msg.to_string())).unwrap();
    }

    fn wait_until(what: &str, mut ok: impl FnMut() -> bool) {
        let deadline = Instant::now() + Duration::from_secs(10);
        while !ok() {
            assert!(Instant::now() < deadline, "timed out waiting for {what}");
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    /// The payload of a binary message frame on subscription 1.
    fn read_data(ws: &mut Ws) -> (u64, Vec<u8>) {
        loop {
            if let Message::Binary(b) = ws.read().unwrap() {
                assert_eq!(b[0], 1, "message data opcode");
                assert_eq!(u32::from_le_bytes(b[1..5].try_into().unwrap()), 1);
                return (u64::from_le_bytes(b[5..13].try_into().unwrap()), b[13..].to_vec());
            }
        }
    }

    #[test]
    fn four_clients_get_every_message_and_a_stalled_fifth_only_loses_its_own() {
        let server = server(16, 8);
        let addr = server.local_addr();
        let hub = server.hub().clone();
        let mut readers: Vec<Ws> = (0..4).map(|_| connect(addr)).collect();
        for ws in &mut readers {
            subscribe(ws, "/goals");
        }
        let mut stalled = connect(addr);
        subscribe(&mut stalled, "/camera/image");
        wait_until("five subscribed clients", || {
            hub.client_stats().iter().filter(|c| c.subscriptions == 1).count() == 5
        });

        // Big images for the stalled client fill its socket; the readers get small goals.
        let image: Arc<[u8]> = vec![7u8; 256 << 10].into();
        let readers_done = std::thread::scope(|s| {
            let handles: Vec<_> = readers
                .iter_mut()
                .map(|ws| s.spawn(move || (0..200u64).map(|_| read_data(ws).0).collect::<Vec<_>>()))
                .collect();
            for i in 0..200u64 {
                hub.publish("/goals", i, vec![i as u8].into());
                hub.publish("/camera/image", i, image.clone());
                std::thread::sleep(Duration::from_millis(1));
            }
            handles.into_iter().map(|h| h.join().unwrap()).collect::<Vec<_>>()
        });
        for log_times in readers_done {
            assert_eq!(log_times, (0..200).collect::<Vec<_>>(), "every reader gets every goal, in order");
        }
        let stats = hub.client_stats();
        let stalled_stats = stats.iter().find(|c| c.counters.dropped > 0).expect("the stalled client dropped");
        assert!(stalled_stats.counters.dropped >= 100, "{stalled_stats:?}");
        assert_eq!(stats.iter().filter(|c| c.counters.dropped > 0).count(), 1, "{stats:?}");
        // It is still served: what its socket took is there to read.
        assert_eq!(read_data(&mut stalled).1.len(), 256 << 10);
        drop(stalled);
        drop(readers);
        wait_until("clients gone", || hub.client_count() == 0);
        assert!(hub.totals().dropped >= 100);
        server.shutdown();
    }

    #[test]
    fn a_client_that_leaves_and_comes_back_gets_the_channels_again() {
        let server = server(64, 8);
        let hub = server.hub().clone();
        let mut first = connect(server.local_addr());
        subscribe(&mut first, "/angles");
        wait_until("subscribed", || hub.wants("/angles"));
        hub.publish("/angles", 1, b"{}".to_vec().into());
        assert_eq!(read_data(&mut first).0, 1);
        first.close(None).unwrap();
        let _ = first.flush();
        wait_until("first gone", || hub.client_count() == 0 && !hub.wants("/angles"));
        let mut second = connect(server.local_addr());
        subscribe(&mut second, "/angles");
        wait_until("subscribed again", || hub.wants("/angles"));
        hub.publish("/angles", 2, b"{}".to_vec().into());
        assert_eq!(read_data(&mut second).0, 2);
    }

    #[test]
    fn errors_are_clear_port_in_use_wrong_subprotocol_too_many_clients() {
        let server = server(16, 1);
        let addr = server.local_addr();
        let hub = Arc::new(
            Hub::new(crate::live_channels().unwrap(), QueueLimits { messages: 8, bytes: 1 << 20 }, 1, BTreeMap::new())
                .unwrap(),
        );
        let e = LiveServer::start(addr, hub, ServerOptions::default()).err().expect("the port is taken");
        assert!(matches!(e, LiveError::AddressInUse { .. }) && e.to_string().contains("--live-addr"), "{e}");

        let refused = tungstenite::connect(format!("ws://{addr}")).unwrap_err();
        assert!(refused.to_string().contains("400"), "{refused}");

        let mut one = connect(addr);
        assert_eq!(read_json(&mut one)["op"], "serverInfo");
        let mut two = connect(addr);
        let status = read_json(&mut two);
        assert_eq!((status["op"].as_str(), status["level"].as_u64()), (Some("status"), Some(2)));
        assert!(status["message"].as_str().unwrap().contains("max_clients"));

        // An invalid message and an unknown channel are answered with status errors.
        assert_eq!(read_json(&mut one)["op"], "advertise");
        one.send(Message::text("{\"op\":\"subscribe\",\"subscriptions\":[{\"id\":1,\"channelId\":999}]}")).unwrap();
        assert!(read_json(&mut one)["message"].as_str().unwrap().contains("no channel 999"));
        one.send(Message::text("not json")).unwrap();
        assert!(read_json(&mut one)["message"].as_str().unwrap().contains("invalid message"));
    }
}
