//! [`TransportError`]: what failed, on which topic, with iceoryx2's own error of that operation
//! as the source.

use iceoryx2::node::{NodeCreationFailure, NodeListFailure};
use iceoryx2::port::listener::{ListenerCreateError, ListenerWaitError};
use iceoryx2::port::notifier::{NotifierCreateError, NotifierNotifyError};
use iceoryx2::port::publisher::PublisherCreateError;
use iceoryx2::port::subscriber::SubscriberCreateError;
use iceoryx2::port::update_connections::ConnectionFailure;
use iceoryx2::port::{LoanError, ReceiveError, SendError};
use iceoryx2::prelude::SemanticStringError;
use iceoryx2::service::builder::event::EventOpenOrCreateError;
use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenOrCreateError;
use iceoryx2::service::service_name::ServiceNameError;
use iceoryx2::waitset::{WaitSetAttachmentError, WaitSetCreateError, WaitSetRunError};

#[derive(Debug, thiserror::Error)]
pub enum TransportError {
    /// A domain or node name iceoryx2 does not accept.
    #[error("iceoryx2: {what}: {source}")]
    Name { what: String, source: SemanticStringError },
    #[error("iceoryx2: topic name {topic:?}: {source}")]
    TopicName { topic: String, source: ServiceNameError },
    #[error("iceoryx2: creating node {name:?} in domain {domain:?}: {source}")]
    NodeCreate { name: String, domain: String, source: NodeCreationFailure },
    #[error("iceoryx2: listing nodes: {source}")]
    NodeList { source: NodeListFailure },
    #[error("iceoryx2: event service {topic:?}: {source}")]
    EventService { topic: String, source: EventOpenOrCreateError },
    #[error("iceoryx2: publish-subscribe service {topic:?}: {source}")]
    PubSubService { topic: String, source: PublishSubscribeOpenOrCreateError },
    #[error("iceoryx2: publisher on {topic:?}: {source}")]
    PublisherCreate { topic: String, source: PublisherCreateError },
    #[error("iceoryx2: subscriber on {topic:?}: {source}")]
    SubscriberCreate { topic: String, source: SubscriberCreateError },
    #[error("iceoryx2: notifier on {topic:?}: {source}")]
    NotifierCreate { topic: String, source: NotifierCreateError },
    #[error("iceoryx2: listener on {topic:?}: {source}")]
    ListenerCreate { topic: String, source: ListenerCreateError },
    #[error("iceoryx2: loan on {topic:?}: {source}")]
    Loan { topic: String, source: LoanError },
    #[error("iceoryx2: send on {topic:?}: {source}")]
    Send { topic: String, source: SendError },
    #[error("iceoryx2: notify on {topic:?}: {source}")]
    Notify { topic: String, source: NotifierNotifyError },
    #[error("iceoryx2: receive on {topic:?}: {source}")]
    Receive { topic: String, source: ReceiveError },
    #[error("iceoryx2: waiting on the listener of {topic:?}: {source}")]
    Listen { topic: String, source: ListenerWaitError },
    #[error("iceoryx2: queue of {topic:?}: {source}")]
    Queue { topic: String, source: ConnectionFailure },
    #[error("iceoryx2: creating a wait set: {source}")]
    WaitSetCreate { source: WaitSetCreateError },
    #[error("iceoryx2: attaching a listener to a wait set: {source}")]
    WaitSetAttach { source: WaitSetAttachmentError },
    #[error("iceoryx2: waiting on a wait set: {source}")]
    WaitSetWait { source: WaitSetRunError },
    #[error(
        "frame of {len} bytes does not fit the frame topic (sized for {max} bytes; raise capture.max_frame_bytes)"
    )]
    FrameTooLarge { len: usize, max: usize },
    #[error("{0}")]
    Invalid(String),
}

pub type Result<T, E = TransportError> = std::result::Result<T, E>;
