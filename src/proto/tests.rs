use proptest::prelude::*;

use super::keys::{self, ParsedKey, Topic};
use super::*;
use crate::track::Obstacle;

fn race() -> RaceId {
    RaceId::new("r1").unwrap()
}

fn car(id: &str) -> CarId {
    CarId::new(id).unwrap()
}

fn command() -> Command {
    Command {
        v: Version,
        car: car("blue"),
        tick: 42,
        input: [0.7, -0.12],
        stats: SolveStats {
            status: SolveStatus::MaxIterations,
            solve_ms: 3.25,
            inner_iterations: 120,
            outer_iterations: 1,
        },
        proof: "k3y".into(),
    }
}

fn tick() -> Tick {
    Tick {
        v: Version,
        tick: 7,
        t: 0.231,
        sent_ns: 1_700_000_000_123_456_789,
        cars: vec![
            CarTick {
                id: car("blue"),
                state: [1.0, 2.0, 0.5, 3.0, -0.1, 0.2],
                status: CarStatus::Running,
                laps: 1,
            },
            CarTick {
                id: car("red"),
                state: [0.0; 6],
                status: CarStatus::Retired { reason: "collision with wall".into() },
                laps: 0,
            },
        ],
    }
}

fn race_info() -> RaceInfo {
    RaceInfo {
        v: Version,
        race: race(),
        track: TrackInfo {
            name: "track_a".into(),
            csv: "# x_m,y_m,w_tr_right_m,w_tr_left_m\n0,0,1,1\n".into(),
        },
        obstacles: vec![Obstacle { x: 1.0, y: 2.0, radius: 0.2 }],
        laps: 3,
        ts: 0.033,
        time_limit_s: 120.0,
        clock: ClockMode::Lockstep,
        cars: vec![CarSlot {
            id: car("blue"),
            profile: "nmpc-paper".into(),
            taken: false,
            lidar: None,
        }],
        plans: true,
    }
}

// ---- keys -------------------------------------------------------------------------------

#[test]
fn keys_are_under_the_race_prefix() {
    let (r, c) = (race(), car("car_7-b"));
    assert_eq!(keys::info(&r), "pitwall/r1/info");
    assert_eq!(keys::join(&r, &c), "pitwall/r1/join/car_7-b");
    assert_eq!(keys::join_all(&r), "pitwall/r1/join/*");
    assert_eq!(keys::tick(&r), "pitwall/r1/tick");
    assert_eq!(keys::cmd(&r, &c), "pitwall/r1/car/car_7-b/cmd");
    assert_eq!(keys::cmd_all(&r), "pitwall/r1/car/*/cmd");
    assert_eq!(keys::plan(&r, &c), "pitwall/r1/car/car_7-b/plan");
    assert_eq!(keys::plan_all(&r), "pitwall/r1/car/*/plan");
    assert_eq!(keys::events(&r), "pitwall/r1/events");
    assert_eq!(keys::standings(&r), "pitwall/r1/standings");
    assert_eq!(keys::agent_token(&r, &c), "pitwall/r1/agents/car_7-b");
    assert_eq!(keys::agents_all(&r), "pitwall/r1/agents/*");
    assert_eq!(keys::race_all(&r), "pitwall/r1/**");
}

#[test]
fn hostile_ids_are_refused() {
    for bad in ["", "a/b", "*", "**", "a*", "$*", "a b", "a?x=1", "a#b", "é", "..", "a\n", "a\0"] {
        assert!(CarId::new(bad).is_err(), "{bad:?} must not be a car id");
        assert!(RaceId::new(bad).is_err(), "{bad:?} must not be a race id");
    }
    let long = "a".repeat(keys::MAX_ID_LEN + 1);
    let err = CarId::new(long).unwrap_err();
    assert!(err.to_string().contains("at most 64"), "{err}");
    assert!(CarId::new("a".repeat(keys::MAX_ID_LEN)).is_ok());
    let err = CarId::new("blue/cmd").unwrap_err().to_string();
    assert!(err.contains("'/'") && err.contains("car id"), "{err}");
}

