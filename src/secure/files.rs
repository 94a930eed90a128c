//! The files `pitwall secure init` writes: the folder and its permissions, the server's and
//! the clients' Zenoh configuration (JSON5: a comment, then plain JSON), and the README.
//!
//! The server's file names its certificate, key, and the dictionary or the CA by relative name
//! (read from the file's folder by `--zenoh-config`), so the folder can be moved whole. A
//! client's file is self-contained: the CA certificate is inside it
//! (`root_ca_certificate_base64`), and so are its password or its client certificate and key
//! (`connect_certificate_base64`, `connect_private_key_base64`), so one file is all a driver
//! needs.
//!
//! With client certificates (`--auth certificate`) both ends set Zenoh's
//! `transport.link.tls.enable_mtls`: the server's listener then asks every client for a
//! certificate and verifies it against `root_ca_certificate` (the race's CA), and a client
//! presents its `connect_certificate`. The server's name is still checked by the client
//! (`verify_name_on_connect`, true by default, is left alone).

use std::io::Write;
use std::path::{Path, PathBuf};

use serde_json::{json, Value};

use super::{acl, Account, Auth, InitOptions, Proof, SecureError};
use crate::proto::{CarId, RaceId};

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> SecureError + '_ {
    move |source| SecureError::Io { path: path.to_owned(), source }
}

/// Creates `dir` (0700) or accepts it empty; refuses a folder with anything in it.
pub fn prepare_dir(dir: &Path) -> Result<(), SecureError> {
    if dir.exists() {
        let mut entries = std::fs::read_dir(dir).map_err(io(dir))?;
        if entries.next().is_some() {
            return Err(SecureError::NotEmpty { dir: dir.to_owned() });
        }
    } else {
        let mut b = std::fs::DirBuilder::new();
        b.recursive(true);
        #[cfg(unix)]
        std::os::unix::fs::DirBuilderExt::mode(&mut b, 0o700);
        b.create(dir).map_err(io(dir))?;
    }
    Ok(())
}

/// Writes the folder's files, never over an existing one, and remembers who gets each.
pub struct Writer {
    dir: PathBuf,
    files: Vec<(String, &'static str)>,
}

impl Writer {
    pub fn new(dir: &Path) -> Self {
        Self { dir: dir.to_owned(), files: Vec::new() }
    }

    /// A file anyone may read (0644).
    pub fn public(&mut self, name: &str, text: &str, to: &'static str) -> Result<(), SecureError> {
        self.write(name, text, 0o644, to)
    }

    /// A file only its owner may read (0600): keys and passwords.
    pub fn secret(&mut self, name: &str, text: &str, to: &'static str) -> Result<(), SecureError> {
        self.write(name, text, 0o600, to)
    }

    fn write(
        &mut self,
        name: &str,
        text: &str,
        mode: u32,
        to: &'static str,
    ) -> Result<(), SecureError> {
        let path = self.dir.join(name);
        let mut o = std::fs::OpenOptions::new();
        o.write(true).create_new(true);
        #[cfg(unix)]
        std::os::unix::fs::OpenOptionsExt::mode(&mut o, mode);
        #[cfg(not(unix))]
        let _ = mode;
        let mut f = o.open(&path).map_err(io(&path))?;
        f.write_all(text.as_bytes()).map_err(io(&path))?;
        self.files.push((name.to_owned(), to));
        Ok(())
    }

