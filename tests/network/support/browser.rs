//! What the browser tests share: where Chromium is, and whether they can run here.
//!
//! They need node, /usr/bin/chromium (or `PITWALL_CHROMIUM`), `setpriv` (util-linux: Chromium
//! dies with node, see [`node`]) and `tests/browser/node_modules` (`npm ci` there); `.ci/run`
//! installs them. Without them a browser test says so and passes,
//! unless `PITWALL_REQUIRE_BROWSER=1` (set by `.ci/run`), when it fails.

use std::path::{Path, PathBuf};
use std::process::Command;

pub fn chromium() -> PathBuf {
    std::env::var_os("PITWALL_CHROMIUM")
        .map_or_else(|| PathBuf::from("/usr/bin/chromium"), PathBuf::from)
}

/// What is missing to run the browser, if anything.
fn missing(browser_dir: &Path) -> Vec<String> {
    let mut out = Vec::new();
    if Command::new("node").arg("--version").output().map_or(true, |o| !o.status.success()) {
        out.push("node (apt-get install nodejs)".to_owned());
    }
    if Command::new("setpriv").arg("--version").output().map_or(true, |o| !o.status.success()) {
        out.push("setpriv (apt-get install util-linux)".to_owned());
    }
    if !chromium().is_file() {
        out.push(format!("{} (apt-get install chromium)", chromium().display()));
    }
    if !browser_dir.join("node_modules/playwright-core/package.json").is_file() {
        out.push(format!("{}/node_modules (npm ci there)", browser_dir.display()));
    }
    out
}

/// `tests/browser/` when the browser can run; `None` (after saying why) when it cannot and
/// nothing requires it; a panic when `PITWALL_REQUIRE_BROWSER=1` requires it.
pub fn browser_dir() -> Option<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/browser");
    let lacking = missing(&dir);
    if lacking.is_empty() {
        return Some(dir);
    }
    let msg = format!("the browser test needs {}", lacking.join(", "));
    super::lacking("PITWALL_REQUIRE_BROWSER", &msg);
    None
}

/// A script in `dir` that runs `browser` (with its arguments) so that it dies with its
/// parent: `setpriv --pdeathsig KILL` then `exec`. playwright starts Chromium in a session of
/// its own (`detached`), so neither a kill of node nor of node's process group reaches it;
/// a node killed on a timeout (or by anything else) would otherwise leave Chromium running.
pub fn dying_with_parent(browser: &Path, dir: &Path) -> PathBuf {
    let quoted = browser.display().to_string().replace('\'', r"'\''");
    let script = dir.join("browser-dying-with-parent");
    let text = format!("#!/bin/sh\nexec setpriv --pdeathsig KILL -- '{quoted}' \"$@\"\n");
    std::fs::write(&script, text).expect("writing the browser's wrapper");
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(&script, std::fs::Permissions::from_mode(0o755)).unwrap();
    script
}

/// Runs `node SCRIPT ARGS...` in `browser_dir` and returns what it printed, within `limit`.
/// Chromium is [`chromium`] behind [`dying_with_parent`] (the scripts read
/// `PITWALL_CHROMIUM`), and node leads a process group of its own, which is killed whole on
/// the timeout: whatever happens, no browser outlives the test.
pub fn node(
    browser_dir: &Path,
    script: &str,
    args: &[&std::ffi::OsStr],
    limit: std::time::Duration,
) -> std::process::Output {
    use std::os::unix::process::CommandExt;
    let wrapper_dir = tempfile::tempdir().unwrap();
    let wrapper = dying_with_parent(&chromium(), wrapper_dir.path());
    let child = Command::new("node")
        .arg(browser_dir.join(script))
        .args(args)
        .current_dir(browser_dir)
        .env("PITWALL_CHROMIUM", &wrapper)
        .process_group(0)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("node starts");
    // Bounded: the script times out its own waits; this catches a hung browser.
    let pid = child.id();
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let _ = tx.send(child.wait_with_output());
    });
    match rx.recv_timeout(limit) {
        Ok(output) => output.expect("waiting for node"),
        Err(_) => {
            super::procs::kill_group(pid);
            panic!("{script} did not finish within {limit:?}");
        }
    }
}

/// What [`dying_with_parent`] promises, with `sleep` for the browser and node starting it as
/// playwright starts Chromium (`detached`, a session of its own): SIGKILL node, and the
/// "browser" goes too.
#[test]
fn a_browser_started_by_node_dies_with_node() {
    use std::io::BufRead;
    let _turn = super::shared();
    if Command::new("node").arg("--version").output().map_or(true, |o| !o.status.success()) {
        super::lacking("PITWALL_REQUIRE_BROWSER", "the browser test needs node");
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let wrapper = dying_with_parent(Path::new("/bin/sleep"), dir.path());
    let js = "const c = require('child_process').spawn(process.env.PITWALL_CHROMIUM, ['300'], \
              { detached: true, stdio: 'ignore' }); console.log(c.pid); setInterval(() => {}, 1000);";
    let mut node = Command::new("node")
        .args(["-e", js])
        .env("PITWALL_CHROMIUM", &wrapper)
        .stdout(std::process::Stdio::piped())
        .spawn()
        .expect("node starts");
    let mut line = String::new();
    std::io::BufReader::new(node.stdout.take().unwrap()).read_line(&mut line).unwrap();
    let browser: u32 = line.trim().parse().unwrap_or_else(|_| panic!("node printed {line:?}"));
    let comm = || std::fs::read_to_string(format!("/proc/{browser}/comm")).unwrap_or_default();
    let gone = || {
        let stat = std::fs::read_to_string(format!("/proc/{browser}/stat")).unwrap_or_default();
        stat.rsplit_once(')').is_none_or(|(_, rest)| rest.trim_start().starts_with('Z'))
    };
    // Once `sleep` runs, setpriv has set the parent-death signal: then kill node.
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(20);
    while comm().trim() != "sleep" && std::time::Instant::now() < deadline {
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
    assert_eq!(comm().trim(), "sleep", "the browser did not start");
    node.kill().unwrap();
    node.wait().unwrap();
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(10);
    while !gone() && std::time::Instant::now() < deadline {
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    let survived = !gone();
    if survived {
        let _ = Command::new("kill").args(["-KILL", &browser.to_string()]).status();
    }
    assert!(!survived, "the browser (pid {browser}) outlived node");
}
