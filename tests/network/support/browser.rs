//! What the browser tests share: where Chromium is, and whether they can run here.
//!
//! They need node, /usr/bin/chromium (or `PITWALL_CHROMIUM`) and `tests/browser/node_modules`
//! (`npm ci` there); `.ci/run` installs them. Without them a browser test says so and passes,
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
