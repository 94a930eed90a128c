//! A race's lidar scans recomputed from its run folder (`pitwall::race::RunScans`) are the
//! scans the race took, bit for bit. The race is driven tick by tick here, as the in-process
//! runner does, so that every scan can be kept as it is taken: three pure-pursuit cars with a
//! noisy lidar scanning every other tick, an obstacle ahead of the grid, the leader withdrawn
//! early (the others drive past its parked body) and the last car silent until too many missed
//! ticks retire it. Both retirements fall on scan ticks, whose scans still see the car. And
//! `pitwall report RUN_DIR --scan CAR --at T` on that run folder: its files, its refusals.

use std::collections::BTreeMap;
use std::fs;
use std::path::Path;
use std::process::Command;

use pitwall::control::view::{step_car, FieldCar};
use pitwall::model::{PX, PY};
use pitwall::race::drive::controller_for;
use pitwall::race::{read_run, CarCommand, RunRecord, RunScans, Session};
use pitwall::report::{scan_at, ScanAtError};
use pitwall::scenario::{parse_scenario, Scenario};
use pitwall::sim::{RaceStatus, RetireReason};
use pitwall::track::Track;

/// Ticks raced (then the race is stopped: its telemetry is written by then).
const TICKS: u64 = 420;
/// The leader is withdrawn once this tick is reached (after its scans).
const WITHDRAWN: (usize, u64) = (0, 90);
/// The last car sends nothing from this tick: the 4th miss in a row retires it, at 304.
const SILENT: (usize, u64) = (2, 301);

fn scenario() -> Scenario {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let track_path = root.join("tracks/paper-track1.csv");
    let csv = fs::read_to_string(&track_path).unwrap();
    let track = Track::from_csv_str("t", &csv, Track::DEFAULT_SPACING).unwrap();
    // On the way, a metre left of the centre line, 8 m past the line.
    let (p, h) = (track.point_at(8.0), track.heading(track.index_at(8.0)));
    let (ox, oy) = (p[0] - h.sin(), p[1] + h.cos());
    let mut text = format!(
        "name = \"scans\"\ntrack = {track_path:?}\nlaps = 2\nseed = 11\n\
         [rules]\nmax_missed_ticks = 3\n\
         [[obstacles]]\nx = {ox}\ny = {oy}\nradius = 0.3\n\
         [sensors.lidar]\nbeams = 541\nsigma_m = 0.02\nevery = 2\n"
    );
    for id in ["lead", "mid", "last"] {
        text += &format!(
            "[[cars]]\nid = \"{id}\"\nprofile = {:?}\n",
            root.join("agents/pure-pursuit.toml")
        );
    }
    let path = root.join("scans.toml");
    parse_scenario(&path, &text, |p: &Path| fs::read_to_string(p)).unwrap_or_else(|e| panic!("{e}"))
}

/// Races the scenario into `dir`; every scan the race took, by (car, tick).
fn race(scenario: &Scenario, dir: &Path) -> BTreeMap<(usize, u64), Vec<f32>> {
    let mut session = Session::new(scenario, "scans-test", dir).unwrap_or_else(|e| panic!("{e}"));
    let mut controllers: Vec<_> =
        scenario.cars.iter().map(|c| controller_for(c, scenario)).collect();
    let mut taken = BTreeMap::new();
    let keep = |session: &Session, taken: &mut BTreeMap<_, _>| {
        let snap = session.observations();
        for (i, car) in snap.cars.iter().enumerate() {
            if let Some(s) = car.scan.as_ref().filter(|s| s.tick == snap.tick) {
                taken.insert((i, s.tick), s.ranges.clone());
            }
        }
    };
    keep(&session, &mut taken);
    while !session.is_over() && session.observations().tick < TICKS {
        let snap = session.observations().clone();
        let field: Vec<FieldCar> = snap
            .cars
            .iter()
            .map(|c| FieldCar {
                id: &c.id,
                state: c.measured,
                running: c.status == RaceStatus::Running,
                plan: None,
            })
            .collect();
        let mut commands = vec![CarCommand::default(); snap.cars.len()];
        for (i, car) in snap.cars.iter().enumerate() {
            if car.status != RaceStatus::Running {
                continue;
            }
            if i == SILENT.0 && snap.tick >= SILENT.1 {
                commands[i].missed = true;
                continue;
            }
            let me = (car.id.as_str(), car.measured, car.input);
            let obstacles = &scenario.obstacles;
            let c =
                step_car(&mut controllers[i], me, (snap.tick, snap.t_s), obstacles, &field, None);
            commands[i].input = Some(c.u);
        }
        session.step(&commands).unwrap_or_else(|e| panic!("{e}"));
        keep(&session, &mut taken);
        if session.observations().tick == WITHDRAWN.1 {
            session.retire("lead", RetireReason::Withdrawn).unwrap();
        }
    }
    session.finish(true).unwrap();
    taken
}

