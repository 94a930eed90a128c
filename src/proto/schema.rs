//! JSON Schemas (draft 2020-12) of the eight messages, generated from their types: what
//! `pitwall schema` writes to `docs/schema/`. Pure.
//!
//! A message's schema says what [`decode`](super::decode) accepts: the types' deserialize
//! side, with `v`, the ids and the car status written by hand where serde is custom. Two
//! choices go beyond the decoder:
//! - a command's `input` and `stats.solve_ms` carry the ranges the server enforces: such a
//!   command decodes, and is then refused as `out_of_range`;
//! - the `data` of an event or of the standings, which the decoder leaves unread, is described
//!   as the server writes it: the race world's types on their serialize side, for each event
//!   kind the world has. An event of another kind is valid with any `data`, and `data` objects
//!   stay open to new fields, as a client must ignore what it does not know.
//!
//! What no schema can say: JSON Schema counts `3.0` as the integer 3, which the decoder
//! refuses; a field given twice is refused by the decoder and never seen by a validator.

use schemars::{generate::SchemaSettings, JsonSchema, SchemaGenerator};
use serde_json::{json, Map, Value};

use super::{Command, Event, JoinReply, JoinRequest, Plan, RaceInfo, Standings, StandingsData};
use super::{Tick, PROTOCOL_VERSION};
use crate::sim::EventKind;

/// One schema file: `docs/schema/<name>.schema.json`.
#[derive(Debug, Clone, PartialEq)]
pub struct SchemaFile {
    /// The message's name in kebab case, e.g. `race-info`.
    pub name: &'static str,
    pub schema: Value,
}

impl SchemaFile {
    /// `<name>.schema.json`.
    pub fn file_name(&self) -> String {
        format!("{}.schema.json", self.name)
    }

    /// The file's text: pretty-printed, ending in a newline.
    pub fn text(&self) -> String {
        let mut text = serde_json::to_string_pretty(&self.schema).unwrap_or_default();
        text.push('\n');
        text
    }
}

/// The schemas of every message, in the order of the protocol's examples (§7).
pub fn all() -> Vec<SchemaFile> {
    let file = |name, mut schema| {
        tidy(&mut schema);
        SchemaFile { name, schema }
    };
    vec![
        file("race-info", message::<RaceInfo>()),
        file("join-request", message::<JoinRequest>()),
        file("join-reply", message::<JoinReply>()),
        file("tick", message::<Tick>()),
        file("command", message::<Command>()),
        file("plan", message::<Plan>()),
        file("event", event()),
        file("standings", standings()),
    ]
}

/// What the decoder accepts of `T`.
fn message<T: JsonSchema>() -> Value {
    let generator = SchemaSettings::draft2020_12().for_deserialize().into_generator();
    let mut schema = generator.into_root_schema_for::<T>().to_value();
    if let Some(root) = schema.as_object_mut() {
        let title = root.get("title").and_then(Value::as_str).unwrap_or_default().to_owned();
        root.insert("$comment".into(), json!(format!("pitwall {title}, v {PROTOCOL_VERSION}")));
    }
    schema
}

/// Descriptions come from doc comments: their rustdoc links become plain code spans and their
/// wrapped lines one line per paragraph. A `u32` or `u64` gets its `maximum`, which serde
/// enforces and the derive leaves to the `format` annotation (validators do not check it).
fn tidy(value: &mut Value) {
    match value {
        Value::Object(map) => {
            let maximum = match map.get("format").and_then(Value::as_str) {
                Some("uint32") => Some(json!(u32::MAX)),
                Some("uint64") => Some(json!(u64::MAX)),
                _ => None,
            };
            if let Some(max) = maximum {
                map.entry("maximum").or_insert(max);
            }
            for (key, v) in map.iter_mut() {
                match v {
                    Value::String(text) if key == "description" => *text = plain(text),
                    _ => tidy(v),
                }
            }
        }
        Value::Array(items) => items.iter_mut().for_each(tidy),
        _ => {}
    }
}

