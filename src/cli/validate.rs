//! `pitwall validate`: scenarios loaded and checked, with the tracks and profiles they name.

use std::path::PathBuf;

use anyhow::{bail, Result};

use pitwall::scenario::load_scenario;

/// The flags of `pitwall validate`.
#[derive(clap::Args)]
pub struct ValidateArgs {
    scenarios: Vec<PathBuf>,
}

/// `pitwall validate`: one line per scenario, or the first one's error.
pub fn run(args: ValidateArgs) -> Result<()> {
    if args.scenarios.is_empty() {
        bail!("name at least one scenario file");
    }
    for path in args.scenarios {
        let s = load_scenario(&path)?;
        say!(
            "{}: ok ({} on {}, {} laps, {} obstacles, cars: {})",
            path.display(),
            s.name,
            s.track.name(),
            s.laps,
            s.obstacles.len(),
            s.cars.iter().map(|c| c.id.as_str()).collect::<Vec<_>>().join(", ")
        );
    }
    Ok(())
}
