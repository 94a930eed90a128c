//! The JSON Schemas of `docs/schema/`: the checked-in files are what the types generate, and
//! real encoded messages validate against them: the examples of `docs/protocol.md` §7, every
//! variant of every tagged enum, and the ticks, events and standings of a real race, converted
//! to the wire as the server converts them. `schema_agreement` has the messages both refuse.

use std::collections::BTreeSet;
use std::fs;
use std::path::{Path, PathBuf};

use jsonschema::Validator;
use pitwall::proto::{self, schema, CarId, CarStatus, CarTick, ClockMode, Command, Event};
use pitwall::proto::{JoinOutcome, JoinReply, Message, RaceInfo, SolveStats, SolveStatus, Tick};
use pitwall::server::publish;
use pitwall::sim::RetireReason;
use pitwall::sim::{EventKind, Fault, FaultKind, IncidentKind, OverReason, RaceEvent};
use serde_json::Value;

/// What regenerates the checked-in schemas.
pub const REGENERATE: &str = "cargo run --release -- schema --out docs/schema";

fn manifest(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(rel)
}

/// The validator of one message's schema, by its file name (`tick`, `race-info`, ...).
pub fn validator(name: &str) -> Validator {
    let file = schema::all().into_iter().find(|f| f.name == name);
    let file = file.unwrap_or_else(|| panic!("no schema named {name}"));
    jsonschema::validator_for(&file.schema).unwrap_or_else(|e| panic!("{name}: {e}"))
}

/// Why `instance` is not valid, one line per error; empty when it is.
pub fn errors(validator: &Validator, instance: &Value) -> Vec<String> {
    validator.iter_errors(instance).map(|e| format!("{e} at {}", e.instance_path())).collect()
}

/// Decodes `bytes` as the message whose schema is `name`.
pub fn decodes(name: &str, bytes: &[u8]) -> Result<(), String> {
    use pitwall::proto::{decode, JoinRequest, Plan, Standings};
    let r = match name {
        "race-info" => decode::<RaceInfo>(bytes).map(drop),
        "join-request" => decode::<JoinRequest>(bytes).map(drop),
        "join-reply" => decode::<JoinReply>(bytes).map(drop),
        "tick" => decode::<Tick>(bytes).map(drop),
        "command" => decode::<Command>(bytes).map(drop),
        "plan" => decode::<Plan>(bytes).map(drop),
        "event" => decode::<Event>(bytes).map(drop),
        "standings" => decode::<Standings>(bytes).map(drop),
        _ => panic!("no message named {name}"),
    };
    r.map_err(|e| e.to_string())
}

/// `msg` as the wire carries it validates against its schema and decodes to itself.
fn check<T: Message + PartialEq + std::fmt::Debug>(v: &Validator, what: &str, msg: &T) {
    let bytes = proto::encode(msg);
    let value: Value = serde_json::from_slice(&bytes).expect("an encoded message is JSON");
    let errs = errors(v, &value);
    assert!(errs.is_empty(), "{what}: {value}\ndoes not validate:\n{}", errs.join("\n"));
    assert_eq!(&proto::decode::<T>(&bytes).expect("it decodes"), msg, "{what}");
}

#[test]
fn the_checked_in_schemas_are_what_the_types_generate() {
    let files = schema::all();
    for file in &files {
        let rel = format!("docs/schema/{}", file.file_name());
        let on_disk = fs::read_to_string(manifest(&rel)).unwrap_or_default();
        assert!(
            on_disk == file.text(),
            "{rel} is not what the message types generate: regenerate it with `{REGENERATE}`"
        );
    }
    let names: BTreeSet<String> = files.iter().map(|f| f.file_name()).collect();
    for entry in fs::read_dir(manifest("docs/schema")).expect("docs/schema/ is there") {
        let name = entry.expect("an entry").file_name().to_string_lossy().into_owned();
        assert!(
            name == "README.md" || names.contains(&name),
            "docs/schema/{name} is no message's schema: remove it, or regenerate with \
             `{REGENERATE}`"
        );
    }
}

#[test]
fn every_schema_is_a_valid_draft_2020_12_schema() {
    for file in schema::all() {
        assert_eq!(file.schema["$schema"], "https://json-schema.org/draft/2020-12/schema");
        jsonschema::meta::validate(&file.schema).unwrap_or_else(|e| panic!("{}: {e}", file.name));
        assert!(file.text().ends_with("}\n"), "{}", file.name);
    }
}

