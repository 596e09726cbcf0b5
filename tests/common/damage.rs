//! Seeded damage to a tlog, as a flaky SD card or a cut radio log does it: stamps hit
//! (zero, 2⁶³ − 1, far future, far past, a record duplicated far backwards), bytes
//! flipped, runs of garbage inserted, the tail cut. Shared by tests/suite/replay_damaged.rs and
//! examples/damaged_tlogs.rs (which writes the copies for timing the CLI on them).
#![allow(dead_code)]

use slung::link::tlog::TlogReader;

/// A small deterministic generator (xorshift64*), so that every run damages the same bytes.
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Self {
        Rng(seed.max(1))
    }
    pub fn next(&mut self) -> u64 {
        let mut x = self.0;
        x ^= x >> 12;
        x ^= x << 25;
        x ^= x >> 27;
        self.0 = x;
        x.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }
    /// Uniform in [0, n).
    pub fn below(&mut self, n: usize) -> usize {
        (self.next() % n.max(1) as u64) as usize
    }
}

/// What was done to a copy, to check the report's counts against.
#[derive(Debug, Default, Clone)]
pub struct Damage {
    /// Stamps set to 0.
    pub zero: u64,
    /// Stamps set outside [2001, 2100): 2⁶³ − 1, and far into the past.
    pub out_of_range: u64,
    /// Stamps moved far off the trend while still in range (years ahead or back, and one
    /// record duplicated hours backwards).
    pub off_trend: u64,
    /// Bytes flipped, garbage bytes inserted, bytes cut off the tail.
    pub flipped: usize,
    pub garbage: usize,
    pub cut: usize,
}

/// The byte ranges (offset, length incl. the 8-byte stamp) of the records of a clean file.
pub fn record_spans(bytes: &[u8]) -> Vec<(usize, usize)> {
    let (records, counts) = TlogReader::from_bytes(bytes.to_vec()).read_all();
    assert!(
        counts.is_clean(),
        "the source file must be clean: {counts:?}"
    );
    records
        .iter()
        .map(|r| (r.offset, 8 + r.raw.len()))
        .collect()
}

/// `n` distinct record indices at least 20 apart, away from the ends.
fn spread(rng: &mut Rng, records: usize, n: usize, taken: &mut Vec<usize>) -> Vec<usize> {
    let mut out = Vec::new();
    while out.len() < n {
        let i = 30 + rng.below(records - 60);
        if taken.iter().all(|&t| t.abs_diff(i) >= 20) {
            taken.push(i);
            out.push(i);
        }
    }
    out
}

fn set_stamp(bytes: &mut [u8], at: usize, us: u64) {
    bytes[at..at + 8].copy_from_slice(&us.to_be_bytes());
}

fn stamp(bytes: &[u8], at: usize) -> u64 {
    u64::from_be_bytes(bytes[at..at + 8].try_into().unwrap())
}

/// Stamps only: `per_kind` records each set to 0, to 2⁶³ − 1, 30 years ahead, to 1995 (out
/// of range), 15 years back (in range), and one record duplicated 3 hours backwards.
pub fn stamps(bytes: &[u8], seed: u64, per_kind: usize) -> (Vec<u8>, Damage) {
    let spans = record_spans(bytes);
    let mut rng = Rng::new(seed);
    let mut out = bytes.to_vec();
    let mut d = Damage::default();
    let mut taken = Vec::new();
    const YEAR_US: u64 = 365 * 86_400 * 1_000_000;
    for i in spread(&mut rng, spans.len(), per_kind, &mut taken) {
        set_stamp(&mut out, spans[i].0, 0);
        d.zero += 1;
    }
    for i in spread(&mut rng, spans.len(), per_kind, &mut taken) {
        set_stamp(&mut out, spans[i].0, i64::MAX as u64);
        d.out_of_range += 1;
    }
    for i in spread(&mut rng, spans.len(), per_kind, &mut taken) {
        let s = stamp(&out, spans[i].0);
        set_stamp(&mut out, spans[i].0, s + 30 * YEAR_US);
        d.off_trend += 1;
    }
    for i in spread(&mut rng, spans.len(), per_kind, &mut taken) {
        set_stamp(&mut out, spans[i].0, 788_918_400_000_000); // 1995-01-01
        d.out_of_range += 1;
    }
    for i in spread(&mut rng, spans.len(), per_kind, &mut taken) {
        let s = stamp(&out, spans[i].0);
        set_stamp(&mut out, spans[i].0, s - 15 * YEAR_US);
        d.off_trend += 1;
    }
    // One record duplicated far backwards: a copy stamped 3 hours earlier, inserted after
    // the original.
    let i = spread(&mut rng, spans.len(), 1, &mut taken)[0];
    let (at, len) = spans[i];
    let mut dup = out[at..at + len].to_vec();
    let s = stamp(&dup, 0);
    set_stamp(&mut dup, 0, s - 3 * 3_600_000_000);
    out.splice(at + len..at + len, dup);
    d.off_trend += 1;
    (out, d)
}

/// Bytes: `flips` bytes flipped, `runs` runs of 20–200 garbage bytes inserted, the tail
/// cut by 1–64 bytes.
pub fn bytes(bytes: &[u8], seed: u64, flips: usize, runs: usize) -> (Vec<u8>, Damage) {
    let mut rng = Rng::new(seed);
    let mut out = bytes.to_vec();
    let mut d = Damage::default();
    for _ in 0..flips {
        let at = rng.below(out.len());
        out[at] ^= 1 << rng.below(8);
        d.flipped += 1;
    }
    for _ in 0..runs {
        let at = rng.below(out.len());
        let n = 20 + rng.below(181);
        let junk: Vec<u8> = (0..n).map(|_| rng.next() as u8).collect();
        out.splice(at..at, junk);
        d.garbage += n;
    }
    let cut = 1 + rng.below(64);
    out.truncate(out.len() - cut);
    d.cut = cut;
    (out, d)
}

/// Both: the stamps hit first, then bytes flipped, garbage inserted and the tail cut.
pub fn everything(bytes_in: &[u8], seed: u64) -> (Vec<u8>, Damage) {
    let (s, ds) = stamps(bytes_in, seed, 3);
    let (b, db) = bytes(&s, seed ^ 0x9E37_79B9_7F4A_7C15, 300, 12);
    (
        b,
        Damage {
            flipped: db.flipped,
            garbage: db.garbage,
            cut: db.cut,
            ..ds
        },
    )
}

/// The same flight as another ground station would have logged it: without the records
/// that only `slung fly` writes (its tick records, DEBUG_FLOAT_ARRAY, and its STATUSTEXT
/// texts), so replay must align the trajectory by best fit.
pub fn as_other_gcs(bytes: &[u8]) -> Vec<u8> {
    let (records, _) = TlogReader::from_bytes(bytes.to_vec()).read_all();
    let mut out = Vec::with_capacity(bytes.len());
    for r in &records {
        let fly_only = r.header.system_id == 255
            && matches!(
                r.msg,
                slung::link::MavMessage::DEBUG_FLOAT_ARRAY(_)
                    | slung::link::MavMessage::STATUSTEXT(_)
            );
        if !fly_only {
            out.extend_from_slice(&bytes[r.offset..r.offset + 8 + r.raw.len()]);
        }
    }
    out
}
