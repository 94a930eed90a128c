//! Test hosts: Linux network namespaces joined by veth pairs, so that a race runs as it is
//! deployed, one machine per role. A [`Hosts`] is a server host, agent hosts `a1`, `a2`, … and
//! a middle namespace, the wire, through which every host reaches the others:
//!
//! ```text
//!   srv 10.99.0.1 ── 10.99.0.2 ┐
//!   a1  10.99.1.1 ── 10.99.1.2 ├ mid (the links of `support::link` listen and connect here)
//!   a2  10.99.2.1 ── 10.99.2.2 ┘
//! ```
//!
//! A host has a route only to its own /30: it reaches another host only through a link in
//! `mid`, which is where delay, loss and partitions are made. Nothing is attached to any
//! interface of the machine's own namespace, so nothing leaves the namespaces made here. The
//! names carry this process's id and a counter (tests run in parallel); dropping a [`Hosts`]
//! deletes them (a panicking test drops it too), and a new one first deletes what a killed
//! test process left behind.

use std::net::{Ipv4Addr, SocketAddr};
use std::process::Command;
use std::sync::atomic::{AtomicU32, Ordering};

/// The prefix of every namespace made here: `pwt<pid>x<n>-<host>`.
const PREFIX: &str = "pwt";
static COUNTER: AtomicU32 = AtomicU32::new(0);

/// Runs `ip` with `args`; its stderr when it fails.
fn ip(args: &[&str]) -> Result<(), String> {
    let out = Command::new("ip").args(args).output().map_err(|e| format!("running ip: {e}"))?;
    if out.status.success() {
        Ok(())
    } else {
        Err(format!("ip {}: {}", args.join(" "), String::from_utf8_lossy(&out.stderr).trim()))
    }
}

/// The namespaces that exist now (`ip netns list`).
fn namespaces() -> Vec<String> {
    let out = Command::new("ip").args(["netns", "list"]).output();
    let text = out.map(|o| String::from_utf8_lossy(&o.stdout).into_owned()).unwrap_or_default();
    text.lines().filter_map(|l| l.split_whitespace().next()).map(str::to_owned).collect()
}

/// Deletes the namespaces of test processes that are gone (killed before their drop ran).
fn sweep_stale() {
    for ns in namespaces() {
        let Some(pid) = ns.strip_prefix(PREFIX).and_then(|r| r.split('x').next()) else {
            continue;
        };
        if pid.parse::<u32>().is_ok() && !std::path::Path::new(&format!("/proc/{pid}")).exists() {
            let _ = ip(&["netns", "del", &ns]);
        }
    }
}

/// A set of test hosts; see the module's documentation.
pub struct Hosts {
    tag: String,
    made: Vec<String>,
}

impl Drop for Hosts {
    fn drop(&mut self) {
        // Deleting a namespace deletes its ends of the veth pairs, and so the pairs.
        for ns in self.made.iter().rev() {
            let _ = ip(&["netns", "del", ns]);
        }
    }
}

impl Hosts {
    /// A server host and `agents` agent hosts, or why they cannot be made here (not root, no
    /// `ip`, no namespaces in this kernel or container).
    pub fn new(agents: usize) -> Result<Hosts, String> {
        assert!((1..=9).contains(&agents), "1 to 9 agent hosts");
        sweep_stale();
        let n = COUNTER.fetch_add(1, Ordering::Relaxed);
        let tag = format!("{PREFIX}{}x{n}", std::process::id());
        let mut hosts = Hosts { tag, made: Vec::new() };
        hosts.add("mid")?;
        let roles: Vec<String> = std::iter::once("srv".to_string())
            .chain((1..=agents).map(|i| format!("a{i}")))
            .collect();
        for (i, role) in roles.iter().enumerate() {
            hosts.add(role)?;
            let (ns, mid) = (hosts.ns(role), hosts.ns("mid"));
            // Interface names are at most 15 bytes: the counter keeps them unique per process,
            // and each lives in its own namespace once moved.
            let (here, there) = (format!("pw{n}h{i}"), format!("pw{n}m{i}"));
            ip(&[
                "link", "add", &here, "netns", &ns, "type", "veth", "peer", "name", &there,
                "netns", &mid,
            ])?;
            for (side, dev, host) in [(&ns, &here, 1), (&mid, &there, 2)] {
                ip(&["-n", side, "addr", "add", &format!("10.99.{i}.{host}/30"), "dev", dev])?;
                ip(&["-n", side, "link", "set", dev, "up"])?;
            }
        }
        Ok(hosts)
    }

    /// Makes namespace `role` with its loopback up.
    fn add(&mut self, role: &str) -> Result<(), String> {
        let ns = self.ns(role);
        ip(&["netns", "add", &ns])?;
        self.made.push(ns.clone());
        ip(&["-n", &ns, "link", "set", "lo", "up"])
    }

    /// The namespace of `role` (`srv`, `mid`, `a1`, …), for `ip netns exec`.
    pub fn ns(&self, role: &str) -> String {
        format!("{}-{role}", self.tag)
    }

    /// The server host's address, on its veth to `mid`.
    pub fn server_addr(&self, port: u16) -> SocketAddr {
        SocketAddr::from((Ipv4Addr::new(10, 99, 0, 1), port))
    }

    /// `mid`'s address facing agent host `i` (1-based): where that host's link listens.
    pub fn mid_addr_for(&self, i: usize, port: u16) -> SocketAddr {
        SocketAddr::from((Ipv4Addr::new(10, 99, i as u8, 2), port))
    }
}

/// Test hosts, or `None` after saying why they cannot be made here (a failure instead when
/// `PITWALL_REQUIRE_NETNS=1`, as `.ci/run`, which runs as root, sets it).
pub fn hosts_or_skip(agents: usize) -> Option<Hosts> {
    match Hosts::new(agents) {
        Ok(h) => Some(h),
        Err(e) => {
            super::lacking(
                "PITWALL_REQUIRE_NETNS",
                &format!(
                    "cannot make network namespaces ({e}); these tests need root and iproute2's \
                     `ip netns`"
                ),
            );
            None
        }
    }
}