#[test]
fn a_hostile_id_in_a_message_fails_to_decode() {
    let json = String::from_utf8(encode(&command())).unwrap().replace("\"blue\"", "\"x/*\"");
    let err = decode::<Command>(json.as_bytes()).unwrap_err().to_string();
    assert!(err.contains("car id") && err.contains("'/'"), "{err}");
}

#[test]
fn parse_recovers_every_concrete_key() {
    let (r, c) = (race(), car("blue"));
    let cases = [
        (keys::info(&r), Topic::Info),
        (keys::tick(&r), Topic::Tick),
        (keys::events(&r), Topic::Events),
        (keys::standings(&r), Topic::Standings),
        (keys::join(&r, &c), Topic::Join(c.clone())),
        (keys::cmd(&r, &c), Topic::Cmd(c.clone())),
        (keys::plan(&r, &c), Topic::Plan(c.clone())),
        (keys::agent_token(&r, &c), Topic::Agent(c.clone())),
    ];
    for (key, topic) in cases {
        assert_eq!(keys::parse(&key).unwrap(), ParsedKey { race: r.clone(), topic }, "{key}");
    }
    assert_eq!(keys::car_of(&r, &keys::cmd(&r, &c)), Some(c.clone()));
    assert_eq!(keys::car_of(&r, &keys::tick(&r)), None);
    // Another race's command is not ours.
    assert_eq!(keys::car_of(&RaceId::new("r2").unwrap(), &keys::cmd(&r, &c)), None);
}

#[test]
fn parse_refuses_wildcards_and_strangers() {
    let r = race();
    for key in [
        keys::cmd_all(&r),
        keys::join_all(&r),
        keys::race_all(&r),
        "pitwall/r1/car/blue/cmd/extra".into(),
        "pitwall/r1/car/blue".into(),
        "other/r1/tick".into(),
        "pitwall".into(),
        "pitwall/r1".into(),
        "pitwall/r1/car//cmd".into(),
        String::new(),
    ] {
        assert!(keys::parse(&key).is_err(), "{key:?} must not parse");
    }
}

// ---- codec ------------------------------------------------------------------------------

#[test]
fn every_message_round_trips() {
    fn rt<T: Message + PartialEq + std::fmt::Debug>(m: T) {
        let bytes = encode(&m);
        assert_eq!(decode::<T>(&bytes).unwrap(), m);
    }
    rt(command());
    rt(tick());
    rt(race_info());
    rt(JoinRequest {
        v: Version,
        car: car("blue"),
        credential: "s3cret".into(),
        agent: "pitwall 0.1".into(),
    });
    rt(JoinReply {
        v: Version,
        car: car("blue"),
        outcome: JoinOutcome::Accepted { session_key: "k".into() },
    });
    rt(JoinReply {
        v: Version,
        car: car("blue"),
        outcome: JoinOutcome::Refused { reason: "taken".into() },
    });
    rt(Plan { v: Version, car: car("blue"), tick: 3, positions: vec![[1.0, 2.0], [1.5, 2.5]] });
    rt(Event {
        v: Version,
        kind: "lap".into(),
        t: 12.5,
        data: serde_json::json!({"car": "blue", "lap": 1}),
    });
    rt(Standings { v: Version, t: 12.5, data: serde_json::json!([{"car": "blue", "pos": 1}]) });
}

#[test]
fn the_wire_form_is_plain_json_with_v() {
    let json: serde_json::Value = serde_json::from_slice(&encode(&command())).unwrap();
    assert_eq!(json["v"], 3);
    assert_eq!(json["car"], "blue");
    assert_eq!(json["stats"]["status"], "max_iterations");
    let json: serde_json::Value = serde_json::from_slice(&encode(&tick())).unwrap();
    assert_eq!(
        json["cars"][1]["status"],
        serde_json::json!({"kind": "retired", "reason": "collision with wall"})
    );
    let json: serde_json::Value = serde_json::from_slice(&encode(&race_info())).unwrap();
    assert_eq!(json["clock"], "lockstep");
}

