//! The Python client's own tests (`clients/python/tests/`, pytest), run by `cargo test` against
//! the `pitwall` binary this build made: real servers, Rust agents and Python agents on
//! loopback, the PettingZoo environment, TLS.
//!
//! They need a virtualenv with the client installed, `clients/python/.venv` (or the Python of
//! `PITWALL_PYTHON`); `.ci/run` makes it from the registries:
//! `python3 -m venv clients/python/.venv && clients/python/.venv/bin/pip install
//! './clients/python[env,test]'`. Without it the test says so and passes, unless
//! `PITWALL_REQUIRE_PYTHON=1` (set by `.ci/run`), when it fails. Before pytest runs, the
//! client is installed again from the source tree (no dependencies, no network), so the tests
//! always test the code beside them, installed the way a user installs it.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use super::support;

/// The whole pytest run takes about half a minute on an idle 2-core machine.
const PYTEST_DEADLINE: Duration = Duration::from_secs(900);

/// The virtualenv's Python, if there is one; `None` (after saying why) when nothing requires it.
fn python(client: &Path) -> Option<PathBuf> {
    let python = std::env::var_os("PITWALL_PYTHON")
        .map_or_else(|| client.join(".venv/bin/python"), PathBuf::from);
    if python.is_file() {
        return Some(python);
    }
    let msg = format!(
        "the Python client's tests need {} (python3 -m venv clients/python/.venv && \
         clients/python/.venv/bin/pip install './clients/python[env,test]')",
        python.display()
    );
    support::lacking("PITWALL_REQUIRE_PYTHON", &msg);
    None
}

#[test]
fn the_python_client_passes_its_own_tests() {
    let client = Path::new(env!("CARGO_MANIFEST_DIR")).join("clients/python");
    let Some(python) = python(&client) else { return };
    // Its races are timed in wall time (joins, leases), as the fault races are.
    let _turn = support::alone();
    let install = Command::new(&python)
        .args(["-m", "pip", "install", "--quiet", "--no-deps", "--no-build-isolation"])
        .arg(&client)
        .output()
        .expect("run pip");
    assert!(
        install.status.success(),
        "installing the client from {} failed:\n{}",
        client.display(),
        String::from_utf8_lossy(&install.stderr)
    );
    // A hung test dumps every thread's stack (faulthandler) and the run is cut at a deadline,
    // so that a hang is a failure with a traceback, never a CI run that waits forever.
    let log = tempfile::NamedTempFile::new().expect("a log file");
    let mut child = Command::new(&python)
        .args(["-m", "pytest", "-q", "-p", "no:cacheprovider", "-o", "faulthandler_timeout=300"])
        .arg(client.join("tests"))
        .env("PITWALL_BIN", env!("CARGO_BIN_EXE_pitwall"))
        .current_dir(&client)
        .stdout(log.reopen().expect("the log"))
        .stderr(log.reopen().expect("the log"))
        .spawn()
        .expect("run pytest");
    let deadline = Instant::now() + PYTEST_DEADLINE;
    let status = loop {
        if let Some(status) = child.try_wait().expect("wait for pytest") {
            break Some(status);
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            let _ = child.wait();
            break None;
        }
        std::thread::sleep(Duration::from_millis(200));
    };
    let report = std::fs::read_to_string(log.path()).unwrap_or_default();
    // pytest's exit status 5: it collected no test, which must not pass for a run of them.
    match status.map(|s| s.code()) {
        Some(Some(0)) => eprintln!("{report}"),
        Some(Some(5)) => panic!("pytest collected no tests in {}:\n{report}", client.display()),
        Some(code) => panic!("the Python client's tests failed (exit {code:?}):\n{report}"),
        None => panic!("pytest did not end within {PYTEST_DEADLINE:?}: killed\n{report}"),
    }
}
