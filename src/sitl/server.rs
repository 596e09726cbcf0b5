//! The async SITL server: a thin adapter that runs a pure [`Sim`] against a clock and moves
//! MAVLink between it and UDP (`slung sitl`). It owns the sockets, the clock and the
//! shutdown; all behaviour lives in `vehicle`, `autopilot` and `plant`.
//!
//! The plant is advanced to `speed × (wall time since start)` every millisecond in steps of
//! 1/rate_hz; everything a step emits is stamped with that step's plant time, so scheduling
//! jitter here delays packets but never corrupts stamps. With `speed` K ≠ 1 the peer must
//! run on the same [`SimClock`] (pass a clone to both sides).
//!
//! With [`ServerOptions::lockstep_step_s`] the plant instead advances one step at a time and
//! waits for the GCS to answer each step (`slung sitl --lockstep`; the handshake is
//! [`crate::link::lockstep`]): plant time then no longer follows the wall clock, the run is
//! as fast as both sides compute, and the same inputs give the same flight.
//!
//! Rejected input is logged at a rate limit ([`crate::link::reject::RejectLog`]: the first
//! of each reason at once, then at most one line per 5 s per reason): the autopilot's
//! allow-list and field checks ([`super::autopilot::Counters`]) and the link's signing,
//! pinning and framing counters.

use super::autopilot::{Channel, Outgoing};
use super::vehicle::{Sim, SitlConfig, Snapshot};
use crate::link::conn::{Link, LinkError, LinkOptions, PinPolicy};
use crate::link::lockstep;
use crate::validate::ConfigError;
use mavlink::MavHeader;
use std::collections::HashMap;
use std::future::Future;
use std::net::SocketAddr;
use std::sync::Arc;
use std::time::{Duration, Instant};
use thiserror::Error;
use tokio::sync::{mpsc, watch};

/// PX4 SITL's offboard port: where `slung fly`, MAVSDK and MAVROS listen.
pub const DEFAULT_LINK: &str = "udpout:127.0.0.1:14540";

/// Most incoming messages handed to the simulated vehicle per 1 ms tick (a flood beyond
/// this waits in the channel and, when that is full, in the socket).
const MAX_RX_PER_TICK: usize = 2000;

/// A clock shared by the SITL and its peer: plant time [s] = speed × wall time since
/// `origin`. Cheap to clone.
#[derive(Debug, Clone, Copy)]
pub struct SimClock {
    origin: Instant,
    speed: f64,
}

impl SimClock {
    /// A clock starting now, running `speed` × real time.
    pub fn new(speed: f64) -> Self {
        SimClock {
            origin: Instant::now(),
            speed,
        }
    }
    /// Plant time now [s].
    pub fn now(&self) -> f64 {
        self.origin.elapsed().as_secs_f64() * self.speed
    }
    /// The speed factor K [-].
    pub fn speed(&self) -> f64 {
        self.speed
    }
    /// Wall-clock duration of `plant_secs` of plant time.
    pub fn wall(&self, plant_secs: f64) -> Duration {
        Duration::from_secs_f64((plant_secs / self.speed).max(0.0))
    }
}

