//! Transport security for a race over Zenoh, and `pitwall secure init`, which writes all of it
//! into one folder: a CA and the server's certificate ([`certs`]), one Zenoh account per car
//! and one read-only account for viewers, the router's access-control list ([`acl`]), the
//! server's and each agent's Zenoh configuration file ([`files`]), and a README saying which
//! file goes to whom. `--zenoh-config FILE` ([`crate::net::zenoh_file`]) reads those files back.
//!
//! Four layers, each stopping something the others do not:
//! - TLS on the server's listener: nobody on the path reads the traffic (the session keys in
//!   commands among it) or poses as the server; an agent trusts only the race's CA.
//! - The account, [`Auth`]: who may open a session at all. Either a Zenoh user/password
//!   (challenge–response, under TLS; `--auth password`, the default), or a client certificate
//!   signed by the race's CA, whose common name is the account's name (mutual TLS: the server
//!   asks for it in the handshake and trusts only that CA; `--auth certificate`).
//! - The ACL: which keys an account may publish, declare or query; a car's account can only
//!   ever publish on its own car's keys. The same rules in both modes.
//! - The pitwall credential (scenario `cars[].credential`) and the session key of each join,
//!   checked by the server: which agent drives the car, also among holders of its account.

pub mod acl;
pub mod certs;
pub mod files;

use std::path::{Path, PathBuf};

use crate::proto::{CarId, RaceId};

/// The listener `secure init` writes into `server.json5` unless told otherwise: TLS, loopback.
pub const DEFAULT_LISTEN: &str = "tls/127.0.0.1:7447";
/// The names the server's certificate is valid for unless `--host` is given.
pub const DEFAULT_HOSTS: [&str; 2] = ["localhost", "127.0.0.1"];

/// What failed in `secure init`, naming the file or the option.
#[derive(Debug, thiserror::Error)]
pub enum SecureError {
    #[error("{dir}: the folder is not empty; secure init never overwrites keys, give a new --out")]
    NotEmpty { dir: PathBuf },
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("--host {host:?}: {why}")]
    BadHost { host: String, why: &'static str },
    #[error("--listen {endpoint:?}: {why}")]
    BadListen { endpoint: String, why: String },
    #[error("making the certificates: {0}")]
    Cert(#[from] rcgen::Error),
    #[error("no random numbers from the operating system: {0}")]
    Random(String),
}

/// How a client proves which account it is (`pitwall secure init --auth`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum Auth {
    /// A Zenoh user and password per account, checked by the router (users.txt).
    #[default]
    Password,
    /// A client certificate per account, signed by the race's CA, whose common name is the
    /// account's name; the server's listener asks for it (mutual TLS).
    Certificate,
}

/// What to secure: the race and its cars, where the server listens, and for which names.
#[derive(Debug, Clone)]
pub struct InitOptions {
    pub race: RaceId,
    /// The cars in starting order, each with whether its scenario entry sets a credential.
    pub cars: Vec<(CarId, bool)>,
    /// Host names and addresses the server's certificate is for (agents connect to one).
    pub hosts: Vec<String>,
    /// The server's TLS listener, `tls/HOST:PORT`.
    pub listen: String,
    /// The scenario, as the user named it (for the README's commands).
    pub scenario: PathBuf,
    /// How clients prove their account.
    pub auth: Auth,
}

/// One Zenoh account: its name (`car-<car>`, `viewer`) and what proves it.
pub struct Account {
    pub name: String,
    pub proof: Proof,
}

/// What a client presents to be taken for its account.
pub enum Proof {
    /// Its password, with its name as the Zenoh user.
    Password(String),
    /// Its certificate (common name: the account's name) and private key.
    Certificate(certs::KeyedCert),
}