/// Every scan `scans` recomputes for `run`, by (car, tick), over the ticks of the telemetry.
fn recomputed(run: &RunRecord) -> BTreeMap<(usize, u64), Vec<f32>> {
    let scans = RunScans::new(run);
    let mut out = BTreeMap::new();
    let (mut others, mut ranges) = (Vec::new(), Vec::new());
    for car in 0..run.cars.len() {
        for &tick in &run.cars[car].tick {
            if scans.scan(car, tick, &mut others, &mut ranges) {
                out.insert((car, tick), ranges.clone());
            }
        }
    }
    out
}

/// The ranges' bits: equal means the same f32, not merely within a rounding.
fn bits(v: &[f32]) -> Vec<u32> {
    v.iter().map(|r| r.to_bits()).collect()
}

#[test]
fn scans_recomputed_from_the_run_folder_are_the_race_s_bit_for_bit() {
    let scenario = scenario();
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("run");
    let taken = race(&scenario, &dir);
    let run = read_run(&dir).unwrap();
    assert_eq!(run.lidars.iter().flatten().count(), 3, "every car carries the lidar");
    let statuses =
        |car: usize| run.cars[car].car_status.iter().filter(|s| **s == RaceStatus::Retired);
    assert!(statuses(0).count() > 0 && statuses(2).count() > 0, "two cars retired");

    let again = recomputed(&run);
    // The race's last tick has no telemetry row, so no poses to recompute it from.
    let last = run.cars[0].tick.last().copied().unwrap();
    let comparable: BTreeMap<_, _> = taken.iter().filter(|((_, k), _)| *k <= last).collect();
    assert!(comparable.len() > 300, "{} scans compared", comparable.len());
    let missing: Vec<_> = comparable.keys().filter(|k| !again.contains_key(k)).collect();
    let extra: Vec<_> = again.keys().filter(|k| !comparable.contains_key(k)).collect();
    assert!(
        missing.is_empty() && extra.is_empty(),
        "(car, tick) {missing:?} not recomputed, {extra:?} not raced"
    );
    for (&&(car, tick), ranges) in &comparable {
        let (a, b) = (bits(&again[&(car, tick)]), bits(ranges));
        let off: Vec<usize> = (0..a.len().max(b.len())).filter(|&i| a.get(i) != b.get(i)).collect();
        assert!(
            off.is_empty(),
            "car {car} tick {tick}: {} beams differ, the first {} ({:?} recomputed, {:?} raced)",
            off.len(),
            off[0],
            again[&(car, tick)].get(off[0]),
            ranges.get(off[0])
        );
    }
    // The retired cars' last scans are those of their retirement's tick.
    assert_eq!(again.keys().rfind(|(c, _)| *c == WITHDRAWN.0), Some(&(0, WITHDRAWN.1)));
    assert_eq!(again.keys().rfind(|(c, _)| *c == SILENT.0), Some(&(2, 304)));

    // Each part of the scene shows in these scans, so the comparison above covers it: the
    // obstacle, and the leader's absence once withdrawn (parked where it stopped, it would
    // be in the way of the cars behind).
    let mut no_obstacle = run.clone();
    no_obstacle.setup.obstacles.clear();
    assert_ne!(recomputed(&no_obstacle), again, "the obstacle is seen");
    let mut parked = run.clone();
    parked.cars[0].car_status.fill(RaceStatus::Running);
    let in_the_way = recomputed(&parked)
        .iter()
        .filter(|((c, k), r)| *c != 0 && *k > WITHDRAWN.1 && again.get(&(*c, *k)) != Some(*r))
        .count();
    assert!(in_the_way >= 3, "a parked leader would be in {in_the_way} scans of the others");
}

