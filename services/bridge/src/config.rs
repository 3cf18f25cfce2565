//! `config/bridge.toml` (and the examples beside it): what the bridge exports and imports, how
//! it reaches its peer through Zenoh, and who may send to it.
//!
//! Validation happens before any socket exists: endpoints must be `tcp/` or `tls/` with an
//! address and port; a bridge that imports motor goals over an endpoint that is not loopback must
//! authenticate the peer at that endpoint (Zenoh's user/password dictionary or mutual TLS when
//! it listens, TLS with a certificate authority when it connects) unless the file says
//! `allow_unauthenticated = true`.

use std::net::IpAddr;
use std::path::{Path, PathBuf};

use mimic_common::config::{resolve_in_repo, FieldError, Validate};
use serde::{Deserialize, Serialize};

use crate::header::SampleType;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BridgeConfig {
    /// Local topics sent to the peer, by their `[topics]` key in pipeline.toml.
    pub export: Vec<String>,
    /// Topics taken from the peer and published locally.
    pub import: Vec<String>,
    /// An exported sample older than this (since its stage published it) is not sent: after a
    /// stall the peer gets the present, never a backlog of old goals. 0 = no limit.
    pub max_age_ms: u64,
    pub zenoh: ZenohConfig,
    pub frames: FramesConfig,
}

/// Zenoh's session roles the bridge supports.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ZenohMode {
    /// Talks directly to the peers it connects to or that connect to it.
    Peer,
    /// Connects to one Zenoh router or peer (`connect`), never listens.
    Client,
}

impl ZenohMode {
    pub fn as_str(self) -> &'static str {
        match self {
            ZenohMode::Peer => "peer",
            ZenohMode::Client => "client",
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ZenohConfig {
    pub mode: ZenohMode,
    /// Endpoints this bridge accepts sessions on, e.g. `tcp/127.0.0.1:7447`.
    pub listen: Vec<String>,
    /// Endpoints of the peer this bridge opens a session to (retried until it answers).
    pub connect: Vec<String>,
    /// Every key is `<key_prefix>/<topic>`; both hosts' bridges must use the same prefix.
    pub key_prefix: String,
    /// Before reporting ready, wait up to this long until every exported key has a subscriber
    /// (the peer's bridge importing it), so that a finite source's first samples are not lost
    /// while the peer is still connecting. 0 = report ready at once.
    pub wait_for_peer_ms: u64,
    /// Accept goals over a non-loopback endpoint without authenticating the peer.
    pub allow_unauthenticated: bool,
    pub auth: AuthConfig,
    pub tls: TlsConfig,
}

/// Zenoh's user/password authentication (`transport/auth/usrpwd`).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AuthConfig {
    /// The user this bridge presents when it opens a session ("" = none).
    pub user: String,
    /// File holding that user's password (one line).
    pub password_file: String,
    /// File of `user:password` lines: the peers allowed to open a session to this bridge.
    pub dictionary_file: String,
}

/// Zenoh's TLS (`transport/link/tls`), used by `tls/` endpoints.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TlsConfig {
    /// Certificate authority that signed the peer's certificate.
    pub root_ca_certificate: String,
    /// This bridge's certificate and key on its `tls/` listen endpoints.
    pub listen_certificate: String,
    pub listen_private_key: String,
    /// This bridge's certificate and key when it connects (mutual TLS).
    pub connect_certificate: String,
    pub connect_private_key: String,
    /// A `tls/` listener requires the connecting peer's certificate, signed by the root CA.
    pub enable_mtls: bool,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FramesConfig {
    /// JPEG quality 1..=100 of exported frames whose source had no JPEG of its own.
    pub jpeg_quality: u8,
    /// Most exported frames per second (the newest is sent); 0 = every frame.
    pub max_fps: f64,
}

/// A `proto/address:port` endpoint, checked.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Endpoint {
    pub protocol: Protocol,
    pub host: String,
    pub port: u16,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Protocol {
    Tcp,
    Tls,
}

impl Endpoint {
    /// Parses `tcp/HOST:PORT` or `tls/HOST:PORT` (HOST: an IPv4 address, `[IPv6]` or a name).
    pub fn parse(text: &str) -> Result<Self, String> {
        let (proto, address) = text
            .split_once('/')
            .ok_or_else(|| format!("{text:?}: expected PROTOCOL/ADDRESS:PORT, e.g. tcp/127.0.0.1:7447"))?;
        let protocol = match proto {
            "tcp" => Protocol::Tcp,
            "tls" => Protocol::Tls,
            other => return Err(format!("{text:?}: protocol {other:?} is not supported (tcp or tls)")),
        };
        if address.contains(['?', '#', '/']) {
            return Err(format!("{text:?}: Zenoh endpoint options (after ? or #) are not supported here"));
        }
        let (host, port) = match address.strip_prefix('[') {
            Some(rest) => {
                let (host, port) = rest.split_once("]:").ok_or_else(|| format!("{text:?}: expected [IPv6]:PORT"))?;
                host.parse::<std::net::Ipv6Addr>().map_err(|_| format!("{text:?}: {host:?} is not an IPv6 address"))?;
                (host, port)
            }
            None => address.rsplit_once(':').ok_or_else(|| format!("{text:?}: expected ADDRESS:PORT"))?,
        };
        if host.is_empty() {
            return Err(format!("{text:?}: the address is empty"));
        }
        let port = port.parse::<u16>().map_err(|_| format!("{text:?}: {port:?} is not a port number"))?;
        Ok(Self { protocol, host: host.to_string(), port })
    }

