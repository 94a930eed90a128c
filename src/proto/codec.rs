//! The one encode/decode pair of the wire.
//!
//! JSON, so that any Zenoh client in any language can watch a race or drive a car; encoding
//! a message costs far less than the loopback round trip that carries it. The decoder is
//! the gate between the network and the race: it bounds the size before parsing, checks the
//! protocol version, refuses fields it does not know and anything after the JSON value, and
//! never panics whatever the bytes (property-tested in `proto::tests`).

use std::fmt;

use schemars::{json_schema, JsonSchema, Schema, SchemaGenerator};
use serde::de::{self, DeserializeOwned, Deserializer, IgnoredAny};
use serde::{Deserialize, Serialize, Serializer};

/// The wire protocol version, carried as `"v"` in every message. Bump it on any change a peer
/// built from an older version would misread (messages refuse unknown fields, so adding a
/// field is such a change).
pub const PROTOCOL_VERSION: u32 = 3;

/// The `"v"` field of every message: serializes as [`PROTOCOL_VERSION`] and only deserializes
/// from it, so a message value in memory is always of this version.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Hash)]
pub struct Version;

impl Serialize for Version {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_u32(PROTOCOL_VERSION)
    }
}

impl<'de> Deserialize<'de> for Version {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let v = u64::deserialize(d)?;
        if v == u64::from(PROTOCOL_VERSION) {
            Ok(Version)
        } else {
            Err(de::Error::custom(format_args!(
                "protocol version {v}, this build speaks version {PROTOCOL_VERSION}"
            )))
        }
    }
}

/// Written by hand: serde reads `v` as an integer and refuses any other than
/// [`PROTOCOL_VERSION`].
impl JsonSchema for Version {
    fn schema_name() -> std::borrow::Cow<'static, str> {
        "Version".into()
    }

    fn inline_schema() -> bool {
        true
    }

    fn json_schema(_: &mut SchemaGenerator) -> Schema {
        json_schema!({
            "description": "The protocol version: the integer 2 in this version of the protocol",
            "type": "integer",
            "const": PROTOCOL_VERSION,
        })
    }
}

/// A message of the wire: what it is called in errors and how large it may be.
pub trait Message: Serialize + DeserializeOwned + JsonSchema {
    /// Used in error messages ("decoding command: ...").
    const KIND: &'static str;
    /// Payloads larger than this are refused before parsing, so a hostile or broken peer
    /// cannot make us parse (and allocate for) megabytes on the control path.
    const MAX_BYTES: usize;
}

/// 64 KiB: commands, plans, joins, events. A command is about 300 bytes.
pub const SMALL_LIMIT: usize = 64 * 1024;
/// 1 MiB: ticks and standings, which grow with the number of cars (about 250 bytes per car).
pub const MEDIUM_LIMIT: usize = 1024 * 1024;
/// 4 MiB: race info, which carries the whole track CSV.
pub const LARGE_LIMIT: usize = 4 * 1024 * 1024;