/// The fenced `json` blocks of §7 of the protocol, each with the schema of its subsection
/// (`### §7.4 \`Tick\``).
fn protocol_examples() -> Vec<(&'static str, String)> {
    let doc = fs::read_to_string(manifest("docs/protocol.md")).expect("docs/protocol.md");
    let section = doc.split("\n## §7 ").nth(1).expect("a §7").split("\n## §8 ").next().unwrap();
    let names = [
        ("`RaceInfo`", "race-info"),
        ("`JoinRequest`", "join-request"),
        ("`JoinReply`", "join-reply"),
        ("`Tick`", "tick"),
        ("`Command`", "command"),
        ("`Plan`", "plan"),
        ("`Event`", "event"),
        ("`Standings`", "standings"),
    ];
    let mut out = Vec::new();
    for sub in section.split("\n### §7.").skip(1) {
        let heading = sub.lines().next().unwrap_or_default();
        let (_, name) = names
            .iter()
            .find(|(title, _)| heading.contains(title))
            .unwrap_or_else(|| panic!("§7.{heading}: which message is it?"));
        for block in sub.split("```json\n").skip(1) {
            out.push((*name, block.split("\n```").next().unwrap_or_default().to_owned()));
        }
    }
    out
}

#[test]
fn every_example_of_the_protocol_validates_and_decodes() {
    let examples = protocol_examples();
    for (name, text) in &examples {
        let value: Value = serde_json::from_str(text).unwrap_or_else(|e| panic!("{text}: {e}"));
        let errs = errors(&validator(name), &value);
        assert!(errs.is_empty(), "§7 {name} example:\n{text}\ndoes not validate:\n{errs:?}");
        // The race info's CSV is cut short: the decoder does not build the track, so it reads.
        decodes(name, text.as_bytes()).unwrap_or_else(|e| panic!("§7 {name} example: {e}"));
    }
    let shown: BTreeSet<&str> = examples.iter().map(|(n, _)| *n).collect();
    let all: BTreeSet<&str> = schema::all().iter().map(|f| f.name).collect();
    assert_eq!(shown, all, "§7 shows every message");
    let events = examples.iter().filter(|(n, _)| *n == "event").count();
    assert!(events >= 10, "§7.7 shows every event kind ({events} examples)");
}

fn car(id: &str) -> CarId {
    id.parse().expect("a valid id")
}

#[test]
fn every_variant_of_the_tagged_enums_validates() {
    let tick = validator("tick");
    let statuses =
        [CarStatus::Running, CarStatus::Finished, CarStatus::Retired { reason: "stuck".into() }];
    for status in statuses {
        let cars = vec![CarTick { id: car("a"), state: [0.5; 6], status, laps: 2 }];
        check(
            &tick,
            "tick",
            &Tick {
                v: proto::Version,
                tick: 3,
                t: 0.099,
                sent_ns: 1_700_000_000_000_000_000,
                cars,
            },
        );
    }
    let reply = validator("join-reply");
    let outcomes = [
        JoinOutcome::Accepted { session_key: "k".into() },
        JoinOutcome::Refused { reason: "no".into() },
    ];
    for outcome in outcomes {
        check(&reply, "join reply", &JoinReply { v: proto::Version, car: car("a"), outcome });
    }
    let command = validator("command");
    let (d, delta) = (Command::D_RANGE, Command::DELTA_RANGE);
    let statuses = [
        SolveStatus::Converged,
        SolveStatus::MaxIterations,
        SolveStatus::OutOfTime,
        SolveStatus::Failed,
    ];
    for (i, status) in statuses.into_iter().enumerate() {
        // The ranges' ends are inside them.
        let input = if i % 2 == 0 { [d.0, delta.0] } else { [d.1, delta.1] };
        let solve_ms = if i % 2 == 0 { 0.0 } else { Command::MAX_SOLVE_MS };
        let stats = SolveStats { status, solve_ms, inner_iterations: 7, outer_iterations: 1 };
        let mut c =
            Command { v: proto::Version, car: car("a"), tick: 1, input, stats, proof: "".into() };
        proto::proof::seal(&mut c, "k", &proto::RaceId::new("r").unwrap());
        check(&command, "command", &c);
    }
    let info = validator("race-info");
    for clock in [ClockMode::Lockstep, ClockMode::Realtime] {
        check(&info, "race info", &race_info(clock));
    }
}

fn race_info(clock: ClockMode) -> RaceInfo {
    RaceInfo {
        v: proto::Version,
        race: "r-1".parse().expect("a valid id"),
        track: proto::TrackInfo { name: "t".into(), csv: "0,0,1,1\n".into() },
        obstacles: vec![pitwall::track::Obstacle { x: 1.0, y: 2.0, radius: 0.5 }],
        laps: 2,
        ts: 0.033,
        time_limit_s: 60.0,
        clock,
        cars: vec![
            proto::CarSlot { id: car("a"), profile: "p".into(), taken: false, lidar: None },
            proto::CarSlot {
                id: car("b"),
                profile: "follow-the-gap".into(),
                taken: true,
                lidar: Some(proto::LidarInfo {
                    beams: 1080,
                    fov_rad: 4.7,
                    range_m: 10.0,
                    sigma_m: 0.01,
                    mount_m: 0.2,
                    every: 2,
                }),
            },
        ],
        plans: true,
    }
}

