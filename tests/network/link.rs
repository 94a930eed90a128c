//! The misbehaving link of `support::link` measured on its own (loopback, no namespaces), so
//! that the figures of the races over it can be trusted: numbered, time-stamped messages go
//! through it to a sink in this process, which notes when each arrives (one clock for both
//! ends). The link's draws are seeded, so what it meant to do is fixed; these tests check that
//! what arrived agrees with it. A loaded 2-core machine only ever makes things later: the
//! lower bounds are tight, the upper ones allow for the machine.

use std::net::SocketAddr;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream};

use crate::support::link::{Link, Shape};
use crate::support::shared;

const MS: Duration = Duration::from_millis(1);
const SEED: u64 = 0x11_4c;

/// What the sink saw: each message's number, when it was sent and when it arrived.
type Arrivals = Arc<Mutex<Vec<(u64, Instant, Instant)>>>;

/// A sink on loopback that reads 16-byte messages (number, ns since `t0`) until EOF.
async fn sink(t0: Instant) -> (SocketAddr, Arrivals) {
    let listener = TcpListener::bind("127.0.0.1:0").await.unwrap();
    let (addr, seen) = (listener.local_addr().unwrap(), Arrivals::default());
    let s = seen.clone();
    tokio::spawn(async move {
        while let Ok((mut conn, _)) = listener.accept().await {
            let s = s.clone();
            tokio::spawn(async move {
                let mut m = [0u8; 16];
                while conn.read_exact(&mut m).await.is_ok() {
                    let at = Instant::now();
                    let n = u64::from_le_bytes(m[..8].try_into().unwrap());
                    let sent =
                        t0 + Duration::from_nanos(u64::from_le_bytes(m[8..].try_into().unwrap()));
                    s.lock().unwrap().push((n, sent, at));
                }
            });
        }
    });
    (addr, seen)
}

async fn send(conn: &mut TcpStream, t0: Instant, n: u64) -> Instant {
    let now = Instant::now();
    let mut m = [0u8; 16];
    m[..8].copy_from_slice(&n.to_le_bytes());
    m[8..].copy_from_slice(&((now - t0).as_nanos() as u64).to_le_bytes());
    conn.write_all(&m).await.unwrap();
    now
}

/// `count` messages `every` apart through a link shaped `up`; what the sink saw, and the link.
async fn through(up: Shape, count: u64, every: Duration) -> (Vec<(u64, Instant, Instant)>, Link) {
    let t0 = Instant::now();
    let (addr, seen) = sink(t0).await;
    let link = Link::start(None, "127.0.0.1:0".parse().unwrap(), addr, up, Shape::CLEAN, SEED)
        .expect("starting the link");
    let mut conn = TcpStream::connect(link.addr).await.unwrap();
    conn.set_nodelay(true).unwrap();
    let mut next = Instant::now();
    for n in 0..count {
        tokio::time::sleep_until(next.into()).await;
        send(&mut conn, t0, n).await;
        next += every;
    }
    wait_for(&seen, count as usize).await;
    let seen = seen.lock().unwrap().clone();
    (seen, link)
}

/// Waits (at most 30 s) until the sink has `count` messages.
async fn wait_for(seen: &Arrivals, count: usize) {
    let deadline = Instant::now() + Duration::from_secs(30);
    while seen.lock().unwrap().len() < count {
        assert!(
            Instant::now() < deadline,
            "only {} of {count} arrived",
            seen.lock().unwrap().len()
        );
        tokio::time::sleep(5 * MS).await;
    }
}

fn quantile(sorted: &[Duration], q: f64) -> Duration {
    sorted[((sorted.len() - 1) as f64 * q).round() as usize]
}

fn ms(d: Duration) -> f64 {
    d.as_secs_f64() * 1e3
}

