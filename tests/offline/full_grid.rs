//! A full grid leaves it: sixteen `nmpc-paper` cars, blind to each other with ghost contacts,
//! on each paper track, one lap in process. On track 1 grid slots 13 and 14 lie in the last
//! hairpin, facing along the line but short of room; every car must get going from its slot
//! (the controller's recovery, not a kinder grid) and finish.

use std::fmt::Write;
use std::path::Path;

use pitwall::race::run_in_process;
use pitwall::scenario::parse_scenario;
use pitwall::sim::RaceStatus;

const CARS: usize = 16;

fn field(track: u32) -> String {
    let mut text = format!(
        "name = \"grid-track{track}\"\ntrack = \"../tracks/paper-track{track}.csv\"\n\
         laps = 1\ntime_limit_s = 90\nseed = 1\n[rules]\ncontact = \"ghost\"\nstuck_after_s = 10\n"
    );
    for i in 1..=CARS {
        let _ =
            write!(text, "\n[[cars]]\nid = \"c{i:02}\"\nprofile = \"../agents/nmpc-paper.toml\"\n");
    }
    text
}

#[test]
fn sixteen_nmpc_paper_cars_leave_the_grid_and_finish_on_every_paper_track() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    for track in 1..=3 {
        let path = root.join(format!("scenarios/grid-track{track}.toml"));
        let scenario = parse_scenario(&path, &field(track), |p: &Path| std::fs::read_to_string(p))
            .unwrap_or_else(|e| panic!("{e}"));
        let tmp = tempfile::tempdir().unwrap();
        let r = run_in_process(&scenario, "grid", &tmp.path().join("run"), |_| {}).unwrap();
        let board = &r.results.leaderboard;
        assert_eq!(board.len(), CARS);
        for s in board {
            assert_eq!(
                (s.status, s.reason, s.laps),
                (RaceStatus::Finished, None, 1),
                "track {track}: {} from the grid",
                s.car
            );
        }
    }
}
