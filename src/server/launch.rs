//! The one-command race (`pitwall race`): a server and one agent per car (or the cars split
//! over K agent processes, `--agent-processes K`), each a child process of this same binary,
//! on a loopback endpoint with a free port.
//!
//! Real processes rather than tasks, so that the race a user starts with one command is the
//! race several machines would run: the same wire, the same clock, the same failure modes.
//! Children are killed if the launcher fails or is dropped (`kill_on_drop`); on ctrl-c the
//! terminal signals the whole process group, so the server aborts the race and writes its run
//! folder, and the launcher only cleans up what is left. On Linux a launcher that dies
//! without cleaning up (SIGKILL) takes them with it: each child gets SIGTERM when it does
//! (see [`dies_with_launcher`]), and the server aborts the race as on ctrl-c.

use std::ffi::OsString;
use std::future::Future;
use std::num::NonZeroUsize;
use std::ops::Range;
use std::path::{Path, PathBuf};
use std::process::{ExitStatus, Stdio};
use std::time::Duration;

use tokio::io::{AsyncBufReadExt, BufReader};
use tokio::process::{Child, Command};

use crate::net::{self, loopback_endpoint, NetError, FAST_LEASE_MS};
use crate::scenario::{CarEntry, Scenario};

/// The environment variable an agent reads `CAR=SECRET` lines from: the launcher passes
/// credentials there rather than on the command line, which any user can read in `ps`.
pub const CREDENTIALS_ENV: &str = "PITWALL_CREDENTIALS";

/// How long the launcher waits for children to exit on their own before it kills them.
const EXIT_WITHIN: Duration = Duration::from_secs(5);
/// How long the launcher waits for the server's ready line (it loads the scenario first).
const READY_WITHIN: Duration = Duration::from_secs(60);

/// The line `pitwall server` prints on stderr once it listens (see
/// [`super::ServerOptions::on_ready`]): the launcher, and the tests, start the agents when
/// they read it instead of letting them knock on a port that is not open yet.
pub fn ready_line(race_id: &str, endpoints: &[String]) -> String {
    format!("race {race_id}: ready on {}", endpoints.join(", "))
}

/// Whether `line` is the ready line of race `race_id`.
pub fn is_ready_line(line: &str, race_id: &str) -> bool {
    line.strip_prefix("race ")
        .and_then(|l| l.strip_prefix(race_id))
        .is_some_and(|l| l.starts_with(": ready on "))
}

/// What to launch.
#[derive(Debug, Clone)]
pub struct Launch {
    /// The `pitwall` binary (`std::env::current_exe()`).
    pub exe: PathBuf,
    /// A scenario file the children can read (see [`materialize_builtin`]).
    pub scenario_path: PathBuf,
    pub race_id: String,
    pub out_dir: PathBuf,
    /// More flags for `pitwall server` (e.g. `--join-timeout-s 30`).
    pub server_args: Vec<String>,
    /// How many agent processes drive the cars (see [`agent_groups`]); `None`: one per car.
    pub agent_processes: Option<NonZeroUsize>,
}

/// The scenario's cars (by index) split over `processes` agent processes, in the scenario's
/// order, the groups' sizes differing by one at most; never more processes than cars, and
/// `None` gives one process per car. An agent with several cars steps them on one thread per
/// core, so on a small machine a big field races faster in one process per core than in one
/// per car (see the README's throughput section).
pub fn agent_groups(cars: usize, processes: Option<NonZeroUsize>) -> Vec<Range<usize>> {
    let k = processes.map_or(cars, |p| p.get().min(cars));
    (0..k).map(|i| i * cars / k..(i + 1) * cars / k).collect()
}

/// The arguments of one `pitwall agent` process of race `race` that drives `cars`, connecting
/// to `endpoint` (Zenoh's other flags go after them).
pub fn agent_args(race: &str, endpoint: &str, cars: &[CarEntry]) -> Vec<OsString> {
    let mut args: Vec<OsString> =
        ["agent", "--race", race, "--connect", endpoint].map(OsString::from).into();
    for car in cars {
        args.extend([
            "--car".into(),
            car.id.clone().into(),
            "--profile".into(),
            car.profile_path.clone().into(),
        ]);
    }
    args
}

