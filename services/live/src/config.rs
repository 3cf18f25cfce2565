//! `config/live.toml`: where the viewer listens, how big and how often images are, the clients'
//! queues and the status period. Every field is documented in the file.

use std::net::{SocketAddr, ToSocketAddrs};
use std::path::{Path, PathBuf};

use mimic_common::config::{config_dir, finite, load_toml, ConfigError, FieldError, Validate};
use serde::{Deserialize, Serialize};

use crate::LiveError;

/// The address `mimic launch --live` serves on.
pub const DEFAULT_ADDR: &str = "127.0.0.1:8765";

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LiveConfig {
    pub addr: String,
    pub max_clients: usize,
    pub wait_for_clients: usize,
    pub image: ImageConfig,
    pub robot: RobotConfig,
    pub client: ClientConfig,
    pub status: StatusConfig,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ImageConfig {
    pub max_width: u32,
    pub max_height: u32,
    pub max_rate_fps: f64,
    pub jpeg_quality: u8,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotConfig {
    pub max_rate_hz: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ClientConfig {
    pub queue_messages: usize,
    pub queue_bytes: usize,
    pub socket_send_buffer_bytes: usize,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StatusConfig {
    pub period_ms: u64,
    pub window_ms: u64,
    pub idle_warning_ms: u64,
}

impl Default for LiveConfig {
    /// The shipped `config/live.toml`'s values.
    fn default() -> Self {
        Self {
            addr: DEFAULT_ADDR.into(),
            max_clients: 8,
            wait_for_clients: 0,
            image: ImageConfig { max_width: 640, max_height: 360, max_rate_fps: 15.0, jpeg_quality: 70 },
            robot: RobotConfig { max_rate_hz: 30.0 },
            client: ClientConfig { queue_messages: 512, queue_bytes: 4 << 20, socket_send_buffer_bytes: 256 << 10 },
            status: StatusConfig { period_ms: 1000, window_ms: 5000, idle_warning_ms: 3000 },
        }
    }
}

impl Validate for LiveConfig {
    fn validate(&self) -> Result<(), FieldError> {
        parse_addr(&self.addr).map_err(|e| FieldError::new("addr", e.to_string()))?;
        if !(1..=64).contains(&self.max_clients) {
            return Err(FieldError::new("max_clients", format!("must be 1..=64, got {}", self.max_clients)));
        }
        if self.wait_for_clients > self.max_clients {
            return Err(FieldError::new("wait_for_clients", "must not exceed max_clients"));
        }
        let i = &self.image;
        if i.max_width < 16 || i.max_height < 16 {
            return Err(FieldError::new("image.max_width", "max_width and max_height must be at least 16 pixels"));
        }
        finite("image.max_rate_fps", i.max_rate_fps)?;
        if i.max_rate_fps <= 0.0 {
            return Err(FieldError::new("image.max_rate_fps", format!("must be > 0, got {}", i.max_rate_fps)));
        }
        if !(1..=100).contains(&i.jpeg_quality) {
            return Err(FieldError::new("image.jpeg_quality", format!("must be 1..=100, got {}", i.jpeg_quality)));
        }
        finite("robot.max_rate_hz", self.robot.max_rate_hz)?;
        if self.robot.max_rate_hz < 0.0 {
            return Err(FieldError::new("robot.max_rate_hz", "must be >= 0 (0 = every state)"));
        }
        if self.client.queue_messages < 8 {
            return Err(FieldError::new("client.queue_messages", "must be at least 8"));
        }
        if self.client.queue_bytes < 64 << 10 {
            return Err(FieldError::new("client.queue_bytes", "must be at least 65536 (one image must fit)"));
        }
        let b = self.client.socket_send_buffer_bytes;
        if b != 0 && b < 4096 {
            return Err(FieldError::new(
                "client.socket_send_buffer_bytes",
                "must be 0 (the kernel's) or at least 4096",
            ));
        }
        let s = &self.status;
        if s.period_ms == 0 || s.window_ms < s.period_ms {
            return Err(FieldError::new("status.window_ms", "period_ms must be > 0 and window_ms >= period_ms"));
        }
        if s.idle_warning_ms == 0 {
            return Err(FieldError::new("status.idle_warning_ms", "must be > 0"));
        }
        Ok(())
    }
}

impl LiveConfig {
    /// `config/live.toml` beside the pipeline config's folder.
    pub fn default_path() -> PathBuf {
        config_dir().join("live.toml")
    }

    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        load_toml(path)
    }
}

/// A `HOST:PORT` to listen on: an IP address (`127.0.0.1:8765`, `[::1]:8765`, `0.0.0.0:8765`) or
/// a host name that resolves to one (`localhost:8765`).
pub fn parse_addr(text: &str) -> Result<SocketAddr, LiveError> {
    let bad = |reason: &str| LiveError::Address { addr: text.to_string(), reason: reason.to_string() };
    if let Ok(addr) = text.parse::<SocketAddr>() {
        return Ok(addr);
    }
    let Some((host, port)) = text.rsplit_once(':') else {
        return Err(bad("expected HOST:PORT, e.g. 127.0.0.1:8765"));
    };
    if host.is_empty() || port.parse::<u16>().is_err() {
        return Err(bad("expected HOST:PORT with a port 0-65535, e.g. 127.0.0.1:8765"));
    }
    let mut addrs = text.to_socket_addrs().map_err(|e| bad(&format!("cannot resolve {host:?}: {e}")))?;
    addrs.next().ok_or_else(|| bad(&format!("{host:?} resolves to no address")))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_shipped_file_is_the_default_and_valid() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/live.toml");
        assert_eq!(LiveConfig::load(&path).unwrap(), LiveConfig::default());
    }

    #[test]
    fn errors_name_the_file_and_the_field() {
        let text = toml::to_string(&LiveConfig::default()).unwrap().replace("jpeg_quality = 70", "jpeg_quality = 0");
        let e = mimic_common::config::parse_toml::<LiveConfig>(&text, Path::new("live.toml")).unwrap_err();
        assert!(e.to_string().contains("live.toml") && e.to_string().contains("image.jpeg_quality"), "{e}");
        let text = toml::to_string(&LiveConfig::default()).unwrap().replace("127.0.0.1:8765", "nowhere");
        let e = mimic_common::config::parse_toml::<LiveConfig>(&text, Path::new("live.toml")).unwrap_err();
        assert!(e.to_string().contains("`addr`") && e.to_string().contains("HOST:PORT"), "{e}");
    }

    #[test]
    fn addresses_parse_or_say_why_not() {
        assert_eq!(parse_addr("127.0.0.1:8765").unwrap(), "127.0.0.1:8765".parse().unwrap());
        assert_eq!(parse_addr("[::1]:9000").unwrap(), "[::1]:9000".parse().unwrap());
        assert!(parse_addr("localhost:8765").unwrap().ip().is_loopback());
        for bad in ["8765", "127.0.0.1", "127.0.0.1:99999", ":8765", "127.0.0.1:port"] {
            let e = parse_addr(bad).unwrap_err().to_string();
            assert!(e.contains(bad) && e.contains("HOST:PORT"), "{bad}: {e}");
        }
    }
}
