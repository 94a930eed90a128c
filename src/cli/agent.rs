//! `pitwall agent`: drives one or more cars of a race over Zenoh (state in, command out), then
//! says how each car ended; exit status 3 when the server went away before the end.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{bail, Context, Result};

use pitwall::agent::{self, AgentCar, AgentOptions, Ending};
use pitwall::net::NetArgs;
use pitwall::proto::{CarId, CarStatus, RaceId};
use pitwall::server::launch;

/// The flags of `pitwall agent`.
#[derive(clap::Args)]
pub struct AgentArgs {
    /// The race id the server runs.
    #[arg(long)]
    race: String,
    /// A car to drive (repeatable; the n-th --car runs the n-th --profile).
    #[arg(long = "car", value_name = "CAR", required = true)]
    cars: Vec<String>,
    /// The agent profile of the car given at the same position.
    #[arg(long = "profile", value_name = "FILE", required = true)]
    profiles: Vec<PathBuf>,
    /// A car's credential, if its scenario sets one (repeatable). Also read from the
    /// environment variable PITWALL_CREDENTIALS, one CAR=SECRET per line, which other
    /// users cannot read the way they can read a command line.
    #[arg(long = "credential", value_name = "CAR=SECRET")]
    credentials: Vec<String>,
    /// Give up if the server and its race cannot be reached within this long (s).
    #[arg(long, value_name = "S", default_value_t = 30.0)]
    connect_timeout_s: f64,
    /// Test knob: busy-wait this long (ms) in every controller step, to make the agent
    /// deterministically slower (e.g. slower than Ts in a realtime race).
    #[arg(long, value_name = "MS", default_value_t = 0.0)]
    extra_compute_ms: f64,
    /// If the server goes away before the end of the race, wait this long (s) for it to
    /// come back, then join its race again [default: stop at once].
    #[arg(long, value_name = "S")]
    wait_for_server_s: Option<f64>,
    #[command(flatten)]
    net: NetArgs,
}

/// The flags checked: durations, one profile per car, ids, credentials (of the flags, then of
/// PITWALL_CREDENTIALS).
impl TryFrom<AgentArgs> for AgentOptions {
    type Error = anyhow::Error;

    fn try_from(args: AgentArgs) -> Result<AgentOptions> {
        let connect_within = super::seconds("--connect-timeout-s", args.connect_timeout_s)?;
        let extra_compute = super::seconds("--extra-compute-ms", args.extra_compute_ms / 1e3)?;
        let wait_for_server =
            args.wait_for_server_s.map(|s| super::seconds("--wait-for-server-s", s)).transpose()?;
        let (cars, profiles) = (args.cars, args.profiles);
        if cars.len() != profiles.len() {
            bail!(
                "give one --profile per --car, in the same order (got {} cars and {} profiles)",
                cars.len(),
                profiles.len()
            );
        }
        let race = RaceId::new(args.race).context("--race")?;
        let creds = credentials(&args.credentials)?;
        for f in &args.credentials {
            let car = f.split_once('=').map_or(f.as_str(), |(c, _)| c);
            if !cars.iter().any(|c| c == car) {
                bail!("--credential names car {car:?}, which this agent does not drive");
            }
        }
        let cars = cars
            .iter()
            .zip(profiles)
            .map(|(c, profile)| {
                let credential = creds.iter().find(|(car, _)| car == c).map(|(_, s)| s.clone());
                let car = CarId::new(c.as_str()).with_context(|| format!("--car {c:?}"))?;
                Ok(AgentCar { car, profile, credential })
            })
            .collect::<Result<Vec<_>>>()?;
        let net = args.net;
        Ok(AgentOptions { race, cars, net, connect_within, extra_compute, wait_for_server })
    }
}

/// `CAR=SECRET` pairs from the flags, then from PITWALL_CREDENTIALS (flags win).
fn credentials(flags: &[String]) -> Result<Vec<(String, String)>> {
    let mut out = Vec::new();
    for f in flags {
        let (car, secret) = f
            .split_once('=')
            .with_context(|| format!("--credential {f:?}: write it as CAR=SECRET"))?;
        out.push((car.to_owned(), secret.to_owned()));
    }
    if let Ok(env) = std::env::var(launch::CREDENTIALS_ENV) {
        for line in env.lines().filter(|l| !l.trim().is_empty()) {
            let (car, secret) = line.split_once('=').with_context(|| {
                format!("{}: a line is not CAR=SECRET", launch::CREDENTIALS_ENV)
            })?;
            if !out.iter().any(|(c, _)| c == car) {
                out.push((car.to_owned(), secret.to_owned()));
            }
        }
    }
    Ok(out)
}

/// `pitwall agent`: 0 when the race is over or the cars are out, 3 when the server went away.
pub fn run(args: AgentArgs) -> Result<ExitCode> {
    let opts = AgentOptions::try_from(args)?;
    let race_id = opts.race.clone();
    let report = super::runtime()?.block_on(agent::run(opts, super::stop_signal()))?;
    for ((car, status, sent), (planned, ctrv)) in report.cars.iter().zip(&report.predictions) {
        let status = match status {
            Some(CarStatus::Running) | None => "still running".to_owned(),
            Some(CarStatus::Finished) => "finished".to_owned(),
            Some(CarStatus::Retired { reason }) => format!("retired ({reason})"),
        };
        let seen = if planned + ctrv > 0 {
            format!("; other cars predicted {planned} times from their plans, {ctrv} times by CTRV")
        } else {
            String::new()
        };
        eprintln!("car {car}: {status}; {sent} commands sent{seen}");
    }
    eprintln!(
        "{}",
        match report.ending {
            Ending::RaceOver => "the race is over",
            Ending::CarsOut => "all my cars are out of the race",
            Ending::Shutdown => "stopped",
            Ending::ServerGone => "the server is gone before the end of the race; stopping",
        }
    );
    if report.ending == Ending::ServerGone {
        // Not an error of this agent, but not a finished race either: its own exit status.
        eprintln!("race {race_id}: no result for my cars (exit status 3)");
        return Ok(ExitCode::from(3));
    }
    Ok(ExitCode::SUCCESS)
}