/// A doc comment's text without rustdoc links (`` [`X`](path) `` and `` [`X`] `` → `` `X` ``)
/// and without line breaks inside a paragraph.
fn plain(doc: &str) -> String {
    let mut out = String::new();
    let mut rest = doc;
    while let Some(start) = rest.find("[`") {
        let Some(len) = rest[start..].find("`]") else { break };
        out.push_str(&rest[..start]);
        out.push_str(&rest[start + 1..start + len + 1]);
        rest = &rest[start + len + 2..];
        if let (Some(tail), Some(end)) = (rest.strip_prefix('('), rest.find(')')) {
            if !tail[..end - 1].contains(char::is_whitespace) {
                rest = &rest[end + 1..];
            }
        }
    }
    out.push_str(rest);
    let paragraphs: Vec<String> = out.split("\n\n").map(|p| p.replace('\n', " ")).collect();
    paragraphs.join("\n\n")
}

/// The race world's types as the server writes them.
fn world() -> SchemaGenerator {
    SchemaSettings::draft2020_12().for_serialize().into_generator()
}

/// Moves the world's definitions into the message's `$defs`. The world's types and the
/// messages' share no name; a clash would be a bug here, so it panics (and the tests see it).
fn merge_defs(schema: &mut Value, defs: Map<String, Value>) {
    let root = schema.as_object_mut().expect("a message schema is an object");
    let mine = root.entry("$defs").or_insert_with(|| json!({}));
    let mine = mine.as_object_mut().expect("$defs is an object");
    for (name, def) in defs {
        assert!(mine.insert(name.clone(), def).is_none(), "two schemas named {name}");
    }
}

/// The schema at `pointer`, which the message's type has.
fn at<'a>(schema: &'a mut Value, pointer: &str) -> &'a mut Map<String, Value> {
    schema
        .pointer_mut(pointer)
        .and_then(Value::as_object_mut)
        .unwrap_or_else(|| panic!("the schema has an object at {pointer}"))
}

/// The event, with each world kind's `data`: the variant of [`EventKind`] without its tag, as
/// `server::publish::event` sends it, and the server's own `race_over` of an aborted race.
fn event() -> Value {
    let mut schema = message::<Event>();
    let mut world = world();
    world.subschema_for::<EventKind>();
    let mut defs = world.take_definitions(true);
    let kinds = defs.remove("EventKind").expect("the world's events have a schema");
    let variants = kinds["oneOf"].as_array().expect("an event is one of its kinds");
    let mut names = Vec::new();
    let mut rules = Vec::new();
    for variant in variants {
        let mut data = variant.clone();
        let name = data["properties"]["event"]["const"].as_str().expect("a tag").to_owned();
        at(&mut data, "/properties").remove("event");
        if let Some(required) = data["required"].as_array_mut() {
            required.retain(|r| r != "event");
        }
        if name == "race_over" {
            data = json!({ "anyOf": [data, aborted()] });
        }
        rules.push(json!({
            "if": { "properties": { "kind": { "const": name } }, "required": ["kind"] },
            "then": { "properties": { "data": data } },
        }));
        names.push(name);
    }
    at(&mut schema, "").insert("allOf".into(), Value::Array(rules));
    let kind = at(&mut schema, "/properties/kind");
    kind.insert("examples".into(), json!(names));
    merge_defs(&mut schema, defs);
    schema
}

/// The `data` of the `race_over` the server sends when it stops a race before its end.
fn aborted() -> Value {
    json!({
        "description": "The server stopped the race before its end (ctrl-c, SIGTERM)",
        "type": "object",
        "properties": {
            "reason": { "type": "string", "const": "aborted" },
            "why": { "description": "What stopped it", "type": "string" },
        },
        "required": ["reason", "why"],
    })
}

/// The standings, with their `data`: [`StandingsData`], as the server writes it.
fn standings() -> Value {
    let mut schema = message::<Standings>();
    let mut world = world();
    let data = world.subschema_for::<StandingsData>().to_value();
    let field = at(&mut schema, "/properties/data");
    field.remove("$ref");
    field.remove("type");
    field.insert("$ref".into(), data["$ref"].clone());
    merge_defs(&mut schema, world.take_definitions(true));
    schema
}