#[test]
fn trailing_bytes_are_refused() {
    let good = encode(&command());
    for tail in [&b" "[..], b"\n", b"x", b"{}", b"\0"] {
        let mut bytes = good.clone();
        bytes.extend_from_slice(tail);
        match decode::<Command>(&bytes) {
            Err(DecodeError::TrailingBytes { end, len, .. }) => {
                assert_eq!((end, len), (good.len(), bytes.len()));
            }
            other => panic!("tail {tail:?}: expected TrailingBytes, got {other:?}"),
        }
    }
}

#[test]
fn oversized_payloads_are_refused_before_parsing() {
    let mut cmd = command();
    cmd.proof = "x".repeat(codec::SMALL_LIMIT);
    let err = decode::<Command>(&encode(&cmd)).unwrap_err();
    assert!(matches!(err, DecodeError::TooLarge { limit: 65536, .. }), "{err}");
    assert!(err.to_string().contains("command"), "{err}");
    // Race info carries a whole track: a 1 MiB CSV is fine there.
    let mut info = race_info();
    info.track.csv = "0,0,1,1\n".repeat(128 * 1024);
    assert!(decode::<RaceInfo>(&encode(&info)).is_ok());
    info.track.csv = "0,0,1,1\n".repeat(600 * 1024);
    assert!(matches!(decode::<RaceInfo>(&encode(&info)), Err(DecodeError::TooLarge { .. })));
}

#[test]
fn a_wrong_version_names_both_versions() {
    assert_eq!(PROTOCOL_VERSION, 3);
    // A command of version 1 (its proof was the session key itself) is refused as such.
    let json = String::from_utf8(encode(&command())).unwrap().replace("\"v\":3", "\"v\":1");
    let err = decode::<Command>(json.as_bytes()).unwrap_err();
    assert!(matches!(err, DecodeError::Version { got: 1, expected: 3, .. }), "{err:?}");
    let msg = err.to_string();
    assert!(
        msg.contains("protocol version mismatch: the message has v = 1, this build speaks v = 3"),
        "{msg}"
    );
    // A tick of version 2 (it had no `sent_ns`) is a version mismatch, not a missing field.
    let mut v2: serde_json::Value = serde_json::from_slice(&encode(&tick())).unwrap();
    v2["v"] = 2.into();
    v2.as_object_mut().unwrap().remove("sent_ns");
    let err = decode::<Tick>(v2.to_string().as_bytes()).unwrap_err();
    assert!(matches!(err, DecodeError::Version { got: 2, expected: 3, .. }), "{err:?}");
    // A message of a future version with fields this build does not know is still reported
    // as a version mismatch, not as an unknown field.
    let future = br#"{"v":4,"car":"blue","tick":1,"input":[0,0],"throttle_map":"x"}"#;
    assert!(matches!(decode::<Command>(future), Err(DecodeError::Version { got: 4, .. })));
    let none = br#"{"car":"blue","tick":1}"#;
    assert!(matches!(decode::<Command>(none), Err(DecodeError::MissingVersion { .. })));
}

#[test]
fn unknown_fields_are_refused_at_every_level() {
    let base: serde_json::Value = serde_json::from_slice(&encode(&command())).unwrap();
    let mut top = base.clone();
    top["extra"] = 1.into();
    let mut nested = base.clone();
    nested["stats"]["extra"] = 1.into();
    for bad in [top, nested] {
        let err = decode::<Command>(&serde_json::to_vec(&bad).unwrap()).unwrap_err().to_string();
        assert!(err.contains("unknown field") && err.contains("extra"), "{err}");
    }
    let mut t: serde_json::Value = serde_json::from_slice(&encode(&tick())).unwrap();
    t["cars"][1]["status"]["extra"] = 1.into();
    assert!(decode::<Tick>(&serde_json::to_vec(&t).unwrap()).is_err());
    let mut t: serde_json::Value = serde_json::from_slice(&encode(&tick())).unwrap();
    t["cars"][0]["status"]["extra"] = 1.into();
    assert!(decode::<Tick>(&serde_json::to_vec(&t).unwrap()).is_err(), "unit variant + field");
    t["cars"][0]["status"] = serde_json::json!({"kind": "running", "reason": "x"});
    assert!(decode::<Tick>(&serde_json::to_vec(&t).unwrap()).is_err(), "running + reason");
    t["cars"][0]["status"] = serde_json::json!({"kind": "retired"});
    assert!(decode::<Tick>(&serde_json::to_vec(&t).unwrap()).is_err(), "retired, no reason");
    let mut j = serde_json::to_value(JoinReply {
        v: Version,
        car: car("blue"),
        outcome: JoinOutcome::Refused { reason: "taken".into() },
    })
    .unwrap();
    j["outcome"]["extra"] = 1.into();
    assert!(decode::<JoinReply>(&serde_json::to_vec(&j).unwrap()).is_err(), "join + field");
    let mut r: serde_json::Value = serde_json::from_slice(&encode(&race_info())).unwrap();
    r["obstacles"][0]["mass"] = 1.into();
    assert!(decode::<RaceInfo>(&serde_json::to_vec(&r).unwrap()).is_err());
}

