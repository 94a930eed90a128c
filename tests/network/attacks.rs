//! Attacks on a default race (plain TCP, no access control) by a bystander: a Zenoh client
//! with no credential that reaches the router. A `pitwall server` and two `pitwall agent`s
//! race one lap of the paper's track 1 in lockstep, once undisturbed and once attacked:
//!
//! - the hijack: the bystander reads the proof off car `paper`'s commands and publishes, as
//!   soon as each tick appears, a command of its own for it (d = 0, full lock) with the lifted
//!   proof, and a replay of the car's last command re-published for the new tick; every one
//!   is `bad_proof`, and the race is the undisturbed race to the digest;
//! - the join reply: the bystander subscribes to everything of the race and never sees a join
//!   reply or a session key;
//! - the hostile token: the bystander declares `agents/<car>` for a car whose agent was
//!   SIGKILLed; the car is retired `agent_lost` within the grace all the same.
//!
//! Races alone on the machine, as the fault races do (their timing conventions are theirs).

use std::path::Path;
use std::time::{Duration, Instant};

use pitwall::net::{self, free_loopback_port, loopback_endpoint, Mode, NetArgs};
use pitwall::proto::{self, keys, CarId, CarStatus, Command, Event, RaceId, Tick};
use serde_json::Value;
use zenoh::qos::CongestionControl;
use zenoh::Session;

use crate::support::alone;
use crate::support::procs::{self, agent, events, json, scenario, server, standing, Proc};

mod flood;
mod guess;
mod rogue;

const CARS: [(&str, &str); 2] = [("paper", "nmpc-paper.toml"), ("pp", "pure-pursuit.toml")];
const GRACE_S: f64 = 1.0;
const LEASE_MS: &str = "500";
/// As in the fault races: what a loaded machine adds to the grace in wall time.
const WALL_MARGIN_S: f64 = 0.9;

/// A client session on the server's port, as any bystander would open one.
async fn bystander(port: u16) -> Session {
    let config = NetArgs::loopback_client(port).config(Mode::Client).unwrap();
    net::open_with_retry(config, Instant::now() + procs::LIMIT).await.unwrap()
}

/// What the attacker sent, and what it saw.
#[derive(Debug, Default)]
struct Attack {
    /// Commands of its own with a lifted proof, one per tick.
    forged: u64,
    /// The car's last command re-published for a later tick, proof unchanged.
    replayed: u64,
    /// Samples seen on `pitwall/<race>/**`.
    seen: u64,
    /// Samples that were a join reply or carried a session key.
    leaks: Vec<String>,
}

/// The hijack of car `paper` until the race is over, from subscriptions made before any agent
/// started (so that every tick and command is seen).
async fn hijack(session: Session, race: RaceId) -> Attack {
    let car = CarId::new("paper").unwrap();
    let everything = session.declare_subscriber(format!("pitwall/{race}/**")).await.unwrap();
    let ticks = session.declare_subscriber(keys::tick(&race)).await.unwrap();
    let cmds = session.declare_subscriber(keys::cmd(&race, &car)).await.unwrap();
    let events = session.declare_subscriber(keys::events(&race)).await.unwrap();
    // Blocking: not one forged command may be lost on the way, so that the server's count
    // can be compared with this one.
    let publisher = session
        .declare_publisher(keys::cmd(&race, &car))
        .congestion_control(CongestionControl::Block)
        .await
        .unwrap();
    net::wait_for_subscribers(&publisher, procs::LIMIT).await.unwrap();
    let mut attack = Attack::default();
    let mut last: Option<Command> = None;
    let mut newest_tick = None;
    loop {
        tokio::select! {
            s = everything.recv_async() => {
                let s = s.unwrap();
                attack.seen += 1;
                let text = String::from_utf8_lossy(&s.payload().to_bytes()).into_owned();
                let key = s.key_expr().as_str();
                if key.contains("/join/") || text.contains("session_key") {
                    attack.leaks.push(format!("{key}: {text}"));
                }
            }
            c = cmds.recv_async() => {
                // The attacker's own commands come back too: its forgeries are not kept (a
                // replay is the agent's command, proof and all, and may be replayed again).
                if let Ok(c) = net::decode_sample::<Command>(&c.unwrap()) {
                    if c.input != [0.0, FULL_LOCK] && last.as_ref().is_none_or(|l| c.tick > l.tick) {
                        last = Some(c);
                    }
                }
            }
            t = ticks.recv_async() => {
                let t: Tick = net::decode_sample(&t.unwrap()).unwrap();
                if newest_tick.is_some_and(|n| t.tick <= n) {
                    continue;
                }
                newest_tick = Some(t.tick);
                // Every tick in which the car runs: once it has finished, the race goes on
                // for the other car, and a forgery then could arrive after the race is over.
                let running = t.cars.iter().any(|c| c.id == car && c.status == CarStatus::Running);
                let Some(lifted) = last.clone().filter(|_| running) else { continue };
                let mut forged = lifted.clone();
                (forged.tick, forged.input) = (t.tick, [0.0, FULL_LOCK]);
                publisher.put(proto::encode(&forged)).await.unwrap();
                attack.forged += 1;
                // The car's answer to this very tick may have come first: re-sending it as
                // it is would be a duplicate of the agent's own command (§4.3), not a replay.
                if lifted.tick < t.tick {
                    let mut replay = lifted;
                    replay.tick = t.tick;
                    publisher.put(proto::encode(&replay)).await.unwrap();
                    attack.replayed += 1;
                }
            }
            e = events.recv_async() => {
                let e: Event = net::decode_sample(&e.unwrap()).unwrap();
                if e.kind == "race_over" {
                    break;
                }
            }
        }
    }
    attack
}

