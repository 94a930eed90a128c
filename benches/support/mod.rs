//! What the networked benches share: paths in the repository, knobs from the environment, and
//! the fields they race (every car on one agent profile, `nmpc-paper` unless said, contact
//! `ghost`).

use std::num::NonZeroUsize;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};

use pitwall::scenario::CarEntry;
use pitwall::server::launch::{agent_args, agent_groups};
use pitwall::server::ServerOptions;

/// A path in the repository, as a string for a command line or a scenario.
pub fn repo(rel: &str) -> String {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(rel).display().to_string()
}

/// A positive number from the environment variable `name`, else `default`.
pub fn env_f64(name: &str, default: f64) -> f64 {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .filter(|v: &f64| *v > 0.0)
        .unwrap_or(default)
}

/// `dir/<name>.toml`: `cars` `nmpc-paper` cars `car0`, `car1`, ... on `track` (a path in the
/// repo) with contact `ghost`, the race's own keys in `race_keys` and more `[rules]` in
/// `rules_keys`.
pub fn ghost_field(
    dir: &Path,
    name: &str,
    track: &str,
    cars: usize,
    race_keys: &str,
    rules_keys: &str,
) -> PathBuf {
    let field = Field { profile: "agents/nmpc-paper.toml", tables: "" };
    field.write(dir, name, track, cars, race_keys, rules_keys)
}

/// A field of cars on one profile, with contact `ghost`.
pub struct Field<'a> {
    /// The agent profile of every car (a path in the repo).
    pub profile: &'a str,
    /// More tables of the scenario (e.g. `[sensors.lidar]`), after `[rules]`.
    pub tables: &'a str,
}

impl Field<'_> {
    /// `dir/<name>.toml`: `cars` cars `car0`, `car1`, ... on `track` (a path in the repo),
    /// the race's own keys in `race_keys` and more `[rules]` in `rules_keys`.
    pub fn write(
        &self,
        dir: &Path,
        name: &str,
        track: &str,
        cars: usize,
        race_keys: &str,
        rules_keys: &str,
    ) -> PathBuf {
        std::fs::create_dir_all(dir).expect("a folder for the race");
        let mut text = format!(
            "name = \"{name}\"\ntrack = {:?}\n{race_keys}\n\n[rules]\ncontact = \"ghost\"\n{rules_keys}\n{}",
            repo(track),
            self.tables
        );
        for i in 0..cars {
            text += &format!("\n[[cars]]\nid = \"car{i}\"\nprofile = {:?}\n", repo(self.profile));
        }
        let path = dir.join(format!("{name}.toml"));
        std::fs::write(&path, text).expect("writing the scenario");
        path
    }
}

/// Starts the agents of `cars` (`processes` of them, none: one a car) once the server listens,
/// as its `on_ready`; the children are returned, for the bench to kill. (`soak` includes this
/// module and races in process.)
#[allow(dead_code)]
pub fn agents_on_ready(
    opts: &mut ServerOptions,
    race: String,
    endpoint: String,
    cars: Vec<CarEntry>,
    processes: usize,
) -> Arc<Mutex<Vec<Child>>> {
    let agents: Arc<Mutex<Vec<Child>>> = Arc::default();
    let a = agents.clone();
    opts.on_ready = Some(Box::new(move || {
        for group in agent_groups(cars.len(), NonZeroUsize::new(processes)) {
            let child = Command::new(env!("CARGO_BIN_EXE_pitwall"))
                .args(agent_args(&race, &endpoint, &cars[group]))
                .args(["--no-multicast-scouting", "--lease-ms", "1000"])
                .stdin(Stdio::null())
                .stdout(Stdio::null())
                .stderr(Stdio::null())
                .spawn()
                .expect("starting an agent");
            a.lock().unwrap().push(child);
        }
    }));
    agents
}