#[derive(Debug, thiserror::Error)]
pub enum LaunchError {
    #[error(transparent)]
    Net(#[from] NetError),
    #[error("starting {what}: {error}")]
    Spawn { what: String, error: std::io::Error },
    #[error("waiting for {what}: {error}")]
    Wait { what: String, error: std::io::Error },
    #[error("the server exited with {0} (its error is above)")]
    ServerFailed(ExitStatus),
    #[error("the server did not report ready within {0:?}")]
    NotReady(Duration),
    #[error("interrupted; the server was stopped")]
    Interrupted,
    #[error("writing the built-in scenario's files to {}: {error}", path.display())]
    Materialize { path: PathBuf, error: std::io::Error },
}

/// The children of one race; killed when dropped, whatever state they are in.
struct Children {
    server: Child,
    /// Each agent process with the ids of its cars (`a` or `a,b,c`).
    agents: Vec<(String, Child)>,
    /// The tasks that forward the children's stderr lines: awaited at the end, so that a
    /// child's last lines (an agent's exit report) are printed before the launcher returns.
    forwarders: Vec<tokio::task::JoinHandle<()>>,
}

impl Children {
    /// Waits a little for every agent to exit, then kills the rest.
    async fn reap_agents(&mut self) {
        for (cars, child) in &mut self.agents {
            match tokio::time::timeout(EXIT_WITHIN, child.wait()).await {
                Ok(Ok(status)) if !status.success() => {
                    eprintln!("agent {cars} exited with {status}");
                }
                Ok(_) => {}
                Err(_) => {
                    eprintln!("agent {cars} did not exit; killing it");
                    let _ = child.kill().await;
                }
            }
        }
        for forwarder in self.forwarders.drain(..) {
            // A child that exited has closed its stderr; the wait is for its last lines.
            let _ = tokio::time::timeout(EXIT_WITHIN, forwarder).await;
        }
    }
}

/// Asks Linux to send the child SIGTERM when the thread that started it ends: the launcher's
/// main thread, which runs [`launch`] to its end, so when the launcher dies. Without it a
/// launcher that is SIGKILLed (a test's cleanup, the OOM killer) would leave its server and
/// agents racing on, orphans. A launcher already gone by the time the child runs (the child
/// then has another parent) makes the child exit at once.
fn dies_with_launcher(command: &mut Command) {
    #[cfg(target_os = "linux")]
    {
        let launcher = std::process::id();
        // SAFETY: between fork and exec the closure only makes two system calls and
        // `_exit`, all async-signal-safe; it allocates nothing and touches no lock.
        unsafe {
            command.pre_exec(move || {
                if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM) != 0 {
                    return Err(std::io::Error::last_os_error());
                }
                if libc::getppid() as u32 != launcher {
                    libc::_exit(1);
                }
                Ok(())
            });
        }
    }
    #[cfg(not(target_os = "linux"))]
    let _ = command;
}

/// Runs the race: starts the server and one agent per car, forwards the agents' messages to
/// stderr prefixed with their car, waits for the server to finish. `shutdown` (ctrl-c) stops
/// the server if it is still running a few seconds later.
pub async fn launch(
    scenario: &Scenario,
    l: &Launch,
    shutdown: impl Future<Output = ()>,
) -> Result<(), LaunchError> {
    let port = net::free_loopback_port()?;
    let endpoint = loopback_endpoint(port);
    let lease = FAST_LEASE_MS.to_string();
    let common = ["--no-multicast-scouting", "--lease-ms", lease.as_str()];

    let mut server = Command::new(&l.exe);
    server
        .arg("server")
        .arg(&l.scenario_path)
        .args(["--race-id", &l.race_id, "--listen", &endpoint])
        .arg("--out")
        .arg(&l.out_dir)
        .args(common)
        .args(&l.server_args)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .kill_on_drop(true);
    dies_with_launcher(&mut server);
    let mut server = server
        .spawn()
        .map_err(|error| LaunchError::Spawn { what: "the race server".into(), error })?;
    // The server's lines go through unchanged (its progress), but for its closing "run folder:"
    // line, which the launcher prints itself after the leaderboard; its ready line starts the
    // agents.
    let (ready_tx, ready_rx) = tokio::sync::oneshot::channel();
    let mut forwarders = Vec::new();
    if let Some(err) = server.stderr.take() {
        let race_id = l.race_id.clone();
        forwarders.push(tokio::spawn(async move {
            let mut ready_tx = Some(ready_tx);
            let mut lines = BufReader::new(err).lines();
            while let Ok(Some(line)) = lines.next_line().await {
                if !line.starts_with("run folder: ") {
                    eprintln!("{line}");
                }
                if is_ready_line(&line, &race_id) {
                    if let Some(tx) = ready_tx.take() {
                        let _ = tx.send(());
                    }
                }
            }
        }));
    }
    let mut children = Children { server, agents: Vec::new(), forwarders };
    let mut shutdown = std::pin::pin!(shutdown);
    tokio::select! {
        r = ready_rx => if r.is_err() {
            // The reader ended without the line: the server exited (its error is above).
            let status = children.server.wait().await
                .map_err(|error| LaunchError::Wait { what: "the server".into(), error })?;
            return Err(LaunchError::ServerFailed(status));
        },
        _ = tokio::time::sleep(READY_WITHIN) => return Err(LaunchError::NotReady(READY_WITHIN)),
        _ = &mut shutdown => return Err(LaunchError::Interrupted),
    }

    for group in agent_groups(scenario.cars.len(), l.agent_processes) {
        let cars = &scenario.cars[group];
        let mut agent = Command::new(&l.exe);
        agent
            .args(agent_args(&l.race_id, &endpoint, cars))
            .args(common)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .kill_on_drop(true);
        dies_with_launcher(&mut agent);
        let credentials: Vec<String> = cars
            .iter()
            .filter_map(|car| Some(format!("{}={}", car.id, car.credential.as_ref()?.as_str())))
            .collect();
        if credentials.is_empty() {
            agent.env_remove(CREDENTIALS_ENV);
        } else {
            agent.env(CREDENTIALS_ENV, credentials.join("\n"));
        }
        let ids = cars.iter().map(|c| c.id.as_str()).collect::<Vec<_>>().join(",");
        let mut child = agent.spawn().map_err(|error| LaunchError::Spawn {
            what: format!("the agent of {} {ids}", if cars.len() == 1 { "car" } else { "cars" }),
            error,
        })?;
        if let Some(err) = child.stderr.take() {
            let ids = ids.clone();
            children.forwarders.push(tokio::spawn(async move {
                let mut lines = BufReader::new(err).lines();
                while let Ok(Some(line)) = lines.next_line().await {
                    eprintln!("[{ids}] {line}");
                }
            }));
        }
        children.agents.push((ids, child));
    }
    eprintln!(
        "race {}: {} agent process(es) started for {} car(s), connecting to {endpoint}",
        l.race_id,
        children.agents.len(),
        scenario.cars.len()
    );

    let status = tokio::select! {
        s = children.server.wait() => Some(s),
        _ = &mut shutdown => None,
    };
    let status = match status {
        Some(s) => s.map_err(|error| LaunchError::Wait { what: "the server".into(), error })?,
        None => {
            // The server got the same ctrl-c and is writing its aborted run folder.
            if tokio::time::timeout(EXIT_WITHIN, children.server.wait()).await.is_err() {
                let _ = children.server.kill().await;
            }
            children.reap_agents().await;
            return Err(LaunchError::Interrupted);
        }
    };
    children.reap_agents().await;
    if !status.success() {
        return Err(LaunchError::ServerFailed(status));
    }
    Ok(())
}

