//! `pitwall validate`: scenarios loaded and checked, with the tracks and profiles they name,
//! and the limit lap of each scenario's car on its track.

use std::path::PathBuf;

use anyhow::{bail, Result};

use pitwall::limit::{LimitCar, LimitLap};
use pitwall::scenario::{load_scenario, Scenario};

/// The flags of `pitwall validate`.
#[derive(clap::Args)]
pub struct ValidateArgs {
    scenarios: Vec<PathBuf>,
}

/// `pitwall validate`: two lines per scenario (what it is, its limit lap), or the first
/// one's error.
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
        say!("  {}", limit_line(&s));
    }
    Ok(())
}

/// The limit lap of the scenario's plant on its track, in one line.
pub fn limit_line(s: &Scenario) -> String {
    let car = LimitCar::new(s.plant.vehicle, s.race_rules().max_steer_rad);
    let centre = match LimitLap::of_centre_line(&s.track, &car) {
        Ok(lap) => format!("{:.2} s", lap.time_s),
        Err(_) => "none".into(),
    };
    let min_curv = match LimitLap::of_min_curvature_line(&s.track, &car) {
        Ok(lap) => format!("{:.2} s ({:.1} m)", lap.time_s, lap.length_m),
        Err(_) => "none".into(),
    };
    match LimitLap::of_track(&s.track, &car) {
        Ok(lap) => {
            let (lo, hi) = lap.speed_range();
            let [grip, lock, drive] = lap.at_limit_share().map(|x| 100.0 * x);
            format!(
                "limit lap: {:.2} s on the line of lambda {} 1/m^2 ({:.1} m, centre {:.2} m \
                 inside the edges), {lo:.2}-{hi:.2} m/s, at the limit of the lock on {lock:.0} %, \
                 of the drivetrain on {drive:.0} %, of the grip on {grip:.0} % of it; on the \
                 minimum-curvature line {min_curv}; on the centre line {centre}",
                lap.time_s,
                lap.line_lambda.unwrap_or(0.0),
                lap.length_m,
                car.margin_m
            )
        }
        Err(e) => format!("limit lap: none ({e})"),
    }
}
