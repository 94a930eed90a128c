//! `pitwall server`: hosts one race over Zenoh (the world and the clock, the agents' commands
//! in), writes the run folder, prints the leaderboard.

use std::path::PathBuf;

use anyhow::{bail, Result};

use pitwall::net::NetArgs;
use pitwall::proto::RaceId;
use pitwall::race;
use pitwall::scenario::Scenario;
use pitwall::server::{self, launch, ServerOptions};

use super::view::PaceArgs;

/// The flags of `pitwall server`.
#[derive(clap::Args)]
pub struct ServerArgs {
    /// Scenario TOML (default: the paper's track 1 with obstacles, built in).
    scenario: Option<PathBuf>,
    /// The run folder, which must not exist or be empty (default: runs/<race id>/).
    #[arg(long)]
    out: Option<PathBuf>,
    /// The race id agents join with `--race` (default: <scenario name>-<seed>).
    #[arg(long)]
    race_id: Option<String>,
    /// Start without the cars that have no agent after this long (s); they are retired.
    #[arg(long, value_name = "S", default_value_t = 60.0)]
    join_timeout_s: f64,
    /// Hold a car whose agent is lost this long (s) after the agent was last heard from, then
    /// retire it (agent_lost). Keep it at least the lease (--lease-ms, default 1000 ms).
    #[arg(long, value_name = "S", default_value_t = 2.0)]
    lost_grace_s: f64,
    /// Race with this seed instead of the scenario's `seed` (the run folder's scenario.toml
    /// records it).
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u64).range(..=i64::MAX as u64))]
    seed: Option<u64>,
    #[command(flatten)]
    pace: PaceArgs,
    #[command(flatten)]
    net: NetArgs,
}

/// The flags made into what `server::run` takes: the scenario (loaded here: the options' race
/// id and run folder come from it), the options, and the endpoints the ready line names.
struct Hosted {
    scenario: Scenario,
    options: ServerOptions,
    listen: Vec<String>,
}

/// The flags checked, the scenario loaded, its race id and run folder chosen.
impl TryFrom<ServerArgs> for Hosted {
    type Error = anyhow::Error;

    fn try_from(args: ServerArgs) -> Result<Hosted> {
        let join_timeout = super::seconds("--join-timeout-s", args.join_timeout_s)?;
        let lost_grace = super::seconds("--lost-grace-s", args.lost_grace_s)?;
        let mut scenario = super::load(args.scenario.as_deref())?;
        if let Some(seed) = args.seed {
            scenario = scenario.with_seed(seed);
        }
        let (id, dir) = race::run_folder(&scenario, args.race_id.as_deref(), args.out.as_deref())?;
        let listen = args.net.router_listen()?;
        let mut options = ServerOptions::new(RaceId::new(id)?, dir, args.net);
        (options.join_timeout, options.lost_grace, options.pace) =
            (join_timeout, lost_grace, args.pace.pace);
        Ok(Hosted { scenario, options, listen })
    }
}

/// `pitwall server`.
pub fn run(args: ServerArgs) -> Result<()> {
    let Hosted { scenario, mut options, listen } = Hosted::try_from(args)?;
    let (id, dir) = (options.race_id.to_string(), options.out_dir.clone());
    let ready = launch::ready_line(&id, &listen);
    options.on_ready = Some(Box::new(move || eprintln!("{ready}")));
    let (start_id, cars) = (id.clone(), scenario.cars.len());
    options.on_start =
        Some(Box::new(move |n| eprintln!("race {start_id}: started with {n} of {cars} cars")));
    options.progress =
        Some(Box::new(|p: &race::Progress| eprintln!("{}", super::progress_line(p))));
    eprintln!(
        "race {id}: {} on {}, {} laps, {} cars ({}), {}; opening {}",
        scenario.name,
        scenario.track.name(),
        scenario.laps,
        scenario.cars.len(),
        scenario.cars.iter().map(|c| c.id.as_str()).collect::<Vec<_>>().join(", "),
        scenario.clock.name(),
        listen.join(", ")
    );
    for endpoint in pitwall::net::exposure::plain_and_reachable(&listen) {
        tracing::warn!(
            "listening on {endpoint} without TLS: anyone who reaches it can watch the race, \
             publish fake ticks or events and answer `info` (commands stay signed); \
             `pitwall secure init` sets up TLS and access control"
        );
    }
    let results =
        super::runtime()?.block_on(server::run(&scenario, options, super::stop_signal()))?;
    say!("{}", race::results::leaderboard_page(&results));
    eprintln!("run folder: {}", dir.display());
    if results.aborted {
        bail!(
            "race {id} was stopped before its end; the run folder has the standings of that moment"
        );
    }
    Ok(())
}