#[test]
fn the_newest_scan_at_or_before_a_tick_skips_the_ticks_without_one() {
    let scenario = scenario();
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("run");
    race(&scenario, &dir);
    let run = read_run(&dir).unwrap();
    let scans = RunScans::new(&run);
    assert!(scans.any());
    assert_eq!(scans.newest(1, 0), Some(0));
    assert_eq!(scans.newest(1, 7), Some(6), "every other tick");
    assert_eq!(scans.newest(0, 200), Some(WITHDRAWN.1), "a withdrawn car scans no more");
    assert_eq!(scans.newest(1, 10_000), Some(418), "the last scan of the telemetry (rows to 419)");
}

#[test]
fn report_scan_writes_the_scan_at_a_time_and_names_what_is_wrong() {
    let scenario = scenario();
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("run");
    let taken = race(&scenario, &dir);
    let pitwall = |args: &[&str]| {
        let mut command = Command::new(env!("CARGO_BIN_EXE_pitwall"));
        let out = command.arg("report").arg(&dir).args(args).output().expect("pitwall runs");
        let text = |b: &[u8]| String::from_utf8_lossy(b).into_owned();
        (out.status.success(), text(&out.stdout), text(&out.stderr))
    };

    // 5 s is tick 151.5: the newest scan at or before it is tick 150's.
    let (ok, stdout, stderr) = pitwall(&["--scan", "mid", "--at", "5"]);
    assert!(ok, "{stderr}");
    let paths: Vec<&str> = stdout.lines().collect();
    let name = |ext: &str| dir.join(format!("scan-mid-150.{ext}")).display().to_string();
    assert_eq!(paths, [name("svg"), name("csv")], "{stdout}");
    let svg = fs::read_to_string(name("svg")).unwrap();
    assert!(svg.starts_with("<svg") && svg.contains("mid, tick 150"), "{}", &svg[..200]);
    let csv = fs::read_to_string(name("csv")).unwrap();
    let mut rows = csv.lines();
    assert_eq!(rows.next(), Some("beam,angle_rad,range_m,x_m,y_m"));
    let ranges: Vec<f32> =
        rows.map(|r| r.split(',').nth(2).unwrap().parse::<f32>().unwrap()).collect();
    assert_eq!(bits(&ranges), bits(&taken[&(1, 150)]), "the CSV holds the race's ranges");
    assert!(!dir.join("report.html").exists(), "a scan is asked for, not the report");

    for (args, expect) in [
        (
            &["--scan", "nope", "--at", "1"][..],
            "no car \"nope\" in this race; its cars are lead, mid, last",
        ),
        (
            &["--scan", "mid", "--at", "99"],
            "--at 99 s is outside the race: its telemetry runs from 0 to 13.827 s",
        ),
        (&["--scan", "mid", "--at", "-1"], "is outside the race"),
        (&["--scan", "last", "--at", "13"], "scan-last-304"),
    ] {
        let (ok, stdout, stderr) = pitwall(args);
        assert!(stdout.contains(expect) || stderr.contains(expect), "{args:?}: {stdout}{stderr}");
        assert_eq!(ok, expect.starts_with("scan-"), "{args:?}: {stderr}");
    }

    // A car without a lidar, in a race with one and in a race without.
    let mut run = read_run(&dir).unwrap();
    run.lidars[1] = None;
    let with = vec!["lead".to_owned(), "last".to_owned()];
    let err = scan_at(&run, "mid", 1.0).unwrap_err();
    assert_eq!(err, ScanAtError::NoLidar { car: "mid".into(), with });
    assert!(err.to_string().contains("lidar = false; the cars with one are lead, last"), "{err}");
    run.lidars.iter_mut().for_each(|l| *l = None);
    let err = scan_at(&run, "mid", 1.0).unwrap_err().to_string();
    assert!(err.contains("its scenario.toml has no [sensors.lidar]"), "{err}");
}

