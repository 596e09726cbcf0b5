//! Async MAVLink connections over the mavlink crate's address syntax — `udpin:HOST:PORT`,
//! `udpout:HOST:PORT`, `tcpout:HOST:PORT`, `serial:PORT:BAUD` — with a pinned UDP peer,
//! robust reading and counters. Owns the sockets; does not interpret messages beyond the
//! HEARTBEAT that pins the peer.
//!
//! Why not the crate's connections: its `udpin` replies to whoever sent last, so one stray
//! datagram would redirect our command stream; and its readers skip bad input silently. Here
//! UDP is done on `tokio::net::UdpSocket` with the sans-I/O framing of [`super::frame`]:
//! - the peer is pinned ([`PinPolicy`]); a datagram from any other address is delivered
//!   (flagged `from_peer == false`, counted) or dropped, but never changes where we send;
//! - bad CRC, unknown ids, garbage, truncated frames, undecodable payloads and oversize
//!   datagrams are counted in [`LinkStats`] and skipped; `recv` never returns them and
//!   never panics;
//! - optional MAVLink 2 signing ([`super::signing`]).
//!
//! All methods take `&self`: one task may `recv` while others `send` (wrap in `Arc`).

use std::collections::VecDeque;
use std::net::SocketAddr;
use std::pin::Pin;
use std::sync::atomic::{AtomicU64, AtomicU8, Ordering};
use std::sync::Mutex as StdMutex;

use mavlink::dialects::ardupilotmega::{MavAutopilot, MavMessage, MavType};
use mavlink::MavHeader;
use thiserror::Error;
use tokio::io::{AsyncRead, AsyncReadExt, AsyncWrite, AsyncWriteExt};
use tokio::net::UdpSocket;
use tokio::sync::Mutex;

use super::frame::{self, FrameError, Scanned};
use super::signing::{Signer, SigningConfig, VerifyError};

/// Datagrams larger than this (bytes) are dropped whole and counted as oversize: no sender
/// of ours packs more than a few frames per datagram, so this only ever meets floods.
pub const MAX_DATAGRAM: usize = 8 * 1024;

/// A connection error.
#[derive(Debug, Error)]
pub enum LinkError {
    /// The address string is not one we understand.
    #[error("bad link address `{addr}`: {reason} (use udpin:HOST:PORT, udpout:HOST:PORT, tcpout:HOST:PORT or serial:PORT:BAUD)")]
    BadAddress {
        /// The address given.
        addr: String,
        /// What is wrong with it.
        reason: String,
    },
    /// An I/O error, with what we were doing.
    #[error("{context}: {source}")]
    Io {
        /// What failed.
        context: String,
        /// The OS error.
        source: std::io::Error,
    },
    /// A `udpin` link has no peer yet (no autopilot heartbeat seen, nothing pinned).
    #[error("no peer yet on {0}: waiting for the autopilot's first heartbeat")]
    NoPeer(String),
    /// A stream link's far end closed.
    #[error("link closed by the far end")]
    Closed,
    /// The message could not be signed (not MAVLink 2).
    #[error("cannot sign the frame")]
    Sign,
}

fn io_err(context: impl Into<String>) -> impl FnOnce(std::io::Error) -> LinkError {
    let context = context.into();
    move |source| LinkError::Io { context, source }
}

/// A parsed link address.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Address {
    /// Listen on a local UDP address; the peer is discovered and pinned.
    UdpIn(SocketAddr),
    /// Send to a fixed UDP address from an ephemeral local port.
    UdpOut(SocketAddr),
    /// Connect to a TCP server.
    TcpOut(String),
    /// A serial port (telemetry radio) at a baud rate.
    Serial {
        /// Device path, e.g. `/dev/ttyUSB0`.
        port: String,
        /// Baud rate, e.g. 57600.
        baud: u32,
    },
}

