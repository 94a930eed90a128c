//! The schemas and the decoder agree: valid messages, one of each, both accept; each of their
//! mutations (an unknown field at any level, a wrong or missing `v`, a bad id, a status with a
//! wrong `reason`, a negative or fractional integer, a missing field, an unknown enum value)
//! both refuse. Where they differ by design, the difference is pinned here too.

use pitwall::proto::{self, Command};
use serde_json::{json, Value};

use crate::schema::{decodes, errors, validator};

/// One valid message of each kind, as JSON values.
fn originals() -> Vec<(&'static str, Value)> {
    let state = json!([1.0, 2.0, 0.5, 3.0, -0.1, 0.2]);
    vec![
        (
            "race-info",
            json!({ "v": 3, "race": "r", "track": { "name": "t", "csv": "0,0,1,1\n" },
                "obstacles": [{ "x": 1.0, "y": 2.0, "radius": 1.0 }], "laps": 2, "ts": 0.033,
                "time_limit_s": 180.0, "clock": "lockstep",
                "cars": [{ "id": "a", "profile": "p", "taken": false }], "plans": false }),
        ),
        ("join-request", json!({ "v": 3, "car": "a", "credential": "", "agent": "x" })),
        (
            "join-reply",
            json!({ "v": 3, "car": "a", "outcome": { "result": "accepted", "session_key": "k" } }),
        ),
        (
            "tick",
            json!({ "v": 3, "tick": 7, "t": 0.231, "sent_ns": 1_700_000_000_123_456_789u64, "cars": [
                { "id": "a", "state": state, "status": { "kind": "running" }, "laps": 1 },
                { "id": "b", "state": state, "status": { "kind": "retired", "reason": "stuck" },
                  "laps": 0 },
                { "id": "c", "state": state, "status": { "kind": "finished" }, "laps": 2 }] }),
        ),
        (
            "command",
            json!({ "v": 3, "car": "a", "tick": 42, "input": [0.7, -0.12],
                "stats": { "status": "converged", "solve_ms": 3.25, "inner_iterations": 120,
                    "outer_iterations": 1 },
                "proof": "881380c34d0109e804b4b863c5c1da1d7c8ad1d58bbec350e98677e3da9fb3cc" }),
        ),
        ("plan", json!({ "v": 3, "car": "a", "tick": 3, "positions": [[1.0, 2.0]] })),
        (
            "event",
            json!({ "v": 3, "kind": "overtake", "t": 4.0,
                "data": { "car": "a", "passed": "b", "lap": 2 } }),
        ),
        (
            "standings",
            json!({ "v": 3, "t": 1.0, "data": { "ticks": 30, "over": null, "leaderboard": [] } }),
        ),
    ]
}

