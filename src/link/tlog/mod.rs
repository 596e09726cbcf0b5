//! `.tlog` telemetry logs: a writer, and a tolerant reader. Owns the file format: each record
//! is an 8-byte big-endian microsecond Unix timestamp followed by one raw MAVLink 1 or 2
//! packet, as MAVProxy, QGroundControl, pymavlink and MAVExplorer use it.
//!
//! The reader survives what real files contain, and counts it in [`TlogCounts`]:
//! - a truncated last packet (`truncated_tail`);
//! - garbage between packets: it resynchronises on the next position where a start byte
//!   (0xFD / 0xFE) 8 bytes on begins a frame whose CRC checks (`garbage_bytes`, `resyncs`);
//! - little-endian timestamps, detected per record by plausibility (`little_endian`);
//! - CRC failures, counted and skipped (`bad_crc`);
//! - message ids outside the dialect: skipped by their header's length when the next record
//!   lines up (`unknown_msg`);
//! - frames whose CRC is right but whose payload does not decode (`parse_errors`);
//! - MAVProxy's link number in the two low timestamp bits ([`TlogRecord::mavproxy_link`]).
//!
//! It never panics on any input (property-tested), and reads a whole file into memory
//! (tlogs are megabytes, not gigabytes).
//!
//! [`stamps`] screens the records' timestamps (a damaged stamp is left out, counted by
//! reason) for every reader of a flight: `slung replay` and `slung identify`.

use std::collections::BTreeMap;
use std::io::{self, Write};
use std::path::Path;

use mavlink::dialects::ardupilotmega::MavMessage;
use mavlink::{MavHeader, MavlinkVersion, Message};

use super::frame::{self, FrameError, STX_V1, STX_V2};

pub mod stamps;

/// Timestamps (µs since the Unix epoch) outside [2001-09-09, 2100-01-01) are implausible.
const PLAUSIBLE_US: std::ops::Range<u64> = 1_000_000_000_000_000..4_102_444_800_000_000;

/// The current Unix time in µs, for the recorder task (pure code takes time as input).
pub fn unix_time_us_now() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_micros() as u64)
        .unwrap_or(0)
}

/// Writes tlog records through a buffer. Call [`TlogWriter::flush`] (or drop) to push them
/// to the file.
pub struct TlogWriter<W: Write> {
    out: io::BufWriter<W>,
    records: u64,
}

impl TlogWriter<std::fs::File> {
    /// Create (truncate) a tlog file.
    pub fn create(path: &Path) -> io::Result<Self> {
        Ok(Self::new(std::fs::File::create(path)?))
    }
}

impl<W: Write> TlogWriter<W> {
    /// Wrap any writer.
    pub fn new(w: W) -> Self {
        TlogWriter {
            out: io::BufWriter::new(w),
            records: 0,
        }
    }

    /// Append one record: `timestamp_us` (µs since the Unix epoch, big-endian) then `packet`
    /// (one complete raw MAVLink frame, as sent or received).
    pub fn write(&mut self, timestamp_us: u64, packet: &[u8]) -> io::Result<()> {
        self.out.write_all(&timestamp_us.to_be_bytes())?;
        self.out.write_all(packet)?;
        self.records += 1;
        Ok(())
    }

    /// Records written so far.
    pub fn records(&self) -> u64 {
        self.records
    }

    /// Flush buffered records to the underlying writer.
    pub fn flush(&mut self) -> io::Result<()> {
        self.out.flush()
    }

    /// Flush and return the underlying writer.
    pub fn into_inner(self) -> io::Result<W> {
        self.out.into_inner().map_err(|e| e.into_error())
    }
}

/// One record read from a tlog.
#[derive(Debug, Clone)]
pub struct TlogRecord {
    /// Timestamp, µs since the Unix epoch, as stored (byte order corrected).
    pub timestamp_us: u64,
    /// True when this record's timestamp was stored little-endian.
    pub little_endian: bool,
    /// Sender header.
    pub header: MavHeader,
    /// MAVLink version of the packet.
    pub version: MavlinkVersion,
    /// Decoded message.
    pub msg: MavMessage,
    /// The raw packet.
    pub raw: Vec<u8>,
    /// Byte offset of the record in the file.
    pub offset: usize,
}

