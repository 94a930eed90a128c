//! Laps at the line, the ranking and the results as written.

use super::*;

/// (e) Pure pursuit from the grid: the first crossing is not a lap, then two laps of about 29 s
/// whose sectors add up, then the finish.
#[test]
fn laps_are_counted_at_the_line() {
    let track = track1();
    let rules = RaceRules { laps: Some(2), ..RaceRules::default() };
    let mut w = world(track.clone(), vec![], rules, &["a"]);
    let mut pp = pursuit(&track);
    let events = run(&mut w, |w| vec![pp.step(&obs(w, 0))], 120.0);
    let laps: Vec<_> = events
        .iter()
        .filter_map(|e| match &e.kind {
            EventKind::LapCompleted { lap, lap_time_s, sectors_s, .. } => {
                Some((e.t_s, *lap, *lap_time_s, *sectors_s))
            }
            _ => None,
        })
        .collect();
    assert_eq!(laps.len(), 2, "{laps:?}");
    for (t, n, lap, sectors) in &laps {
        assert!((25.0..35.0).contains(lap), "lap {n}: {lap} s at {t}");
        assert!(sectors.iter().all(|s| *s > 5.0), "{sectors:?}");
        assert!((sectors.iter().sum::<f64>() - lap).abs() < 1e-9);
    }
    // Lap 1 starts at the first crossing, a fraction of a second after the start.
    let first_crossing = laps[0].0 - laps[0].2;
    assert!(first_crossing > 0.1 && first_crossing < 1.5, "{first_crossing}");
    assert!((laps[1].0 - laps[0].0 - laps[1].2).abs() < 1e-9);
    let r = w.results();
    let a = &r.leaderboard[0];
    assert_eq!((a.status, a.laps, a.position), (RaceStatus::Finished, 2, 1));
    assert!((a.total_time_s - laps[1].0).abs() < 1e-12);
    assert_eq!(a.best_lap_s, Some(laps[0].2.min(laps[1].2)));
    assert_eq!(a.sector_times_s.len(), 2);
    let fin: Vec<_> = events
        .iter()
        .filter(|e| matches!(e.kind, EventKind::Finished { position: 1, .. }))
        .collect();
    assert_eq!(fin.len(), 1);
    assert_eq!(r.over, Some(OverReason::NoCarRunning));
}

/// (e) Crossing backwards never counts, and neither does going back and forth after a lap.
#[test]
fn backwards_crossings_do_not_count() {
    let track = track1();
    let line = StartLine::of(&track);
    let l = track.length();
    let mut lt = LapTracker::default();
    let step = |lt: &mut LapTracker, a: f64, b: f64, gain: f64, t: f64| {
        lt.step(&line, l, ([a, 0.0], [b, 0.0]), gain, (t, 0.1))
    };
    assert!(step(&mut lt, -0.1, 0.1, 0.2, 0.0).is_none(), "the grid crossing is a reference");
    assert!(lt.started());
    // A lap's worth of progress, then backwards over the line: not a lap.
    lt.progress += l;
    assert!(step(&mut lt, 0.1, -0.1, -0.2, 30.0).is_none());
    // Forwards again, with the lap's progress still there: that one counts.
    let lap = step(&mut lt, -0.1, 0.1, 0.2, 31.0).expect("a lap");
    assert!((lap.time_s - 31.0).abs() < 1e-9 && lap.number == 1, "{lap:?}");
    // Back and forth right after: nothing.
    assert!(step(&mut lt, 0.1, -0.1, -0.2, 32.0).is_none());
    assert!(step(&mut lt, -0.1, 0.1, 0.2, 33.0).is_none());
    assert_eq!(lt.laps.len(), 1);

    // In the world: a car rolling backwards over the line from the front does not even start.
    let mut w = world(track.clone(), vec![], RaceRules::default(), &["a"]);
    w.place(0, [1.0, 0.0, PI, 3.0, 0.0, 0.0]);
    run(&mut w, |_| vec![[0.0, 0.0]], 3.0);
    let x = obs(&w, 0);
    assert!(x[PX] < -0.2 && x[VX] == 0.0, "rolled back over the line: {x:?}");
    let r = w.results();
    assert_eq!(r.leaderboard[0].laps, 0);
    assert!(r.leaderboard[0].progress_m < -1.0);
}

/// Pure pursuit along any polyline (the rear-axle law of `pure_pursuit`), at a fixed duty.
fn follow(path: &[[f64; 2]], hint: &mut usize, x: &State) -> Input {
    let vp = VehicleParams::default();
    let (s, c) = x[PHI].sin_cos();
    let rear = [x[PX] - vp.lr * c, x[PY] - vp.lr * s];
    let d2 = |p: [f64; 2]| (p[0] - rear[0]).powi(2) + (p[1] - rear[1]).powi(2);
    let window =
        (*hint..(*hint + 40).min(path.len())).min_by(|&a, &b| d2(path[a]).total_cmp(&d2(path[b])));
    *hint = window.unwrap_or(*hint);
    // 0.1 m between path points: 1.2 m ahead.
    let target = path[(*hint + 12).min(path.len() - 1)];
    let (dx, dy) = (target[0] - rear[0], target[1] - rear[1]);
    let (fwd, left) = (dx * c + dy * s, -dx * s + dy * c);
    let l = fwd.hypot(left).max(1e-6);
    let delta = (2.0 * (vp.lf + vp.lr) * left / (l * l)).atan();
    [0.45, delta]
}