impl Address {
    /// Parse `udpin:`, `udpout:`, `tcpout:` or `serial:` syntax. Host names resolve for UDP.
    pub fn parse(s: &str) -> Result<Address, LinkError> {
        let bad = |reason: &str| LinkError::BadAddress {
            addr: s.to_string(),
            reason: reason.to_string(),
        };
        let (scheme, rest) = s.split_once(':').ok_or_else(|| bad("missing scheme"))?;
        let sock = |rest: &str| -> Result<SocketAddr, LinkError> {
            use std::net::ToSocketAddrs;
            rest.to_socket_addrs()
                .map_err(|e| bad(&format!("cannot resolve `{rest}`: {e}")))?
                .next()
                .ok_or_else(|| bad("address resolves to nothing"))
        };
        match scheme {
            "udpin" => Ok(Address::UdpIn(sock(rest)?)),
            "udpout" => Ok(Address::UdpOut(sock(rest)?)),
            "tcpout" => {
                if rest.rsplit_once(':').is_none() {
                    return Err(bad("need HOST:PORT"));
                }
                Ok(Address::TcpOut(rest.to_string()))
            }
            "serial" => {
                let (port, baud) = rest.rsplit_once(':').ok_or_else(|| bad("need PORT:BAUD"))?;
                let baud: u32 = baud
                    .parse()
                    .ok()
                    .filter(|b| *b > 0)
                    .ok_or_else(|| bad("baud must be a positive integer"))?;
                if port.is_empty() {
                    return Err(bad("empty serial port"));
                }
                Ok(Address::Serial {
                    port: port.to_string(),
                    baud,
                })
            }
            other => Err(bad(&format!("unknown scheme `{other}`"))),
        }
    }
}

/// How a `udpin` link chooses the one address it sends to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum PinPolicy {
    /// Pin the sender of the first HEARTBEAT from an autopilot (autopilot field not
    /// INVALID, type not GCS). The default for a ground station.
    #[default]
    FirstAutopilotHeartbeat,
    /// Pin the sender of the first valid frame (e.g. a SITL waiting for its GCS).
    FirstFrame,
    /// Only [`Link::pin_peer`] pins.
    Manual,
}

/// Options of a link.
#[derive(Debug, Clone, Default)]
pub struct LinkOptions {
    /// Peer pinning for `udpin` (ignored for the other kinds, whose peer is fixed).
    pub pin: PinPolicy,
    /// Drop (rather than deliver, flagged) frames from addresses other than the peer.
    pub drop_unpinned: bool,
    /// MAVLink 2 signing; `None` sends unsigned and accepts anything that parses.
    pub signing: Option<SigningConfig>,
}

/// Counters of a link, a snapshot.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct LinkStats {
    /// Frames received and delivered.
    pub rx_ok: u64,
    /// Bytes received (datagrams or stream reads).
    pub rx_bytes: u64,
    /// Candidates with a bad CRC.
    pub bad_crc: u64,
    /// Candidates with a message id outside the dialect.
    pub unknown_msg: u64,
    /// Candidates with unsupported incompatibility flags.
    pub bad_flags: u64,
    /// Bytes skipped that held no start marker.
    pub garbage_bytes: u64,
    /// Frames cut short (end of datagram before end of frame).
    pub truncated: u64,
    /// Frames whose CRC was right but whose payload did not decode (e.g. bad enum value).
    pub parse_errors: u64,
    /// Datagrams over [`MAX_DATAGRAM`], dropped whole.
    pub oversize: u64,
    /// Valid frames from an address other than the pinned peer (delivered or dropped).
    /// Not counted here: frames that arrived while no peer was pinned yet (`before_pin`).
    pub from_unpinned: u64,
    /// Valid frames that arrived before a peer was pinned (e.g. an autopilot's telemetry
    /// before its first HEARTBEAT): delivered, flagged, and not a rejection.
    pub before_pin: u64,
    /// Of those, dropped because of `drop_unpinned`.
    pub dropped_unpinned: u64,
    /// Unsigned frames rejected by the signing policy.
    pub unsigned_rejected: u64,
    /// Signed frames with a wrong signature.
    pub bad_signature: u64,
    /// Signed frames refused as replays (old timestamp).
    pub replayed: u64,
    /// Transient receive I/O errors survived.
    pub rx_io_errors: u64,
    /// Frames sent.
    pub tx: u64,
    /// Bytes sent.
    pub tx_bytes: u64,
}

impl LinkStats {
    /// Everything received that was not delivered: bad CRC, unknown ids, bad flags,
    /// truncated, undecodable, oversize, dropped unpinned, and signing rejections (garbage
    /// bytes are not frames and are not included).
    pub fn rejected(&self) -> u64 {
        self.bad_crc
            + self.unknown_msg
            + self.bad_flags
            + self.truncated
            + self.parse_errors
            + self.oversize
            + self.dropped_unpinned
            + self.unsigned_rejected
            + self.bad_signature
            + self.replayed
    }
}