impl TlogRecord {
    /// MAVProxy's link number (the two low bits of the timestamp). Meaningful only for
    /// files written by MAVProxy; elsewhere it is timestamp noise.
    pub fn mavproxy_link(&self) -> u8 {
        (self.timestamp_us & 3) as u8
    }
}

/// What a read found, reported at the end.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct TlogCounts {
    /// Records read and decoded.
    pub records: u64,
    /// Records per message name (e.g. `"HEARTBEAT"`).
    pub per_message: BTreeMap<String, u64>,
    /// Records whose timestamp was little-endian.
    pub little_endian: u64,
    /// Records with a valid frame but an implausible timestamp in both byte orders.
    pub implausible_timestamps: u64,
    /// Frame candidates with a bad CRC.
    pub bad_crc: u64,
    /// Records with a message id outside the dialect, skipped.
    pub unknown_msg: u64,
    /// Frames with a valid CRC whose payload did not decode.
    pub parse_errors: u64,
    /// Bytes skipped while resynchronising.
    pub garbage_bytes: u64,
    /// Times the reader had to resynchronise.
    pub resyncs: u64,
    /// True when the file ended inside a record.
    pub truncated_tail: bool,
}

impl TlogCounts {
    /// True when nothing at all was wrong with the file.
    pub fn is_clean(&self) -> bool {
        self.little_endian == 0
            && self.implausible_timestamps == 0
            && self.bad_crc == 0
            && self.unknown_msg == 0
            && self.parse_errors == 0
            && self.garbage_bytes == 0
            && !self.truncated_tail
    }
}

/// A tolerant tlog reader over an in-memory file; iterate it for records, then read
/// [`TlogReader::counts`].
pub struct TlogReader {
    data: Vec<u8>,
    pos: usize,
    counts: TlogCounts,
}

/// Outcome of trying one record at a position.
enum Try {
    /// A decodable record of this many bytes (timestamp included).
    Record(Box<TlogRecord>, usize),
    /// A valid frame that does not decode; skip this many bytes.
    Undecodable(usize),
    /// An unknown message id whose length lines up with what follows; skip this many bytes.
    Unknown(usize),
    /// Nothing valid here.
    No(Option<FrameError>),
    /// The file ends inside what may be a record.
    Tail,
}

impl TlogReader {
    /// Read a whole file.
    pub fn open(path: &Path) -> io::Result<Self> {
        Ok(Self::from_bytes(std::fs::read(path)?))
    }

    /// Read from bytes.
    pub fn from_bytes(data: Vec<u8>) -> Self {
        TlogReader {
            data,
            pos: 0,
            counts: TlogCounts::default(),
        }
    }

    /// Counts so far (final once the iterator returned `None`).
    pub fn counts(&self) -> &TlogCounts {
        &self.counts
    }

    /// Read everything: all records and the final counts.
    pub fn read_all(mut self) -> (Vec<TlogRecord>, TlogCounts) {
        let records: Vec<_> = self.by_ref().collect();
        (records, self.counts)
    }

    fn timestamp(&self, at: usize) -> (u64, bool, bool) {
        let mut b = [0u8; 8];
        b.copy_from_slice(&self.data[at..at + 8]);
        let be = u64::from_be_bytes(b);
        let le = u64::from_le_bytes(b);
        if PLAUSIBLE_US.contains(&be) {
            (be, false, true)
        } else if PLAUSIBLE_US.contains(&le) {
            (le, true, true)
        } else {
            (be, false, false)
        }
    }

    /// Does a record plausibly start at `at` (or is it the end of the file)? Loose: a start
    /// marker 8 bytes on. Strict: a frame there whose CRC checks.
    fn lines_up(&self, at: usize, strict: bool) -> bool {
        if at == self.data.len() {
            return true;
        }
        match self.data.get(at + 8..) {
            Some(rest) if strict => frame::parse_frame(rest).is_ok(),
            Some(rest) => matches!(rest.first(), Some(&STX_V1) | Some(&STX_V2)),
            None => false,
        }
    }

