//! The channel set and the connected clients: who is subscribed to what, each client's queue,
//! and the protocol messages a client gets on connecting (server info, advertise). No sockets
//! here: the server feeds it subscribe/unsubscribe requests and drains the queues.

use std::collections::BTreeMap;
use std::net::SocketAddr;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};

use foxglove::ws_protocol::server::{Advertise, Channel, ServerInfo};
use foxglove::ws_protocol::JsonMessage;
use mimic_recorder::view_channels::ViewChannel;
use serde::Serialize;

use crate::queue::{ClientQueue, Control, DataMessage, QueueCounters, QueueLimits};
use crate::LiveError;

/// A channel as advertised: its id (1, 2, ... in the order given) and its view.
#[derive(Debug, Clone)]
pub struct LiveChannel {
    pub id: u64,
    pub view: ViewChannel,
}

/// One connected client.
pub struct Client {
    pub id: u64,
    pub addr: SocketAddr,
    pub queue: ClientQueue,
    /// subscription id -> channel id.
    subscriptions: Mutex<BTreeMap<u32, u64>>,
}

impl Client {
    fn subscriptions(&self) -> MutexGuard<'_, BTreeMap<u32, u64>> {
        self.subscriptions.lock().unwrap_or_else(|e| e.into_inner())
    }
}

/// A client's counters for the status channel.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct ClientStats {
    pub id: u64,
    pub addr: String,
    pub subscriptions: usize,
    #[serde(flatten)]
    pub counters: QueueCounters,
    pub backlog_messages: usize,
    pub backlog_bytes: usize,
}

pub struct Hub {
    channels: Vec<LiveChannel>,
    limits: QueueLimits,
    max_clients: usize,
    server_info: String,
    advertise: String,
    clients: Mutex<Vec<Arc<Client>>>,
    next_client_id: AtomicU64,
    /// Counters of clients that have gone, so that totals never go down.
    gone: Mutex<QueueCounters>,
}

/// What the hub refuses a client (the text goes to the client as a status message).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum Refusal {
    #[error("mimic-live serves at most {max_clients} clients at once (config/live.toml max_clients)")]
    Full { max_clients: usize },
    #[error("no channel {channel_id}")]
    NoChannel { channel_id: u64 },
    #[error("subscription id {subscription_id} is already in use")]
    SubscriptionInUse { subscription_id: u32 },
}

