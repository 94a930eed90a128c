//! `pitwall view --race ID`, and the view of `pitwall race --view`: the live view of a race in
//! the browser (see `pitwall::live`), and the pacing that makes a lockstep race watchable (the
//! view flags of `pitwall race` and the pace flag of `pitwall server`).

use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};

use pitwall::live::{self, Ending, View, ViewOptions};
use pitwall::net::{self, loopback_endpoint, Mode, NetArgs, FAST_LEASE_MS};
use pitwall::proto::RaceId;
use pitwall::scenario::Scenario;
use pitwall::server::launch::{self, Launch};

use super::seconds;

/// The flags of `pitwall view`.
#[derive(clap::Args, Debug, Clone)]
pub struct ViewArgs {
    /// The race id the server runs.
    #[arg(long)]
    race: String,
    /// Serve the page on 127.0.0.1:PORT (0: any free port).
    #[arg(long, value_name = "PORT", default_value_t = live::DEFAULT_PORT)]
    view_port: u16,
    /// After the end of the race, stay up this long (s) so that a browser gets the last state.
    #[arg(long, value_name = "S", default_value_t = live::DEFAULT_LINGER.as_secs_f64())]
    linger_s: f64,
    /// Give up if the server and its race cannot be reached within this long (s).
    #[arg(long, value_name = "S", default_value_t = 30.0)]
    connect_timeout_s: f64,
    #[command(flatten)]
    net: NetArgs,
}

/// The view flags of `pitwall race`.
#[derive(clap::Args, Debug, Clone, Default)]
pub struct RaceViewArgs {
    /// Serve the live view of the race on 127.0.0.1 (see --view-port), and pace a lockstep
    /// race to real time (see --pace).
    #[arg(long)]
    pub view: bool,
    /// The live view's port (0: any free port) [default: 8747].
    #[arg(long, value_name = "PORT")]
    pub view_port: Option<u16>,
    /// Let lockstep race time run at most this many times as fast as wall time (1: real
    /// time); the results do not change [default: 1 with --view, else as fast as the agents
    /// compute].
    #[arg(long, value_name = "X", value_parser = parse_pace)]
    pub pace: Option<f64>,
}

fn parse_pace(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(x) if x.is_finite() && x > 0.0 => Ok(x),
        _ => Err(format!(
            "{s:?} is not a pace: give a positive number (1 = real time, 2 = twice as fast)"
        )),
    }
}

/// The flags of `pitwall server` that pace it: `--pace X` (parsed as `race --pace` is).
#[derive(clap::Args, Debug, Clone, Default)]
pub struct PaceArgs {
    /// Let lockstep race time run at most this many times as fast as wall time (1: real
    /// time), for a race people watch; the results do not change [default: as fast as the
    /// agents compute].
    #[arg(long, value_name = "X", value_parser = parse_pace)]
    pub pace: Option<f64>,
}

impl RaceViewArgs {
    /// Refuses flags that mean nothing for this race.
    pub fn check(&self, in_process: bool) -> Result<()> {
        if in_process && (self.view || self.pace.is_some()) {
            bail!("--view and --pace watch the networked race: leave out --in-process");
        }
        if !self.view && self.view_port.is_some() {
            bail!("--view-port is the port of --view: give --view too");
        }
        Ok(())
    }

    /// The pace the server gets: the flag, else real time with --view.
    pub fn pace(&self) -> Option<f64> {
        self.pace.or(self.view.then_some(1.0))
    }
}

/// The flags of `pitwall view` but the port, checked.
impl TryFrom<ViewArgs> for ViewOptions {
    type Error = anyhow::Error;

    fn try_from(args: ViewArgs) -> Result<ViewOptions> {
        Ok(ViewOptions {
            race: RaceId::new(args.race.as_str()).context("--race")?,
            net: args.net,
            connect_within: seconds("--connect-timeout-s", args.connect_timeout_s)?,
            linger: seconds("--linger-s", args.linger_s)?,
        })
    }
}

/// `pitwall view`: serves the view of race `--race` until it is over (and `--linger-s`), the
/// server goes away, or ctrl-c.
pub fn run(args: ViewArgs) -> Result<()> {
    let port = args.view_port;
    let opts = ViewOptions::try_from(args)?;
    let race = opts.race.clone();
    let ending = super::runtime()?.block_on(async {
        let view = View::bind(port).await?;
        eprintln!("live view: {}", view.url());
        view.run(opts, super::stop_signal()).await
    })?;
    match ending {
        Ending::RaceOver => eprintln!("race {race}: over; the view is closed"),
        Ending::Stopped => eprintln!("race {race}: the view was stopped"),
        Ending::ServerGone => {
            bail!("race {race}: the server went away before the end of the race")
        }
    }
    Ok(())
}

/// `pitwall race --view`: the race launched as without it, the server paced, and the view in
/// this process beside the launcher. The view's session listens on a loopback port of its own
/// before the server starts, and the server connects to it (`--connect`): so the view is
/// there from the first tick, and no one knocks on a port that is not open yet.
pub async fn launch_watched(
    scenario: &Scenario,
    mut l: Launch,
    watch: &RaceViewArgs,
) -> Result<()> {
    let view = View::bind(watch.view_port.unwrap_or(live::DEFAULT_PORT)).await?;
    let endpoint = loopback_endpoint(net::free_loopback_port()?);
    let net = NetArgs {
        mode: Some(Mode::Router),
        listen: vec![endpoint.clone()],
        no_multicast_scouting: true,
        lease_ms: Some(FAST_LEASE_MS),
        ..NetArgs::default()
    };
    let opts = ViewOptions {
        race: RaceId::new(l.race_id.as_str())?,
        net,
        // The server loads its scenario before it connects: as long as the launcher waits.
        connect_within: Duration::from_secs(60),
        linger: live::DEFAULT_LINGER,
    };
    let session = live::open(&opts.race, &opts.net, Instant::now() + opts.connect_within).await?;
    eprintln!("live view: {}", view.url());
    if let Some(pace) = watch.pace() {
        l.server_args.extend(["--pace".to_owned(), pace.to_string()]);
    }
    l.server_args.extend(["--connect".to_owned(), endpoint]);
    let mut viewing = tokio::spawn(view.run_on(session, opts, super::stop_signal()));
    let raced = launch::launch(scenario, &l, super::stop_signal()).await;
    if raced.is_ok() {
        // The view saw the end; it lingers, then stops.
        match tokio::time::timeout(live::DEFAULT_LINGER + Duration::from_secs(10), &mut viewing)
            .await
        {
            Ok(Ok(Err(e))) => eprintln!("live view: {e}"),
            Ok(_) => {}
            Err(_) => viewing.abort(),
        }
    } else {
        viewing.abort();
    }
    Ok(raced?)
}
