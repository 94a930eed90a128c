//! What the networked benches share: paths in the repository, knobs from the environment, and
//! the field they race (every car an `nmpc-paper` agent, contact `ghost`, on the paper's
//! track 1).

use std::path::{Path, PathBuf};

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
    std::fs::create_dir_all(dir).expect("a folder for the race");
    let mut text = format!(
        "name = \"{name}\"\ntrack = {:?}\n{race_keys}\n\n[rules]\ncontact = \"ghost\"\n{rules_keys}",
        repo(track)
    );
    for i in 0..cars {
        text += &format!(
            "\n[[cars]]\nid = \"car{i}\"\nprofile = {:?}\n",
            repo("agents/nmpc-paper.toml")
        );
    }
    let path = dir.join(format!("{name}.toml"));
    std::fs::write(&path, text).expect("writing the scenario");
    path
}
