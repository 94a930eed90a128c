//! The paper's scenarios, tracks and profiles (and the system-identification experiment), compiled into the binary so that `pitwall drive`
//! runs the paper's scenario from any directory with no files at hand.

use std::io;
use std::path::Path;

/// `(file name, contents)` of every embedded file.
const FILES: &[(&str, &str)] = &[
    ("paper-track1.toml", include_str!("../../scenarios/paper-track1.toml")),
    ("paper-track2.toml", include_str!("../../scenarios/paper-track2.toml")),
    ("paper-track3.toml", include_str!("../../scenarios/paper-track3.toml")),
    ("paper-track1-obstacles.toml", include_str!("../../scenarios/paper-track1-obstacles.toml")),
    ("paper-track2-obstacles.toml", include_str!("../../scenarios/paper-track2-obstacles.toml")),
    ("paper-track3-obstacles.toml", include_str!("../../scenarios/paper-track3-obstacles.toml")),
    ("paper-track1.csv", include_str!("../../tracks/paper-track1.csv")),
    ("paper-track2.csv", include_str!("../../tracks/paper-track2.csv")),
    ("paper-track3.csv", include_str!("../../tracks/paper-track3.csv")),
    ("nmpc-paper.toml", include_str!("../../agents/nmpc-paper.toml")),
    ("nmpc-strict.toml", include_str!("../../agents/nmpc-strict.toml")),
    ("pure-pursuit.toml", include_str!("../../agents/pure-pursuit.toml")),
    ("follow-the-gap.toml", include_str!("../../agents/follow-the-gap.toml")),
    ("sysid-pad.toml", include_str!("../../scenarios/sysid-pad.toml")),
    ("sysid-pad.csv", include_str!("../../tracks/sysid-pad.csv")),
    ("sysid-excitation.toml", include_str!("../../agents/sysid-excitation.toml")),
];

/// The experiment `pitwall sysid record` runs when given no scenario.
pub const SYSID_SCENARIO: &str = "scenarios/sysid-pad.toml";

/// The scenario `pitwall drive` runs when given none.
pub const DEFAULT_SCENARIO: &str = "scenarios/paper-track1-obstacles.toml";

/// The six paper scenarios, as `scenarios/<name>.toml` paths.
pub const PAPER_SCENARIOS: [&str; 6] = [
    "scenarios/paper-track1.toml",
    "scenarios/paper-track2.toml",
    "scenarios/paper-track3.toml",
    "scenarios/paper-track1-obstacles.toml",
    "scenarios/paper-track2-obstacles.toml",
    "scenarios/paper-track3-obstacles.toml",
];

/// Reads an embedded file by its file name (the folders of the repository are implied).
pub fn read(path: &Path) -> io::Result<String> {
    let name = path.file_name().and_then(|n| n.to_str()).unwrap_or_default();
    FILES
        .iter()
        .find(|(n, _)| *n == name)
        .map(|(_, text)| (*text).to_owned())
        .ok_or_else(|| io::Error::new(io::ErrorKind::NotFound, format!("{name} is not embedded")))
}
