//! Zenoh's own JSON5 configuration file, as `--zenoh-config FILE` reads it: the base on which
//! [`NetArgs::config`](crate::net::NetArgs::config) applies the command-line flags.
//!
//! Two things are added to what `zenoh::Config::from_json5` does. Relative file names of
//! certificates, keys and the user/password dictionary are taken from the file's folder, not
//! from wherever the process happens to start, so that a folder written by `pitwall secure
//! init` works from any directory and can be moved whole. And the file is read once more as
//! plain JSON5 to see which endpoints it sets itself, since a parsed `Config` holds Zenoh's
//! defaults and cannot tell a default from a choice.

use std::path::{Path, PathBuf};

use zenoh::Config;

use crate::net::{Mode, NetError};

/// The configuration keys that name files: resolved against the file's folder.
const FILE_KEYS: [&str; 9] = [
    "transport/link/tls/root_ca_certificate",
    "transport/link/tls/listen_private_key",
    "transport/link/tls/listen_certificate",
    "transport/link/tls/connect_private_key",
    "transport/link/tls/connect_certificate",
    "transport/auth/usrpwd/dictionary_file",
    "transport/auth/pubkey/public_key_file",
    "transport/auth/pubkey/private_key_file",
    "transport/auth/pubkey/known_keys_file",
];

/// Which endpoint lists the file sets itself (and the flags must not replace unasked).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Sets {
    pub listen: bool,
    pub connect: bool,
}

fn bad(path: &Path, what: impl std::fmt::Display) -> NetError {
    NetError::Config(format!("--zenoh-config {}: {what}", path.display()))
}

/// Reads `path`: the Zenoh configuration it holds, with its file names made absolute, and
/// which endpoints it sets. Every error names the file (and Zenoh's own message the field).
pub fn load(path: &Path) -> Result<(Config, Sets), NetError> {
    let text =
        std::fs::read_to_string(path).map_err(|e| bad(path, format!("cannot read it: {e}")))?;
    let raw: serde_json::Value =
        json5::from_str(&text).map_err(|e| bad(path, format!("not JSON5: {e}")))?;
    let sets = Sets {
        listen: raw.pointer("/listen/endpoints").is_some(),
        connect: raw.pointer("/connect/endpoints").is_some(),
    };
    let mut config = Config::from_json5(&text)
        .map_err(|e| bad(path, format!("not a valid Zenoh configuration: {e}")))?;
    let folder = std::path::absolute(path)
        .ok()
        .and_then(|p| p.parent().map(Path::to_path_buf))
        .unwrap_or_default();
    for key in FILE_KEYS {
        let Some(name) = string_at(&config, key) else { continue };
        let name = PathBuf::from(name);
        if name.is_relative() {
            let full = folder.join(&name);
            let value = serde_json::Value::String(full.display().to_string()).to_string();
            config.insert_json5(key, &value).map_err(|e| bad(path, format!("{key}: {e}")))?;
        }
    }
    Ok((config, sets))
}

/// The string at `key`, if the configuration has one there.
fn string_at(config: &Config, key: &str) -> Option<String> {
    let json = config.get_json(key).ok()?;
    match serde_json::from_str(&json).ok()? {
        serde_json::Value::String(s) => Some(s),
        _ => None,
    }
}