/// Writes a built-in scenario (see [`crate::scenario::embedded`]) and the files it names under `dir`,
/// at the same relative places, so that child processes can load it from disk; returns the
/// scenario's path there.
pub fn materialize_builtin(scenario: &Scenario, dir: &Path) -> Result<PathBuf, LaunchError> {
    let write = |rel: &Path, text: &str| -> Result<PathBuf, LaunchError> {
        let path = dir.join(rel);
        let fail = |error| LaunchError::Materialize { path: path.clone(), error };
        if let Some(parent) = path.parent() {
            std::fs::create_dir_all(parent).map_err(fail)?;
        }
        std::fs::write(&path, text).map_err(fail)?;
        Ok(path)
    };
    let embedded = |rel: &Path| {
        crate::scenario::embedded::read(rel)
            .map_err(|error| LaunchError::Materialize { path: rel.to_owned(), error })
    };
    // The scenario first: the other paths go through its folder (`scenarios/../tracks`).
    let path = write(&scenario.path, &scenario.source)?;
    write(&scenario.track_path, &embedded(&scenario.track_path)?)?;
    for car in &scenario.cars {
        write(&car.profile_path, &embedded(&car.profile_path)?)?;
    }
    Ok(path)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn k(n: usize) -> Option<NonZeroUsize> {
        NonZeroUsize::new(n)
    }

    #[test]
    fn agent_groups_cover_every_car_once_in_order_and_evenly() {
        assert_eq!(agent_groups(3, None), [0..1, 1..2, 2..3]);
        assert_eq!(agent_groups(16, k(2)), [0..8, 8..16]);
        assert_eq!(agent_groups(4, k(3)), [0..1, 1..2, 2..4]);
        // Never more processes than cars.
        assert_eq!(agent_groups(2, k(5)), [0..1, 1..2]);
        assert_eq!(agent_groups(0, None), Vec::<Range<usize>>::new());
        for cars in 1..40 {
            for p in 1..10 {
                let groups = agent_groups(cars, k(p));
                assert_eq!(groups.len(), p.min(cars));
                let flat: Vec<usize> = groups.iter().cloned().flatten().collect();
                assert_eq!(flat, (0..cars).collect::<Vec<_>>());
                let sizes = groups.iter().map(|g| g.len());
                assert!(sizes.clone().max().unwrap() - sizes.min().unwrap() <= 1);
            }
        }
    }
}