#[derive(Default)]
struct Counters {
    rx_ok: AtomicU64,
    rx_bytes: AtomicU64,
    bad_crc: AtomicU64,
    unknown_msg: AtomicU64,
    bad_flags: AtomicU64,
    garbage_bytes: AtomicU64,
    truncated: AtomicU64,
    parse_errors: AtomicU64,
    oversize: AtomicU64,
    from_unpinned: AtomicU64,
    before_pin: AtomicU64,
    dropped_unpinned: AtomicU64,
    unsigned_rejected: AtomicU64,
    bad_signature: AtomicU64,
    replayed: AtomicU64,
    rx_io_errors: AtomicU64,
    tx: AtomicU64,
    tx_bytes: AtomicU64,
}

fn inc(c: &AtomicU64, n: u64) {
    c.fetch_add(n, Ordering::Relaxed);
}

impl Counters {
    fn snapshot(&self) -> LinkStats {
        let g = |c: &AtomicU64| c.load(Ordering::Relaxed);
        LinkStats {
            rx_ok: g(&self.rx_ok),
            rx_bytes: g(&self.rx_bytes),
            bad_crc: g(&self.bad_crc),
            unknown_msg: g(&self.unknown_msg),
            bad_flags: g(&self.bad_flags),
            garbage_bytes: g(&self.garbage_bytes),
            truncated: g(&self.truncated),
            parse_errors: g(&self.parse_errors),
            oversize: g(&self.oversize),
            from_unpinned: g(&self.from_unpinned),
            before_pin: g(&self.before_pin),
            dropped_unpinned: g(&self.dropped_unpinned),
            unsigned_rejected: g(&self.unsigned_rejected),
            bad_signature: g(&self.bad_signature),
            replayed: g(&self.replayed),
            rx_io_errors: g(&self.rx_io_errors),
            tx: g(&self.tx),
            tx_bytes: g(&self.tx_bytes),
        }
    }

    fn skipped(&self, bytes: usize, reason: FrameError) {
        match reason {
            FrameError::NoMarker => inc(&self.garbage_bytes, bytes as u64),
            FrameError::Truncated { .. } => inc(&self.truncated, 1),
            FrameError::BadFlags(_) => inc(&self.bad_flags, 1),
            FrameError::UnknownMessage { .. } => inc(&self.unknown_msg, 1),
            FrameError::BadCrc { .. } => inc(&self.bad_crc, 1),
        }
    }
}

/// One received, checked and decoded frame.
#[derive(Debug, Clone)]
pub struct Received {
    /// Sender header (system id, component id, sequence).
    pub header: MavHeader,
    /// Decoded message.
    pub msg: MavMessage,
    /// The raw frame bytes as received (for the tlog).
    pub raw: Vec<u8>,
    /// Source address (UDP and TCP; `None` for serial).
    pub addr: Option<SocketAddr>,
    /// True when the frame came from the pinned peer (always true on stream links).
    pub from_peer: bool,
    /// True when no peer was pinned yet as it arrived (so `from_peer` is false): traffic
    /// before the first HEARTBEAT, not a stranger's.
    pub before_pin: bool,
    /// True when the frame was signed and verified.
    pub signed: bool,
}

impl Received {
    /// Validated, typed view of the message ([`super::messages::decode`]).
    pub fn inbound(
        &self,
    ) -> Result<Option<super::messages::Inbound>, super::messages::DecodeError> {
        super::messages::decode(&self.header, &self.msg)
    }
}

type BoxRead = Pin<Box<dyn AsyncRead + Send>>;
type BoxWrite = Pin<Box<dyn AsyncWrite + Send>>;

enum Transport {
    Udp {
        sock: UdpSocket,
        /// Fixed peer (udpout) — never re-pinned.
        fixed: bool,
    },
    Stream {
        reader: Mutex<(BoxRead, Vec<u8>)>,
        writer: Mutex<BoxWrite>,
        peer: Option<SocketAddr>,
    },
}

/// An open MAVLink connection. See the module doc.
pub struct Link {
    name: String,
    transport: Transport,
    opts: LinkOptions,
    peer: StdMutex<Option<SocketAddr>>,
    pending: Mutex<RecvState>,
    seq: AtomicU8,
    counters: Counters,
    signer: Option<StdMutex<Signer>>,
}

impl std::fmt::Debug for Link {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Link")
            .field("name", &self.name)
            .field("peer", &self.peer())
            .finish()
    }
}

impl Link {
    /// Open with default options.
    pub async fn open(addr: &str) -> Result<Link, LinkError> {
        Self::open_with(addr, LinkOptions::default()).await
    }