/// The endpoints at `key` (`listen/endpoints`, `connect/endpoints`) for a session of `mode`:
/// Zenoh accepts a plain list or one list per mode.
pub fn endpoints(config: &Config, key: &str, mode: Mode) -> Vec<String> {
    let Some(value) = config.get_json(key).ok().and_then(|j| serde_json::from_str(&j).ok()) else {
        return Vec::new();
    };
    let list = match value {
        serde_json::Value::Object(by_mode) => by_mode.get(mode.as_str()).cloned(),
        v => Some(v),
    };
    match list {
        Some(serde_json::Value::Array(items)) => {
            items.into_iter().filter_map(|v| v.as_str().map(str::to_owned)).collect()
        }
        _ => Vec::new(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::net::NetArgs;

    fn write(dir: &Path, text: &str) -> PathBuf {
        let path = dir.join("z.json5");
        std::fs::write(&path, text).unwrap();
        path
    }

    fn json(c: &Config, key: &str) -> serde_json::Value {
        serde_json::from_str(&c.get_json(key).unwrap()).unwrap()
    }

    #[test]
    fn the_file_is_the_base_and_the_flags_go_on_top() {
        let tmp = tempfile::tempdir().unwrap();
        let path = write(
            tmp.path(),
            "{ // a comment, as JSON5 allows\n mode: 'peer', listen: { endpoints: ['tls/127.0.0.1:7999'] },\n\
             transport: { link: { tls: { listen_certificate: 'server.pem' } } } }",
        );
        let args =
            NetArgs { zenoh_config: Some(path.clone()), lease_ms: Some(700), ..Default::default() };
        let c = args.config(Mode::Router).unwrap();
        assert_eq!(json(&c, "mode"), "router");
        assert_eq!(json(&c, "listen/endpoints"), serde_json::json!(["tls/127.0.0.1:7999"]));
        assert_eq!(json(&c, "transport/link/tx/lease"), 700);
        let cert = json(&c, "transport/link/tls/listen_certificate");
        let want = std::path::absolute(tmp.path().join("server.pem")).unwrap();
        assert_eq!(cert.as_str(), Some(want.display().to_string().as_str()));
        assert_eq!(args.router_listen().unwrap(), ["tls/127.0.0.1:7999"]);
        let args = NetArgs { listen: vec!["tcp/127.0.0.1:1".into()], ..args };
        let c = args.config(Mode::Router).unwrap();
        assert_eq!(json(&c, "listen/endpoints"), serde_json::json!(["tcp/127.0.0.1:1"]));
        assert_eq!(args.router_listen().unwrap(), ["tcp/127.0.0.1:1"]);
    }

    #[test]
    fn without_listen_endpoints_in_the_file_a_router_stays_on_loopback() {
        let tmp = tempfile::tempdir().unwrap();
        let path = write(tmp.path(), "{ transport: { link: { tx: { lease: 3000 } } } }");
        let args = NetArgs { zenoh_config: Some(path), ..Default::default() };
        let c = args.config(Mode::Router).unwrap();
        assert_eq!(
            json(&c, "listen/endpoints"),
            serde_json::json!([crate::net::DEFAULT_ROUTER_LISTEN])
        );
        assert_eq!(json(&c, "transport/link/tx/lease"), 3000);
    }

    #[test]
    fn a_client_file_with_connect_endpoints_needs_no_connect_flag() {
        let tmp = tempfile::tempdir().unwrap();
        let path = write(tmp.path(), "{ connect: { endpoints: ['tls/127.0.0.1:7447'] } }");
        let args =
            NetArgs { zenoh_config: Some(path), no_multicast_scouting: true, ..Default::default() };
        let c = args.config(Mode::Client).unwrap();
        assert_eq!(json(&c, "connect/endpoints"), serde_json::json!(["tls/127.0.0.1:7447"]));
        assert!(args.file_connects().unwrap());
        assert!(!NetArgs::default().file_connects().unwrap());
    }

    #[test]
    fn errors_name_the_file_and_the_field() {
        let tmp = tempfile::tempdir().unwrap();
        let missing = tmp.path().join("nope.json5");
        let err = NetArgs { zenoh_config: Some(missing), ..Default::default() }
            .config(Mode::Router)
            .unwrap_err()
            .to_string();
        assert!(err.contains("nope.json5") && err.contains("cannot read"), "{err}");
        let path = write(tmp.path(), "{ mode: ");
        let err = load(&path).unwrap_err().to_string();
        assert!(err.contains("z.json5") && err.contains("JSON5"), "{err}");
        let path = write(tmp.path(), "{ transport: { link: { tls: { no_such_key: 1 } } } }");
        let err = load(&path).unwrap_err().to_string();
        assert!(err.contains("z.json5") && err.contains("no_such_key"), "{err}");
    }
}