/// 20 ms ± 5 ms: the draws are uniform over [15, 25] ms, no message arrives before 15 ms, and
/// what arrived is spread as the draws are. Messages 15 ms apart, more than the jitter's
/// width, so that the stream's order holds none of them up.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn delay_and_jitter_arrive_as_drawn() {
    let _turn = shared();
    let (seen, link) = through(Shape::delay_ms(20.0, 5.0), 100, 15 * MS).await;
    let mut drawn = link.up().drawn;
    drawn.sort();
    let mean = drawn.iter().map(|d| ms(*d)).sum::<f64>() / drawn.len() as f64;
    assert!(quantile(&drawn, 0.0) >= 15 * MS && quantile(&drawn, 1.0) <= 25 * MS, "{drawn:?}");
    assert!((mean - 20.0).abs() < 1.0, "mean draw {mean} ms");
    // Uniform over [15, 25] ms: its 10 % to 90 % quantiles are 8 ms apart.
    let drawn_width = quantile(&drawn, 0.9) - quantile(&drawn, 0.1);
    assert!(drawn_width >= 6 * MS, "draws spread {:.2} ms, not ± 5 ms", ms(drawn_width));
    let mut got: Vec<Duration> = seen.iter().map(|(_, sent, at)| *at - *sent).collect();
    got.sort();
    let (lo, med, p10, p90) =
        (got[0], quantile(&got, 0.5), quantile(&got, 0.1), quantile(&got, 0.9));
    eprintln!(
        "one-way: min {:.2} p10 {:.2} median {:.2} p90 {:.2} max {:.2} ms; drawn p10 {:.2} p90 {:.2}",
        ms(lo), ms(p10), ms(med), ms(p90), ms(*got.last().unwrap()),
        ms(quantile(&drawn, 0.1)), ms(quantile(&drawn, 0.9))
    );
    assert!(lo >= 15 * MS - MS / 2, "a message arrived {:.2} ms after it left", ms(lo));
    assert!(med >= 19 * MS && med <= 25 * MS, "median one-way {:.2} ms", ms(med));
    let (spread, drawn_spread) = (p90 - p10, quantile(&drawn, 0.9) - quantile(&drawn, 0.1));
    assert!(
        spread >= drawn_spread.mul_f64(0.7) && spread <= drawn_spread + 8 * MS,
        "arrivals spread {:.2} ms (p10..p90), draws {:.2} ms",
        ms(spread),
        ms(drawn_spread)
    );
    assert!(seen.windows(2).all(|w| w[0].0 < w[1].0), "out of order");
}

/// 20 % loss, each loss costing a 40 ms RTO: exactly the messages the link counted lost are
/// the late ones, each at least the delay plus the RTO late, and about a fifth of them.
/// Messages 50 ms apart, so that no loss holds up the next message.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_loss_costs_its_rto() {
    let _turn = shared();
    let shape = Shape { loss: 0.2, rto: 40 * MS, ..Shape::delay_ms(2.0, 0.0) };
    let (seen, link) = through(shape, 100, 50 * MS).await;
    let up = link.up();
    assert_eq!(up.chunks, 100, "one chunk per message at this spacing");
    let late: Vec<Duration> =
        seen.iter().map(|(_, sent, at)| *at - *sent).filter(|d| *d >= 30 * MS).collect();
    eprintln!(
        "lost {} of {} chunks; {} messages late by 30 ms or more",
        up.lost,
        up.chunks,
        late.len()
    );
    assert_eq!(late.len() as u64, up.lost, "late messages against the link's losses");
    assert!((10..=30).contains(&up.lost), "{} of 100 lost at p = 0.2", up.lost);
    assert!(late.iter().all(|d| *d >= 42 * MS - MS / 2), "{late:?}");
}