    /// Open with options.
    pub async fn open_with(addr: &str, opts: LinkOptions) -> Result<Link, LinkError> {
        let parsed = Address::parse(addr)?;
        let (transport, peer) = match &parsed {
            Address::UdpIn(local) => {
                let sock = UdpSocket::bind(local)
                    .await
                    .map_err(io_err(format!("binding UDP {local}")))?;
                (Transport::Udp { sock, fixed: false }, None)
            }
            Address::UdpOut(remote) => {
                let local: SocketAddr = if remote.is_ipv4() {
                    "0.0.0.0:0".parse().expect("literal")
                } else {
                    "[::]:0".parse().expect("literal")
                };
                let sock = UdpSocket::bind(local)
                    .await
                    .map_err(io_err("binding UDP for udpout"))?;
                (Transport::Udp { sock, fixed: true }, Some(*remote))
            }
            Address::TcpOut(hostport) => {
                let s = tokio::net::TcpStream::connect(hostport)
                    .await
                    .map_err(io_err(format!("connecting TCP {hostport}")))?;
                let _ = s.set_nodelay(true);
                let peer = s.peer_addr().ok();
                let (r, w) = s.into_split();
                (
                    Transport::Stream {
                        reader: Mutex::new((Box::pin(r), Vec::new())),
                        writer: Mutex::new(Box::pin(w)),
                        peer,
                    },
                    peer,
                )
            }
            Address::Serial { port, baud } => {
                use tokio_serial::SerialPortBuilderExt;
                let s = tokio_serial::new(port, *baud)
                    .open_native_async()
                    .map_err(|e| LinkError::Io {
                        context: format!("opening serial {port} at {baud} baud"),
                        source: e.into(),
                    })?;
                let (r, w) = tokio::io::split(s);
                (
                    Transport::Stream {
                        reader: Mutex::new((Box::pin(r), Vec::new())),
                        writer: Mutex::new(Box::pin(w)),
                        peer: None,
                    },
                    None,
                )
            }
        };
        let signer = opts.signing.clone().map(|c| StdMutex::new(Signer::new(c)));
        Ok(Link {
            name: addr.to_string(),
            transport,
            opts,
            peer: StdMutex::new(peer),
            pending: Mutex::new(RecvState {
                queue: VecDeque::new(),
                buf: vec![0u8; 65_536],
            }),
            seq: AtomicU8::new(0),
            counters: Counters::default(),
            signer,
        })
    }

    /// The address string this link was opened with.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Local socket address (UDP links).
    pub fn local_addr(&self) -> Option<SocketAddr> {
        match &self.transport {
            Transport::Udp { sock, .. } => sock.local_addr().ok(),
            Transport::Stream { .. } => None,
        }
    }

    /// The address we send to, once known.
    pub fn peer(&self) -> Option<SocketAddr> {
        match &self.transport {
            Transport::Stream { peer, .. } => *peer,
            Transport::Udp { .. } => *lock(&self.peer),
        }
    }

    /// Pin the peer of a `udpin` link explicitly (no effect on `udpout` or stream links).
    pub fn pin_peer(&self, addr: SocketAddr) {
        if let Transport::Udp { fixed: false, .. } = self.transport {
            *lock(&self.peer) = Some(addr);
        }
    }

    /// Counters so far.
    pub fn stats(&self) -> LinkStats {
        self.counters.snapshot()
    }

    /// Send `msg` from (`sysid`, `compid`) with this link's next sequence number. Returns the
    /// frame bytes as sent (for the tlog).
    pub async fn send(
        &self,
        sysid: u8,
        compid: u8,
        msg: &MavMessage,
    ) -> Result<Vec<u8>, LinkError> {
        self.send_numbered(sysid, compid, msg).await.map(|(_, b)| b)
    }

    /// [`Link::send`], also returning the header it went with, so that the frame can be
    /// sent again as a copy (same sequence number) with [`Link::send_with_header`].
    pub async fn send_numbered(
        &self,
        sysid: u8,
        compid: u8,
        msg: &MavMessage,
    ) -> Result<(MavHeader, Vec<u8>), LinkError> {
        let header = MavHeader {
            system_id: sysid as u32,
            component_id: compid,
            sequence: self.seq.fetch_add(1, Ordering::Relaxed),
        };
        self.send_with_header(&header, msg)
            .await
            .map(|b| (header, b))
    }

