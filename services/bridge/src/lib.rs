//! The pipeline across hosts: `mimic-bridge` exports chosen local topics to Eclipse Zenoh key
//! expressions and imports chosen keys into local topics, so that perception can run on one
//! machine and NICO's servo bus hang off another.
//!
//! The library is the bridge's logic, without IPC or network (it builds without iceoryx2 and
//! Zenoh); the `mimic-bridge` binary (the `service` feature) opens the transport and the Zenoh
//! session and implements the two loops' ports with them.
//!
//! - [`header`]: the wire format (a 64-byte header with sample type, layout version and sender,
//!   then the fixed-layout sample's bytes) and the mapping of a sender's stamps onto this
//!   host's clock;
//! - [`config`]: `config/bridge.toml`, validated before any socket (endpoints, the
//!   authentication rule for imported goals);
//! - [`session`]: the Zenoh settings the file stands for (explicit endpoints only, no
//!   scouting);
//! - [`gate`]: one sender per imported key, in order;
//! - [`wire`]: samples as bytes, frames as JPEG;
//! - [`export`], [`import`]: the two loops behind their ports.
//!
//! Imported goals are published on the local goals topic like the reconstruct stage's, so the
//! motors stage applies the same limits, velocity limits and watchdog to them; each imported
//! sample also yields a [`mimic_common::BridgeReceipt`] with both hosts' stamps for the
//! recording and the profile.

use std::collections::BTreeMap;

pub mod config;
pub mod export;
pub mod gate;
pub mod header;
pub mod import;
pub mod session;
pub mod wire;

pub use config::BridgeConfig;
pub use export::{ExportPort, ExportStage};
pub use import::{ImportPort, ImportStage};

/// Counts of one run, by topic name.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct BridgeSummary {
    pub exported: BTreeMap<String, u64>,
    pub imported: BTreeMap<String, u64>,
    /// Messages refused (malformed, another layout version, another sender owning the key, stale).
    pub refused: BTreeMap<String, u64>,
    /// Samples of the current sender that never arrived (sequence gaps).
    pub lost: BTreeMap<String, u64>,
    /// Messages dropped because the import thread fell behind its queue.
    pub import_queue_full: u64,
    /// Exported samples not sent because they were older than `max_age_ms`.
    pub too_old: BTreeMap<String, u64>,
}

impl BridgeSummary {
    /// Adds another part's counts (the export and import threads' summaries).
    pub fn merge(&mut self, part: BridgeSummary) {
        for (dst, src) in [
            (&mut self.exported, part.exported),
            (&mut self.imported, part.imported),
            (&mut self.refused, part.refused),
            (&mut self.lost, part.lost),
            (&mut self.too_old, part.too_old),
        ] {
            for (k, v) in src {
                *dst.entry(k).or_default() += v;
            }
        }
        self.import_queue_full += part.import_queue_full;
    }
}