#[test]
fn a_non_finite_state_does_not_survive_the_wire() {
    let mut t = tick();
    t.cars[0].state[3] = f64::NAN;
    let err = decode::<Tick>(&encode(&t)).unwrap_err();
    assert!(err.to_string().starts_with("decoding tick:"), "{err}");
}

#[test]
fn empty_and_garbage_payloads_are_errors() {
    assert!(matches!(decode::<Command>(b""), Err(DecodeError::Empty { .. })));
    assert!(matches!(decode::<Command>(b"   "), Err(DecodeError::Empty { .. })));
    for bad in [&b"null"[..], b"[]", b"\"hi\"", b"{", b"\xff\xfe", b"{\"v\":3}"] {
        assert!(decode::<Command>(bad).is_err(), "{bad:?}");
    }
}

// ---- command validation -----------------------------------------------------------------

#[test]
fn commands_inside_the_box_are_valid_including_its_edges() {
    for input in
        [[0.0, 0.0], [1.0, std::f64::consts::FRAC_PI_2], [0.5, -std::f64::consts::FRAC_PI_2]]
    {
        let mut c = command();
        c.input = input;
        assert_eq!(c.validate(), Ok(()), "{input:?}");
    }
}

#[test]
fn out_of_range_or_non_finite_commands_are_rejected_not_clamped() {
    let cases = [
        ([1.0 + 1e-12, 0.0], "d = "),
        ([-1.0 - 1e-12, 0.0], "d = "),
        ([0.5, 1.6], "delta = "),
        ([0.5, -1.6], "delta = "),
        ([f64::NAN, 0.0], "d is not finite"),
        ([0.5, f64::INFINITY], "delta is not finite"),
    ];
    for (input, needle) in cases {
        let mut c = command();
        c.input = input;
        let err = c.validate().unwrap_err().to_string();
        assert!(
            err.contains(needle) && err.contains("car blue") && err.contains("tick 42"),
            "{err}"
        );
        // Rejected means untouched: the command still says what the agent sent.
        assert_eq!(c.input[0].to_bits(), input[0].to_bits());
    }
    for ms in [-1.0, Command::MAX_SOLVE_MS * 1.001, 1e300] {
        let mut c = command();
        c.stats.solve_ms = ms;
        assert!(matches!(c.validate(), Err(InvalidCommand::BadSolveTime { .. })), "{ms}");
    }
}

#[test]
fn solve_status_mirrors_the_solver() {
    use crate::control::nmpc::SolveStatus as S;
    for (s, w) in [
        (S::Converged, SolveStatus::Converged),
        (S::MaxIterations, SolveStatus::MaxIterations),
        (S::OutOfTime, SolveStatus::OutOfTime),
        (S::Failed, SolveStatus::Failed),
    ] {
        assert_eq!(SolveStatus::from(s), w);
        // Same wire name as the solver's own report.
        assert_eq!(serde_json::to_value(w).unwrap(), s.name());
    }
}

// ---- properties -------------------------------------------------------------------------

fn id_strategy() -> impl Strategy<Value = CarId> {
    "[A-Za-z0-9_-]{1,64}".prop_map(|s| CarId::new(s).unwrap())
}

fn finite() -> impl Strategy<Value = f64> {
    any::<f64>().prop_filter("finite", |x| x.is_finite())
}

