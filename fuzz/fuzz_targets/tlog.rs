//! Fuzz the tolerant tlog reader (`TlogReader::from_bytes`, the in-memory constructor that
//! `TlogReader::open` uses) on arbitrary bytes.
//!
//! Invariants checked:
//! - reading terminates without a panic;
//! - the counts agree with the records returned: `records`, the per-message totals and
//!   the little-endian count; garbage never exceeds the file;
//! - records are in file order, do not overlap, lie inside the file, and each one's `raw`
//!   is the file's bytes at its offset, a frame that parses and decodes to the same message;
//! - writing the records back with `TlogWriter` gives a file that reads back clean (no
//!   garbage, CRC, unknown, parse or tail counts, no little-endian timestamps) with the same
//!   timestamps, packets and per-message counts.

#![no_main]

use libfuzzer_sys::fuzz_target;
use slung::link::frame;
use slung::link::tlog::{TlogReader, TlogWriter};

fuzz_target!(|data: &[u8]| {
    let (records, counts) = TlogReader::from_bytes(data.to_vec()).read_all();

    assert_eq!(counts.records, records.len() as u64);
    assert_eq!(counts.per_message.values().sum::<u64>(), counts.records);
    let le = records.iter().filter(|r| r.little_endian).count() as u64;
    assert_eq!(counts.little_endian, le);
    assert!(counts.implausible_timestamps + counts.little_endian <= counts.records);
    assert!(counts.garbage_bytes <= data.len() as u64);

    let mut end = 0usize;
    let mut record_bytes = 0usize;
    for r in &records {
        assert!(r.offset >= end, "records overlap or go backwards");
        let start = r.offset + 8;
        end = start + r.raw.len();
        assert!(end <= data.len(), "record runs past the end of the file");
        assert_eq!(&data[start..end], &r.raw[..]);
        record_bytes += 8 + r.raw.len();
        let f = frame::parse_frame(&r.raw).expect("a record's packet is a valid frame");
        assert_eq!(f.bytes.len(), r.raw.len());
        assert_eq!(f.header, r.header);
        let m = f.decode().expect("a record's packet decodes");
        // Debug text compares every field, NaN included (NaN != NaN under PartialEq).
        assert_eq!(format!("{m:?}"), format!("{:?}", r.msg));
        let mut ts = [0u8; 8];
        ts.copy_from_slice(&data[r.offset..start]);
        let stored = if r.little_endian {
            u64::from_le_bytes(ts)
        } else {
            u64::from_be_bytes(ts)
        };
        assert_eq!(stored, r.timestamp_us);
    }
    assert!(record_bytes as u64 + counts.garbage_bytes <= data.len() as u64);

    // Round trip through the writer.
    let mut w = TlogWriter::new(Vec::new());
    for r in &records {
        w.write(r.timestamp_us, &r.raw).expect("writing to memory");
    }
    assert_eq!(w.records(), records.len() as u64);
    let bytes = w.into_inner().expect("flushing to memory");
    let (again, c2) = TlogReader::from_bytes(bytes).read_all();
    assert_eq!(again.len(), records.len());
    for (a, b) in again.iter().zip(&records) {
        assert_eq!(a.timestamp_us, b.timestamp_us);
        assert_eq!(a.raw, b.raw);
        assert!(!a.little_endian);
    }
    assert_eq!(c2.records, counts.records);
    assert_eq!(c2.per_message, counts.per_message);
    assert_eq!(c2.implausible_timestamps, counts.implausible_timestamps);
    assert_eq!(
        (
            c2.little_endian,
            c2.bad_crc,
            c2.unknown_msg,
            c2.parse_errors
        ),
        (0, 0, 0, 0)
    );
    assert_eq!(
        (c2.garbage_bytes, c2.resyncs, c2.truncated_tail),
        (0, 0, false)
    );
});