impl Hub {
    /// A hub serving `views` (channel ids 1, 2, ... in this order) to at most `max_clients`.
    pub fn new(
        views: Vec<ViewChannel>,
        limits: QueueLimits,
        max_clients: usize,
        metadata: BTreeMap<String, String>,
    ) -> Result<Self, LiveError> {
        let channels: Vec<LiveChannel> =
            views.into_iter().enumerate().map(|(i, view)| LiveChannel { id: i as u64 + 1, view }).collect();
        let advertised = channels
            .iter()
            .map(|c| {
                Channel::builder(c.id, c.view.topic, c.view.message_encoding.as_str())
                    .with_schema((&c.view.schema).into())
                    .build()
                    .map_err(|source| LiveError::Advertise { topic: c.view.topic.to_string(), source })
            })
            .collect::<Result<Vec<_>, _>>()?;
        let advertise = Advertise::new(advertised).to_string();
        let session = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_millis().to_string())
            .unwrap_or_default();
        let server_info =
            ServerInfo::new("mimic-live").with_metadata(metadata.into_iter().collect()).with_session_id(session);
        Ok(Self {
            channels,
            limits,
            max_clients,
            server_info: server_info.to_string(),
            advertise,
            clients: Mutex::new(Vec::new()),
            next_client_id: AtomicU64::new(1),
            gone: Mutex::new(QueueCounters::default()),
        })
    }

    fn clients(&self) -> MutexGuard<'_, Vec<Arc<Client>>> {
        self.clients.lock().unwrap_or_else(|e| e.into_inner())
    }

    pub fn channels(&self) -> &[LiveChannel] {
        &self.channels
    }

    pub fn channel_id(&self, topic: &str) -> Option<u64> {
        self.channels.iter().find(|c| c.view.topic == topic).map(|c| c.id)
    }

    /// Registers a client and queues what it gets first: server info, then every channel's
    /// advertisement. `Err` (told to the client) when the hub is full.
    pub fn connect(&self, addr: SocketAddr) -> Result<Arc<Client>, Refusal> {
        let mut clients = self.clients();
        if clients.len() >= self.max_clients {
            return Err(Refusal::Full { max_clients: self.max_clients });
        }
        let client = Arc::new(Client {
            id: self.next_client_id.fetch_add(1, Ordering::Relaxed),
            addr,
            queue: ClientQueue::new(self.limits),
            subscriptions: Mutex::new(BTreeMap::new()),
        });
        client.queue.push_control(Control::Text(self.server_info.clone()));
        client.queue.push_control(Control::Text(self.advertise.clone()));
        clients.push(client.clone());
        Ok(client)
    }

    /// Removes a client and closes its queue.
    pub fn disconnect(&self, client_id: u64) {
        let mut clients = self.clients();
        if let Some(i) = clients.iter().position(|c| c.id == client_id) {
            let client = clients.remove(i);
            client.queue.close();
            let c = client.queue.counters();
            let mut gone = self.gone.lock().unwrap_or_else(|e| e.into_inner());
            gone.queued += c.queued;
            gone.dropped += c.dropped;
            gone.sent += c.sent;
            gone.sent_bytes += c.sent_bytes;
        }
    }

    pub fn client_count(&self) -> usize {
        self.clients().len()
    }

    /// A client's `subscribe`: `Err` (for a status message) for an unknown channel or a
    /// subscription id already in use.
    pub fn subscribe(&self, client: &Client, subscription_id: u32, channel_id: u64) -> Result<(), Refusal> {
        if !self.channels.iter().any(|c| c.id == channel_id) {
            return Err(Refusal::NoChannel { channel_id });
        }
        let mut subs = client.subscriptions();
        if subs.contains_key(&subscription_id) {
            return Err(Refusal::SubscriptionInUse { subscription_id });
        }
        subs.insert(subscription_id, channel_id);
        Ok(())
    }

    pub fn unsubscribe(&self, client: &Client, subscription_id: u32) {
        client.subscriptions().remove(&subscription_id);
    }

    /// Whether any client is subscribed to `topic` (the viewer encodes nothing nobody watches).
    pub fn wants(&self, topic: &str) -> bool {
        let Some(id) = self.channel_id(topic) else { return false };
        self.clients().iter().any(|c| c.subscriptions().values().any(|&ch| ch == id))
    }

    /// Queues a message of `topic` for every subscription to it. Returns the number of queues
    /// it went to; nobody waits (full queues drop their oldest).
    pub fn publish(&self, topic: &str, log_time_ns: u64, payload: Arc<[u8]>) -> usize {
        let Some(id) = self.channel_id(topic) else { return 0 };
        let clients = self.clients();
        let mut delivered = 0;
        for client in clients.iter() {
            let subs: Vec<u32> = client.subscriptions().iter().filter(|(_, &ch)| ch == id).map(|(&s, _)| s).collect();
            for subscription_id in subs {
                client.queue.push_data(DataMessage { subscription_id, log_time_ns, payload: payload.clone() });
                delivered += 1;
            }
        }
        delivered
    }

    /// A protocol message (JSON text: a status, a status removal) for every client.
    pub fn broadcast_text(&self, text: &str) {
        for client in self.clients().iter() {
            client.queue.push_control(Control::Text(text.to_string()));
        }
    }

    /// Every connected client's counters.
    pub fn client_stats(&self) -> Vec<ClientStats> {
        self.clients()
            .iter()
            .map(|c| {
                let (backlog_messages, backlog_bytes) = c.queue.backlog();
                ClientStats {
                    id: c.id,
                    addr: c.addr.to_string(),
                    subscriptions: c.subscriptions().len(),
                    counters: c.queue.counters(),
                    backlog_messages,
                    backlog_bytes,
                }
            })
            .collect()
    }

    /// Counters summed over every client since the start, the gone ones included.
    pub fn totals(&self) -> QueueCounters {
        let mut t = *self.gone.lock().unwrap_or_else(|e| e.into_inner());
        for c in self.clients().iter() {
            let c = c.queue.counters();
            t.queued += c.queued;
            t.dropped += c.dropped;
            t.sent += c.sent;
            t.sent_bytes += c.sent_bytes;
        }
        t
    }

    /// Closes every client's queue (the server is stopping).
    pub fn close_all(&self) {
        for client in self.clients().iter() {
            client.queue.close();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::queue::{Outgoing, Pop};
    use std::time::Duration;

    fn hub(max_clients: usize) -> Hub {
        let views = crate::live_channels().unwrap();
        Hub::new(views, QueueLimits { messages: 4, bytes: 1 << 20 }, max_clients, BTreeMap::new()).unwrap()
    }

    fn addr() -> SocketAddr {
        "127.0.0.1:1".parse().unwrap()
    }

    fn texts(client: &Client) -> Vec<String> {
        let mut out = Vec::new();
        while let Pop::Item(Outgoing::Control(Control::Text(t))) = client.queue.pop(Duration::ZERO) {
            out.push(t);
        }
        out
    }

    #[test]
    fn a_client_gets_server_info_then_every_channel() {
        let hub = hub(2);
        let client = hub.connect(addr()).unwrap();
        let first = texts(&client);
        assert_eq!(first.len(), 2);
        let info: serde_json::Value = serde_json::from_str(&first[0]).unwrap();
        assert_eq!((info["op"].as_str(), info["name"].as_str()), (Some("serverInfo"), Some("mimic-live")));
        let adv: serde_json::Value = serde_json::from_str(&first[1]).unwrap();
        assert_eq!(adv["op"], "advertise");
        let channels = adv["channels"].as_array().unwrap();
        assert_eq!(channels.len(), hub.channels().len());
        let image = channels.iter().find(|c| c["topic"] == "/camera/image").unwrap();
        assert_eq!(
            (image["encoding"].as_str(), image["schemaName"].as_str()),
            (Some("protobuf"), Some("foxglove.CompressedImage"))
        );
        assert_eq!(image["schemaEncoding"], "protobuf");
        let goals = channels.iter().find(|c| c["topic"] == "/goals").unwrap();
        assert_eq!((goals["encoding"].as_str(), goals["schemaEncoding"].as_str()), (Some("json"), Some("jsonschema")));
        // The JSON schema travels as text.
        let schema: serde_json::Value = serde_json::from_str(goals["schema"].as_str().unwrap()).unwrap();
        assert_eq!(schema["title"], "mimic.MotorGoals");
    }

    #[test]
    fn messages_go_to_subscriptions_only_and_a_slow_client_never_holds_up_another() {
        let hub = hub(4);
        let (fast, slow, idle) =
            (hub.connect(addr()).unwrap(), hub.connect(addr()).unwrap(), hub.connect(addr()).unwrap());
        for c in [&fast, &slow, &idle] {
            texts(c);
        }
        let goals = hub.channel_id("/goals").unwrap();
        assert!(!hub.wants("/goals"));
        hub.subscribe(&fast, 7, goals).unwrap();
        hub.subscribe(&slow, 1, goals).unwrap();
        assert!(hub.subscribe(&slow, 1, goals).is_err(), "subscription ids are unique per client");
        assert!(hub.subscribe(&slow, 2, 999).is_err(), "unknown channel");
        assert!(hub.wants("/goals") && !hub.wants("/angles"));
        let mut got = Vec::new();
        for i in 0..10u8 {
            assert_eq!(hub.publish("/goals", i as u64, vec![i].into()), 2);
            // The fast client keeps up; the slow one reads nothing.
            while let Pop::Item(Outgoing::Data(d)) = fast.queue.pop(Duration::ZERO) {
                assert_eq!(d.subscription_id, 7);
                got.push(d.payload[0]);
            }
        }
        assert_eq!(got, (0..10).collect::<Vec<u8>>());
        assert_eq!(fast.queue.counters().dropped, 0);
        assert_eq!(slow.queue.counters().dropped, 6, "queue of 4: the 6 oldest went");
        assert_eq!(idle.queue.counters().queued, 0);
        let stats = hub.client_stats();
        assert_eq!(stats.iter().map(|s| s.counters.dropped).sum::<u64>(), 6);
        hub.disconnect(slow.id);
        assert!(slow.queue.is_closed());
        assert_eq!(hub.totals().dropped, 6, "a gone client's drops stay counted");
        hub.unsubscribe(&fast, 7);
        assert!(!hub.wants("/goals"));
    }

    #[test]
    fn a_full_hub_refuses_with_a_reason() {
        let hub = hub(1);
        let _one = hub.connect(addr()).unwrap();
        let refusal = hub.connect(addr()).err().unwrap();
        assert_eq!(refusal, Refusal::Full { max_clients: 1 });
        assert!(refusal.to_string().contains("max_clients"), "{refusal}");
    }
}