/// Standard base64 (with padding) decoded, as the page's `atob` reads the replay's ranges.
fn unbase64(s: &str) -> Vec<u8> {
    const ABC: &[u8] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let six: Vec<u32> = s
        .bytes()
        .filter(|&b| b != b'=')
        .map(|b| ABC.iter().position(|&a| a == b).expect("a base64 letter") as u32)
        .collect();
    let mut out = Vec::new();
    for q in six.chunks(4) {
        let n = q.iter().enumerate().fold(0, |n, (i, &v)| n | v << (18 - 6 * i));
        out.extend((0..q.len() - 1).map(|i| (n >> (16 - 8 * i)) as u8));
    }
    out
}

#[test]
fn the_replay_shows_the_scans_as_raced_thinned_and_none_after_a_car_left() {
    let scenario = scenario();
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("run");
    let taken = race(&scenario, &dir);
    let run = read_run(&dir).unwrap();
    let page = pitwall::report::html(&run);
    let start = page.find("id=\"replay-data\">").unwrap() + "id=\"replay-data\">".len();
    let end = start + page[start..].find("</script>").unwrap();
    let data: serde_json::Value = serde_json::from_str(&page[start..end]).unwrap();
    let scans = data["scans"].as_array().expect("the lidar cars' scans");
    assert_eq!(scans.len(), 3, "every car carries the lidar");
    assert!(page.contains("id=\"replay-scan\"") && page.contains("function pitwallScanLayer"));

    let last = run.cars[0].tick.last().copied().unwrap();
    for s in scans {
        let car = s["car"].as_u64().unwrap() as usize;
        // About 0.1 s apart, on the lidar's ticks (every other one).
        let step = s["step"].as_u64().unwrap();
        let dt = step as f64 * run.setup.ts;
        assert!(step % 2 == 0 && (0.1..0.1 + 2.0 * run.setup.ts).contains(&dt), "step {step}");
        // 541 beams: every 5th, 109 of them, 1 cm a unit.
        let stride = 541_usize.div_ceil(120);
        assert_eq!(s["beams"], 109);
        assert_eq!(s["max_cm"], 1000);
        let r = s["r"].as_array().unwrap();
        assert_eq!(r.len() as u64, (last + 1).div_ceil(step), "a slot per kept tick");
        let mut shown = 0;
        for (j, packed) in r.iter().enumerate() {
            let tick = j as u64 * step;
            let packed = packed.as_str().unwrap();
            let Some(raced) = taken.get(&(car, tick)) else {
                assert_eq!(packed, "", "car {car} took no scan at tick {tick}");
                continue;
            };
            let cm: Vec<u16> =
                unbase64(packed).chunks(2).map(|b| u16::from_le_bytes([b[0], b[1]])).collect();
            let want: Vec<u16> = raced
                .iter()
                .step_by(stride)
                .map(|&m| (f64::from(m) * 100.0).round() as u16)
                .collect();
            assert_eq!(cm, want, "car {car} tick {tick}");
            // Drawn from where it was taken: the telemetry's pose, to the cm.
            let row = run.cars[car].tick.binary_search(&tick).unwrap();
            let (x, y) = (run.cars[car].x[row][PX], run.cars[car].x[row][PY]);
            assert!((s["x"][j].as_f64().unwrap() - x).abs() <= 0.005, "car {car} tick {tick}");
            assert!((s["y"][j].as_f64().unwrap() - y).abs() <= 0.005, "car {car} tick {tick}");
            shown += 1;
        }
        // The two retired cars, retired between steps: no scan once they left.
        let gone = [WITHDRAWN, (SILENT.0, 304)].iter().find(|(c, _)| *c == car).map(|w| w.1);
        let kept_last = r.iter().rposition(|p| p != "").unwrap() as u64 * step;
        match gone {
            Some(k) => assert!(kept_last <= k && k - kept_last < step, "car {car}: {kept_last}"),
            None => assert!(last - kept_last < step, "car {car} scans to the end: {kept_last}"),
        }
        assert!(shown > 20, "car {car}: {shown} scans shown");
    }
}
