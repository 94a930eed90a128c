//! What a car sees at a tick, and its controller's step on it: one function for the in-process
//! race, the car agent and the benches, so that a networked race gives the in-process digest
//! because both build the same [`Observation`] from the same field.

use super::opponents::PlanView;
use super::{Answer, Controller, Observation, ScanView};
use crate::model::{Input, State};
use crate::track::Obstacle;

/// One car of the field at a tick, as every other car is told of it.
#[derive(Debug, Clone, Copy)]
pub struct FieldCar<'a> {
    pub id: &'a str,
    /// The state the race publishes for it (measured, with the scenario's sensor noise).
    pub state: State,
    /// Still racing: neither finished nor retired.
    pub running: bool,
    /// Its newest plan from before this tick, if known: the tick it answered and its
    /// positions.
    pub plan: Option<(u64, &'a [[f64; 2]])>,
}

/// The other cars as one car sees them: the running ones, in the field's (starting) order,
/// and the plans known of them, each aged by the ticks since it was made.
#[derive(Debug, Default)]
pub struct Others<'a> {
    pub states: Vec<State>,
    pub plans: Vec<Option<PlanView<'a>>>,
}

impl<'a> Others<'a> {
    /// What car `me` sees of `field` at tick `tick` (buffers reused).
    pub fn of(&mut self, field: &[FieldCar<'a>], me: &str, tick: u64) {
        self.states.clear();
        self.plans.clear();
        for car in field.iter().filter(|c| c.running && c.id != me) {
            self.states.push(car.state);
            let view =
                car.plan.map(|(k, positions)| PlanView { age: tick.saturating_sub(k), positions });
            self.plans.push(view);
        }
    }
}

/// One car's step at tick `tick` (race time `t`): its own state and last input, the static
/// obstacles, the others of `field` as [`Others::of`] sees them, and its newest lidar scan.
#[allow(clippy::too_many_arguments)]
pub fn step_car(
    controller: &mut Controller,
    (me, state, u_prev): (&str, State, Input),
    (tick, t): (u64, f64),
    obstacles: &[Obstacle],
    field: &[FieldCar],
    scan: Option<ScanView>,
) -> Answer {
    let mut others = Others::default();
    others.of(field, me, tick);
    let obs = Observation {
        t,
        state,
        u_prev,
        obstacles,
        opponents: &others.states,
        plans: &others.plans,
        scan,
    };
    controller.step(&obs)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_car_sees_the_other_running_cars_in_order_with_their_plans_aged() {
        let plan = [[1.0, 2.0], [3.0, 4.0]];
        let car = |id, x: f64, running, plan| FieldCar {
            id,
            state: [x, 0.0, 0.0, 0.0, 0.0, 0.0],
            running,
            plan,
        };
        let field = [
            car("a", 1.0, true, Some((6, &plan[..]))),
            car("me", 2.0, true, None),
            car("out", 3.0, false, Some((6, &plan[..]))),
            car("b", 4.0, true, None),
        ];
        let mut others = Others::default();
        others.of(&field, "me", 7);
        assert_eq!(others.states.iter().map(|x| x[0]).collect::<Vec<_>>(), [1.0, 4.0]);
        assert_eq!(others.plans.len(), 2);
        let a = others.plans[0].expect("a's plan");
        assert_eq!((a.age, a.positions), (1, &plan[..]));
        assert!(others.plans[1].is_none());
        // A plan stamped at or after the tick is not older than it.
        let late = [car("a", 1.0, true, Some((9, &plan[..])))];
        others.of(&late, "me", 7);
        assert_eq!(others.plans[0].map(|p| p.age), Some(0));
    }
}