/// What `init` wrote: each file with who gets it.
#[derive(Debug, Clone)]
pub struct Written {
    pub dir: PathBuf,
    pub files: Vec<(String, &'static str)>,
    /// The endpoint the agents' files connect to.
    pub connect: String,
}

/// Writes everything for `opts` into `dir` (created if missing; refused if not empty).
/// Secrets (keys, passwords, and the files holding either) are written 0600, in a 0700
/// folder.
pub fn init(opts: &InitOptions, dir: &Path) -> Result<Written, SecureError> {
    for h in &opts.hosts {
        check_host(h)?;
    }
    let (listen_host, port) = parse_listen(&opts.listen)?;
    let unspecified = listen_host.parse::<std::net::IpAddr>().is_ok_and(|ip| ip.is_unspecified());
    let connect_host = if unspecified {
        opts.hosts.first().cloned().ok_or(SecureError::BadHost {
            host: String::new(),
            why: "a listener on every interface needs a --host for the agents to connect to",
        })?
    } else {
        listen_host.clone()
    };
    let mut hosts = opts.hosts.clone();
    if !hosts.contains(&connect_host) {
        hosts.push(connect_host.clone());
    }
    let connect = format!("tls/{}:{port}", bracket(&connect_host));

    files::prepare_dir(dir)?;
    let names: Vec<String> = (opts.cars.iter().map(|(car, _)| acl::car_user(car)))
        .chain([acl::VIEWER_USER.to_owned()])
        .collect();
    let clients: &[String] = match opts.auth {
        Auth::Password => &[],
        Auth::Certificate => &names,
    };
    let issued = certs::issue(opts.race.as_str(), &hosts, clients)?;
    let mut accounts: Vec<Account> = match opts.auth {
        Auth::Password => names
            .into_iter()
            .map(|name| Ok(Account { name, proof: Proof::Password(password()?) }))
            .collect::<Result<_, SecureError>>()?,
        Auth::Certificate => (issued.clients.into_iter())
            .map(|(name, cert)| Account { name, proof: Proof::Certificate(cert) })
            .collect(),
    };
    let viewer = accounts.pop().expect("the viewer's account is the last");
    let cars: Vec<(CarId, Account)> =
        opts.cars.iter().map(|(car, _)| car.clone()).zip(accounts).collect();

    let mut w = files::Writer::new(dir);
    w.public(
        "ca.pem",
        &issued.ca_pem,
        "everyone (public; already inside every agent and viewer file)",
    )?;
    w.public("server.pem", &issued.server.cert_pem, "the server")?;
    w.secret("server-key.pem", &issued.server.key_pem, "the server (secret)")?;
    // Each account's proof: a line of the server's dictionary, or its certificate and key.
    let to_car = "the driver of that car (secret; already inside its agent file)";
    let to_viewer = "viewers (secret; already inside viewer.json5)";
    let mut dictionary = String::new();
    for (a, to) in cars.iter().map(|(_, a)| (a, to_car)).chain([(&viewer, to_viewer)]) {
        match &a.proof {
            Proof::Password(p) => dictionary += &format!("{}:{p}\n", a.name),
            Proof::Certificate(c) => {
                w.secret(&format!("{}.pem", a.name), &c.cert_pem, to)?;
                w.secret(&format!("{}-key.pem", a.name), &c.key_pem, to)?;
            }
        }
    }
    if opts.auth == Auth::Password {
        w.secret("users.txt", &dictionary, "the server (secret)")?;
    }
    let car_ids: Vec<CarId> = cars.iter().map(|(c, _)| c.clone()).collect();
    w.public(
        "server.json5",
        &files::server_json5(&opts.race, &car_ids, &opts.listen, opts.auth),
        "the server",
    )?;
    for (car, account) in &cars {
        let text = files::client_json5(&connect, &issued.ca_pem, account, &format!("car {car}"));
        w.secret(&format!("agent-{car}.json5"), &text, "the driver of that car (secret)")?;
    }
    let text = files::client_json5(&connect, &issued.ca_pem, &viewer, "viewers (read-only)");
    w.secret("viewer.json5", &text, "viewers (secret; read-only account)")?;
    let readme = files::readme(opts, &hosts, &connect);
    w.public("README.txt", &readme, "whoever sets the race up")?;
    Ok(Written { dir: dir.to_owned(), files: w.into_files(), connect })
}

/// 24 random bytes from the operating system, as hex: 192 bits, no `:` (the dictionary's
/// separator), nothing a shell or JSON would need to escape.
fn password() -> Result<String, SecureError> {
    let mut bytes = [0u8; 24];
    getrandom::getrandom(&mut bytes).map_err(|e| SecureError::Random(e.to_string()))?;
    Ok(bytes.iter().map(|b| format!("{b:02x}")).collect())
}

/// A DNS name or an IP address, as a certificate's subject alternative name takes it.
fn check_host(h: &str) -> Result<(), SecureError> {
    let bad = |why| Err(SecureError::BadHost { host: h.to_owned(), why });
    if h.parse::<std::net::IpAddr>().is_ok() {
        return Ok(());
    }
    if h.is_empty() || h.len() > 253 {
        return bad("a host name is 1 to 253 characters long");
    }
    let label_ok = |l: &str| {
        !l.is_empty()
            && l.len() <= 63
            && !l.starts_with('-')
            && !l.ends_with('-')
            && l.chars().all(|c| c.is_ascii_alphanumeric() || c == '-')
    };
    if !h.split('.').all(label_ok) {
        return bad("not a DNS name (letters, digits and '-' between dots) nor an IP address");
    }
    Ok(())
}

/// The host and port of a `tls/HOST:PORT` endpoint.
fn parse_listen(endpoint: &str) -> Result<(String, u16), SecureError> {
    let bad =
        |why: &str| SecureError::BadListen { endpoint: endpoint.to_owned(), why: why.to_owned() };
    let parsed: zenoh::config::EndPoint = endpoint.parse().map_err(|e| bad(&format!("{e}")))?;
    if parsed.protocol().as_str() != "tls" {
        return Err(bad("the listener must be TLS: tls/HOST:PORT"));
    }
    let address = parsed.address().as_str().to_owned();
    let (host, port) = address.rsplit_once(':').ok_or_else(|| bad("no :PORT"))?;
    let port = port.parse::<u16>().map_err(|_| bad("the port is not a number"))?;
    let host = host.trim_start_matches('[').trim_end_matches(']').to_owned();
    Ok((host, port))
}

/// An IPv6 address in brackets, as an endpoint writes it.
fn bracket(host: &str) -> String {
    if host.contains(':') {
        format!("[{host}]")
    } else {
        host.to_owned()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hosts_and_listeners_are_checked_with_the_option_named() {
        assert!(check_host("race.example.org").is_ok() && check_host("::1").is_ok());
        let err = check_host("not a host").unwrap_err().to_string();
        assert!(err.contains("--host") && err.contains("not a host"), "{err}");
        assert_eq!(parse_listen("tls/127.0.0.1:7447").unwrap(), ("127.0.0.1".into(), 7447));
        assert_eq!(parse_listen("tls/[::]:7000").unwrap(), ("::".into(), 7000));
        let err = parse_listen("tcp/127.0.0.1:7447").unwrap_err().to_string();
        assert!(err.contains("--listen") && err.contains("TLS"), "{err}");
    }

    #[test]
    fn passwords_are_long_random_and_dictionary_safe() {
        let (a, b) = (password().unwrap(), password().unwrap());
        assert_ne!(a, b);
        assert_eq!(a.len(), 48);
        assert!(a.chars().all(|c| c.is_ascii_hexdigit()));
    }
}
