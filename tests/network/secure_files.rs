//! What `pitwall secure init` writes, in both modes (`--auth password`, the default, and
//! `--auth certificate`): which files, which of them are secret (0600, in a 0700 folder),
//! never over an existing folder, and the access control the same in both. No session opens
//! here; the files are raced with in [`crate::secure`] and [`crate::secure_mtls`].

use std::path::Path;

use pitwall::secure::Auth;

use crate::secure::{init, scenario, spawn_init};
use crate::support::shared;

/// The names in `dir`, sorted.
fn names(dir: &Path) -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    names
}

/// The permission bits of `path` (on Unix; elsewhere nothing to check).
fn mode(path: &Path) -> u32 {
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        std::fs::metadata(path).unwrap().permissions().mode() & 0o777
    }
    #[cfg(not(unix))]
    {
        let _ = path;
        0
    }
}

fn assert_modes(keys: &Path, secrets: &[&str], public: &[&str]) {
    if !cfg!(unix) {
        return;
    }
    assert_eq!(mode(keys), 0o700, "{}", keys.display());
    for name in secrets {
        assert_eq!(mode(&keys.join(name)), 0o600, "{name}");
    }
    for name in public {
        assert_eq!(mode(&keys.join(name)), 0o644, "{name}");
    }
}

fn json5(path: &Path) -> serde_json::Value {
    json5::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

#[test]
fn init_writes_secrets_private_and_never_overwrites() {
    let _turn = shared();
    let tmp = tempfile::tempdir().unwrap();
    let scenario = scenario(tmp.path());
    let keys = init(tmp.path(), &scenario, 7447, Auth::Password);
    let want = [
        "README.txt",
        "agent-a.json5",
        "agent-b.json5",
        "ca.pem",
        "server-key.pem",
        "server.json5",
        "server.pem",
        "users.txt",
        "viewer.json5",
    ];
    assert_eq!(names(&keys), want);
    let secrets = ["server-key.pem", "users.txt", "agent-a.json5", "agent-b.json5", "viewer.json5"];
    assert_modes(&keys, &secrets, &["ca.pem", "server.pem", "server.json5", "README.txt"]);
    let users = std::fs::read_to_string(keys.join("users.txt")).unwrap();
    let accounts: Vec<&str> = users.lines().map(|l| l.split(':').next().unwrap()).collect();
    assert_eq!(accounts, ["car-a", "car-b", "viewer"]);
    let readme = std::fs::read_to_string(keys.join("README.txt")).unwrap();
    assert!(
        readme.contains("--zenoh-config agent-a.json5") && readme.contains("--credential a=SECRET"),
        "{readme}"
    );
    // A second init into the same folder is refused, and names the folder.
    let mut p = spawn_init("second init", &scenario, &keys, &[]);
    assert!(!p.exit().success());
    assert!(p.log().contains("not empty") && p.log().contains("keys"), "{}", p.log());
}

#[test]
fn with_certificates_init_writes_one_private_certificate_per_account_and_no_passwords() {
    let _turn = shared();
    let tmp = tempfile::tempdir().unwrap();
    let scenario = scenario(tmp.path());
    let keys = init(tmp.path(), &scenario, 7447, Auth::Certificate);
    let want = [
        "README.txt",
        "agent-a.json5",
        "agent-b.json5",
        "ca.pem",
        "car-a-key.pem",
        "car-a.pem",
        "car-b-key.pem",
        "car-b.pem",
        "server-key.pem",
        "server.json5",
        "server.pem",
        "viewer-key.pem",
        "viewer.json5",
        "viewer.pem",
    ];
    assert_eq!(names(&keys), want);
    let secrets = [
        "server-key.pem",
        "car-a.pem",
        "car-a-key.pem",
        "car-b.pem",
        "car-b-key.pem",
        "viewer.pem",
        "viewer-key.pem",
        "agent-a.json5",
        "agent-b.json5",
        "viewer.json5",
    ];
    assert_modes(&keys, &secrets, &["ca.pem", "server.pem", "server.json5", "README.txt"]);
    for key in ["car-a-key.pem", "car-b-key.pem", "viewer-key.pem"] {
        let text = std::fs::read_to_string(keys.join(key)).unwrap();
        assert!(text.starts_with("-----BEGIN PRIVATE KEY-----"), "{key}");
    }

    // The server asks for certificates and keeps no password; the clients hold none.
    let server = json5(&keys.join("server.json5"));
    let tls = &server["transport"]["link"]["tls"];
    assert_eq!(tls["enable_mtls"], true, "{server}");
    assert_eq!(tls["root_ca_certificate"], "ca.pem", "{server}");
    assert!(server["transport"].get("auth").is_none(), "{server}");
    for file in ["agent-a.json5", "agent-b.json5", "viewer.json5"] {
        let client = json5(&keys.join(file));
        let tls = &client["transport"]["link"]["tls"];
        assert_eq!(tls["enable_mtls"], true, "{file}");
        assert!(tls["connect_certificate_base64"].is_string(), "{file}");
        assert!(tls["connect_private_key_base64"].is_string(), "{file}");
        assert!(client["transport"].get("auth").is_none(), "{file}");
    }
    // The access control is the password mode's, its subjects named by common name.
    let by_password = init(&tmp.path().join("passwords"), &scenario, 7447, Auth::Password);
    let by_password = json5(&by_password.join("server.json5"))["access_control"].clone();
    let acl = &server["access_control"];
    for part in ["default_permission", "rules", "policies"] {
        assert_eq!(acl[part], by_password[part], "{part}");
    }
    let subjects: Vec<&serde_json::Value> =
        acl["subjects"].as_array().unwrap().iter().map(|s| &s["cert_common_names"]).collect();
    assert_eq!(
        subjects,
        [
            &serde_json::json!(["viewer"]),
            &serde_json::json!(["car-a"]),
            &serde_json::json!(["car-b"])
        ]
    );
    assert!(!acl.to_string().contains("usernames"), "{acl}");

    let readme = std::fs::read_to_string(keys.join("README.txt")).unwrap();
    for needle in [
        "--auth certificate",
        "agent-a.json5  presents the certificate car-a",
        "car-a.pem, car-a-key.pem",
        "viewer.pem, viewer-key.pem",
    ] {
        assert!(readme.contains(needle), "no {needle:?} in:\n{readme}");
    }
    assert!(!readme.contains("users.txt") && !readme.contains("password"), "{readme}");
    // Never over an existing folder, in this mode either.
    let mut p = spawn_init("second init", &scenario, &keys, &["--auth", "certificate"]);
    assert!(!p.exit().success());
    assert!(p.log().contains("not empty"), "{}", p.log());
}

#[test]
fn a_bad_auth_mode_is_refused_naming_the_flag_and_writes_nothing() {
    let _turn = shared();
    let tmp = tempfile::tempdir().unwrap();
    let scenario = scenario(tmp.path());
    let keys = tmp.path().join("keys");
    let mut p = spawn_init("init --auth passwd", &scenario, &keys, &["--auth", "passwd"]);
    assert!(!p.exit().success());
    let log = p.log();
    assert!(log.contains("'passwd'") && log.contains("--auth"), "{log}");
    assert!(log.contains("password, certificate"), "{log}");
    assert!(!keys.exists());
}
