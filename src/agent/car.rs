//! One car of an agent: its controller, built from a profile and the server's track, and the
//! step from a tick's state to a wire command.

use std::sync::Arc;
use std::time::{Duration, Instant};

use crate::control::view::{step_car, FieldCar};
use crate::control::Controller;
use crate::model::{Input, State};
use crate::proto::{proof, CarId, Command, Plan, RaceId, Scan, SolveStats, Version};
use crate::scenario::Profile;
use crate::track::{Obstacle, Track};

/// The controller a profile asks for, believing the profile's vehicle parameters: the same
/// construction as [`crate::race::drive::controller_for`], from the pieces an agent has (its own
/// profile file, the track and `Ts` the server sent) rather than from a scenario it never saw.
pub fn controller_from_profile(profile: &Profile, track: Arc<Track>, ts: f64) -> Controller {
    Controller::from_profile(profile, track, ts)
}

/// A car this agent drives: the controller, what it last sent, and the key of its join.
pub struct JoinedCar {
    pub car: CarId,
    /// The race joined: part of what each command's proof signs.
    race: RaceId,
    controller: Controller,
    /// The input sent for the previous tick: the `u(t_{i-1})` the controller starts from. In
    /// lockstep it is what the server applied; in realtime it is the agent's best knowledge.
    u_prev: Input,
    /// The session key of the accepted join: every command's proof is a MAC under it. Never
    /// sent (see [`crate::proto::proof`]).
    key: String,
    /// Test knob: a deterministic busy wait added to every step (see [`super::AgentOptions`]).
    extra_compute: Duration,
    /// Commands computed so far, for the exit message.
    pub steps: u64,
    /// The tick of the last step.
    last_tick: u64,
    /// Realtime with `compensate_link_delay`: the prediction over the link's delay.
    pub predictor: Option<super::latency::Predictor>,
    /// The ticks the next command will lag (set before each step; see `latency`).
    pub lag: usize,
    /// The last step's solve (s).
    pub last_solve_s: f64,
}

impl JoinedCar {
    pub fn new(
        (race, car): (RaceId, CarId),
        controller: Controller,
        key: String,
        extra_compute: Duration,
    ) -> Self {
        let u_prev = [0.0, 0.0];
        Self {
            car,
            race,
            controller,
            u_prev,
            key,
            extra_compute,
            steps: 0,
            last_tick: 0,
            predictor: None,
            lag: 0,
            last_solve_s: 0.0,
        }
    }

    /// Opponent predictions so far: (from their plans, by CTRV); zeros without an NMPC.
    pub fn predictions(&self) -> (u64, u64) {
        self.controller.predictions().unwrap_or((0, 0))
    }

    /// The plan of the last step, for `car/<car>/plan` (NMPC cars only).
    pub fn plan(&self) -> Option<Plan> {
        let positions = self.controller.plan()?;
        Some(Plan { v: Version, car: self.car.clone(), tick: self.last_tick, positions })
    }

    /// The command for tick `tick` at race time `t`, from the car's state (and its newest
    /// scan, for a car with a lidar) and the field of
    /// the tick: the other running cars, with the plans kept of them (which an
    /// opponent-aware NMPC takes as moving obstacles), as [`Others::of`](crate::control::view::Others::of) sees them.
    ///
    /// CPU-bound (an NMPC solve takes milliseconds): call it off the async runtime.
    pub fn step(
        &mut self,
        (tick, t): (u64, f64),
        (state, scan): (State, Option<&Scan>),
        obstacles: &[Obstacle],
        field: &[FieldCar],
    ) -> Command {
        let start = Instant::now();
        // Where the car will be when this command applies, rather than where it was.
        let state = match (&self.predictor, self.lag) {
            (Some(p), lag) if lag > 0 => p.predict(&state, lag, &self.u_prev),
            _ => state,
        };
        let me = (self.car.as_str(), state, self.u_prev);
        let scan = scan.map(super::scans::view);
        let c = step_car(&mut self.controller, me, (tick, t), obstacles, field, scan);
        // Spinning, not sleeping: the knob stands for a slower solver, which keeps a core
        // busy, and a sleep's wake-up would add the scheduler's jitter on top.
        while start.elapsed() < self.extra_compute {
            std::hint::spin_loop();
        }
        let mut stats = SolveStats::from_control(&c);
        stats.solve_ms = start.elapsed().as_secs_f64() * 1e3;
        self.last_solve_s = start.elapsed().as_secs_f64();
        if let Some(p) = &mut self.predictor {
            p.sent(c.u);
        }
        self.u_prev = c.u;
        self.steps += 1;
        self.last_tick = tick;
        let mut cmd = Command {
            v: Version,
            car: self.car.clone(),
            tick,
            input: c.u,
            stats,
            proof: String::new(),
        };
        proof::seal(&mut cmd, &self.key, &self.race);
        cmd
    }
}