/// Full lock: the car's steering limit (the plant clamps to it; the protocol admits more).
const FULL_LOCK: f64 = std::f64::consts::FRAC_PI_6;

/// A `pitwall server` for one lap of the two cars (`keys` top-level scenario keys), up and
/// ready, before any agent starts: an attacker can be in place first.
struct Served {
    /// `(car, profile)`, in starting order.
    cars: Vec<(&'static str, &'static str)>,
    race: RaceId,
    port: u16,
    endpoint: String,
    out: std::path::PathBuf,
    server: Proc,
}

impl Served {
    fn new(dir: &Path, name: &str, keys: &str, extra: &[&str]) -> Served {
        Served::of(&scenario(dir, name, keys, &CARS), &CARS, dir, name, extra)
    }

    fn of(
        path: &Path,
        cars: &[(&'static str, &'static str)],
        dir: &Path,
        name: &str,
        extra: &[&str],
    ) -> Served {
        let out = dir.join(format!("run-{name}"));
        let port = free_loopback_port().unwrap();
        let endpoint = loopback_endpoint(port);
        let server = server(path, name, &out, &endpoint, extra);
        let (cars, race) = (cars.to_vec(), RaceId::new(name).unwrap());
        Served { cars, race, port, endpoint, out, server }
    }

    /// The agent of each car (`extra(car)` its flags beyond the race's), to the end of the
    /// race; the server's and agents' success; `results.json` and `wire.json`.
    async fn race(self, extra: impl Fn(&str) -> Vec<String>) -> (Value, Value) {
        let mut agents: Vec<Proc> = self
            .cars
            .iter()
            .map(|(car, profile)| {
                let extra = extra(car);
                let extra: Vec<&str> = extra.iter().map(String::as_str).collect();
                agent(self.race.as_str(), car, profile, &self.endpoint, &extra)
            })
            .collect();
        let mut srv = self.server;
        tokio::task::spawn_blocking(move || {
            srv.succeeds();
            for a in &mut agents {
                a.succeeds();
            }
        })
        .await
        .unwrap();
        (json(&self.out.join("results.json")), json(&self.out.join("wire.json")))
    }
}

/// No flags beyond the race's for any agent.
fn none(_: &str) -> Vec<String> {
    Vec::new()
}

/// One lap of the two cars, undisturbed or hijacked: results, wire counts, the attack.
async fn lap(dir: &Path, name: &str, attacked: bool) -> (Value, Value, Option<Attack>) {
    let served = Served::new(dir, name, "laps = 1\ntime_limit_s = 60", &[]);
    let attacker = match attacked {
        true => Some(tokio::spawn(hijack(bystander(served.port).await, served.race.clone()))),
        false => None,
    };
    // Subscribed and matched before the agents start: the attacker misses nothing.
    if attacked {
        tokio::time::sleep(Duration::from_millis(300)).await;
    }
    let (results, wire) = served.race(none).await;
    let attack = match attacker {
        Some(task) => Some(task.await.unwrap()),
        None => None,
    };
    (results, wire, attack)
}

fn wire_of<'a>(wire: &'a Value, car: &str) -> &'a Value {
    wire["cars"].as_array().unwrap().iter().find(|c| c["car"] == car).unwrap()
}

