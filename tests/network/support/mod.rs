//! What the network tests share: child `pitwall` processes ([`procs`]), the headless browser
//! ([`browser`]), and the machine ([`alone`], [`shared`]).

pub mod browser;
pub mod deployed;
pub mod link;
pub mod netns;
pub mod procs;

use std::sync::{RwLock, RwLockReadGuard, RwLockWriteGuard};

/// Who races on this machine. The fault tests race alone: each is a server and agents racing
/// flat out, with a lease of 500 ms and a grace timed in wall time; beside another race on two
/// cores, the races starved each other's Zenoh threads past the lease (a fresh-clone CI run
/// saw a healthy agent lose its router and stop with "the server is gone"). So does the wire
/// fuzzer, whose 10^5 messages must all go out before its race ends (2 s to spare of a 5.6 s
/// race on a loaded 2-core machine): a race beside it may slow the fuzzer and its race by
/// different factors. Neither ever had another race beside it: each was a binary of its own,
/// the fault races one at a time. Every other test of this crate takes a shared turn: they run
/// side by side, as the tests of one file always did, but never beside a test that is alone.
static MACHINE: RwLock<()> = RwLock::new(());

/// The machine to this test alone, until the guard drops: no other test of this crate runs
/// meanwhile (a test that panicked while holding it does not matter).
pub fn alone() -> RwLockWriteGuard<'static, ()> {
    MACHINE.write().unwrap_or_else(|p| p.into_inner())
}

/// A turn beside the other shared ones, until the guard drops: never while a test is
/// [`alone`]. Every test of this crate holds one or the other, for its whole length.
pub fn shared() -> RwLockReadGuard<'static, ()> {
    MACHINE.read().unwrap_or_else(|p| p.into_inner())
}

/// A test that needs what this machine lacks (`msg` says what and how to install it): a panic
/// when the environment variable `require` is `1` (`.ci/run` sets it, having installed it),
/// else `SKIPPED` and a pass.
pub fn lacking(require: &str, msg: &str) {
    if std::env::var(require).is_ok_and(|v| v == "1") {
        panic!("{msg}; {require}=1 says it must run (.ci/run installs it)");
    }
    eprintln!("SKIPPED: {msg}");
}