    /// Whether only this host can reach the endpoint: 127.0.0.0/8, ::1 or `localhost`. An
    /// unspecified address (0.0.0.0, ::) listens on every interface, a name may resolve
    /// anywhere: neither counts.
    pub fn is_loopback(&self) -> bool {
        match self.host.parse::<IpAddr>() {
            Ok(ip) => ip.is_loopback(),
            Err(_) => self.host.eq_ignore_ascii_case("localhost"),
        }
    }
}

fn set(s: &str) -> bool {
    !s.trim().is_empty()
}

fn check_file(field: &str, path: &str) -> Result<(), FieldError> {
    if set(path) && !resolve_in_repo(Path::new(path)).is_file() {
        return Err(FieldError::new(field, format!("{path:?}: no such file")));
    }
    Ok(())
}

/// Checks a key prefix: one or more `/`-separated chunks of letters, digits, `_`, `-` or `.`
/// (no Zenoh wildcards or special characters, so a prefix names exactly one set of keys).
pub fn check_key_prefix(field: &str, prefix: &str) -> Result<(), FieldError> {
    let ok_chunk = |c: &str| !c.is_empty() && c.chars().all(|ch| ch.is_ascii_alphanumeric() || "_-.".contains(ch));
    if prefix.is_empty() || prefix.len() > 200 || !prefix.split('/').all(ok_chunk) {
        return Err(FieldError::new(
            field,
            format!("{prefix:?}: expected chunks of letters, digits, '_', '-', '.' separated by single '/'"),
        ));
    }
    Ok(())
}

impl BridgeConfig {
    /// The exported topics, checked names.
    pub fn exports(&self) -> Vec<SampleType> {
        self.export.iter().filter_map(|n| SampleType::from_name(n)).collect()
    }

    pub fn imports(&self) -> Vec<SampleType> {
        self.import.iter().filter_map(|n| SampleType::from_name(n)).collect()
    }

    /// The Zenoh key of a topic.
    pub fn key(&self, sample_type: SampleType) -> String {
        format!("{}/{}", self.zenoh.key_prefix, sample_type.name())
    }