    pub fn into_files(self) -> Vec<(String, &'static str)> {
        self.files
    }
}

/// JSON5 with a comment on top; the body is JSON (which JSON5 reads), written by serde_json.
fn json5(comment: &str, body: &Value) -> String {
    let mut out: String = comment.lines().map(|l| format!("// {l}\n")).collect();
    out += &serde_json::to_string_pretty(body).expect("a JSON value serializes");
    out.push('\n');
    out
}

/// Multicast and gossip scouting off: the router is found only through its endpoint, and does
/// not announce itself on the local network.
fn no_scouting() -> Value {
    json!({ "multicast": { "enabled": false }, "gossip": { "enabled": false } })
}

/// The server's `server.json5`: a router on the TLS `listen` endpoint, the accounts checked
/// as `auth` says (user/password from `users.txt`, or client certificates signed by `ca.pem`),
/// the race's access-control list.
pub fn server_json5(race: &RaceId, cars: &[CarId], listen: &str, auth: Auth) -> String {
    let mut tls = json!({
        "listen_certificate": "server.pem",
        "listen_private_key": "server-key.pem",
    });
    let mut transport = json!({});
    match auth {
        Auth::Password => {
            transport["auth"] = json!({ "usrpwd": { "dictionary_file": "users.txt" } });
        }
        Auth::Certificate => {
            tls["enable_mtls"] = json!(true);
            tls["root_ca_certificate"] = json!("ca.pem");
        }
    }
    transport["link"] = json!({ "tls": tls });
    let body = json!({
        "mode": "router",
        "listen": { "endpoints": [listen] },
        "scouting": no_scouting(),
        "transport": transport,
        "access_control": acl::access_control(race, cars, auth),
    });
    let accounts = match auth {
        Auth::Password => "user/password from users.txt",
        Auth::Certificate => "client certificates signed by ca.pem (mutual TLS)",
    };
    let comment = format!(
        "Zenoh configuration of the pitwall server of race {race}: give it as\n\
         `pitwall server SCENARIO --race-id {race} --zenoh-config server.json5`.\n\
         Accounts: {accounts}.\n\
         File names are relative to this file's folder."
    );
    json5(&comment, &body)
}

/// A client's file (an agent's or the viewer's): TLS to `connect` trusting only `ca_pem`, and
/// its account: a user/password, or its client certificate and key.
pub fn client_json5(connect: &str, ca_pem: &str, account: &Account, whose: &str) -> String {
    let mut tls = json!({ "root_ca_certificate_base64": base64(ca_pem.as_bytes()) });
    let mut transport = json!({});
    let (who, secret) = match &account.proof {
        Proof::Password(password) => {
            let usrpwd = json!({ "user": account.name, "password": password });
            transport["auth"] = json!({ "usrpwd": usrpwd });
            (format!("as Zenoh user {}", account.name), "the account's password")
        }
        Proof::Certificate(cert) => {
            tls["enable_mtls"] = json!(true);
            tls["connect_certificate_base64"] = json!(base64(cert.cert_pem.as_bytes()));
            tls["connect_private_key_base64"] = json!(base64(cert.key_pem.as_bytes()));
            (format!("with the client certificate of {}", account.name), "its private key")
        }
    };
    transport["link"] = json!({ "tls": tls });
    let body = json!({
        "mode": "client",
        "connect": { "endpoints": [connect] },
        "scouting": no_scouting(),
        "transport": transport,
    });
    let comment = format!(
        "Zenoh configuration for {whose}: TLS to {connect}, trusting only the race's CA,\n\
         {who}. Secret: it holds {secret}."
    );
    json5(&comment, &body)
}

/// Standard base64 with padding (what Zenoh's `*_base64` TLS options decode).
fn base64(bytes: &[u8]) -> String {
    const ABC: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut out = String::with_capacity(bytes.len().div_ceil(3) * 4);
    for chunk in bytes.chunks(3) {
        let b = [chunk[0], *chunk.get(1).unwrap_or(&0), *chunk.get(2).unwrap_or(&0)];
        let n = (u32::from(b[0]) << 16) | (u32::from(b[1]) << 8) | u32::from(b[2]);
        for i in 0..4 {
            if i <= chunk.len() {
                out.push(ABC[(n >> (18 - 6 * i) & 63) as usize] as char);
            } else {
                out.push('=');
            }
        }
    }
    out
}

/// The folder's README.txt: which file goes to whom in `opts.auth`'s mode, and the commands.
pub fn readme(opts: &InitOptions, hosts: &[String], connect: &str) -> String {
    let race = &opts.race;
    let scenario = opts.scenario.display();
    let cert = opts.auth == Auth::Certificate;
    let (mode, server_accounts) = if cert {
        (
            "client certificates (--auth certificate): every account is a certificate signed by\n\
             the race's CA, whose common name is the account's name; the server asks for it\n\
             (mutual TLS) and takes no other",
            "  ca.pem          the CA the clients' certificates must be signed by\n",
        )
    } else {
        (
            "passwords (--auth password): every account is a Zenoh user and its password",
            "  users.txt       every Zenoh account's user:password (secret)\n",
        )
    };
    let mut t = format!(
        "pitwall secure init: race {race}, scenario {scenario}\n\
         Accounts: {mode}.\n\n\
         The server's certificate is valid for: {hosts}. It is signed by the race's own CA\n\
         (ca.pem), whose private key was never written: to add a host{car}, run init again.\n\n\
         TO THE RACE SERVER (keep private)\n\
         \x20 server.json5    TLS listener {listen}, {checks}, access control\n\
         \x20 server.pem      the server's certificate\n\
         \x20 server-key.pem  its private key (secret)\n\
         {server_accounts}\
         \x20 run:  pitwall server {scenario} --race-id {race} --zenoh-config server.json5\n\n\
         TO EACH CAR'S DRIVER (secret: {each})\n",
        hosts = hosts.join(", "),
        car = if cert { " or a car" } else { "" },
        listen = opts.listen,
        checks = if cert { "client certificates" } else { "user/password" },
        each = if cert {
            "agent-<car>.json5 is all an agent needs; the\n\
             \x20 two .pem files hold its certificate and key again, for tools that take files"
        } else {
            "one file each, nothing else"
        },
    );
    for (car, has_credential) in &opts.cars {
        let user = acl::car_user(car);
        let account = if cert {
            format!("presents the certificate {user}")
        } else {
            format!("Zenoh user {user}")
        };
        t += &format!(
            "  agent-{car}.json5  {account}, may publish only on pitwall/{race}/car/{car}/cmd and /plan\n"
        );
        if cert {
            t += &format!("  {user}.pem, {user}-key.pem  that certificate and its private key\n");
        }
        t += &format!(
            "  run:  pitwall agent --race {race} --car {car} --profile PROFILE --zenoh-config agent-{car}.json5 --connect {connect}{}\n",
            if *has_credential { format!(" --credential {car}=SECRET") } else { String::new() },
        );
        if !has_credential {
            t += &format!(
                "        (car {car} has no credential in the scenario: anyone with agent-{car}.json5\n\
                 \x20        can claim it; set cars[].credential to bind the car to its driver)\n"
            );
        }
    }
    let viewer = acl::VIEWER_USER;
    t += "\nTO VIEWERS\n";
    if cert {
        t += &format!(
            "  viewer.json5    presents the certificate {viewer}: subscribe and query only, publishes nothing\n\
             \x20 {viewer}.pem, {viewer}-key.pem  that certificate and its private key\n"
        );
    } else {
        t += &format!(
            "  viewer.json5    Zenoh user {viewer}: subscribe and query only, publishes nothing\n"
        );
    }
    t += "\nTO EVERYONE\n\
          \x20 ca.pem          the race's CA certificate (public; already inside the files above)\n\n";
    t += if cert {
        "What each layer stops: TLS, eavesdropping and a fake server; the client certificate,\n\
         sessions from anyone without one signed by the race's CA; the access control, an account\n\
         publishing on another car's keys; the pitwall credential and the session key of each\n\
         join, an agent driving a car it was not given.\n"
    } else {
        "What each layer stops: TLS, eavesdropping and a fake server; user/password, sessions\n\
         from anyone without an account; the access control, an account publishing on another\n\
         car's keys; the pitwall credential and the session key of each join, an agent driving\n\
         a car it was not given.\n"
    };
    t
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn base64_matches_the_standard_alphabet_and_padding() {
        assert_eq!(base64(b""), "");
        assert_eq!(base64(b"f"), "Zg==");
        assert_eq!(base64(b"fo"), "Zm8=");
        assert_eq!(base64(b"foo"), "Zm9v");
        assert_eq!(base64(b"foobar"), "Zm9vYmFy");
    }

    fn get(c: &zenoh::Config, key: &str) -> Value {
        serde_json::from_str(&c.get_json(key).unwrap()).unwrap()
    }

    #[test]
    fn the_files_are_zenoh_configurations() {
        let race = RaceId::new("r").unwrap();
        let cars = [CarId::new("a").unwrap()];
        let text = server_json5(&race, &cars, "tls/127.0.0.1:7447", Auth::Password);
        let c = zenoh::Config::from_json5(&text).unwrap();
        assert_eq!(get(&c, "transport/auth/usrpwd/dictionary_file"), "users.txt");
        assert_eq!(get(&c, "transport/link/tls/enable_mtls"), Value::Null);
        let account = Account { name: "car-a".into(), proof: Proof::Password("p".into()) };
        let text = client_json5("tls/127.0.0.1:7447", "PEM", &account, "car a");
        let c = zenoh::Config::from_json5(&text).unwrap();
        assert_eq!(get(&c, "transport/auth/usrpwd/user"), "car-a");
        assert_eq!(get(&c, "transport/auth/usrpwd/password"), "p");
    }

    #[test]
    fn with_certificates_both_ends_ask_for_mutual_tls_and_no_password() {
        let race = RaceId::new("r").unwrap();
        let cars = [CarId::new("a").unwrap()];
        let text = server_json5(&race, &cars, "tls/127.0.0.1:7447", Auth::Certificate);
        let c = zenoh::Config::from_json5(&text).unwrap();
        assert_eq!(get(&c, "transport/link/tls/enable_mtls"), true);
        assert_eq!(get(&c, "transport/link/tls/root_ca_certificate"), "ca.pem");
        assert_eq!(get(&c, "transport/link/tls/listen_certificate"), "server.pem");
        assert_eq!(get(&c, "transport/auth/usrpwd/dictionary_file"), Value::Null);
        let raw: Value = json5::from_str(&text).unwrap();
        assert_eq!(raw["access_control"]["subjects"][1]["cert_common_names"], json!(["car-a"]));

        let cert =
            crate::secure::certs::KeyedCert { cert_pem: "CERT".into(), key_pem: "KEY".into() };
        let account = Account { name: "car-a".into(), proof: Proof::Certificate(cert) };
        let text = client_json5("tls/127.0.0.1:7447", "PEM", &account, "car a");
        let c = zenoh::Config::from_json5(&text).unwrap();
        assert_eq!(get(&c, "transport/link/tls/enable_mtls"), true);
        assert_eq!(get(&c, "transport/auth/usrpwd/user"), Value::Null);
        // The `*_base64` fields are secrets Zenoh never shows again: read the file itself.
        let raw: Value = json5::from_str(&text).unwrap();
        let tls = &raw["transport"]["link"]["tls"];
        assert_eq!(tls["connect_certificate_base64"], base64(b"CERT"));
        assert_eq!(tls["connect_private_key_base64"], base64(b"KEY"));
        assert_eq!(tls["root_ca_certificate_base64"], base64(b"PEM"));
        assert!(text.contains("with the client certificate of car-a"), "{text}");
    }
}