fn status_strategy() -> impl Strategy<Value = CarStatus> {
    prop_oneof![
        Just(CarStatus::Running),
        Just(CarStatus::Finished),
        ".{0,40}".prop_map(|reason| CarStatus::Retired { reason }),
    ]
}

prop_compose! {
    fn command_strategy()(
        car in id_strategy(),
        tick in any::<u64>(),
        input in [finite(), finite()],
        solve_ms in finite(),
        inner in any::<u64>(),
        outer in any::<u64>(),
        status in prop_oneof![
            Just(SolveStatus::Converged), Just(SolveStatus::MaxIterations),
            Just(SolveStatus::OutOfTime), Just(SolveStatus::Failed)
        ],
        proof in ".{0,80}",
    ) -> Command {
        Command {
            v: Version, car, tick, input, proof,
            stats: SolveStats {
                status, solve_ms, inner_iterations: inner, outer_iterations: outer,
            },
        }
    }
}

prop_compose! {
    fn tick_strategy()(
        tick in any::<u64>(),
        t in finite(),
        sent_ns in any::<u64>(),
        cars in prop::collection::vec(
            (id_strategy(), prop::array::uniform6(finite()), status_strategy(), any::<u32>())
                .prop_map(|(id, state, status, laps)| CarTick { id, state, status, laps }),
            0..8,
        ),
    ) -> Tick {
        Tick { v: Version, tick, t, sent_ns, cars }
    }
}

proptest! {
    #[test]
    fn decoding_arbitrary_bytes_never_panics(bytes in prop::collection::vec(any::<u8>(), 0..512)) {
        let _ = decode::<Command>(&bytes);
        let _ = decode::<Tick>(&bytes);
        let _ = decode::<RaceInfo>(&bytes);
        let _ = decode::<JoinRequest>(&bytes);
        let _ = decode::<JoinReply>(&bytes);
        let _ = decode::<Plan>(&bytes);
        let _ = decode::<Event>(&bytes);
        let _ = decode::<Standings>(&bytes);
    }

    #[test]
    fn decoding_mutated_messages_never_panics(
        cmd in command_strategy(),
        at in any::<prop::sample::Index>(),
        byte in any::<u8>(),
        cut in any::<prop::sample::Index>(),
    ) {
        let mut bytes = encode(&cmd);
        let i = at.index(bytes.len());
        bytes[i] = byte;
        let _ = decode::<Command>(&bytes);
        bytes.truncate(cut.index(bytes.len()));
        let _ = decode::<Command>(&bytes);
    }

    #[test]
    fn commands_round_trip(cmd in command_strategy()) {
        let back = decode::<Command>(&encode(&cmd)).unwrap();
        // Bit-exact: lockstep determinism needs the agent to see what the server computed.
        prop_assert_eq!(back.input[0].to_bits(), cmd.input[0].to_bits());
        prop_assert_eq!(back.input[1].to_bits(), cmd.input[1].to_bits());
        prop_assert_eq!(back, cmd);
    }

    #[test]
    fn ticks_round_trip(t in tick_strategy()) {
        let back = decode::<Tick>(&encode(&t)).unwrap();
        for (a, b) in back.cars.iter().zip(&t.cars) {
            for k in 0..6 {
                prop_assert_eq!(a.state[k].to_bits(), b.state[k].to_bits());
            }
        }
        prop_assert_eq!(back, t);
    }

    #[test]
    fn plans_round_trip(
        car in id_strategy(),
        tick in any::<u64>(),
        positions in prop::collection::vec([finite(), finite()], 0..60),
    ) {
        let p = Plan { v: Version, car, tick, positions };
        prop_assert_eq!(decode::<Plan>(&encode(&p)).unwrap(), p);
    }

    #[test]
    fn ids_are_exactly_the_safe_grammar(s in ".{0,70}") {
        let ok = !s.is_empty()
            && s.len() <= keys::MAX_ID_LEN
            && s.chars().all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-');
        prop_assert_eq!(CarId::new(s.clone()).is_ok(), ok);
        if ok {
            let r = race();
            let c = CarId::new(s).unwrap();
            prop_assert_eq!(keys::car_of(&r, &keys::cmd(&r, &c)), Some(c));
        }
    }
}
