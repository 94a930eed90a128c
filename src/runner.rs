//! The first runner: every car of a scenario driven alone, in process, plant in the loop.

use serde::Serialize;

use crate::control::Controller;
use crate::drive::{drive_car, start_state, Body, CarRun, DriveConfig, TelemetryRow};
use crate::model::Plant;
use crate::scenario::{CarEntry, Scenario};

/// The controller a car's profile asks for, believing the profile's vehicle parameters.
pub fn controller_for(car: &CarEntry, scenario: &Scenario) -> Controller {
    Controller::from_profile(&car.profile, scenario.track.clone(), scenario.ts)
}

/// The loop settings of a scenario.
pub fn drive_config(scenario: &Scenario) -> DriveConfig {
    let mut plant = Plant::new(scenario.plant.vehicle);
    plant.substep = scenario.plant.substep_s;
    DriveConfig { ts: scenario.ts, laps: scenario.laps, time_limit_s: scenario.time_limit_s, plant, body: Body::default() }
}

/// One car's summary as `pitwall drive` prints it.
#[derive(Debug, Clone, Serialize)]
pub struct CarSummary {
    pub id: String,
    pub profile: String,
    pub variant: &'static str,
    /// The NMPC preset the profile starts from (none for other controllers).
    pub preset: Option<&'static str>,
    #[serde(flatten)]
    pub run: CarRun,
}

/// Everything `pitwall drive` reports.
#[derive(Debug, Clone, Serialize)]
pub struct DriveReport {
    pub scenario: String,
    pub track: String,
    pub ts: f64,
    pub laps: u32,
    pub obstacles: usize,
    pub cars: Vec<CarSummary>,
}

/// Drives the scenario's cars (those in `only`, or all) one after the other; `telemetry`
/// collects `(car id, rows)` when given.
pub fn run_scenario(
    scenario: &Scenario,
    only: &[String],
    mut telemetry: Option<&mut Vec<(String, Vec<TelemetryRow>)>>,
) -> DriveReport {
    let cfg = drive_config(scenario);
    let x0 = start_state(&scenario.track);
    let mut cars = Vec::new();
    for car in scenario.cars.iter().filter(|c| only.is_empty() || only.contains(&c.id)) {
        let mut controller = controller_for(car, scenario);
        let mut rows = telemetry.as_ref().map(|_| Vec::new());
        let run = drive_car(&scenario.track, &scenario.obstacles, &cfg, &mut controller, x0, rows.as_mut());
        if let (Some(t), Some(rows)) = (telemetry.as_deref_mut(), rows) {
            t.push((car.id.clone(), rows));
        }
        cars.push(CarSummary {
            id: car.id.clone(),
            profile: car.profile.name.clone(),
            variant: controller.variant(),
            preset: car.profile.controller.preset().map(|p| p.name()),
            run,
        });
    }
    DriveReport {
        scenario: scenario.name.clone(),
        track: scenario.track.name().to_owned(),
        ts: scenario.ts,
        laps: scenario.laps,
        obstacles: scenario.obstacles.len(),
        cars,
    }
}