    /// Try a record at `at`. `strict` while resynchronising: an unknown message id (whose
    /// CRC cannot be checked) is only believed when a valid frame follows it.
    fn try_at(&self, at: usize, strict: bool) -> Try {
        let rest = self.data.len() - at;
        if rest < 8 + 1 {
            return Try::Tail;
        }
        let fbuf = &self.data[at + 8..];
        match frame::parse_frame(fbuf) {
            Ok(f) => {
                let len = 8 + f.bytes.len();
                match f.decode() {
                    Ok(msg) => {
                        let (ts, le, _plausible) = self.timestamp(at);
                        Try::Record(
                            Box::new(TlogRecord {
                                timestamp_us: ts,
                                little_endian: le,
                                header: f.header,
                                version: f.version,
                                msg,
                                raw: f.bytes.to_vec(),
                                offset: at,
                            }),
                            len,
                        )
                    }
                    Err(_) => Try::Undecodable(len),
                }
            }
            Err(FrameError::Truncated { .. }) => {
                // Only a tail if no later record could start within it.
                Try::Tail
            }
            Err(FrameError::UnknownMessage { len, .. }) => {
                let end = at + 8 + len;
                if end <= self.data.len() && self.lines_up(end, strict) {
                    Try::Unknown(8 + len)
                } else {
                    Try::No(Some(FrameError::UnknownMessage { msgid: 0, len }))
                }
            }
            Err(e) => Try::No(Some(e)),
        }
    }
}

impl Iterator for TlogReader {
    type Item = TlogRecord;

    fn next(&mut self) -> Option<TlogRecord> {
        loop {
            if self.pos >= self.data.len() {
                return None;
            }
            match self.try_at(self.pos, false) {
                Try::Record(rec, len) => {
                    self.pos += len;
                    let c = &mut self.counts;
                    c.records += 1;
                    if rec.little_endian {
                        c.little_endian += 1;
                    } else if !PLAUSIBLE_US.contains(&rec.timestamp_us) {
                        c.implausible_timestamps += 1;
                    }
                    *c.per_message
                        .entry(rec.msg.message_name().to_string())
                        .or_insert(0) += 1;
                    return Some(*rec);
                }
                Try::Undecodable(len) => {
                    self.counts.parse_errors += 1;
                    self.pos += len;
                }
                Try::Unknown(len) => {
                    self.counts.unknown_msg += 1;
                    self.pos += len;
                }
                Try::Tail => {
                    // Is there a valid record later on (the "tail" was really garbage that
                    // claimed a long length)? Resync; otherwise the file ends here.
                    if self.resync_from(self.pos + 1) {
                        continue;
                    }
                    self.counts.truncated_tail = true;
                    self.pos = self.data.len();
                    return None;
                }
                Try::No(reason) => {
                    if let Some(FrameError::BadCrc { .. }) = reason {
                        self.counts.bad_crc += 1;
                    }
                    if !self.resync_from(self.pos + 1) {
                        // Nothing valid in the rest: it is all garbage (or a truncated tail).
                        let left = self.data.len() - self.pos;
                        self.counts.garbage_bytes += left as u64;
                        self.pos = self.data.len();
                        return None;
                    }
                }
            }
        }
    }
}

impl TlogReader {
    /// Find the next position ≥ `from` where a full valid record (or a decodable-length
    /// unknown/undecodable one) starts; skip to it, counting the bytes. Returns false when
    /// there is none.
    fn resync_from(&mut self, from: usize) -> bool {
        let mut p = from;
        while p + 9 <= self.data.len() {
            // Next marker at or after p + 8.
            let Some(off) = self.data[p + 8..]
                .iter()
                .position(|&b| b == STX_V1 || b == STX_V2)
            else {
                return false;
            };
            let cand = p + off;
            match self.try_at(cand, true) {
                Try::Record(..) | Try::Undecodable(_) | Try::Unknown(_) => {
                    let skipped = cand - self.pos;
                    self.counts.garbage_bytes += skipped as u64;
                    self.counts.resyncs += 1;
                    self.pos = cand;
                    return true;
                }
                _ => p = cand + 1,
            }
        }
        false
    }
}

