//! `pitwall race`: the scenario's cars raced against each other, in this process (lockstep,
//! no network) or networked (a server and agent processes of this binary over Zenoh); then the
//! run folder's report and record. `pitwall sysid record` races through here too.

use std::num::NonZeroUsize;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};

use pitwall::race;
use pitwall::scenario::{load_scenario, Scenario};
use pitwall::server::launch;

use super::common::{after_race, DbArgs};
use super::view::{launch_watched, RaceViewArgs};

/// The flags of `pitwall race`.
#[derive(clap::Args)]
pub struct RaceArgs {
    /// Scenario TOML (default: the paper's track 1 with obstacles, built in).
    scenario: Option<PathBuf>,
    /// The run folder, which must not exist or be empty (default: runs/<race id>/, with
    /// a suffix -2, -3, ... on the default id when that folder exists).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Run every car's controller in this process, lockstep, without a network.
    #[arg(long)]
    in_process: bool,
    /// Split the cars over K agent processes (default: one per car). A process steps its
    /// cars on one thread per core: for a field bigger than the machine's cores, K = the
    /// number of cores races fastest.
    #[arg(long, value_name = "K")]
    agent_processes: Option<NonZeroUsize>,
    /// With --in-process: step the cars' controllers on N threads (default: one per core).
    /// The results are the same for any N.
    #[arg(long, value_name = "N")]
    threads: Option<NonZeroUsize>,
    /// The race id, `[A-Za-z0-9_-]+` (default: <scenario name>-<seed>).
    #[arg(long)]
    race_id: Option<String>,
    #[command(flatten)]
    db: DbArgs,
    #[command(flatten)]
    watch: RaceViewArgs,
}

/// Where a race's controllers run.
#[derive(Debug, Clone, Copy)]
pub enum Layout {
    /// In this process, lockstep, without a network (`--in-process`), the controllers
    /// stepped on this many threads (`--threads`).
    InProcess(usize),
    /// In agent processes over Zenoh: one per car, or the cars split over K
    /// (`--agent-processes K`).
    Networked(Option<NonZeroUsize>),
}

impl Layout {
    /// From `--in-process`, `--threads` and `--agent-processes`: the first two go together,
    /// the last excludes them.
    fn of(
        in_process: bool,
        threads: Option<NonZeroUsize>,
        agent_processes: Option<NonZeroUsize>,
    ) -> Result<Layout> {
        match (in_process, agent_processes) {
            (true, Some(_)) => {
                bail!("--agent-processes splits the networked race's cars: leave out --in-process")
            }
            (true, None) => Ok(Layout::InProcess(threads.map_or_else(cores, NonZeroUsize::get))),
            (false, _) if threads.is_some() => bail!(
                "--threads steps an in-process race's cars: add --in-process (a networked \
                 race's agents step their cars on one thread per core already)"
            ),
            (false, k) => Ok(Layout::Networked(k)),
        }
    }
}

/// A race to run: where its scenario comes from, where its run folder goes, how it runs.
pub struct Race {
    /// The scenario file; `None`: the built-in one.
    pub path: Option<PathBuf>,
    /// The run folder (default: runs/<race id>/).
    pub out: Option<PathBuf>,
    pub layout: Layout,
    pub race_id: Option<String>,
    pub db: DbArgs,
    pub watch: RaceViewArgs,
}

/// The flags, checked against each other.
impl TryFrom<RaceArgs> for Race {
    type Error = anyhow::Error;

    fn try_from(args: RaceArgs) -> Result<Race> {
        args.watch.check(args.in_process)?;
        Ok(Race {
            layout: Layout::of(args.in_process, args.threads, args.agent_processes)?,
            path: args.scenario,
            out: args.out,
            race_id: args.race_id,
            db: args.db,
            watch: args.watch,
        })
    }
}

/// `pitwall race`.
pub fn run(args: RaceArgs) -> Result<()> {
    let race = Race::try_from(args)?;
    let scenario = super::load(race.path.as_deref())?;
    race.run(&scenario).map(|_| ())
}

