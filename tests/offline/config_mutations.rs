//! Bad input on disk, generated: valid scenarios, the profiles and tracks they name, mutated
//! at random — cut short, lines deleted, doubled or swapped, values swapped between keys,
//! numbers replaced by extreme ones, garbage bytes and tokens inserted — and parsed with the
//! library (`parse_scenario` with an in-memory reader). Errors are expected and fine; a panic
//! never is. Each case mutates one file of one scenario (the scenario itself, its track or a
//! profile), 1 to 3 times.

use std::cell::RefCell;
use std::collections::HashMap;
use std::io;
use std::path::{Path, PathBuf};

use pitwall::scenario::parse_scenario;
use proptest::prelude::*;
use proptest::sample::Index;

/// The bases: the corpus's valid fixtures and two shipped scenarios (the paper's tracks are
/// ten times the fixtures' oval).
const BASES: [&str; 7] = [
    "tests/scenarios/valid-minimal.toml",
    "tests/scenarios/valid-inline-tables.toml",
    "tests/scenarios/valid-obstacles.toml",
    "tests/scenarios/valid-plant-overrides.toml",
    "tests/scenarios/valid-race-keys.toml",
    "scenarios/four-cars.toml",
    "scenarios/sysid-pad.toml",
];

/// Tokens a broken or hostile file might hold where a value or a key should be.
const TOKENS: [&str; 24] = [
    "[[cars]]",
    "[rules]",
    "[nmpc]",
    "=",
    "\"",
    "'",
    "[",
    "]",
    "{",
    "}",
    ",",
    "\n",
    "nan",
    "inf",
    "-inf",
    "-1",
    "0",
    "1e308",
    "-1e308",
    "1e-320",
    "18446744073709551616",
    "true",
    "\"\"",
    "#",
];

/// Numbers that break naive code: zero, negatives, the extremes, not-a-number.
const NUMBERS: [&str; 12] = [
    "0",
    "-0.0",
    "-1",
    "1e308",
    "-1e308",
    "5e-324",
    "nan",
    "inf",
    "-inf",
    "1e15",
    "9007199254740993",
    "0.000001",
];

/// One base scenario: its path, its text, and every file it reads, as read.
struct Base {
    path: PathBuf,
    text: String,
    files: Vec<(PathBuf, String)>,
}

fn bases() -> Vec<Base> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    BASES
        .iter()
        .map(|rel| {
            let path = root.join(rel);
            let text = std::fs::read_to_string(&path).unwrap();
            let seen = RefCell::new(Vec::new());
            let read = |p: &Path| {
                let t = std::fs::read_to_string(p)?;
                seen.borrow_mut().push((p.to_owned(), t.clone()));
                Ok(t)
            };
            parse_scenario(&path, &text, read).unwrap_or_else(|e| panic!("{rel} is valid: {e}"));
            Base { path, text, files: seen.into_inner() }
        })
        .collect()
}

#[derive(Debug, Clone)]
enum Mutation {
    Truncate(Index),
    DeleteLine(Index),
    DuplicateLine(Index),
    SwapLines(Index, Index),
    /// The value of one `key = value` line (or CSV field) put in another's place.
    SwapValues(Index, Index),
    Number(Index, usize),
    Token(Index, usize),
    Bytes(Index, Vec<u8>),
}

fn mutation() -> impl Strategy<Value = Mutation> {
    prop_oneof![
        any::<Index>().prop_map(Mutation::Truncate),
        any::<Index>().prop_map(Mutation::DeleteLine),
        any::<Index>().prop_map(Mutation::DuplicateLine),
        (any::<Index>(), any::<Index>()).prop_map(|(a, b)| Mutation::SwapLines(a, b)),
        (any::<Index>(), any::<Index>()).prop_map(|(a, b)| Mutation::SwapValues(a, b)),
        (any::<Index>(), 0..NUMBERS.len()).prop_map(|(a, k)| Mutation::Number(a, k)),
        (any::<Index>(), 0..TOKENS.len()).prop_map(|(a, k)| Mutation::Token(a, k)),
        (any::<Index>(), prop::collection::vec(any::<u8>(), 1..8))
            .prop_map(|(a, b)| Mutation::Bytes(a, b)),
    ]
}

