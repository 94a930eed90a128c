//! The files `pitwall secure init` writes: the folder and its permissions, the server's and
//! the clients' Zenoh configuration (JSON5: a comment, then plain JSON), and the README.
//!
//! The server's file names its certificate, key and dictionary by relative name (read from
//! the file's folder by `--zenoh-config`), so the folder can be moved whole. A client's file
//! is self-contained: the CA certificate is inside it (`root_ca_certificate_base64`), so one
//! file is all a driver needs.

use std::io::Write;
use std::path::{Path, PathBuf};

use serde_json::{json, Value};

use super::{acl, Account, InitOptions, SecureError};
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

/// The server's `server.json5`: a router on the TLS `listen` endpoint, user/password from
/// `users.txt`, the race's access-control list.
pub fn server_json5(race: &RaceId, cars: &[CarId], listen: &str) -> String {
    let body = json!({
        "mode": "router",
        "listen": { "endpoints": [listen] },
        "scouting": no_scouting(),
        "transport": {
            "link": { "tls": {
                "listen_certificate": "server.pem",
                "listen_private_key": "server-key.pem",
            } },
            "auth": { "usrpwd": { "dictionary_file": "users.txt" } },
        },
        "access_control": acl::access_control(race, cars),
    });
    let comment = format!(
        "Zenoh configuration of the pitwall server of race {race}: give it as\n\
         `pitwall server SCENARIO --race-id {race} --zenoh-config server.json5`.\n\
         File names are relative to this file's folder."
    );
    json5(&comment, &body)
}

/// A client's file (an agent's or the viewer's): TLS to `connect` trusting only `ca_pem`, and
/// its account.
pub fn client_json5(connect: &str, ca_pem: &str, account: &Account, whose: &str) -> String {
    let body = json!({
        "mode": "client",
        "connect": { "endpoints": [connect] },
        "scouting": no_scouting(),
        "transport": {
            "link": { "tls": { "root_ca_certificate_base64": base64(ca_pem.as_bytes()) } },
            "auth": { "usrpwd": { "user": account.user, "password": account.password } },
        },
    });
    let comment = format!(
        "Zenoh configuration for {whose}: TLS to {connect}, trusting only the race's CA,\n\
         as Zenoh user {}. Secret: it holds the account's password.",
        account.user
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

/// The folder's README.txt: which file goes to whom, and the commands.
pub fn readme(opts: &InitOptions, hosts: &[String], connect: &str) -> String {
    let race = &opts.race;
    let scenario = opts.scenario.display();
    let mut t = format!(
        "pitwall secure init: race {race}, scenario {scenario}\n\n\
         The server's certificate is valid for: {hosts}. It is signed by the race's own CA\n\
         (ca.pem), whose private key was never written: to add a host, run init again.\n\n\
         TO THE RACE SERVER (keep private)\n\
         \x20 server.json5    TLS listener {listen}, user/password, access control\n\
         \x20 server.pem      the server's certificate\n\
         \x20 server-key.pem  its private key (secret)\n\
         \x20 users.txt       every Zenoh account's user:password (secret)\n\
         \x20 run:  pitwall server {scenario} --race-id {race} --zenoh-config server.json5\n\n\
         TO EACH CAR'S DRIVER (secret: one file each, nothing else)\n",
        hosts = hosts.join(", "),
        listen = opts.listen,
    );
    for (car, has_credential) in &opts.cars {
        t += &format!(
            "  agent-{car}.json5  Zenoh user {}, may publish only on pitwall/{race}/car/{car}/**\n\
             \x20 run:  pitwall agent --race {race} --car {car} --profile PROFILE --zenoh-config agent-{car}.json5 --connect {connect}{}\n",
            acl::car_user(car),
            if *has_credential { format!(" --credential {car}=SECRET") } else { String::new() },
        );
        if !has_credential {
            t += &format!(
                "        (car {car} has no credential in the scenario: anyone with agent-{car}.json5\n\
                 \x20        can claim it; set cars[].credential to bind the car to its driver)\n"
            );
        }
    }
    t += "\nTO VIEWERS\n\
         \x20 viewer.json5    Zenoh user viewer: subscribe and query only, publishes nothing\n\n\
         TO EVERYONE\n\
         \x20 ca.pem          the race's CA certificate (public; already inside the files above)\n\n\
         What each layer stops: TLS, eavesdropping and a fake server; user/password, sessions\n\
         from anyone without an account; the access control, an account publishing on another\n\
         car's keys; the pitwall credential and the session key of each join, an agent driving\n\
         a car it was not given.\n";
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

    #[test]
    fn the_files_are_zenoh_configurations() {
        let race = RaceId::new("r").unwrap();
        let cars = [CarId::new("a").unwrap()];
        zenoh::Config::from_json5(&server_json5(&race, &cars, "tls/127.0.0.1:7447")).unwrap();
        let account = Account { user: "car-a".into(), password: "p".into() };
        let text = client_json5("tls/127.0.0.1:7447", "PEM", &account, "car a");
        let c = zenoh::Config::from_json5(&text).unwrap();
        assert_eq!(c.get_json("transport/auth/usrpwd/user").unwrap(), "\"car-a\"");
    }
}
