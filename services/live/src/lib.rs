//! Live view: the pipeline's topics served to Foxglove over WebSocket (`foxglove.websocket.v1`)
//! while it runs, under the same topic names and schemas as a recording (the recorder's
//! [`view_channels`](mimic_recorder::view_channels)), plus `/pipeline/status`.
//!
//! - [`hub::Hub`]: the channel set, the clients and their subscriptions;
//! - [`queue::ClientQueue`]: each client's bounded queue (drop oldest, counted);
//! - [`server::LiveServer`]: the WebSocket server, a writer and a reader thread per client;
//! - [`status::StatusTracker`]: rates, gaps and latency over the last seconds, calibration,
//!   servo faults, the viewer's drops, bytes and CPU;
//! - [`image`]: the camera image scaled and encoded for the link;
//! - [`stage`]: the viewer's loop behind a small port (frames and samples in, ready out) and
//!   what it does with each frame and sample ([`stage::Viewer`]); the `mimic-live` binary
//!   implements the port with the transport (cargo feature `service`).

pub mod config;
pub mod hub;
pub mod image;
pub mod queue;
pub mod server;
pub mod stage;
pub mod status;

pub use config::{parse_addr, LiveConfig, DEFAULT_ADDR};

use mimic_common::config::ImageEncoding;
use mimic_recorder::view_channels::{json_channel, view_channels, ViewChannel, ViewError};

#[derive(Debug, thiserror::Error)]
pub enum LiveError {
    #[error("live address {addr:?}: {reason}")]
    Address { addr: String, reason: String },
    #[error(
        "cannot listen on {addr}: the port is in use (another mimic-live, or a Foxglove bridge?); \
         choose another with --live-addr HOST:PORT (or mimic-live --addr)"
    )]
    AddressInUse { addr: std::net::SocketAddr },
    #[error("cannot listen on {addr}")]
    Bind {
        addr: std::net::SocketAddr,
        #[source]
        source: std::io::Error,
    },
    #[error("the view channels")]
    Channels(#[source] ViewError),
    #[error("advertising channel {topic}")]
    Advertise {
        topic: String,
        #[source]
        source: foxglove::ws_protocol::schema::EncodeError,
    },
}

/// The channels the viewer serves: every view channel of a recording (the image as JPEG), then
/// the status channel.
pub fn live_channels() -> Result<Vec<ViewChannel>, LiveError> {
    let mut channels = view_channels(ImageEncoding::Jpeg).map_err(LiveError::Channels)?;
    channels.push(json_channel(status::STATUS_TOPIC, &status::status_schema()).map_err(LiveError::Channels)?);
    Ok(channels)
}