/// Where a value starts in a line: after `=` in TOML, after the last `,` in CSV.
fn value_start(line: &str) -> Option<usize> {
    line.find('=').map(|i| i + 1).or_else(|| line.rfind(',').map(|i| i + 1))
}

fn apply(text: &str, m: &Mutation) -> String {
    let mut lines: Vec<String> = text.lines().map(str::to_owned).collect();
    if lines.is_empty() {
        lines.push(String::new());
    }
    let n = lines.len();
    match m {
        Mutation::Truncate(at) => {
            let bytes = text.as_bytes();
            return String::from_utf8_lossy(&bytes[..at.index(bytes.len() + 1)]).into_owned();
        }
        Mutation::DeleteLine(i) => {
            lines.remove(i.index(n));
        }
        Mutation::DuplicateLine(i) => {
            let i = i.index(n);
            lines.insert(i, lines[i].clone());
        }
        Mutation::SwapLines(a, b) => lines.swap(a.index(n), b.index(n)),
        Mutation::SwapValues(a, b) => {
            let (a, b) = (a.index(n), b.index(n));
            if let (Some(x), Some(y)) = (value_start(&lines[a]), value_start(&lines[b])) {
                let va = lines[a][x..].to_owned();
                let vb = lines[b][y..].to_owned();
                lines[a].replace_range(x.., &vb);
                lines[b].replace_range(y.., &va);
            }
        }
        Mutation::Number(i, k) => {
            let i = i.index(n);
            if let Some(x) = value_start(&lines[i]) {
                lines[i].replace_range(x.., NUMBERS[*k]);
            }
        }
        Mutation::Token(i, k) => return insert(text, i, TOKENS[*k].as_bytes()),
        Mutation::Bytes(i, b) => return insert(text, i, b),
    }
    lines.join("\n") + "\n"
}

fn insert(text: &str, at: &Index, garbage: &[u8]) -> String {
    let mut bytes = text.as_bytes().to_vec();
    let at = at.index(bytes.len() + 1);
    bytes.splice(at..at, garbage.iter().copied());
    String::from_utf8_lossy(&bytes).into_owned()
}

thread_local! {
    static BASES_: Vec<Base> = bases();
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 3000, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn mutated_scenarios_profiles_and_tracks_never_panic(
        base in any::<Index>(),
        file in any::<Index>(),
        mutations in prop::collection::vec(mutation(), 1..4),
    ) {
        BASES_.with(|bases| {
            let b = &bases[base.index(bases.len())];
            // 0: the scenario itself; then each file it reads.
            let target = file.index(b.files.len() + 1);
            let original = if target == 0 { &b.text } else { &b.files[target - 1].1 };
            let mutated = mutations.iter().fold(original.clone(), |t, m| apply(&t, m));
            let files: HashMap<&Path, &str> = b.files.iter().map(|(p, t)| (p.as_path(), t.as_str())).collect();
            let read = |p: &Path| -> io::Result<String> {
                if target > 0 && p == b.files[target - 1].0 {
                    return Ok(mutated.clone());
                }
                files.get(p).map(|t| t.to_string()).ok_or_else(|| io::Error::new(io::ErrorKind::NotFound, "not in the base"))
            };
            let text = if target == 0 { &mutated } else { &b.text };
            // Errors are the expected outcome; the property is that there is one, not a panic.
            // Every error names the file that was mutated, and for a TOML file where in it:
            // `FILE:LINE` (a track can be wrong as a whole: too few points, a loop that does not
            // close, so a track's error names the file, and its lines when it has some).
            if let Err(e) = parse_scenario(&b.path, text, read) {
                let msg = e.to_string();
                let mutated = if target == 0 { &b.path } else { &b.files[target - 1].0 };
                let at = format!("{}:", mutated.display());
                let csv = mutated.extension().is_some_and(|x| x == "csv");
                let located = msg.match_indices(&at).any(|(i, _)| {
                    let rest = &msg[i + at.len()..];
                    csv || rest.starts_with(|c: char| c.is_ascii_digit())
                });
                prop_assert!(located, "the error does not locate {at}LINE: {msg}");
            }
            Ok(())
        })?;
    }
}
