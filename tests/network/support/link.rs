//! A misbehaving link: a TCP proxy between two hosts' Zenoh routers that adds one-way delay,
//! jitter, loss, a bandwidth cap and partitions on command, each direction shaped on its own.
//! The kernel's netem qdisc is not available on the machines this runs on, so the link is in
//! userspace, in the test process: its sockets are made in a namespace of [`super::netns`]
//! (`setns(2)` on the link's own thread), or in this process's namespace for the link's own
//! tests.
//!
//! What each fault means on a TCP stream (Zenoh's routers talk TCP here):
//! - **delay** and **jitter**: every chunk read from one side is written to the other after
//!   `delay` plus a uniform draw in `[-jitter, +jitter]`. A stream keeps its order, so a chunk
//!   never overtakes the one before it: it waits for it (as TCP's in-order delivery does).
//! - **loss**: TCP loses no byte; a lost segment costs its sender a retransmission. A chunk is
//!   lost with probability `loss`, and then arrives `rto` later (Linux's minimum RTO is
//!   200 ms), holding up everything behind it. Loss is per chunk, one `read` (for the small
//!   messages of a race, about one Zenoh batch).
//! - **bandwidth**: a chunk of n bytes occupies its direction for n / rate before it leaves.
//! - **partition** ([`Link::cut`]): for T seconds nothing crosses, in either direction, nor
//!   does a new connection reach the other side; what was sent meanwhile arrives at the heal,
//!   as TCP would retransmit it, unless one side gave up and closed first.
//!
//! Every draw is `hash_uniform(seed, chunk number, …)`: the same seed, the same faults. The
//! link records each chunk's drawn delay, so that its tests compare what it meant to do with
//! what arrived.

use std::net::SocketAddr;
use std::os::fd::AsRawFd;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use pitwall::stats::hash_uniform;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::tcp::{OwnedReadHalf, OwnedWriteHalf};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::{mpsc, oneshot};

/// How one direction of the link misbehaves.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Shape {
    /// One-way delay.
    pub delay: Duration,
    /// Half-width of the uniform jitter around `delay`.
    pub jitter: Duration,
    /// Probability that a chunk is lost (and retransmitted `rto` later).
    pub loss: f64,
    /// What a loss costs.
    pub rto: Duration,
    /// Bytes per second, or no cap.
    pub rate: Option<f64>,
}

impl Shape {
    /// A clean link: no delay, no loss, no cap.
    pub const CLEAN: Shape = Shape {
        delay: Duration::ZERO,
        jitter: Duration::ZERO,
        loss: 0.0,
        rto: Duration::from_millis(200),
        rate: None,
    };

    /// `ms` one-way, `jitter_ms` either side, nothing lost.
    pub fn delay_ms(ms: f64, jitter_ms: f64) -> Shape {
        let d = |ms: f64| Duration::from_secs_f64(ms / 1000.0);
        Shape { delay: d(ms), jitter: d(jitter_ms), ..Shape::CLEAN }
    }
}

/// What one direction carried.
#[derive(Debug, Clone, Default)]
pub struct Carried {
    pub chunks: u64,
    pub bytes: u64,
    pub lost: u64,
    /// Each chunk's drawn delay (delay, jitter and a loss's RTO; before waiting for the chunk
    /// ahead, the cap or a partition), in order.
    pub drawn: Vec<Duration>,
}

#[derive(Debug, Default)]
struct Control {
    /// Nothing crosses before this instant.
    cut_until: Mutex<Option<Instant>>,
    up: Mutex<Carried>,
    down: Mutex<Carried>,
    connections: AtomicU64,
    chunk: AtomicU64,
}

impl Control {
    /// Waits until no partition holds.
    async fn healed(&self) {
        loop {
            let until = *self.cut_until.lock().unwrap();
            match until {
                Some(t) if Instant::now() < t => tokio::time::sleep_until(t.into()).await,
                _ => return,
            }
        }
    }
}

