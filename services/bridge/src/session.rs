//! The Zenoh configuration a [`BridgeConfig`] stands for, as the (key, JSON5 value) pairs that
//! `mimic-bridge` sets on Zenoh's defaults.
//!
//! Built from the validated file only, before any socket: explicit endpoints (a Zenoh peer
//! otherwise listens on every interface, `tcp/[::]:0`), no multicast scouting and no gossip
//! (the bridge talks to the peers its file names, and sends nothing anywhere else), the file's
//! user/password and TLS settings.

use crate::config::BridgeConfig;

#[derive(Debug, thiserror::Error)]
pub enum SessionConfigError {
    #[error("cannot read zenoh.auth.password_file {path}: {source}")]
    Password {
        path: String,
        #[source]
        source: std::io::Error,
    },
}

fn json_string(s: &str) -> String {
    serde_json::Value::String(s.to_string()).to_string()
}

fn json_list(items: &[String]) -> String {
    serde_json::Value::Array(items.iter().cloned().map(serde_json::Value::String).collect()).to_string()
}

fn path_string(p: &str) -> String {
    BridgeConfig::path(p).display().to_string()
}

/// The (key, JSON5 value) pairs set on Zenoh's default configuration, in order. The password
/// is read from its file here.
pub fn zenoh_settings(cfg: &BridgeConfig) -> Result<Vec<(String, String)>, SessionConfigError> {
    let z = &cfg.zenoh;
    let mut out: Vec<(String, String)> = vec![
        ("mode".into(), json_string(z.mode.as_str())),
        // Always set, even empty: Zenoh's default for a peer is to listen on every interface.
        ("listen/endpoints".into(), json_list(&z.listen)),
        ("connect/endpoints".into(), json_list(&z.connect)),
        // Nothing but the named peers: no multicast scouting (UDP 224.0.0.224), no gossip of
        // other peers' addresses (which would have this bridge connect to hosts the file does
        // not name).
        ("scouting/multicast/enabled".into(), "false".into()),
        ("scouting/gossip/enabled".into(), "false".into()),
        ("metadata".into(), r#"{"name":"mimic-bridge"}"#.into()),
    ];
    let auth = &z.auth;
    if !auth.user.trim().is_empty() {
        let path = path_string(&auth.password_file);
        let password = std::fs::read_to_string(&path)
            .map_err(|source| SessionConfigError::Password { path: path.clone(), source })?;
        out.push(("transport/auth/usrpwd/user".into(), json_string(auth.user.trim())));
        out.push(("transport/auth/usrpwd/password".into(), json_string(password.trim())));
    }
    if !auth.dictionary_file.trim().is_empty() {
        out.push(("transport/auth/usrpwd/dictionary_file".into(), json_string(&path_string(&auth.dictionary_file))));
    }
    let tls = &z.tls;
    for (key, value) in [
        ("root_ca_certificate", &tls.root_ca_certificate),
        ("listen_certificate", &tls.listen_certificate),
        ("listen_private_key", &tls.listen_private_key),
        ("connect_certificate", &tls.connect_certificate),
        ("connect_private_key", &tls.connect_private_key),
    ] {
        if !value.trim().is_empty() {
            out.push((format!("transport/link/tls/{key}"), json_string(&path_string(value))));
        }
    }
    if tls.enable_mtls {
        out.push(("transport/link/tls/enable_mtls".into(), "true".into()));
    }
    Ok(out)
}

/// Whether a setting's value is a secret (never shown in an error).
pub fn is_secret(key: &str) -> bool {
    key.ends_with("password")
}

#[cfg(test)]
mod tests {
    use super::*;
    use mimic_common::config::parse_toml;
    use std::path::Path;

    fn robot() -> BridgeConfig {
        let text =
            std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/bridge-robot.toml"))
                .unwrap();
        parse_toml(&text, Path::new("bridge-robot.toml")).unwrap()
    }

    #[test]
    fn zenoh_gets_explicit_endpoints_and_no_scouting() {
        let settings = zenoh_settings(&robot()).unwrap();
        let get = |k: &str| settings.iter().find(|(key, _)| key == k).map(|(_, v)| v.clone()).unwrap();
        assert_eq!(get("mode"), "\"peer\"");
        assert_eq!(get("scouting/multicast/enabled"), "false");
        assert_eq!(get("scouting/gossip/enabled"), "false");
        assert!(get("listen/endpoints").contains("tcp/127.0.0.1:7447"));
        let connect = get("connect/endpoints");
        assert!(!connect.contains("tcp/"), "{connect}");
        assert!(is_secret("transport/auth/usrpwd/password") && !is_secret("transport/auth/usrpwd/user"));
    }

    #[test]
    fn credentials_and_tls_files_reach_zenoh() {
        let dir = tempfile::tempdir().unwrap();
        let password = dir.path().join("password");
        std::fs::write(&password, "s3cret\n").unwrap();
        let mut cfg = robot();
        cfg.zenoh.auth.user = "robot".into();
        cfg.zenoh.auth.password_file = password.display().to_string();
        cfg.zenoh.auth.dictionary_file = dir.path().join("users.txt").display().to_string();
        cfg.zenoh.tls.root_ca_certificate = "/etc/mimic/ca.pem".into();
        cfg.zenoh.tls.enable_mtls = true;
        let settings = zenoh_settings(&cfg).unwrap();
        let get = |k: &str| settings.iter().find(|(key, _)| key == k).map(|(_, v)| v.clone());
        assert_eq!(get("transport/auth/usrpwd/user").as_deref(), Some("\"robot\""));
        assert_eq!(get("transport/auth/usrpwd/password").as_deref(), Some("\"s3cret\""));
        assert!(get("transport/auth/usrpwd/dictionary_file").unwrap().contains("users.txt"));
        assert_eq!(get("transport/link/tls/root_ca_certificate").as_deref(), Some("\"/etc/mimic/ca.pem\""));
        assert_eq!(get("transport/link/tls/enable_mtls").as_deref(), Some("true"));
        // A missing password file is an error naming it.
        cfg.zenoh.auth.password_file = "/nonexistent/password".into();
        let err = zenoh_settings(&cfg).unwrap_err().to_string();
        assert!(err.contains("/nonexistent/password"), "{err}");
    }
}