/// Why bytes from the network are not a message.
#[derive(Debug, thiserror::Error)]
pub enum DecodeError {
    #[error("decoding {kind}: payload is {len} bytes, more than the {limit} allowed")]
    TooLarge { kind: &'static str, len: usize, limit: usize },
    #[error(
        "decoding {kind}: protocol version mismatch: the message has v = {got}, this build \
         speaks v = {expected}; run matching versions of server and agent"
    )]
    Version { kind: &'static str, got: u64, expected: u32 },
    #[error(
        "decoding {kind}: the message has no protocol version field \"v\" \
         (expected v = {expected})"
    )]
    MissingVersion { kind: &'static str, expected: u32 },
    #[error(
        "decoding {kind}: {len} bytes, but the JSON value ends at byte {end}: \
         trailing bytes refused"
    )]
    TrailingBytes { kind: &'static str, end: usize, len: usize },
    #[error("decoding {kind}: empty payload")]
    Empty { kind: &'static str },
    #[error("decoding {kind}: {source}")]
    Json {
        kind: &'static str,
        #[source]
        source: serde_json::Error,
    },
}

/// Serializes a message to JSON bytes.
///
/// Infallible for the messages of this module: they hold only strings, numbers, booleans,
/// sequences and string-keyed maps, which serde_json always writes. A non-finite float is
/// written as `null` and then refused by [`decode`] on the other side; the world must not
/// produce one: a NaN in the world is a bug, never a value on the wire.
pub fn encode<T: Message>(msg: &T) -> Vec<u8> {
    match serde_json::to_vec(msg) {
        Ok(bytes) => bytes,
        // Unreachable for our types (see above); an empty payload fails loudly at the peer
        // rather than panicking the sender's control loop.
        Err(e) => {
            tracing::error!("encoding {} failed: {e}", T::KIND);
            Vec::new()
        }
    }
}

/// Parses one message from bytes received from the network.
///
/// Refuses, in this order: more than `T::MAX_BYTES` bytes; an empty payload; anything that
/// does not parse as `T` (unknown fields included); a protocol version other than
/// [`PROTOCOL_VERSION`] (reported as such even when the foreign version's fields are what
/// failed to parse); any byte after the JSON value, whitespace included.
pub fn decode<T: Message>(bytes: &[u8]) -> Result<T, DecodeError> {
    let kind = T::KIND;
    if bytes.len() > T::MAX_BYTES {
        return Err(DecodeError::TooLarge { kind, len: bytes.len(), limit: T::MAX_BYTES });
    }
    let mut stream = serde_json::Deserializer::from_slice(bytes).into_iter::<T>();
    match stream.next() {
        None => Err(DecodeError::Empty { kind }),
        Some(Ok(msg)) => {
            let end = stream.byte_offset();
            if end != bytes.len() {
                return Err(DecodeError::TrailingBytes { kind, end, len: bytes.len() });
            }
            Ok(msg)
        }
        Some(Err(source)) => {
            Err(version_error::<T>(bytes).unwrap_or(DecodeError::Json { kind, source }))
        }
    }
}

/// After a failed parse: was it a message of another protocol version, or one without a
/// version? Only looked at on the error path, so a good message is parsed once.
fn version_error<T: Message>(bytes: &[u8]) -> Option<DecodeError> {
    #[derive(Deserialize)]
    struct Probe {
        v: Option<IgnoredAnyOr>,
    }
    /// `v` as a number if it is one; anything else is a malformed message, not a version.
    enum IgnoredAnyOr {
        Number(u64),
        Other,
    }
    impl<'de> Deserialize<'de> for IgnoredAnyOr {
        fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
            struct V;
            impl<'de> de::Visitor<'de> for V {
                type Value = IgnoredAnyOr;
                fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                    f.write_str("any JSON value")
                }
                fn visit_u64<E>(self, n: u64) -> Result<IgnoredAnyOr, E> {
                    Ok(IgnoredAnyOr::Number(n))
                }
                fn visit_i64<E>(self, _: i64) -> Result<IgnoredAnyOr, E> {
                    Ok(IgnoredAnyOr::Other)
                }
                fn visit_f64<E>(self, _: f64) -> Result<IgnoredAnyOr, E> {
                    Ok(IgnoredAnyOr::Other)
                }
                fn visit_bool<E>(self, _: bool) -> Result<IgnoredAnyOr, E> {
                    Ok(IgnoredAnyOr::Other)
                }
                fn visit_str<E>(self, _: &str) -> Result<IgnoredAnyOr, E> {
                    Ok(IgnoredAnyOr::Other)
                }
                fn visit_unit<E>(self) -> Result<IgnoredAnyOr, E> {
                    Ok(IgnoredAnyOr::Other)
                }
                fn visit_seq<A: de::SeqAccess<'de>>(
                    self,
                    mut a: A,
                ) -> Result<IgnoredAnyOr, A::Error> {
                    while a.next_element::<IgnoredAny>()?.is_some() {}
                    Ok(IgnoredAnyOr::Other)
                }
                fn visit_map<A: de::MapAccess<'de>>(
                    self,
                    mut a: A,
                ) -> Result<IgnoredAnyOr, A::Error> {
                    while a.next_entry::<IgnoredAny, IgnoredAny>()?.is_some() {}
                    Ok(IgnoredAnyOr::Other)
                }
            }
            d.deserialize_any(V)
        }
    }

    let kind = T::KIND;
    let probe: Probe =
        serde_json::Deserializer::from_slice(bytes).into_iter::<Probe>().next()?.ok()?;
    match probe.v {
        None => Some(DecodeError::MissingVersion { kind, expected: PROTOCOL_VERSION }),
        Some(IgnoredAnyOr::Number(got)) if got != u64::from(PROTOCOL_VERSION) => {
            Some(DecodeError::Version { kind, got, expected: PROTOCOL_VERSION })
        }
        Some(_) => None,
    }
}