/// A 100 kB/s cap: 50 kB take at least half a second to cross, all of them arrive.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_cap_holds_the_rate() {
    let _turn = shared();
    let listener = TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    let shape = Shape { rate: Some(100_000.0), ..Shape::CLEAN };
    let link =
        Link::start(None, "127.0.0.1:0".parse().unwrap(), addr, shape, Shape::CLEAN, SEED).unwrap();
    let reader = tokio::spawn(async move {
        let (mut conn, _) = listener.accept().await.unwrap();
        let mut all = Vec::new();
        conn.read_to_end(&mut all).await.unwrap();
        (all.len(), Instant::now())
    });
    let mut conn = TcpStream::connect(link.addr).await.unwrap();
    let started = Instant::now();
    conn.write_all(&vec![7u8; 50_000]).await.unwrap();
    conn.shutdown().await.unwrap();
    let (n, done) = reader.await.unwrap();
    let took = done - started;
    eprintln!("50 kB at 100 kB/s took {:.3} s", took.as_secs_f64());
    assert_eq!(n, 50_000);
    assert!(took >= Duration::from_millis(495), "{took:?}: faster than the cap");
    assert!(took <= Duration::from_millis(1500), "{took:?}: far slower than the cap");
}

/// A 0.5 s cut in a stream of messages every 10 ms: nothing arrives during it, everything sent
/// arrives, in order, and the held messages flow again at the heal; a connection opened
/// during the cut carries its first message only after the heal.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_cut_holds_everything_until_it_heals() {
    let _turn = shared();
    let t0 = Instant::now();
    let (addr, seen) = sink(t0).await;
    let link = Link::start(
        None,
        "127.0.0.1:0".parse().unwrap(),
        addr,
        Shape::delay_ms(5.0, 0.0),
        Shape::CLEAN,
        SEED,
    )
    .unwrap();
    let mut conn = TcpStream::connect(link.addr).await.unwrap();
    conn.set_nodelay(true).unwrap();
    let (mut cut_at, mut late_conn) = (None, None);
    let mut next = Instant::now();
    for n in 0..150u64 {
        tokio::time::sleep_until(next.into()).await;
        if n == 50 {
            link.cut(Duration::from_millis(500));
            cut_at = Some(Instant::now());
        }
        if n == 60 {
            let mut c = TcpStream::connect(link.addr).await.unwrap();
            send(&mut c, t0, 1000).await;
            late_conn = Some(c);
        }
        send(&mut conn, t0, n).await;
        next += 10 * MS;
    }
    wait_for(&seen, 151).await;
    let (cut_at, heal) = (cut_at.unwrap(), cut_at.unwrap() + Duration::from_millis(500));
    let seen = seen.lock().unwrap().clone();
    let stream: Vec<_> = seen.iter().filter(|m| m.0 < 1000).collect();
    assert_eq!(stream.len(), 150);
    assert!(stream.windows(2).all(|w| w[0].0 + 1 == w[1].0), "lost or out of order");
    let during: Vec<_> = seen.iter().filter(|m| m.2 > cut_at + 20 * MS && m.2 < heal).collect();
    assert!(during.is_empty(), "arrived during the cut: {during:?}");
    let held: Vec<_> = stream.iter().filter(|m| m.1 >= cut_at).take_while(|m| m.1 < heal).collect();
    assert!(held.len() >= 40, "{} messages sent during the cut", held.len());
    assert!(
        held.iter().all(|m| m.2 >= heal),
        "a message sent during the cut arrived before the heal"
    );
    let flowing = held.iter().map(|m| m.2).min().unwrap() - heal;
    let opened = seen.iter().find(|m| m.0 == 1000).unwrap();
    eprintln!(
        "held {} messages; the first arrived {:.1} ms after the heal; the new connection's {:.1} ms",
        held.len(),
        ms(flowing),
        ms(opened.2 - heal)
    );
    assert!(flowing <= Duration::from_millis(100), "{flowing:?} from the heal to the first");
    assert!(opened.2 >= heal, "the connection opened during the cut got through it");
    assert_eq!(link.connections(), 2);
    drop(late_conn);
}
