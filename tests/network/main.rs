//! The network tests: one test crate, one module a file (`cargo test --release --test
//! network`). A file is here when one of its tests opens a Zenoh session, starts `pitwall`
//! servers, agents or views (itself, or through `pitwall race` or `pitwall sysid record`
//! without `--in-process`), or drives another program (node and headless Chromium, in
//! [`live_view`] and [`report_browser`]; pytest and Python agents, in [`python_client`]).
//! [`report`] and [`sysid_cli`] are here for one such test each; their other tests would be
//! offline. Everything runs on loopback, bounded in time.
//!
//! Helpers are modules of [`support`]: child `pitwall` processes and the browser's needs.
//!
//! One machine for all of them: every test holds a turn, [`support::alone`] for the fault
//! races and the attacks (their leases and graces are timed in wall time, and starve beside
//! another race) and
//! the wire fuzzer (whose flood must end before its race does), [`support::shared`] for every
//! other, which runs beside other shared ones, as the tests of one file always did. The turn
//! is held across awaits in the `#[tokio::test]`s on purpose: only test threads wait for it,
//! never a runtime's worker.

// The turns above, held for a whole `#[tokio::test]`.
#![allow(clippy::await_holding_lock)]

mod attacks;
mod faults;
mod hosts;
mod lidar;
mod link;
mod live_view;
mod physical;
mod plans;
mod python_client;
mod race_network;
mod realtime_clock;
mod report;
mod report_browser;
mod secure;
mod secure_files;
mod secure_mtls;
mod slow_agent;
mod support;
mod sysid_cli;
mod tls_link;
mod wire_fuzz;
mod zenoh_loopback;