    /// Send `msg` with an explicit header (sequence included).
    pub async fn send_with_header(
        &self,
        header: &MavHeader,
        msg: &MavMessage,
    ) -> Result<Vec<u8>, LinkError> {
        let mut bytes = frame::encode_v2(header, msg);
        if let Some(s) = &self.signer {
            bytes = lock(s).sign(&bytes).ok_or(LinkError::Sign)?;
        }
        self.send_raw(&bytes).await?;
        Ok(bytes)
    }

    /// Send raw bytes (one or more frames) as they are.
    pub async fn send_raw(&self, bytes: &[u8]) -> Result<(), LinkError> {
        match &self.transport {
            Transport::Udp { sock, .. } => {
                let peer = self
                    .peer()
                    .ok_or_else(|| LinkError::NoPeer(self.name.clone()))?;
                sock.send_to(bytes, peer)
                    .await
                    .map_err(io_err(format!("sending to {peer}")))?;
            }
            Transport::Stream { writer, .. } => {
                let mut w = writer.lock().await;
                w.write_all(bytes)
                    .await
                    .map_err(io_err("writing to link"))?;
                w.flush().await.map_err(io_err("flushing link"))?;
            }
        }
        inc(&self.counters.tx, 1);
        inc(&self.counters.tx_bytes, bytes.len() as u64);
        Ok(())
    }

    /// Receive the next valid frame. Bad input is counted and skipped; this only returns an
    /// error for a closed stream or a persistent I/O error. Cancel-safe: dropping the future
    /// loses no frame.
    pub async fn recv(&self) -> Result<Received, LinkError> {
        let mut state = self.pending.lock().await;
        let RecvState {
            queue: pending,
            buf: dgram,
        } = &mut *state;
        loop {
            if let Some(r) = pending.pop_front() {
                return Ok(r);
            }
            match &self.transport {
                Transport::Udp { sock, fixed } => {
                    let (n, from) = match sock.recv_from(dgram).await {
                        Ok(x) => x,
                        Err(e) if transient(&e) => {
                            inc(&self.counters.rx_io_errors, 1);
                            continue;
                        }
                        Err(e) => return Err(io_err("receiving UDP")(e)),
                    };
                    inc(&self.counters.rx_bytes, n as u64);
                    if n > MAX_DATAGRAM {
                        inc(&self.counters.oversize, 1);
                        continue;
                    }
                    self.ingest_datagram(&dgram[..n], from, *fixed, pending);
                }
                Transport::Stream { reader, peer, .. } => {
                    let mut guard = reader.lock().await;
                    let (r, buf) = &mut *guard;
                    // Parse what is buffered first; read more only when nothing is complete.
                    let consumed = self.ingest_stream(buf, *peer, pending);
                    buf.drain(..consumed);
                    if !pending.is_empty() {
                        continue;
                    }
                    let mut chunk = [0u8; 4096];
                    let n = r.read(&mut chunk).await.map_err(io_err("reading link"))?;
                    if n == 0 {
                        return Err(LinkError::Closed);
                    }
                    inc(&self.counters.rx_bytes, n as u64);
                    buf.extend_from_slice(&chunk[..n]);
                }
            }
        }
    }

    fn ingest_datagram(
        &self,
        data: &[u8],
        from: SocketAddr,
        fixed: bool,
        out: &mut VecDeque<Received>,
    ) {
        let mut pos = 0;
        while let Some(item) = frame::scan(data, &mut pos, true) {
            match item {
                Scanned::Skipped { bytes, reason } => self.counters.skipped(bytes, reason),
                Scanned::Frame(f) => {
                    let Some((msg, signed)) = self.accept(&f) else {
                        continue;
                    };
                    let mut peer = lock(&self.peer);
                    if peer.is_none() && !fixed {
                        let pin = match self.opts.pin {
                            PinPolicy::FirstFrame => true,
                            PinPolicy::FirstAutopilotHeartbeat => is_autopilot_heartbeat(&msg),
                            PinPolicy::Manual => false,
                        };
                        if pin {
                            tracing::info!(link = %self.name, peer = %from, "pinned peer");
                            *peer = Some(from);
                        }
                    }
                    let from_peer = *peer == Some(from);
                    let before_pin = peer.is_none();
                    drop(peer);
                    if !from_peer {
                        if before_pin {
                            inc(&self.counters.before_pin, 1);
                        } else {
                            inc(&self.counters.from_unpinned, 1);
                        }
                        if self.opts.drop_unpinned {
                            inc(&self.counters.dropped_unpinned, 1);
                            continue;
                        }
                    }
                    inc(&self.counters.rx_ok, 1);
                    out.push_back(Received {
                        header: f.header,
                        msg,
                        raw: f.bytes.to_vec(),
                        addr: Some(from),
                        from_peer,
                        before_pin,
                        signed,
                    });
                }
            }
        }
    }