impl Race {
    /// Runs the race of `scenario` (read from `self.path`, or built in) and returns its run
    /// folder. The report and the record follow every race that got as far as its run folder,
    /// also an aborted or failed one (from what the folder holds); a folder that held another
    /// race before is left alone.
    pub fn run(&self, scenario: &Scenario) -> Result<PathBuf> {
        let (race_id, dir) =
            race::run_folder(scenario, self.race_id.as_deref(), self.out.as_deref())?;
        let taken = dir.join("race.json").exists();
        let outcome = match self.layout {
            Layout::InProcess(threads) => in_process(scenario, &race_id, &dir, threads),
            Layout::Networked(k) => self.networked(scenario, &race_id, &dir, k),
        };
        if !taken && dir.join("race.json").exists() {
            after_race(&dir, &self.db);
        }
        outcome.map(|()| dir)
    }

    /// Without `--in-process`: a server and the agents (one per car, or `agent_processes`) as
    /// child processes.
    fn networked(
        &self,
        scenario: &Scenario,
        race_id: &str,
        dir: &Path,
        agent_processes: Option<NonZeroUsize>,
    ) -> Result<()> {
        let exe = std::env::current_exe()
            .context("finding the pitwall binary to start the server and agents")?;
        eprintln!(
            "race {race_id}: {} on {}, {} laps, {} cars, {}, networked",
            scenario.name,
            scenario.track.name(),
            scenario.laps,
            scenario.cars.len(),
            scenario.clock.name()
        );
        // A built-in scenario is written out for the children, and removed afterwards.
        let scratch = std::env::temp_dir().join(format!("pitwall-race-{}", std::process::id()));
        let (scenario_path, materialized) = match &self.path {
            Some(p) => (p.to_owned(), None),
            None => {
                let p = launch::materialize_builtin(scenario, &scratch)?;
                // Loaded again from there, so that the agents get the profiles' paths on disk.
                (p.clone(), Some(load_scenario(&p)?))
            }
        };
        let scenario = materialized.as_ref().unwrap_or(scenario);
        let mut l = launch::Launch {
            exe,
            scenario_path,
            race_id: race_id.to_owned(),
            out_dir: dir.to_owned(),
            server_args: Vec::new(),
            agent_processes,
        };
        let outcome: Result<()> = if self.watch.view {
            super::runtime()?.block_on(launch_watched(scenario, l, &self.watch))
        } else {
            if let Some(pace) = self.watch.pace() {
                l.server_args.extend(["--pace".to_owned(), pace.to_string()]);
            }
            let launched = launch::launch(scenario, &l, super::stop_signal());
            super::runtime()?.block_on(launched).map_err(Into::into)
        };
        if self.path.is_none() {
            let _ = std::fs::remove_dir_all(&scratch);
        }
        // An interrupted race still has its (aborted) leaderboard.
        if let Ok(board) = std::fs::read_to_string(dir.join("leaderboard.md")) {
            say!("{board}");
            say!("run folder: {}", dir.display());
        }
        outcome
    }
}

/// The machine's cores (1 if it cannot tell).
pub fn cores() -> usize {
    std::thread::available_parallelism().map_or(1, NonZeroUsize::get)
}

/// `--in-process`: every controller in this process, stepped on `threads` threads.
fn in_process(scenario: &Scenario, race_id: &str, dir: &Path, threads: usize) -> Result<()> {
    eprintln!(
        "race {race_id}: {} on {}, {} laps, {} cars, lockstep, in process, {threads} thread{}",
        scenario.name,
        scenario.track.name(),
        scenario.laps,
        scenario.cars.len(),
        if threads == 1 { "" } else { "s" }
    );
    let results = race::run_in_process_on(scenario, race_id, dir, threads, |p| {
        eprintln!("{}", super::progress_line(p));
    })?;
    say!("{}", race::results::leaderboard_page(&results));
    say!("run folder: {}", dir.display());
    Ok(())
}