/// The hijack of the issue, rerun: the lifted proofs and the replays prove nothing, the race
/// is the undisturbed one, and no join reply reaches the bystander.
#[tokio::test(flavor = "multi_thread")]
async fn a_bystander_that_lifts_proofs_and_replays_commands_changes_nothing() {
    let _alone = alone();
    let tmp = tempfile::tempdir().unwrap();
    let (clean, clean_wire, _) = lap(tmp.path(), "clean", false).await;
    let (hit, hit_wire, attack) = lap(tmp.path(), "hijacked", true).await;
    let attack = attack.unwrap();
    eprintln!("attack: {attack:?}");
    assert!(attack.forged > 100 && attack.replayed > 100, "{attack:?}");
    assert_eq!(hit["digest"], clean["digest"], "the attack changed the race");
    for car in ["paper", "pp"] {
        let (a, b) = (standing(&clean, car), standing(&hit, car));
        assert_eq!(a["status"], "finished", "{a}");
        assert_eq!((&a["status"], &a["total_time_s"]), (&b["status"], &b["total_time_s"]), "{b}");
    }
    let w = wire_of(&hit_wire, "paper");
    assert_eq!(w["bad_proof"].as_u64(), Some(attack.forged + attack.replayed), "{w}");
    assert_eq!(wire_of(&clean_wire, "paper")["bad_proof"], 0);
    // Everything of the race reached the bystander but the join replies.
    assert!(attack.seen > 1000, "{attack:?}");
    assert!(attack.leaks.is_empty(), "{:?}", attack.leaks);
}

/// A dead agent's car is retired `agent_lost` within the allowance while a hostile token for
/// it stands: declared again right after the kill, so that the server sees the token come
/// back. The scenario's tick timeout is the grace, so the allowance is the grace (§3.6).
#[tokio::test(flavor = "multi_thread")]
async fn a_hostile_token_does_not_keep_a_dead_agent_s_car_alive() {
    let _alone = alone();
    let tmp = tempfile::tempdir().unwrap();
    let keys = "laps = 1\ntime_limit_s = 60\n[rules]\ntick_timeout_ms = 1000";
    let path = scenario(tmp.path(), "token", keys, &CARS);
    let (race, out) = ("token", tmp.path().join("run"));
    let port = free_loopback_port().unwrap();
    let endpoint = loopback_endpoint(port);
    let grace = GRACE_S.to_string();
    let srv =
        server(&path, race, &out, &endpoint, &["--lost-grace-s", &grace, "--lease-ms", LEASE_MS]);
    let mut agents: Vec<Proc> = CARS
        .iter()
        .map(|(car, profile)| agent(race, car, profile, &endpoint, &["--lease-ms", LEASE_MS]))
        .collect();
    let srv = tokio::task::spawn_blocking(move || {
        srv.wait_line("the start", |l| l.contains("started with 2 of 2 cars"));
        srv.wait_line("the first progress line", |l| l.contains("] leader "));
        srv
    })
    .await
    .unwrap();
    let hostile = bystander(port).await;
    let token_key = keys::agent_token(&RaceId::new(race).unwrap(), &CarId::new("paper").unwrap());
    let first = hostile.liveliness().declare_token(&token_key).await.unwrap();
    let kill_at = Instant::now();
    agents[0].signal("KILL");
    agents[0].reap();
    tokio::time::sleep(Duration::from_millis(100)).await;
    drop(first);
    let again = hostile.liveliness().declare_token(&token_key).await.unwrap();
    let (srv, retired_at, line) = tokio::task::spawn_blocking(move || {
        let (at, line) = srv.wait_line("paper's retirement", |l| l.contains("car paper retired"));
        (srv, at, line)
    })
    .await
    .unwrap();
    drop(again);
    hostile.close().await.unwrap();
    let mut srv = srv;
    tokio::task::spawn_blocking(move || {
        srv.succeeds();
        agents[1].succeeds();
    })
    .await
    .unwrap();

    assert!(line.contains("agent_lost"), "{line}");
    let wall_s = retired_at.duration_since(kill_at).as_secs_f64();
    eprintln!("hostile token: retired {wall_s:.3} s after the kill: {line}");
    assert!(wall_s <= GRACE_S + WALL_MARGIN_S, "{wall_s}");
    let results = json(&out.join("results.json"));
    let s = standing(&results, "paper");
    assert_eq!((s["status"].as_str(), s["reason"].as_str()), (Some("retired"), Some("agent_lost")));
    assert_eq!(standing(&results, "pp")["status"], "finished", "{results}");
    let retired = events(&out).into_iter().find(|e| e["event"] == "retired").unwrap();
    assert_eq!(retired["car"], "paper");
}
