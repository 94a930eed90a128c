//! The database's schema, as migrations: `MIGRATIONS[i]` takes a database from version `i` to
//! `i + 1`. A new version appends a migration; one that was released is never edited.
//!
//! Version 1:
//! - `races`: one row per run folder (`run_dir`, absolute, unique: a race recorded again
//!   replaces its row), its identity, `status` (`finished` or `aborted`), `recovered` (the
//!   results were rebuilt from the logs: no `results.json`), and `sweep`: the sweep a race
//!   belongs to (issue 5's sweeps), none for a plain race.
//! - `entries`: one row per car of a race: starting slot, profile, controller, preset, the
//!   resolved profile as JSON (`tuning`) with its FNV-1a (`tuning_hash`: two entries are one
//!   variant when profile name and hash agree), input bounds, and the car's standing.
//! - `laps`: every completed lap with its sectors. `incidents` and `incident_cars` (the cars of
//!   each). `solve_stats`: per entry, steps with a solve time, mean, p50, p99, max (ms) and the
//!   steps over Ts.
//!
//! Child rows go with their race (`ON DELETE CASCADE`, with `foreign_keys` on).
//!
//! Version 2: `incidents` gains what a physical contact records (`contact = "physical"`):
//! `impulse_ns`, `closing_speed_mps` and `peak_yaw_rate_radps`, NULL for other contacts and
//! for the races recorded before.

pub(super) const MIGRATIONS: &[&str] = &[V1, V2];

const V2: &str = "
ALTER TABLE incidents ADD COLUMN impulse_ns REAL;
ALTER TABLE incidents ADD COLUMN closing_speed_mps REAL;
ALTER TABLE incidents ADD COLUMN peak_yaw_rate_radps REAL;
";

const V1: &str = "
CREATE TABLE races (
    id               INTEGER PRIMARY KEY,
    run_dir          TEXT NOT NULL UNIQUE,
    race_id          TEXT NOT NULL,
    scenario         TEXT NOT NULL,
    description      TEXT NOT NULL DEFAULT '',
    track            TEXT NOT NULL,
    clock            TEXT NOT NULL,
    seed             INTEGER NOT NULL,
    ts_s             REAL NOT NULL,
    laps             INTEGER,
    status           TEXT NOT NULL CHECK (status IN ('finished', 'aborted')),
    over_reason      TEXT,
    recovered        INTEGER NOT NULL DEFAULT 0,
    time_s           REAL NOT NULL,
    ticks            INTEGER NOT NULL,
    digest           TEXT,
    started_unix_ms  INTEGER NOT NULL,
    recorded_unix_ms INTEGER NOT NULL,
    dropped_lines    INTEGER NOT NULL DEFAULT 0,
    sweep            TEXT
);
CREATE INDEX races_by_scenario ON races (scenario);
CREATE INDEX races_by_track ON races (track);
CREATE INDEX races_by_sweep ON races (sweep);

CREATE TABLE entries (
    race            INTEGER NOT NULL REFERENCES races (id) ON DELETE CASCADE,
    car             TEXT NOT NULL,
    slot            INTEGER NOT NULL,
    profile         TEXT NOT NULL,
    controller      TEXT NOT NULL,
    preset          TEXT,
    tuning          TEXT NOT NULL,
    tuning_hash     TEXT NOT NULL,
    d_min           REAL NOT NULL,
    d_max           REAL NOT NULL,
    delta_min       REAL NOT NULL,
    delta_max       REAL NOT NULL,
    position        INTEGER NOT NULL,
    status          TEXT NOT NULL,
    reason          TEXT,
    laps            INTEGER NOT NULL,
    progress_m      REAL NOT NULL,
    total_time_s    REAL NOT NULL,
    best_lap_s      REAL,
    gap_s           REAL,
    laps_down       INTEGER,
    incidents       INTEGER NOT NULL,
    missed_ticks    INTEGER NOT NULL,
    late_ticks      INTEGER NOT NULL,
    min_clearance_m REAL,
    PRIMARY KEY (race, car)
);
CREATE INDEX entries_by_profile ON entries (profile, tuning_hash);

CREATE TABLE laps (
    race   INTEGER NOT NULL,
    car    TEXT NOT NULL,
    lap    INTEGER NOT NULL,
    time_s REAL NOT NULL,
    s1_s   REAL,
    s2_s   REAL,
    s3_s   REAL,
    PRIMARY KEY (race, car, lap),
    FOREIGN KEY (race, car) REFERENCES entries (race, car) ON DELETE CASCADE
);

CREATE TABLE incidents (
    race               INTEGER NOT NULL REFERENCES races (id) ON DELETE CASCADE,
    idx                INTEGER NOT NULL,
    kind               TEXT NOT NULL,
    obstacle           INTEGER,
    t_start_s          REAL NOT NULL,
    t_end_s            REAL,
    x                  REAL NOT NULL,
    y                  REAL NOT NULL,
    s_m                REAL NOT NULL,
    max_penetration_m  REAL NOT NULL,
    relative_speed_mps REAL NOT NULL,
    PRIMARY KEY (race, idx)
);

CREATE TABLE incident_cars (
    race INTEGER NOT NULL,
    idx  INTEGER NOT NULL,
    car  TEXT NOT NULL,
    PRIMARY KEY (race, idx, car),
    FOREIGN KEY (race, idx) REFERENCES incidents (race, idx) ON DELETE CASCADE
);

CREATE TABLE solve_stats (
    race    INTEGER NOT NULL,
    car     TEXT NOT NULL,
    steps   INTEGER NOT NULL,
    mean_ms REAL NOT NULL,
    p50_ms  REAL NOT NULL,
    p99_ms  REAL NOT NULL,
    max_ms  REAL NOT NULL,
    over_ts INTEGER NOT NULL,
    PRIMARY KEY (race, car),
    FOREIGN KEY (race, car) REFERENCES entries (race, car) ON DELETE CASCADE
);
";
