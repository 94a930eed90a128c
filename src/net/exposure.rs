//! Which endpoints a router listens on that another machine can reach without TLS: there,
//! anyone can publish ticks and events, answer `info`, or read every message of the race
//! (see `docs/protocol.md` §2.4). Pure: endpoints as Zenoh writes them
//! (`tcp/127.0.0.1:7447`, `tls/[::]:7447`, `unixsock-stream/path`).

use std::net::IpAddr;

/// The endpoints of `endpoints` that are neither TLS nor loopback nor a Unix socket.
pub fn plain_and_reachable(endpoints: &[String]) -> Vec<&str> {
    endpoints.iter().map(String::as_str).filter(|e| !protected(e)).collect()
}

fn protected(endpoint: &str) -> bool {
    // Zenoh endpoints may carry `?metadata` and `#config` after the address.
    let endpoint = endpoint.split(['?', '#']).next().unwrap_or(endpoint);
    let Some((proto, address)) = endpoint.split_once('/') else {
        return false;
    };
    match proto {
        "tls" | "unixsock-stream" => true,
        _ => is_loopback(address),
    }
}

/// `127.0.0.1:7447`, `[::1]:7447`, `localhost:7447`.
fn is_loopback(address: &str) -> bool {
    let host = match address.rsplit_once(':') {
        Some((host, _port)) => host,
        None => address,
    };
    let host = host.trim_start_matches('[').trim_end_matches(']');
    host.eq_ignore_ascii_case("localhost")
        || host.parse::<IpAddr>().is_ok_and(|ip| ip.is_loopback())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_plain_endpoints_beyond_loopback_are_reported() {
        let all: Vec<String> = [
            "tcp/127.0.0.1:7447",
            "tcp/[::1]:7447",
            "tcp/localhost:7447",
            "tls/0.0.0.0:7448",
            "unixsock-stream//tmp/race.sock",
            "tcp/0.0.0.0:7447",
            "tcp/[::]:7447",
            "tcp/192.168.1.20:7447#iface=eth0",
        ]
        .map(String::from)
        .into();
        assert_eq!(
            plain_and_reachable(&all),
            ["tcp/0.0.0.0:7447", "tcp/[::]:7447", "tcp/192.168.1.20:7447#iface=eth0"]
        );
    }
}