    /// The liveliness key every bridge of this prefix declares (layout version and sender id in
    /// it, so that a peer of another version is named as soon as it connects).
    pub fn liveliness_key(&self, layout_version: u16, sender_id: u64) -> String {
        format!("{}/bridges/layout{layout_version}/{sender_id:016x}", self.zenoh.key_prefix)
    }

    pub fn liveliness_pattern(&self) -> String {
        format!("{}/bridges/*/*", self.zenoh.key_prefix)
    }

    pub fn listen_endpoints(&self) -> Vec<Endpoint> {
        self.zenoh.listen.iter().filter_map(|e| Endpoint::parse(e).ok()).collect()
    }

    pub fn connect_endpoints(&self) -> Vec<Endpoint> {
        self.zenoh.connect.iter().filter_map(|e| Endpoint::parse(e).ok()).collect()
    }

    /// Resolves a path from this file the way the other config files do (the repository root
    /// unless absolute).
    pub fn path(p: &str) -> PathBuf {
        resolve_in_repo(Path::new(p))
    }

    /// The authentication rule: with goals imported, the peer behind every non-loopback
    /// endpoint must be authenticated.
    fn check_goal_authentication(&self) -> Result<(), FieldError> {
        if !self.imports().contains(&SampleType::Goals) || self.zenoh.allow_unauthenticated {
            return Ok(());
        }
        let z = &self.zenoh;
        let dictionary = set(&z.auth.dictionary_file);
        let mtls = z.tls.enable_mtls && set(&z.tls.root_ca_certificate);
        for (text, e) in z.listen.iter().zip(self.listen_endpoints()) {
            if e.is_loopback() {
                continue;
            }
            let authenticated = dictionary || (e.protocol == Protocol::Tls && mtls);
            if !authenticated {
                return Err(FieldError::new(
                    "zenoh.listen",
                    format!(
                        "{text:?} is not a loopback address and this bridge imports goals, but nothing authenticates \
                         the peers that connect there: set zenoh.auth.dictionary_file (the users allowed to connect), \
                         or use a tls/ endpoint with zenoh.tls.enable_mtls = true and zenoh.tls.root_ca_certificate; \
                         or write allow_unauthenticated = true in [zenoh] to move the robot for anyone who can reach \
                         this port"
                    ),
                ));
            }
        }
        for (text, e) in z.connect.iter().zip(self.connect_endpoints()) {
            if e.is_loopback() {
                continue;
            }
            let authenticated = e.protocol == Protocol::Tls && set(&z.tls.root_ca_certificate);
            if !authenticated {
                return Err(FieldError::new(
                    "zenoh.connect",
                    format!(
                        "{text:?} is not a loopback address and this bridge imports goals, but nothing authenticates \
                         the peer it reaches there (Zenoh's user/password only authenticates this side): use a tls/ \
                         endpoint with zenoh.tls.root_ca_certificate, or let the peer connect to a listen endpoint \
                         here with zenoh.auth.dictionary_file; or write allow_unauthenticated = true in [zenoh]"
                    ),
                ));
            }
        }
        Ok(())
    }
}

impl Validate for BridgeConfig {
    fn validate(&self) -> Result<(), FieldError> {
        let mut seen = Vec::new();
        for (field, list) in [("export", &self.export), ("import", &self.import)] {
            for name in list {
                let Some(t) = SampleType::from_name(name) else {
                    return Err(FieldError::new(
                        field,
                        format!(
                            "unknown topic {name:?}; expected some of {}",
                            SampleType::ALL.map(|t| t.name()).join(", ")
                        ),
                    ));
                };
                if seen.contains(&t) {
                    return Err(FieldError::new(
                        field,
                        format!("{name:?} is listed twice (a topic is either exported or imported, once)"),
                    ));
                }
                seen.push(t);
            }
        }
        if self.max_age_ms > 60_000 {
            return Err(FieldError::new("max_age_ms", "at most 60000 ms (0 = no limit)"));
        }
        if self.export.is_empty() && self.import.is_empty() {
            return Err(FieldError::new("export", "nothing to export or import"));
        }
        let z = &self.zenoh;
        for (field, list) in [("zenoh.listen", &z.listen), ("zenoh.connect", &z.connect)] {
            for text in list {
                let e = Endpoint::parse(text).map_err(|reason| FieldError::new(field, reason))?;
                if field == "zenoh.connect" && e.port == 0 {
                    return Err(FieldError::new(field, format!("{text:?}: a connect endpoint needs a port")));
                }
                if e.protocol == Protocol::Tls {
                    let (cert_field, cert, key_field, key) = if field == "zenoh.listen" {
                        (
                            "zenoh.tls.listen_certificate",
                            &z.tls.listen_certificate,
                            "zenoh.tls.listen_private_key",
                            &z.tls.listen_private_key,
                        )
                    } else {
                        ("zenoh.tls.root_ca_certificate", &z.tls.root_ca_certificate, "", &String::new())
                    };
                    if !set(cert) {
                        return Err(FieldError::new(cert_field, format!("the endpoint {text:?} needs it")));
                    }
                    if !key_field.is_empty() && !set(key) {
                        return Err(FieldError::new(key_field, format!("the endpoint {text:?} needs it")));
                    }
                }
            }
        }
        if z.listen.is_empty() && z.connect.is_empty() {
            return Err(FieldError::new("zenoh.listen", "no endpoint: give zenoh.listen or zenoh.connect"));
        }
        if z.mode == ZenohMode::Client {
            if !z.listen.is_empty() {
                return Err(FieldError::new("zenoh.listen", "a Zenoh client does not listen (mode = \"peer\" does)"));
            }
            if z.connect.is_empty() {
                return Err(FieldError::new("zenoh.connect", "a Zenoh client needs an endpoint to connect to"));
            }
        }
        check_key_prefix("zenoh.key_prefix", &z.key_prefix)?;
        if z.wait_for_peer_ms > 600_000 {
            return Err(FieldError::new("zenoh.wait_for_peer_ms", "at most 600000 ms"));
        }
        if set(&z.auth.user) != set(&z.auth.password_file) {
            return Err(FieldError::new("zenoh.auth.password_file", "zenoh.auth.user and password_file go together"));
        }
        for (field, path) in [
            ("zenoh.auth.password_file", &z.auth.password_file),
            ("zenoh.auth.dictionary_file", &z.auth.dictionary_file),
            ("zenoh.tls.root_ca_certificate", &z.tls.root_ca_certificate),
            ("zenoh.tls.listen_certificate", &z.tls.listen_certificate),
            ("zenoh.tls.listen_private_key", &z.tls.listen_private_key),
            ("zenoh.tls.connect_certificate", &z.tls.connect_certificate),
            ("zenoh.tls.connect_private_key", &z.tls.connect_private_key),
        ] {
            check_file(field, path)?;
        }
        if set(&z.tls.connect_certificate) != set(&z.tls.connect_private_key) {
            return Err(FieldError::new(
                "zenoh.tls.connect_private_key",
                "zenoh.tls.connect_certificate and connect_private_key go together",
            ));
        }
        if z.tls.enable_mtls && !set(&z.tls.root_ca_certificate) {
            return Err(FieldError::new(
                "zenoh.tls.root_ca_certificate",
                "enable_mtls needs the CA that signs the peers",
            ));
        }
        self.check_goal_authentication()?;
        if !(1..=100).contains(&self.frames.jpeg_quality) {
            return Err(FieldError::new("frames.jpeg_quality", "must be within 1..=100"));
        }
        mimic_common::config::finite("frames.max_fps", self.frames.max_fps)?;
        if !(0.0..=1000.0).contains(&self.frames.max_fps) {
            return Err(FieldError::new("frames.max_fps", "must be within 0..=1000 (0 = every frame)"));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mimic_common::config::parse_toml;

    fn repo_file(name: &str) -> String {
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config").join(name)).unwrap()
    }

    fn parse(text: &str) -> Result<BridgeConfig, String> {
        parse_toml::<BridgeConfig>(text, Path::new("bridge.toml")).map_err(|e| e.to_string())
    }

    #[test]
    fn shipped_configs_are_valid_and_stay_on_loopback() {
        for name in ["bridge.toml", "bridge-perception.toml", "bridge-robot.toml"] {
            let cfg = parse(&repo_file(name)).unwrap_or_else(|e| panic!("{name}: {e}"));
            let endpoints: Vec<Endpoint> = cfg.listen_endpoints().into_iter().chain(cfg.connect_endpoints()).collect();
            assert!(!endpoints.is_empty(), "{name}");
            assert!(endpoints.iter().all(Endpoint::is_loopback), "{name}: {endpoints:?}");
            assert!(!cfg.zenoh.allow_unauthenticated, "{name}");
        }
        let perception = parse(&repo_file("bridge-perception.toml")).unwrap();
        assert_eq!(perception.exports(), vec![SampleType::Angles, SampleType::Goals]);
        assert_eq!(perception.imports(), vec![SampleType::RobotState]);
        let robot = parse(&repo_file("bridge-robot.toml")).unwrap();
        assert_eq!(robot.imports(), vec![SampleType::Goals]);
        assert_eq!(robot.exports(), vec![SampleType::RobotState]);
        // The two examples meet: the robot listens where perception connects, one prefix.
        assert_eq!(robot.zenoh.listen, perception.zenoh.connect);
        assert_eq!(robot.key(SampleType::Goals), perception.key(SampleType::Goals));
    }

    #[test]
    fn endpoints_parse_and_tell_loopback() {
        let e = Endpoint::parse("tcp/127.0.0.1:7447").unwrap();
        assert_eq!((e.protocol, e.host.as_str(), e.port, e.is_loopback()), (Protocol::Tcp, "127.0.0.1", 7447, true));
        assert!(Endpoint::parse("tcp/127.3.2.1:1").unwrap().is_loopback());
        assert!(Endpoint::parse("tcp/[::1]:7447").unwrap().is_loopback());
        assert!(Endpoint::parse("tls/localhost:7447").unwrap().is_loopback());
        for far in ["tcp/0.0.0.0:7447", "tcp/[::]:7447", "tcp/192.0.2.10:7447", "tcp/robot.lab:7447"] {
            assert!(!Endpoint::parse(far).unwrap().is_loopback(), "{far}");
        }
        for bad in ["127.0.0.1:7447", "udp/127.0.0.1:7447", "tcp/127.0.0.1", "tcp/:7447", "tcp/[zz]:1", "tcp/1.2.3.4:x"]
        {
            assert!(Endpoint::parse(bad).is_err(), "{bad}");
        }
        assert!(Endpoint::parse("tcp/127.0.0.1:7447#iface=lo").unwrap_err().contains("options"));
    }

    /// The robot example with its listen endpoint moved off loopback (the config is only parsed:
    /// no socket is opened for it).
    fn robot_listening_on(endpoint: &str) -> String {
        repo_file("bridge-robot.toml")
            .replace("listen = [\"tcp/127.0.0.1:7447\"]", &format!("listen = [\"{endpoint}\"]"))
    }

    #[test]
    fn importing_goals_off_loopback_needs_authentication_or_an_explicit_opt_out() {
        let text = robot_listening_on("tcp/0.0.0.0:7447");
        assert_ne!(text, repo_file("bridge-robot.toml"));
        let err = parse(&text).unwrap_err();
        assert!(err.contains("zenoh.listen") && err.contains("allow_unauthenticated"), "{err}");
        assert!(err.contains("tcp/0.0.0.0:7447"), "{err}");
        // The explicit opt-out.
        let opted = text.replace("allow_unauthenticated = false", "allow_unauthenticated = true");
        assert!(parse(&opted).unwrap().zenoh.allow_unauthenticated);
        // Zenoh's user/password dictionary authenticates who connects.
        let dir = tempfile::tempdir().unwrap();
        let dict = dir.path().join("users.txt");
        std::fs::write(&dict, "perception:secret\n").unwrap();
        let with_dict =
            text.replace("dictionary_file = \"\"", &format!("dictionary_file = {:?}", dict.to_str().unwrap()));
        assert!(parse(&with_dict).is_ok());
        // A missing dictionary file is named.
        let missing = text.replace("dictionary_file = \"\"", "dictionary_file = \"/nonexistent/users.txt\"");
        assert!(parse(&missing).unwrap_err().contains("zenoh.auth.dictionary_file"));
        // Exporting (not importing) goals off loopback is not this rule's business.
        let perception = repo_file("bridge-perception.toml")
            .replace("connect = [\"tcp/127.0.0.1:7447\"]", "connect = [\"tcp/192.0.2.10:7447\"]");
        assert!(parse(&perception).is_ok());
        // A robot that connects out must verify the peer's certificate: plain tcp is refused.
        let robot_connecting = repo_file("bridge-robot.toml")
            .replace("listen = [\"tcp/127.0.0.1:7447\"]", "listen = []")
            .replace("connect = []", "connect = [\"tcp/192.0.2.10:7447\"]");
        let err = parse(&robot_connecting).unwrap_err();
        assert!(err.contains("zenoh.connect") && err.contains("root_ca_certificate"), "{err}");
    }

    #[test]
    fn errors_name_the_field() {
        let robot = repo_file("bridge-robot.toml");
        let cases = [
            (robot.replace("import = [\"goals\"]", "import = [\"legs\"]"), "import"),
            (robot.replace("import = [\"goals\"]", "import = [\"robot_state\"]"), "import"),
            (robot.replace("listen = [\"tcp/127.0.0.1:7447\"]", "listen = [\"udp/127.0.0.1:7447\"]"), "zenoh.listen"),
            (
                robot.replace("listen = [\"tcp/127.0.0.1:7447\"]", "listen = [\"tls/127.0.0.1:7447\"]"),
                "zenoh.tls.listen_certificate",
            ),
            (robot.replace("key_prefix = \"mimic\"", "key_prefix = \"mimic/**\""), "zenoh.key_prefix"),
            (robot.replace("jpeg_quality = 80", "jpeg_quality = 0"), "frames.jpeg_quality"),
            (robot.replace("max_age_ms = 500", "max_age_ms = 60001"), "max_age_ms"),
            (robot.replace("user = \"\"", "user = \"robot\""), "zenoh.auth.password_file"),
            (robot.replace("mode = \"peer\"", "mode = \"client\""), "zenoh.listen"),
            (robot.replace("enable_mtls = false", "enable_mtls = true"), "zenoh.tls.root_ca_certificate"),
        ];
        for (text, field) in cases {
            assert_ne!(text, robot, "the replacement for {field} matched nothing");
            let err = parse(&text).unwrap_err();
            assert!(err.contains(&format!("`{field}`")), "{field}: {err}");
        }
        let err = parse(&format!("{robot}\nsurprise = 1\n")).unwrap_err();
        assert!(err.contains("surprise"), "{err}");
    }

    #[test]
    fn keys_hang_off_the_prefix() {
        let cfg = parse(&repo_file("bridge-robot.toml")).unwrap();
        assert_eq!(cfg.key(SampleType::Goals), "mimic/goals");
        assert_eq!(cfg.liveliness_key(1, 0xab), "mimic/bridges/layout1/00000000000000ab");
        assert!(check_key_prefix("p", "lab/nico-2").is_ok());
        for bad in ["", "/a", "a/", "a//b", "a/*", "a/$b", "a b"] {
            assert!(check_key_prefix("p", bad).is_err(), "{bad}");
        }
    }
}