/// A running link: listens on [`Link::addr`], forwards to its upstream. Stops when dropped.
pub struct Link {
    pub addr: SocketAddr,
    control: Arc<Control>,
    stop: Option<oneshot::Sender<()>>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Drop for Link {
    fn drop(&mut self) {
        drop(self.stop.take());
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// Moves this thread into the network namespace `ns` (made by `ip netns add`).
fn enter(ns: &str) -> std::io::Result<()> {
    let file = std::fs::File::open(format!("/var/run/netns/{ns}"))?;
    // SAFETY: setns on a descriptor we own; it changes only this thread's namespace.
    if unsafe { libc::setns(file.as_raw_fd(), libc::CLONE_NEWNET) } != 0 {
        return Err(std::io::Error::last_os_error());
    }
    Ok(())
}

impl Link {
    /// A link listening on `listen` (port 0: any) that forwards each connection to `upstream`,
    /// `up` shaping what goes upstream and `down` what comes back; its sockets are made in the
    /// namespace `netns` when given.
    pub fn start(
        netns: Option<&str>,
        listen: SocketAddr,
        upstream: SocketAddr,
        up: Shape,
        down: Shape,
        seed: u64,
    ) -> std::io::Result<Link> {
        let control = Arc::new(Control::default());
        let (stop, stopped) = oneshot::channel::<()>();
        let (ready, is_ready) = std::sync::mpsc::channel();
        let (c, ns) = (control.clone(), netns.map(str::to_owned));
        let thread = std::thread::spawn(move || {
            let bound = (|| {
                if let Some(ns) = &ns {
                    enter(ns)?;
                }
                let rt = tokio::runtime::Builder::new_current_thread().enable_all().build()?;
                let listener = rt.block_on(TcpListener::bind(listen))?;
                Ok((rt, listener))
            })();
            let (rt, listener) = match bound {
                Ok(b) => b,
                Err(e) => return drop(ready.send(Err(e))),
            };
            let _ = ready.send(listener.local_addr());
            rt.block_on(async move {
                tokio::select! {
                    _ = stopped => {}
                    _ = serve(listener, upstream, up, down, seed, c) => {}
                }
            });
            // Dropping the runtime cancels every connection's tasks and closes their sockets.
        });
        let addr =
            is_ready.recv().map_err(|_| std::io::Error::other("the link's thread died"))??;
        Ok(Link { addr, control, stop: Some(stop), thread: Some(thread) })
    }

    /// A partition: nothing crosses for `d` from now, then the link heals by itself.
    pub fn cut(&self, d: Duration) {
        *self.control.cut_until.lock().unwrap() = Some(Instant::now() + d);
    }

    /// What went upstream so far.
    pub fn up(&self) -> Carried {
        self.control.up.lock().unwrap().clone()
    }

    /// What came back so far.
    pub fn down(&self) -> Carried {
        self.control.down.lock().unwrap().clone()
    }

    /// Connections accepted so far.
    pub fn connections(&self) -> u64 {
        self.control.connections.load(Ordering::Relaxed)
    }
}

async fn serve(
    listener: TcpListener,
    upstream: SocketAddr,
    up: Shape,
    down: Shape,
    seed: u64,
    control: Arc<Control>,
) {
    while let Ok((inbound, _)) = listener.accept().await {
        control.connections.fetch_add(1, Ordering::Relaxed);
        let c = control.clone();
        tokio::spawn(async move {
            // A connection opened during a partition reaches the other side at the heal.
            c.healed().await;
            let Ok(outbound) = TcpStream::connect(upstream).await else { return };
            let _ = (inbound.set_nodelay(true), outbound.set_nodelay(true));
            let (in_r, in_w) = inbound.into_split();
            let (out_r, out_w) = outbound.into_split();
            tokio::spawn(pipe(in_r, out_w, up, seed, c.clone(), true));
            tokio::spawn(pipe(out_r, in_w, down, seed, c, false));
        });
    }
}

/// One direction: reads chunks, stamps when each may arrive, writes them then.
async fn pipe(
    mut from: OwnedReadHalf,
    mut to: OwnedWriteHalf,
    shape: Shape,
    seed: u64,
    control: Arc<Control>,
    is_up: bool,
) {
    let (tx, mut rx) = mpsc::unbounded_channel::<(Instant, Vec<u8>)>();
    let c = control.clone();
    let reader = async move {
        let (mut tx_free, mut last) = (Instant::now(), Instant::now());
        let mut buf = vec![0u8; 64 * 1024];
        while let Ok(n) = from.read(&mut buf).await {
            if n == 0 {
                break;
            }
            let now = Instant::now();
            let k = c.chunk.fetch_add(1, Ordering::Relaxed);
            let j = shape.jitter.as_secs_f64() * (2.0 * hash_uniform(seed, k, 0) - 1.0);
            let lost = hash_uniform(seed, k, 1) < shape.loss;
            let mut drawn = (shape.delay.as_secs_f64() + j).max(0.0);
            if lost {
                drawn += shape.rto.as_secs_f64();
            }
            let drawn = Duration::from_secs_f64(drawn);
            let sent = match shape.rate {
                Some(rate) => tx_free.max(now) + Duration::from_secs_f64(n as f64 / rate),
                None => now,
            };
            tx_free = sent;
            last = last.max(sent + drawn);
            {
                let mut carried = if is_up { c.up.lock() } else { c.down.lock() }.unwrap();
                carried.chunks += 1;
                carried.bytes += n as u64;
                carried.lost += lost as u64;
                carried.drawn.push(drawn);
            }
            if tx.send((last, buf[..n].to_vec())).is_err() {
                break;
            }
        }
    };
    let writer = async move {
        while let Some((at, data)) = rx.recv().await {
            tokio::time::sleep_until(at.into()).await;
            control.healed().await;
            if to.write_all(&data).await.is_err() {
                return;
            }
        }
        // The other side closed: pass it on once everything before it is through.
        control.healed().await;
        let _ = to.shutdown().await;
    };
    tokio::join!(reader, writer);
}
