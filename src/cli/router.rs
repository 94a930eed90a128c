//! `pitwall router`: a Zenoh router and nothing else, for a host whose agents should reach the
//! race through a router of their own (a team's laptop, a car's board): the agents connect to
//! it on loopback, and it connects to the server's router (router to router) over the one link
//! that leaves the host. Zenoh retries a lost `--connect` endpoint after 1 s, then up to 4 s;
//! the endpoint's own settings shorten that, e.g.
//! `tcp/SERVER:7447#retry_period_init_ms=100;retry_period_max_ms=500`. See docs/deploy.md.

use std::time::{Duration, Instant};

use anyhow::{Context, Result};

use pitwall::net::{self, Mode, NetArgs};

/// The flags of `pitwall router`.
#[derive(clap::Args)]
pub struct RouterArgs {
    #[command(flatten)]
    net: NetArgs,
}

/// The line `pitwall router` prints once its session is open.
fn ready_line(listen: &[String], connect: &[String]) -> String {
    format!("router: ready on {}; connecting to {}", listen.join(", "), connect.join(", "))
}

/// `pitwall router`: runs until ctrl-c or SIGTERM.
pub fn run(args: RouterArgs) -> Result<()> {
    let listen = args.net.router_listen()?;
    let config = args.net.config(Mode::Router)?;
    let connect = if args.net.connect.is_empty() {
        vec!["(none)".to_string()]
    } else {
        args.net.connect.clone()
    };
    super::runtime()?.block_on(async move {
        let deadline = Instant::now() + Duration::from_secs(10);
        let session = net::open_with_retry(config, deadline).await.context("opening the router")?;
        eprintln!("{}", ready_line(&listen, &connect));
        super::stop_signal().await;
        session.close().await.map_err(|e| anyhow::anyhow!("closing the router: {e}"))?;
        Ok(())
    })
}