    /// Parse complete frames from `buf`; returns how many bytes were consumed.
    fn ingest_stream(
        &self,
        buf: &[u8],
        peer: Option<SocketAddr>,
        out: &mut VecDeque<Received>,
    ) -> usize {
        let mut pos = 0;
        while let Some(item) = frame::scan(buf, &mut pos, false) {
            match item {
                Scanned::Skipped { bytes, reason } => self.counters.skipped(bytes, reason),
                Scanned::Frame(f) => {
                    if let Some((msg, signed)) = self.accept(&f) {
                        inc(&self.counters.rx_ok, 1);
                        out.push_back(Received {
                            header: f.header,
                            msg,
                            raw: f.bytes.to_vec(),
                            addr: peer,
                            from_peer: true,
                            before_pin: false,
                            signed,
                        });
                    }
                }
            }
        }
        pos
    }

    /// Signature policy and payload decode; counts rejections.
    fn accept(&self, f: &frame::RawFrame<'_>) -> Option<(MavMessage, bool)> {
        if let Some(s) = &self.signer {
            match lock(s).verify(f) {
                Ok(()) => {}
                Err(VerifyError::Unsigned) => {
                    inc(&self.counters.unsigned_rejected, 1);
                    return None;
                }
                Err(VerifyError::BadSignature) => {
                    inc(&self.counters.bad_signature, 1);
                    return None;
                }
                Err(VerifyError::Replay) => {
                    inc(&self.counters.replayed, 1);
                    return None;
                }
            }
        }
        match f.decode() {
            Ok(m) => Some((m, f.signed && self.signer.is_some())),
            Err(_) => {
                inc(&self.counters.parse_errors, 1);
                None
            }
        }
    }
}

struct RecvState {
    queue: VecDeque<Received>,
    buf: Vec<u8>,
}

fn lock<T>(m: &StdMutex<T>) -> std::sync::MutexGuard<'_, T> {
    // A panic while holding these locks is impossible (no code in them panics); recover
    // from poisoning anyway rather than propagate.
    m.lock().unwrap_or_else(|p| p.into_inner())
}

fn transient(e: &std::io::Error) -> bool {
    use std::io::ErrorKind::*;
    matches!(
        e.kind(),
        ConnectionRefused | ConnectionReset | Interrupted | WouldBlock | TimedOut
    )
}

fn is_autopilot_heartbeat(msg: &MavMessage) -> bool {
    match msg {
        MavMessage::HEARTBEAT(h) => {
            h.autopilot != MavAutopilot::MAV_AUTOPILOT_INVALID && h.mavtype != MavType::MAV_TYPE_GCS
        }
        _ => false,
    }
}

/// Send `msg` from (`sysid`, `compid`) every `period` on `link` (e.g. the GCS HEARTBEAT at
/// 1 Hz, [`super::messages::gcs_heartbeat`]), recording each sent frame to `sink` when given.
/// While a `udpin` link has no peer the beat is skipped; send errors are logged (at most once
/// per 10 s) and the task keeps going. Abort the returned handle to stop it.
pub fn spawn_periodic(
    link: std::sync::Arc<Link>,
    sysid: u8,
    compid: u8,
    msg: MavMessage,
    period: std::time::Duration,
    sink: Option<super::tlog::TlogSink>,
) -> tokio::task::JoinHandle<()> {
    tokio::spawn(async move {
        let mut tick = tokio::time::interval(period);
        tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        let mut last_warn: Option<tokio::time::Instant> = None;
        loop {
            tick.tick().await;
            match link.send(sysid, compid, &msg).await {
                Ok(raw) => {
                    if let Some(s) = &sink {
                        s.record(super::tlog::unix_time_us_now(), &raw);
                    }
                }
                Err(LinkError::NoPeer(_)) => {}
                Err(e) => {
                    let now = tokio::time::Instant::now();
                    if last_warn.is_none_or(|t| now - t > std::time::Duration::from_secs(10)) {
                        tracing::warn!(link = %link.name(), error = %e, "periodic send failed");
                        last_warn = Some(now);
                    }
                }
            }
        }
    })
}
