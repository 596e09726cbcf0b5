//! The async SITL server: a thin adapter that runs a pure [`Sim`] against a clock and moves
//! MAVLink between it and UDP (`slung sitl`). It owns the sockets, the clock and the
//! shutdown; all behaviour lives in `vehicle`, `autopilot` and `plant`.
//!
//! The plant is advanced to `speed × (wall time since start)` every millisecond in steps of
//! 1/rate_hz; everything a step emits is stamped with that step's plant time, so scheduling
//! jitter here delays packets but never corrupts stamps. With `speed` K ≠ 1 the peer must
//! run on the same [`SimClock`] (pass a clone to both sides).
//!
//! Rejected input is logged at a rate limit ([`crate::link::reject::RejectLog`]: the first
//! of each reason at once, then at most one line per 5 s per reason): the autopilot's
//! allow-list and field checks ([`super::autopilot::Counters`]) and the link's signing,
//! pinning and framing counters.

use super::autopilot::{Channel, Outgoing};
use super::vehicle::{Sim, SitlConfig, Snapshot};
use crate::link::conn::{Link, LinkError, LinkOptions, PinPolicy};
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
}

impl Server {
    /// Validate `cfg`, build the simulated vehicle and open the links.
    pub async fn bind(cfg: SitlConfig, opts: ServerOptions) -> Result<Server, SitlError> {
        let sim = Sim::new(cfg)?;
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
    pub async fn run(self, shutdown: impl Future<Output = ()>) -> Result<Sim, SitlError> {
        let Server {
            mut sim,
            link,
            mocap,
            clock,
            state,
            trace,
        } = self;
        let clock = clock.unwrap_or_else(|| SimClock::new(sim.config().speed));
        let (tx, mut rx) =
            mpsc::channel::<(MavHeader, mavlink::dialects::ardupilotmega::MavMessage)>(4096);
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
        let mut seq: HashMap<(u8, u8), u8> = HashMap::new();
        let mut tick = tokio::time::interval(Duration::from_millis(1));
        tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
        let mut send_errors: u64 = 0;
        let started = Instant::now();
        let mut reject_log = crate::link::reject::RejectLog::default();
        let mut n_ticks: u64 = 0;
        tokio::pin!(shutdown);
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
                    for o in out {
                        let target = match (o.channel, &mocap) {
                            (Channel::Mocap, Some(m)) => m,
                            _ => &link,
                        };
                        if let Err(e) = send(target, &mut seq, &o).await {
                            send_errors += 1;
                            if send_errors.is_power_of_two() {
                                tracing::debug!("sitl send ({send_errors} errors so far): {e}");
                            }
                        }
                    }
                    let snap = sim.snapshot();
                    n_ticks += 1;
                    if n_ticks.is_multiple_of(100) {
                        let t = started.elapsed().as_secs_f64();
                        for (reason, n) in rejections(&snap, &link) {
                            if let Some(line) = reject_log.update(reason, n, t) {
                                tracing::warn!("sitl: {line}");
                            }
                        }
                    }
                    state.send_replace(snap);
                    if let Some(t) = &trace {
                        let _ = t.send(snap);
                    }
                }
            }
        }
        reader.abort();
        Ok(sim)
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

async fn send(link: &Link, seq: &mut HashMap<(u8, u8), u8>, o: &Outgoing) -> Result<(), LinkError> {
    let s = seq.entry((o.system_id, o.component_id)).or_insert(0);
    let header = MavHeader {
        system_id: o.system_id as u32,
        component_id: o.component_id,
        sequence: *s,
    };
    *s = s.wrapping_add(1);
    link.send_with_header(&header, &o.msg).await.map(|_| ())
}

/// Serve one simulated vehicle on `link_addr` (e.g. [`DEFAULT_LINK`]) until `shutdown`
/// completes (mini-redis style: the caller owns the shutdown signal, e.g. Ctrl-C).
pub async fn run(
    cfg: SitlConfig,
    link_addr: &str,
    shutdown: impl Future<Output = ()>,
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