/// What is done to a valid message: set the value at a JSON pointer, or remove it.
enum Edit {
    Set(&'static str, Value),
    Remove(&'static str),
}

fn apply(mut msg: Value, edit: &Edit) -> Value {
    let (pointer, value) = match edit {
        Edit::Set(p, v) => (*p, Some(v.clone())),
        Edit::Remove(p) => (*p, None),
    };
    let (parent, key) = pointer.rsplit_once('/').expect("a pointer");
    let target = msg.pointer_mut(parent).unwrap_or_else(|| panic!("no {parent} to edit"));
    match (target, value) {
        (Value::Object(map), Some(v)) => drop(map.insert(key.to_owned(), v)),
        (Value::Object(map), None) => {
            assert!(map.remove(key).is_some(), "nothing at {pointer} to remove");
        }
        (Value::Array(items), Some(v)) => items[key.parse::<usize>().expect("an index")] = v,
        _ => panic!("cannot edit {pointer}"),
    }
    msg
}

/// The mutations of each message, which both the schema and the decoder must refuse.
fn mutations(name: &str) -> Vec<Edit> {
    use Edit::{Remove, Set};
    let x = || json!("x");
    let mut edits = vec![
        Set("/extra", x()),
        Set("/v", json!(1)),
        Set("/v", json!(2)),
        Set("/v", json!(4)),
        Set("/v", json!("1")),
        Set("/v", json!(1.5)),
        Set("/v", json!(null)),
        Remove("/v"),
    ];
    let bad_ids = [json!("x/*"), json!(""), json!("a".repeat(65)), json!("é"), json!("a b")];
    let id = |field: &'static str| bad_ids.iter().map(move |b| Set(field, b.clone()));
    let integer = |field: &'static str| [Set(field, json!(-1)), Set(field, json!(3.5))];
    let more: Vec<Edit> = match name {
        "race-info" => {
            let mut e: Vec<Edit> = id("/race").chain(id("/cars/0/id")).collect();
            e.extend(integer("/laps"));
            e.push(Set("/laps", json!(u64::from(u32::MAX) + 1)));
            e.extend([
                Set("/track/extra", x()),
                Set("/obstacles/0/extra", x()),
                Set("/cars/0/extra", x()),
                Set("/clock", json!("Lockstep")),
                Set("/plans", json!(0)),
                Remove("/track/csv"),
                Remove("/obstacles/0/radius"),
                Remove("/cars/0/taken"),
            ]);
            e
        }
        "join-request" => id("/car").collect(),
        "join-reply" => {
            let mut e: Vec<Edit> = id("/car").collect();
            e.extend([
                Set("/outcome/extra", x()),
                Set("/outcome/reason", x()),
                Set("/outcome/result", json!("refused")),
                Set("/outcome/result", json!("maybe")),
                Remove("/outcome/result"),
            ]);
            e
        }
        "tick" => {
            let mut e: Vec<Edit> = id("/cars/0/id").collect();
            e.extend(integer("/tick"));
            e.extend(integer("/cars/0/laps"));
            e.extend([
                Set("/cars/0/extra", x()),
                Set("/cars/0/status/extra", x()),
                Set("/cars/0/status/reason", x()),
                Set("/cars/2/status/reason", x()),
                Remove("/cars/1/status/reason"),
                Set("/cars/1/status/reason", json!(null)),
                Set("/cars/0/status/kind", json!("crashed")),
                Set("/cars/0/state", json!([1.0, 2.0])),
                Remove("/cars/0/status/kind"),
                Remove("/cars/0/laps"),
            ]);
            e
        }
        "command" => {
            let mut e: Vec<Edit> = id("/car").collect();
            e.extend(integer("/tick"));
            e.extend(integer("/stats/inner_iterations"));
            e.extend([
                Set("/stats/extra", x()),
                Set("/stats/status", json!("ok")),
                Set("/input", json!([0.5])),
                Set("/input", json!([0.5, 0.0, 0.0])),
                Remove("/stats/solve_ms"),
            ]);
            e
        }
        "plan" => {
            let mut e: Vec<Edit> = id("/car").collect();
            e.extend(integer("/tick"));
            e.push(Set("/positions/0", json!([1.0])));
            e
        }
        "event" => vec![Set("/kind", json!(3)), Set("/t", json!("now"))],
        "standings" => vec![Set("/t", json!(null))],
        _ => panic!("no message named {name}"),
    };
    edits.extend(more);
    edits
}

/// Every top-level field but the one optional one, removed in turn.
fn missing_fields(msg: &Value) -> Vec<Edit> {
    let keys = msg.as_object().expect("a message is an object").keys();
    let keys = keys.filter(|k| *k != "plans" && *k != "v");
    keys.map(|k| Edit::Remove(Box::leak(format!("/{k}").into_boxed_str()))).collect()
}

#[test]
fn the_schemas_and_the_decoder_accept_and_refuse_the_same_messages() {
    let mut refused = 0;
    for (name, original) in originals() {
        let v = validator(name);
        let errs = errors(&v, &original);
        assert!(errs.is_empty(), "{name}: {original} does not validate: {errs:?}");
        decodes(name, original.to_string().as_bytes()).unwrap_or_else(|e| panic!("{e}"));
        let mut edits = mutations(name);
        edits.extend(missing_fields(&original));
        for edit in &edits {
            let msg = apply(original.clone(), edit);
            assert!(v.iter_errors(&msg).next().is_some(), "{name}: the schema accepts {msg}");
            let decoded = decodes(name, msg.to_string().as_bytes());
            assert!(decoded.is_err(), "{name}: the decoder accepts {msg}");
            refused += 1;
        }
    }
    assert!(refused > 100, "{refused} mutations");
}

#[test]
fn they_differ_only_where_the_schemas_say_so() {
    let v = validator("command");
    let command = &originals()[4].1;
    // Out of the server's ranges: decodes, refused by `validate` (`out_of_range`) and the schema.
    let out = [
        ("/input/0", json!(1.5)),
        ("/input/1", json!(-2.0)),
        ("/stats/solve_ms", json!(6e4 + 1.0)),
    ];
    for (pointer, value) in out {
        let msg = apply(command.clone(), &Edit::Set(pointer, value));
        let bytes = msg.to_string();
        let c: Command = proto::decode(bytes.as_bytes()).expect("it decodes");
        assert!(c.validate().is_err(), "{msg}");
        assert!(!errors(&v, &msg).is_empty(), "the schema accepts {msg}");
    }
    // A proof that is not 64 lowercase hex digits: decodes, refused by the server
    // (`bad_proof`) and the schema.
    for proof in ["k", "881380C34D0109E804B4B863C5C1DA1D7C8AD1D58BBEC350E98677E3DA9FB3CC"] {
        let msg = apply(command.clone(), &Edit::Set("/proof", json!(proof)));
        assert!(decodes("command", msg.to_string().as_bytes()).is_ok(), "{msg}");
        assert!(!errors(&v, &msg).is_empty(), "the schema accepts {msg}");
    }
    // JSON Schema's integers include 3.0, and a validator sees a field given twice once: the
    // decoder refuses both.
    let tick = apply(command.clone(), &Edit::Set("/tick", json!(42.0)));
    assert!(
        errors(&v, &tick).is_empty() && decodes("command", tick.to_string().as_bytes()).is_err()
    );
    let twice = command.to_string().replacen("\"tick\":42", "\"tick\":41,\"tick\":42", 1);
    let parsed: Value = serde_json::from_str(&twice).expect("JSON");
    assert!(errors(&v, &parsed).is_empty() && decodes("command", twice.as_bytes()).is_err());
}
