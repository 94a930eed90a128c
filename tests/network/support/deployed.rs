//! A race deployed on test hosts ([`super::netns`]) as it runs on real machines: the server on
//! its host is that host's Zenoh router; each agent host runs `pitwall router`, which connects
//! router to router to the server through that host's link ([`super::link`], in the middle
//! namespace), and its agents connect to their local router on loopback.

use std::path::Path;
use std::time::Duration;

use super::link::{Link, Shape};
use super::netns::Hosts;
use super::procs::{repo, strings, Proc};

/// The port every router listens on, in its own namespace.
pub const PORT: u16 = 7447;

/// A deployed race. Fields drop in order: processes first, then the links, then the hosts.
pub struct Deployed {
    /// Per agent host, its agents.
    pub agents: Vec<Vec<Proc>>,
    /// Per agent host, its router.
    pub _routers: Vec<Proc>,
    pub server: Proc,
    /// Per agent host, its link to the server's host.
    pub links: Vec<Link>,
    /// Held for the namespaces' lifetime: dropped last, it deletes them.
    _hosts: Hosts,
}

/// What to deploy: per agent host, its cars `(id, profile under agents/)`.
pub struct Plan<'a> {
    pub race: &'a str,
    pub scenario: &'a Path,
    pub out: &'a Path,
    pub cars: &'a [&'a [(&'a str, &'a str)]],
    /// Each link's shape, both directions.
    pub shape: Shape,
    pub lease_ms: u64,
    /// More flags for the server and for every agent.
    pub server_flags: &'a [&'a str],
    pub agent_flags: &'a [&'a str],
}

impl Deployed {
    /// Starts the server, the links, the routers (once each says it is ready) and the agents.
    pub fn start(hosts: Hosts, plan: &Plan) -> Deployed {
        let lease = plan.lease_ms.to_string();
        let srv_ns = hosts.ns("srv");
        let listen = format!("tcp/{}", hosts.server_addr(PORT));
        let mut args = strings(&["server", &plan.scenario.display().to_string()]);
        args.extend(strings(&["--race-id", plan.race, "--out", &plan.out.display().to_string()]));
        args.extend(strings(&[
            "--listen",
            &listen,
            "--no-multicast-scouting",
            "--lease-ms",
            &lease,
        ]));
        args.extend(strings(plan.server_flags));
        let server = Proc::spawn_in("server", Some(&srv_ns), &args);
        server.wait_line("ready line", |l| pitwall::server::launch::is_ready_line(l, plan.race));
        let mut links = Vec::new();
        let mut routers = Vec::new();
        let mut agents = Vec::new();
        for (i, cars) in plan.cars.iter().enumerate() {
            let host = i + 1;
            let link = Link::start(
                Some(&hosts.ns("mid")),
                hosts.mid_addr_for(host, PORT),
                hosts.server_addr(PORT),
                plan.shape,
                plan.shape,
                0x5eed + host as u64,
            )
            .expect("starting a link in the middle namespace");
            let ns = hosts.ns(&format!("a{host}"));
            // Back within the lost grace once a cut heals: Zenoh's own retry waits 1 s to 4 s.
            let connect =
                format!("tcp/{}#retry_period_init_ms=100;retry_period_max_ms=500", link.addr);
            let local = format!("tcp/127.0.0.1:{PORT}");
            let args = strings(&[
                "router",
                "--listen",
                &local,
                "--connect",
                &connect,
                "--no-multicast-scouting",
                "--lease-ms",
                &lease,
            ]);
            let router = Proc::spawn_in(&format!("router a{host}"), Some(&ns), &args);
            router.wait_line("the router's ready line", |l| l.starts_with("router: ready on"));
            let mut here = Vec::new();
            for (car, profile) in cars.iter() {
                let mut args = strings(&["agent", "--race", plan.race, "--car", car, "--profile"]);
                args.extend(strings(&[&repo(&format!("agents/{profile}")), "--connect", &local]));
                args.extend(strings(&["--no-multicast-scouting", "--lease-ms", &lease]));
                args.extend(strings(plan.agent_flags));
                here.push(Proc::spawn_in(&format!("agent {car} on a{host}"), Some(&ns), &args));
            }
            links.push(link);
            routers.push(router);
            agents.push(here);
        }
        Deployed { agents, _routers: routers, server, links, _hosts: hosts }
    }

    /// Waits for the server's exit, and every agent's; each must succeed.
    pub fn finish(&mut self) {
        self.server.succeeds();
        for a in self.agents.iter_mut().flatten() {
            a.succeeds();
        }
    }

    /// Cuts agent host `i`'s link (1-based) for `d`.
    pub fn cut(&self, i: usize, d: Duration) {
        self.links[i - 1].cut(d);
    }
}