/// One queued record.
struct Queued {
    timestamp_us: u64,
    raw: Vec<u8>,
}

/// A cheap, clonable handle that queues records for a [`TlogRecorder`]'s writer thread.
/// By default `record` never blocks: when the queue is full the record is dropped and
/// counted, so a slow disk can never delay the I/O tasks that call it. A
/// [`TlogSink::lossless`] sink waits for room instead.
#[derive(Clone)]
pub struct TlogSink {
    tx: std::sync::mpsc::SyncSender<Queued>,
    dropped: std::sync::Arc<std::sync::atomic::AtomicU64>,
    lossless: bool,
}

impl TlogSink {
    /// Queue one packet stamped `timestamp_us` (µs since the Unix epoch).
    pub fn record(&self, timestamp_us: u64, raw: &[u8]) {
        let q = Queued {
            timestamp_us,
            raw: raw.to_vec(),
        };
        let sent = if self.lossless {
            self.tx.send(q).is_ok()
        } else {
            self.tx.try_send(q).is_ok()
        };
        if !sent {
            self.dropped
                .fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        }
    }

    /// This sink, waiting for room in a full queue instead of dropping the record (it drops
    /// one only when the writer has stopped). For a flight on a simulated clock (lockstep),
    /// whose plant waits for the controller anyway: there a burst of records can outrun the
    /// writer thread on a busy machine, and a gap in the file would break replay and the
    /// byte-identical tlogs of two runs. The writer thread drains the queue by itself, so
    /// the wait is bounded by the disk, never by the link.
    pub fn lossless(mut self) -> Self {
        self.lossless = true;
        self
    }

    /// Records dropped because the queue was full (or the writer had stopped).
    pub fn dropped(&self) -> u64 {
        self.dropped.load(std::sync::atomic::Ordering::Relaxed)
    }
}

/// Records packets to a tlog file from a dedicated writer thread (thin adapter around
/// [`TlogWriter`]). It flushes at least every 200 ms, so a crash loses little.
pub struct TlogRecorder {
    sink: TlogSink,
    thread: Option<std::thread::JoinHandle<io::Result<u64>>>,
}

/// Queue capacity of a recorder, records (≈ 10 s of a busy 1 kHz link).
pub const RECORDER_QUEUE: usize = 10_000;

impl TlogRecorder {
    /// Create the file and start the writer thread.
    pub fn create(path: &Path) -> io::Result<Self> {
        let mut w = TlogWriter::create(path)?;
        let (tx, rx) = std::sync::mpsc::sync_channel::<Queued>(RECORDER_QUEUE);
        let thread = std::thread::Builder::new()
            .name("tlog-recorder".into())
            .spawn(move || -> io::Result<u64> {
                use std::sync::mpsc::RecvTimeoutError;
                loop {
                    match rx.recv_timeout(std::time::Duration::from_millis(200)) {
                        Ok(q) => w.write(q.timestamp_us, &q.raw)?,
                        Err(RecvTimeoutError::Timeout) => w.flush()?,
                        Err(RecvTimeoutError::Disconnected) => break,
                    }
                }
                w.flush()?;
                Ok(w.records())
            })?;
        Ok(TlogRecorder {
            sink: TlogSink {
                tx,
                dropped: Default::default(),
                lossless: false,
            },
            thread: Some(thread),
        })
    }

    /// A handle for the tasks that record.
    pub fn sink(&self) -> TlogSink {
        self.sink.clone()
    }

    /// Stop once every sink is dropped and the queue is drained; returns records written.
    /// Drop all sinks obtained from [`TlogRecorder::sink`] first, or this waits for them.
    pub fn finish(mut self) -> io::Result<u64> {
        let thread = self.thread.take();
        drop(self);
        match thread {
            Some(t) => t
                .join()
                .unwrap_or_else(|_| Err(io::Error::other("tlog writer thread panicked"))),
            None => Ok(0),
        }
    }
}