/// Errors that stop the server.
#[derive(Debug, Error)]
pub enum SitlError {
    #[error(transparent)]
    Config(#[from] ConfigError),
    #[error("SITL link: {0}")]
    Link(#[from] LinkError),
}

/// How the server connects.
#[derive(Debug, Clone)]
pub struct ServerOptions {
    /// Vehicle link address (`udpout:HOST:PORT` or `udpin:HOST:PORT`).
    pub link: String,
    /// Separate link for the mocap stream; `None` sends mocap on the vehicle link.
    pub mocap_out: Option<String>,
    /// Shared clock; `None` starts a new one at `cfg.speed`.
    pub clock: Option<SimClock>,
    /// Link options (signing; pinning for `udpin`, default: first frame).
    pub link_options: LinkOptions,
    /// Send every snapshot (one per server tick, about 1 kHz wall) on this channel, for
    /// metrics; `None` = only the latest via [`Server::subscribe`].
    pub trace: Option<mpsc::UnboundedSender<Snapshot>>,
    /// Lockstep with the GCS in steps of this much plant time [s] (match fly's control
    /// period, 1/80 s by default); `None` = run on the wall clock (× `speed`).
    pub lockstep_step_s: Option<f64>,
}

impl Default for ServerOptions {
    fn default() -> Self {
        ServerOptions {
            link: DEFAULT_LINK.to_string(),
            mocap_out: None,
            clock: None,
            link_options: LinkOptions {
                pin: PinPolicy::FirstFrame,
                drop_unpinned: true,
                signing: None,
            },
            trace: None,
            lockstep_step_s: None,
        }
    }
}

/// A bound, not yet running SITL server.
pub struct Server {
    sim: Sim,
    link: Arc<Link>,
    mocap: Option<Arc<Link>>,
    clock: Option<SimClock>,
    state: watch::Sender<Snapshot>,
    trace: Option<mpsc::UnboundedSender<Snapshot>>,
    lockstep_step_s: Option<f64>,
}

impl Server {
    /// Validate `cfg`, build the simulated vehicle and open the links.
    pub async fn bind(cfg: SitlConfig, opts: ServerOptions) -> Result<Server, SitlError> {
        let sim = Sim::new(cfg)?;
        if let Some(step) = opts.lockstep_step_s {
            crate::validate::within("lockstep step [s]", step, 1e-3, 0.1)?;
        }
        let link = Arc::new(Link::open_with(&opts.link, opts.link_options.clone()).await?);
        let mocap = match &opts.mocap_out {
            Some(a) => Some(Arc::new(
                Link::open_with(a, opts.link_options.clone()).await?,
            )),
            None => None,
        };
        let (state, _) = watch::channel(sim.snapshot());
        Ok(Server {
            sim,
            link,
            mocap,
            clock: opts.clock,
            state,
            trace: opts.trace,
            lockstep_step_s: opts.lockstep_step_s,
        })
    }

    /// Local address of the vehicle link's socket.
    pub fn local_addr(&self) -> Option<SocketAddr> {
        self.link.local_addr()
    }

    /// The vehicle link (for its counters).
    pub fn link(&self) -> Arc<Link> {
        self.link.clone()
    }

    /// The latest snapshot of the simulated vehicle, updated every server tick.
    pub fn subscribe(&self) -> watch::Receiver<Snapshot> {
        self.state.subscribe()
    }

    /// Run until `shutdown` completes; returns the simulated vehicle as it ended.
    pub async fn run(self, shutdown: impl Future<Output = ()> + Send) -> Result<Sim, SitlError> {
        // Not generic below: compiled once in the library (see `fly::run::run`).
        self.run_boxed(Box::pin(shutdown)).await
    }

    async fn run_boxed(
        self,
        shutdown: std::pin::Pin<Box<dyn Future<Output = ()> + Send + '_>>,
    ) -> Result<Sim, SitlError> {
        let Server {
            mut sim,
            link,
            mocap,
            clock,
            state,
            trace,
            lockstep_step_s,
        } = self;
        let clock = clock.unwrap_or_else(|| SimClock::new(sim.config().speed));
        let (tx, mut rx): (_, Inbox) = mpsc::channel(4096);
        let reader = {
            let link = link.clone();
            tokio::spawn(async move {
                loop {
                    match link.recv().await {
                        Ok(r) if r.from_peer => {
                            if tx.send((r.header, r.msg)).await.is_err() {
                                break;
                            }
                        }
                        Ok(_) => {}
                        Err(LinkError::Closed) => break,
                        Err(e) => {
                            tracing::warn!("sitl link receive: {e}");
                            tokio::time::sleep(Duration::from_millis(10)).await;
                        }
                    }
                }
            })
        };
        let mut io = Io {
            link,
            mocap,
            seq: HashMap::new(),
            send_errors: 0,
            state,
            trace,
            started: Instant::now(),
            reject_log: crate::link::reject::RejectLog::default(),
            n_ticks: 0,
        };
        let mut tick = tokio::time::interval(Duration::from_millis(1));
        tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
        tokio::pin!(shutdown);
        if let Some(step) = lockstep_step_s {
            // The server's TIMESYNC requests are the markers: PX4's own would be taken for
            // them.
            sim.stop_timesync_requests();
            lockstep(&mut sim, &mut io, &mut rx, step, &mut tick, shutdown).await;
            reader.abort();
            return Ok(sim);
        }
        loop {
            // Incoming messages are drained at each tick (at most 1 ms late), so that a
            // flood on the socket can never starve the plant clock and the telemetry.
            tokio::select! {
                biased;
                _ = &mut shutdown => break,
                _ = tick.tick() => {
                    let mut n = 0;
                    while let Ok((h, m)) = rx.try_recv() {
                        sim.receive(h, m);
                        n += 1;
                        if n >= MAX_RX_PER_TICK {
                            break;
                        }
                    }
                    let out = sim.advance_to(clock.now());
                    io.send_all(out).await;
                    io.publish(&sim);
                }
            }
        }
        reader.abort();
        Ok(sim)
    }
}

type Inbox = mpsc::Receiver<(MavHeader, mavlink::dialects::ardupilotmega::MavMessage)>;

/// The server's sending side and its reporting: links, sequence numbers, snapshots.
struct Io {
    link: Arc<Link>,
    mocap: Option<Arc<Link>>,
    seq: HashMap<(u8, u8), u8>,
    send_errors: u64,
    state: watch::Sender<Snapshot>,
    trace: Option<mpsc::UnboundedSender<Snapshot>>,
    started: Instant,
    reject_log: crate::link::reject::RejectLog,
    n_ticks: u64,
}

impl Io {
    /// Send what a step emitted, each on its channel's link (mocap on the vehicle link when
    /// there is no separate one); send errors are counted, not fatal.
    async fn send_all(&mut self, out: Vec<Outgoing>) {
        for o in out {
            let target = match (o.channel, &self.mocap) {
                (Channel::Mocap, Some(m)) => m,
                _ => &self.link,
            };
            if let Err(e) = send(target, &mut self.seq, &o).await {
                self.send_errors += 1;
                if self.send_errors.is_power_of_two() {
                    tracing::debug!("sitl send ({} errors so far): {e}", self.send_errors);
                }
            }
        }
    }

    /// Publish the snapshot (and log rejections, every 100 calls).
    fn publish(&mut self, sim: &Sim) {
        let snap = sim.snapshot();
        self.n_ticks += 1;
        if self.n_ticks.is_multiple_of(100) {
            let t = self.started.elapsed().as_secs_f64();
            for (reason, n) in rejections(&snap, &self.link) {
                if let Some(line) = self.reject_log.update(reason, n, t) {
                    tracing::warn!("sitl: {line}");
                }
            }
        }
        self.state.send_replace(snap);
        if let Some(t) = &self.trace {
            let _ = t.send(snap);
        }
    }
}

/// The lockstep loop (see [`crate::link::lockstep`]): advance one `step` [s], send what came
/// due and the marker, then wait for the GCS's reply, handing everything that arrives before
/// it to the autopilot at this step's time. Unanswered markers are resent every
/// [`lockstep::RESEND_S`]; once the GCS has answered at least once, [`lockstep::STALL_S`]
/// without an answer runs the plant on in real time (markers still sent each step) until
/// an answer to the current marker comes. Before the first answer the plant waits at 0.
async fn lockstep(
    sim: &mut Sim,
    io: &mut Io,
    rx: &mut Inbox,
    step: f64,
    tick: &mut tokio::time::Interval,
    mut shutdown: std::pin::Pin<&mut impl Future<Output = ()>>,
) {
    let from = {
        let ap = &sim.config().autopilot;
        (ap.system_id, ap.component_id)
    };
    let t_of = |k: u64| k as f64 * step;
    let mut k: u64 = 0;
    // The first step is plant time 0: whatever is due then, and its marker.
    let (mut marker_ns, mut marker_frame) = lockstep_step(sim, io, from, t_of(k)).await;
    let mut sent_at = Instant::now();
    let mut first_sent = sent_at;
    let mut answered = false;
    // Running in real time since (wall, plant time), while the GCS does not answer.
    let mut free_run: Option<(Instant, f64)> = None;
    loop {
        tokio::select! {
            biased;
            _ = &mut shutdown => break,
            _ = tick.tick() => {
                if let Some((w0, p0)) = free_run {
                    let target = p0 + w0.elapsed().as_secs_f64();
                    while t_of(k + 1) <= target {
                        k += 1;
                        (marker_ns, marker_frame) = lockstep_step(sim, io, from, t_of(k)).await;
                    }
                } else if answered && first_sent.elapsed().as_secs_f64() > lockstep::STALL_S {
                    tracing::warn!(
                        "sitl: lockstep: no answer for {} s at plant time {:.3} s; running in real time until the GCS answers again",
                        lockstep::STALL_S, t_of(k)
                    );
                    free_run = Some((Instant::now(), t_of(k)));
                } else if sent_at.elapsed().as_secs_f64() > lockstep::RESEND_S {
                    // The same frame again, sequence number included (signed afresh on a
                    // signed link): a resend is a copy, so the GCS's loss count and its
                    // tlog do not depend on the wall clock.
                    let _ = match &marker_frame {
                        Some(h) => io.link.send_with_header(h, &lockstep::marker(t_of(k))).await.map(|_| ()),
                        None => send(&io.link, &mut io.seq, &marker_out(from, t_of(k)))
                            .await
                            .map(|h| marker_frame = Some(h)),
                    };
                    sent_at = Instant::now();
                }
            }
            Some((h, m)) = rx.recv() => {
                match lockstep::parse_reply(&m) {
                    Some(ns) if ns == marker_ns => {
                        if free_run.take().is_some() {
                            tracing::info!("sitl: lockstep: the GCS answers again at plant time {:.3} s", t_of(k));
                        }
                        answered = true;
                        k += 1;
                        (marker_ns, marker_frame) = lockstep_step(sim, io, from, t_of(k)).await;
                        sent_at = Instant::now();
                        first_sent = sent_at;
                    }
                    // A reply to an older marker (a resend's second answer): nothing to do.
                    Some(_) => {}
                    None => sim.receive(h, m),
                }
            }
        }
    }
}

/// One lockstep step: advance to `t` [s], send what came due, publish, send the marker;
/// returns the marker's wire time [ns] and the header it went with (`None` if the send
/// failed).
async fn lockstep_step(
    sim: &mut Sim,
    io: &mut Io,
    from: (u8, u8),
    t: f64,
) -> (i64, Option<MavHeader>) {
    let out = sim.advance_to(t);
    io.send_all(out).await;
    io.publish(sim);
    let m = marker_out(from, t);
    let frame = send(&io.link, &mut io.seq, &m).await.ok();
    (lockstep::to_ns(t), frame)
}

fn marker_out(from: (u8, u8), t: f64) -> Outgoing {
    Outgoing {
        channel: Channel::Vehicle,
        system_id: from.0,
        component_id: from.1,
        msg: lockstep::marker(t),
    }
}

/// What the SITL refused so far, by reason: the autopilot's counters and the vehicle link's.
pub fn rejections(snap: &Snapshot, link: &Link) -> [(&'static str, u64); 12] {
    let c = &snap.counters;
    let l = link.stats();
    [
        (
            "command or setpoint from a system not in gcs_sysids",
            c.rejected_sender,
        ),
        (
            "command or setpoint addressed to another system or component",
            c.rejected_target,
        ),
        (
            "setpoint with an unsupported type_mask or non-finite fields",
            c.rejected_setpoint,
        ),
        ("unsigned frame (signing on)", l.unsigned_rejected),
        ("frame with a bad signature", l.bad_signature),
        ("replayed signed frame (old timestamp)", l.replayed),
        (
            "frame from an address other than the pinned GCS",
            l.dropped_unpinned,
        ),
        ("frame with a bad CRC", l.bad_crc),
        ("truncated frame", l.truncated),
        (
            "frame with an undecodable payload",
            l.parse_errors + l.unknown_msg + l.bad_flags,
        ),
        ("oversize datagram", l.oversize),
        (
            "bytes of garbage (no MAVLink start marker)",
            l.garbage_bytes,
        ),
    ]
}

/// Send `o` with its sender's next sequence number; the header it went with.
async fn send(
    link: &Link,
    seq: &mut HashMap<(u8, u8), u8>,
    o: &Outgoing,
) -> Result<MavHeader, LinkError> {
    let s = seq.entry((o.system_id, o.component_id)).or_insert(0);
    let header = MavHeader {
        system_id: o.system_id as u32,
        component_id: o.component_id,
        sequence: *s,
    };
    *s = s.wrapping_add(1);
    link.send_with_header(&header, &o.msg).await.map(|_| header)
}

/// Serve one simulated vehicle on `link_addr` (e.g. [`DEFAULT_LINK`]) until `shutdown`
/// completes (mini-redis style: the caller owns the shutdown signal, e.g. Ctrl-C).
pub async fn run(
    cfg: SitlConfig,
    link_addr: &str,
    shutdown: impl Future<Output = ()> + Send,
) -> Result<(), SitlError> {
    let opts = ServerOptions {
        link: link_addr.to_string(),
        ..ServerOptions::default()
    };
    Server::bind(cfg, opts)
        .await?
        .run(shutdown)
        .await
        .map(|_| ())
}
