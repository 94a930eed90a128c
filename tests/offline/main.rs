//! The offline tests: one test crate, one module a file (`cargo test --release --test
//! offline`). Offline means that a test runs in this process, or runs the `pitwall` binary as a
//! command-line tool (`pitwall drive`, `pitwall sweep`, a command refused at its flags), and
//! nothing else: no Zenoh session, no server, agent or view, no socket, no other program. A
//! file with one test that needs more is in `tests/network/`, whole. No helper is shared with
//! that crate.
//!
//! Several of them drive the NMPC in closed loop: release mode (`cargo test --release`).
//!
//! The `#[global_allocator]` of [`nmpc_allocations`] counts the allocations of every test of
//! this crate, each on its own thread's counter; that module reads its own thread's counter
//! before and after what it measures, so the tests beside it do not change its numbers, and
//! theirs pay one thread-local increment an allocation.

mod cli;
mod config;
mod config_mutations;
mod db_physical;
mod flying_lap;
mod full_grid;
mod layers;
mod nmpc_allocations;
mod opponents;
mod paper_scenarios;
mod race_inprocess;
mod race_threads;
mod report_limit;
mod scan_replay;
mod schema;
mod schema_agreement;
mod schema_race;
mod sweep;
mod sysid_recovery;