/// (e) A short cut across the infield: the crossing after it is not a lap.
#[test]
fn a_short_cut_does_not_count() {
    let track = track1();
    let l = track.length();
    let (a, b) = (15.0, 78.0);
    let mut path: Vec<[f64; 2]> = Vec::new();
    let mut s = -1.0;
    while s < a {
        path.push(track.point_at(s));
        s += 0.1;
    }
    let (p, q) = (track.point_at(a), track.point_at(b));
    let n = ((q[0] - p[0]).hypot(q[1] - p[1]) / 0.1).ceil() as usize;
    for k in 1..n {
        let f = k as f64 / n as f64;
        path.push([p[0] + f * (q[0] - p[0]), p[1] + f * (q[1] - p[1])]);
    }
    s = b;
    while s < l + 10.0 {
        path.push(track.point_at(s));
        s += 0.1;
    }
    let mut w = world(
        track.clone(),
        vec![],
        RaceRules { laps: Some(1), ..RaceRules::default() },
        &["cutter"],
    );
    let mut hint = 0;
    let line = StartLine::of(&track);
    let mut crossings = 0;
    let mut last = obs(&w, 0);
    while crossings < 2 && w.time() < 60.0 {
        let x = obs(&w, 0);
        w.step(&[follow(&path, &mut hint, &x)]);
        let y = obs(&w, 0);
        if line.crossing([last[PX], last[PY]], [y[PX], y[PY]]).is_some() {
            crossings += 1;
        }
        last = y;
    }
    assert_eq!(crossings, 2, "the cut lap ends at the line");
    let r = w.results();
    let c = &r.leaderboard[0];
    assert_eq!((c.laps, c.status), (0, RaceStatus::Running), "{c:?}");
    assert!(c.progress_m < 0.7 * l, "credited {} m of {l}", c.progress_m);
}

/// (g) Finished by time, then the rest by laps and progress; gaps in s or laps.
#[test]
fn ranking_and_gaps() {
    use RaceStatus::*;
    let mut board = vec![
        entry("slow", Finished, 3, 330.0, 100.0),
        entry("e", Retired, 0, 20.0, 5.0),
        entry("c", Running, 2, 250.0, 110.0),
        entry("fast", Finished, 3, 331.0, 98.0),
        entry("d", Retired, 2, 260.0, 80.0),
    ];
    rank(&mut board);
    let order: Vec<_> = board.iter().map(|s| s.car.as_str()).collect();
    assert_eq!(order, ["fast", "slow", "d", "c", "e"]);
    assert_eq!(board.iter().map(|s| s.position).collect::<Vec<_>>(), [1, 2, 3, 4, 5]);
    assert_eq!(board[0].gap_s, Some(0.0));
    assert!((board[1].gap_s.expect("finished") - 2.0).abs() < 1e-12);
    assert_eq!(
        board.iter().map(|s| s.laps_down).collect::<Vec<_>>(),
        [None, None, Some(1), Some(1), Some(3)]
    );

    // With nobody finished, everyone is counted in laps behind the leader.
    let mut timed = vec![entry("x", Running, 4, 400.0, 60.0), entry("y", Running, 5, 500.0, 60.0)];
    rank(&mut timed);
    assert_eq!(
        (timed[0].car.as_str(), timed[0].laps_down, timed[1].laps_down),
        ("y", Some(0), Some(1))
    );

    let r = Results {
        track: "t".into(),
        ts: 0.033,
        laps: Some(3),
        time_s: 110.0,
        ticks: 3333,
        over: Some(OverReason::GraceExpired),
        leaderboard: board,
        incidents: vec![],
        digest: "0".into(),
    };
    let md = leaderboard_md(&r);
    assert_eq!(md.lines().filter(|l| l.starts_with("| ")).count(), 6, "{md}");
    assert!(
        md.contains("| 2 | slow |")
            && md.contains("+2.000 s")
            && md.contains("retired (agent_lost)"),
        "{md}"
    );
    assert!(collisions_md(&r).contains("No incidents."));
}

/// The names `results.json` promises, and events that read back.
#[test]
fn results_and_events_serialise_with_the_promised_names() {
    let (w, events) = ram(ContactPolicy::Ghost, 1.0);
    let r = w.results();
    let v = serde_json::to_value(&r).expect("results serialise");
    let s = &v["leaderboard"][0];
    for key in [
        "position",
        "car",
        "profile",
        "status",
        "laps",
        "total_time_s",
        "best_lap_s",
        "lap_times_s",
        "missed_ticks",
        "late_ticks",
        "gap_s",
        "incidents",
        "overtakes",
        "penalty_s",
    ] {
        assert!(s.get(key).is_some(), "leaderboard entry lacks {key}: {s}");
    }
    for key in ["mean", "p50", "p99", "max"] {
        assert!(s["solve_ms"].get(key).is_some(), "solve_ms lacks {key}");
    }
    let i = &v["incidents"][0];
    assert_eq!(i["kind"], "car_car");
    assert_eq!(i["fault"]["kind"], "rear_end");
    assert_eq!(i["fault"]["at_fault"], "rammer");
    for key in [
        "cars",
        "t_start_s",
        "t_end_s",
        "x",
        "y",
        "max_penetration_m",
        "relative_speed_mps",
        "fault",
    ] {
        assert!(i.get(key).is_some(), "incident lacks {key}: {i}");
    }
    assert!(v.get("digest").is_some());
    let back: Results = serde_json::from_value(v).expect("results read back");
    assert_eq!(back, r);
    for e in &events {
        let j = serde_json::to_string(e).expect("event serialises");
        let kind_ok = j.contains("\"event\":\"incident_") || j.contains("\"event\":\"overtake\"");
        assert!(j.starts_with("{\"t_s\":") && kind_ok, "{j}");
        assert_eq!(&serde_json::from_str::<RaceEvent>(&j).expect("reads back"), e);
    }
    let md = collisions_md(&r);
    assert!(
        md.contains("| 1 | car_car (rear end, rammer behind, at fault rammer) | parked × rammer |"),
        "{md}"
    );
}
