//! A real race for `schema`: the four-car scenario cut to one lap, every car's controller in
//! this process as in `pitwall race --in-process`, one car withdrawn on the way, and every
//! tick, event and standings turned into wire messages by the server's own conversion
//! (`server::publish`).

use std::fs;
use std::path::Path;

use pitwall::control::view::{step_car, FieldCar};
use pitwall::proto::{CarId, Event, Standings, Tick};
use pitwall::race::drive::controller_for;
use pitwall::race::{CarCommand, Session};
use pitwall::scenario::parse_scenario;
use pitwall::server::publish;
use pitwall::sim::{RaceStatus, RetireReason};

/// What the server would have published.
pub struct Race {
    pub ticks: Vec<Tick>,
    pub events: Vec<Event>,
    pub standings: Vec<Standings>,
}

/// The car withdrawn, and the tick it is withdrawn at: a `retired` event, a retired status.
const WITHDRAWN: (&str, u64) = ("strict-n30", 200);

pub fn race() -> Race {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/four-cars.toml");
    let text = fs::read_to_string(&path).expect("the scenario is shipped");
    let text = text.replace("\nlaps = 3\n", "\nlaps = 1\n");
    let scenario = parse_scenario(&path, &text, |p: &Path| fs::read_to_string(p))
        .unwrap_or_else(|e| panic!("{e}"));
    let tmp = tempfile::tempdir().expect("a temporary folder");
    let mut session = Session::new(&scenario, "schema-test", &tmp.path().join("run"))
        .unwrap_or_else(|e| panic!("{e}"));
    let ids: Vec<CarId> = scenario.cars.iter().map(|c| c.id.parse().expect("an id")).collect();
    let mut controllers: Vec<_> =
        scenario.cars.iter().map(|c| controller_for(c, &scenario)).collect();
    let mut race = Race { ticks: Vec::new(), events: Vec::new(), standings: Vec::new() };
    while !session.is_over() {
        let snapshot = session.observations().clone();
        race.ticks.push(publish::tick(&snapshot, &ids, publish::clock_ns()));
        let field: Vec<FieldCar> = snapshot
            .cars
            .iter()
            .map(|c| FieldCar {
                id: &c.id,
                state: c.measured,
                running: c.status == RaceStatus::Running,
                plan: None,
            })
            .collect();
        let mut commands = vec![CarCommand::default(); controllers.len()];
        for ((car, controller), command) in
            snapshot.cars.iter().zip(&mut controllers).zip(&mut commands)
        {
            if car.status != RaceStatus::Running {
                continue;
            }
            let me = (car.id.as_str(), car.measured, car.input);
            let c = step_car(
                controller,
                me,
                (snapshot.tick, snapshot.t_s),
                &scenario.obstacles,
                &field,
                None,
            );
            command.input = Some(c.u);
            command.solve_ms = Some(c.compute_s * 1e3);
        }
        let mut events = session.step(&commands).unwrap_or_else(|e| panic!("{e}"));
        if snapshot.tick == WITHDRAWN.1 {
            events.extend(session.retire(WITHDRAWN.0, RetireReason::Withdrawn).expect("a car"));
        }
        race.events.extend(events.iter().map(publish::event));
        if snapshot.tick % 100 == 0 || session.is_over() {
            race.standings.push(publish::standings(session.world()));
        }
    }
    race
}