/// One world event of every kind (and of every form a kind has), as the server sends them.
fn world_events() -> Vec<Event> {
    let fault = Fault {
        kind: FaultKind::RearEnd,
        behind: "b".into(),
        at_fault: Some("b".into()),
        penalty_s: 5.0,
    };
    let racing =
        Fault { kind: FaultKind::RacingIncident, at_fault: None, penalty_s: 0.0, ..fault.clone() };
    let started = |kind, cars: &[&str], fault| EventKind::IncidentStarted {
        incident: 1,
        kind,
        cars: cars.iter().map(|c| c.to_string()).collect(),
        x: 1.0,
        y: -2.0,
        fault,
    };
    let mut kinds = vec![
        EventKind::LapCompleted { car: "a".into(), lap: 1, lap_time_s: 20.1, sectors_s: [7.0; 3] },
        started(IncidentKind::CarCar, &["a", "b"], Some(fault)),
        started(IncidentKind::CarCar, &["a", "b"], Some(racing)),
        started(IncidentKind::CarObstacle, &["a"], None),
        started(IncidentKind::TrackLimits, &["a"], None),
        EventKind::IncidentEnded {
            incident: 1,
            kind: IncidentKind::TrackLimits,
            cars: vec!["a".into()],
            duration_s: 0.4,
            max_penetration_m: 0.1,
        },
        EventKind::Penalty {
            car: "b".into(),
            incident: 1,
            kind: FaultKind::Blocking,
            seconds: 5.0,
        },
        EventKind::Overtake { car: "b".into(), passed: "a".into(), lap: 2 },
        EventKind::Finished { car: "a".into(), position: 1, total_time_s: 41.8 },
    ];
    let reasons = [
        RetireReason::AgentLost,
        RetireReason::MissedTicks,
        RetireReason::Stuck,
        RetireReason::Contact,
        RetireReason::InvalidState,
        RetireReason::Withdrawn,
    ];
    kinds.extend(reasons.map(|reason| EventKind::Retired { car: "c".into(), reason }));
    let over = [OverReason::NoCarRunning, OverReason::GraceExpired, OverReason::TimeLimit];
    kinds.extend(over.map(|reason| EventKind::RaceOver { reason }));
    kinds.into_iter().map(|kind| publish::event(&RaceEvent { t_s: 12.5, kind })).collect()
}

#[test]
fn every_event_kind_validates_with_its_data() {
    let v = validator("event");
    let events = world_events();
    for e in &events {
        check(&v, &format!("event {}", e.kind), e);
    }
    check(&v, "aborted", &publish::aborted(3.0, "the server was shut down"));
    // Every kind the schema describes is among them.
    let described: BTreeSet<String> = schema::all()
        .into_iter()
        .find(|f| f.name == "event")
        .map(|f| f.schema["properties"]["kind"]["examples"].clone())
        .and_then(|k| serde_json::from_value(k).ok())
        .expect("the event schema lists its kinds");
    let sent: BTreeSet<String> = events.iter().map(|e| e.kind.clone()).collect();
    assert_eq!(described, sent, "a sample of every kind the world has");
    // A kind the schema does not know takes any data; a known one only its own.
    let unknown = Event { v: proto::Version, kind: "pit_stop".into(), t: 1.0, data: 7.into() };
    check(&v, "an unknown kind", &unknown);
    let mut wrong = events[0].clone();
    wrong.data["lap"] = "one".into();
    assert!(!errors(&v, &serde_json::to_value(&wrong).unwrap()).is_empty(), "{wrong:?}");
}

#[test]
fn a_real_race_validates_tick_by_tick() {
    let race = crate::schema_race::race();
    let (tick, event, standings) = (validator("tick"), validator("event"), validator("standings"));
    for t in &race.ticks {
        check(&tick, &format!("tick {}", t.tick), t);
    }
    for e in &race.events {
        check(&event, &format!("event {} at {}", e.kind, e.t), e);
    }
    for s in &race.standings {
        check(&standings, &format!("standings at {}", s.t), s);
    }
    let kinds: BTreeSet<&str> = race.events.iter().map(|e| e.kind.as_str()).collect();
    for kind in
        ["lap_completed", "incident_started", "overtake", "retired", "finished", "race_over"]
    {
        assert!(kinds.contains(kind), "the race has a {kind} event: {kinds:?}");
    }
    let last = race.standings.last().expect("final standings");
    assert_eq!(last.data["over"], "no_car_running");
    let rows = last.data["leaderboard"].as_array().expect("a leaderboard");
    let statuses: BTreeSet<&str> = rows.iter().filter_map(|r| r["status"].as_str()).collect();
    assert!(statuses.contains("finished") && statuses.contains("retired"));
}
