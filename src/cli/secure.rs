//! `pitwall secure init`: the CA, the server's certificate, the Zenoh accounts (passwords, or
//! client certificates), the access control and every party's Zenoh configuration for one
//! race, in one folder (see `pitwall::secure`).

use std::path::PathBuf;

use anyhow::{Context, Result};

use pitwall::proto::{CarId, KeyError, RaceId};
use pitwall::race::run_dir::default_race_id;
use pitwall::scenario::load_scenario;
use pitwall::secure::{self, Auth, InitOptions, DEFAULT_HOSTS, DEFAULT_LISTEN};

/// The flags of `pitwall secure`.
#[derive(clap::Args)]
pub struct SecureArgs {
    #[command(subcommand)]
    command: SecureCommand,
}

#[derive(clap::Subcommand)]
enum SecureCommand {
    /// Write a race's TLS certificates, Zenoh accounts (one per car, one read-only viewer;
    /// passwords or client certificates), access control, server.json5, one agent-<car>.json5
    /// per car and a README.txt saying which file goes to whom. Secrets are written 0600; the
    /// CA's key is never written.
    Init(InitArgs),
}

/// The flags of `pitwall secure init`.
#[derive(clap::Args)]
struct InitArgs {
    /// The scenario of the race (its cars become the accounts).
    scenario: PathBuf,
    /// The folder to write (created; must not exist or be empty).
    #[arg(long)]
    out: PathBuf,
    /// A host name or address agents connect to, for the server's certificate
    /// (repeatable) [default: localhost and 127.0.0.1].
    #[arg(long = "host", value_name = "NAME")]
    hosts: Vec<String>,
    /// The race id the server will run (default: <scenario name>-<seed>, as the server's).
    #[arg(long, value_name = "ID")]
    race: Option<String>,
    /// The server's TLS listener written into server.json5; agents connect to its address
    /// (or, for 0.0.0.0 or [::], to the first --host).
    #[arg(long, value_name = "ENDPOINT", default_value = DEFAULT_LISTEN)]
    listen: String,
    /// How each account proves itself: a Zenoh user/password, or a client certificate signed
    /// by the race's CA (mutual TLS; no passwords at all).
    #[arg(long, value_enum, value_name = "MODE", default_value_t = Auth::Password)]
    auth: Auth,
}

/// The flags, with the scenario loaded for its cars and its default race id.
impl TryFrom<&InitArgs> for InitOptions {
    type Error = anyhow::Error;

    fn try_from(args: &InitArgs) -> Result<InitOptions> {
        let s = load_scenario(&args.scenario)?;
        let race = args.race.clone().unwrap_or_else(|| default_race_id(&s));
        let race = RaceId::new(race).context("--race")?;
        let cars = s
            .cars
            .iter()
            .map(|c| Ok((CarId::new(c.id.as_str())?, c.credential.is_some())))
            .collect::<Result<Vec<_>, KeyError>>()?;
        let hosts = if args.hosts.is_empty() {
            DEFAULT_HOSTS.iter().map(|h| h.to_string()).collect()
        } else {
            args.hosts.clone()
        };
        let (listen, scenario) = (args.listen.clone(), args.scenario.clone());
        Ok(InitOptions { race, cars, hosts, listen, scenario, auth: args.auth })
    }
}

/// `pitwall secure ...`.
pub fn run(args: SecureArgs) -> Result<()> {
    match args.command {
        SecureCommand::Init(args) => {
            let opts = InitOptions::try_from(&args)?;
            let written = secure::init(&opts, &args.out)?;
            eprintln!("race {}: wrote {}", opts.race, written.dir.display());
            for (file, to) in &written.files {
                eprintln!("  {file:<18} to {to}");
            }
            eprintln!("agents connect to {}; see README.txt there", written.connect);
            Ok(())
        }
    }
}
