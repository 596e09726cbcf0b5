//! Property tests (issue 8): MAVLink encode/decode and tlog write/read round trips, and that
//! no input — random payloads for every dialect message, random byte streams, damaged tlogs,
//! any f64 in a command — panics or lets a non-finite value through.

use std::sync::OnceLock;

use mavlink::{MavHeader, MavlinkVersion, Message};
use proptest::prelude::*;
use slung::link::frame::{self, encode_v2, parse_frame, Scanned};
use slung::link::messages::{self as m, CommandLimits, RateThrustCommand};
use slung::link::thrust::ThrustModel;
use slung::link::tlog::{TlogReader, TlogWriter};
use slung::link::MavMessage;

/// Every message id of the ardupilotmega dialect.
fn known_ids() -> &'static [u32] {
    static IDS: OnceLock<Vec<u32>> = OnceLock::new();
    IDS.get_or_init(|| {
        (0..=65_535u32)
            .filter(|&id| frame::is_known_message(id))
            .collect()
    })
}

fn header() -> impl Strategy<Value = MavHeader> {
    (any::<u8>(), any::<u8>(), any::<u8>()).prop_map(|(s, c, q)| MavHeader {
        system_id: s as u32,
        component_id: c,
        sequence: q,
    })
}

/// A random message of any dialect type, from random payload bytes that the crate accepts.
fn any_message() -> impl Strategy<Value = MavMessage> {
    (
        any::<prop::sample::Index>(),
        prop::collection::vec(any::<u8>(), 1..=255),
    )
        .prop_filter_map("payload must decode", |(idx, payload)| {
            let id = known_ids()[idx.index(known_ids().len())];
            MavMessage::parse(MavlinkVersion::V2, id, &payload).ok()
        })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 512, ..ProptestConfig::default() })]

    #[test]
    fn encode_decode_round_trip_for_every_message(h in header(), msg in any_message()) {
        let bytes = encode_v2(&h, &msg);
        let f = parse_frame(&bytes).expect("our own frame parses");
        prop_assert_eq!(f.header, h);
        prop_assert_eq!(f.msgid, msg.message_id());
        prop_assert_eq!(f.bytes.len(), bytes.len());
        let back = f.decode().expect("our own payload decodes");
        // Bytes, not `==`: NaN fields compare unequal but must survive bit for bit.
        prop_assert_eq!(encode_v2(&h, &back), bytes);
        // Validated decoding never panics, whatever the field values.
        let _ = m::decode(&h, &back);
    }

    #[test]
    fn random_payloads_never_panic(idx in any::<prop::sample::Index>(), payload in prop::collection::vec(any::<u8>(), 0..300)) {
        let id = known_ids()[idx.index(known_ids().len())];
        if let Ok(msg) = MavMessage::parse(MavlinkVersion::V2, id, &payload) {
            let _ = m::decode(&MavHeader::default(), &msg);
        }
    }

    #[test]
    fn scanning_random_bytes_never_panics_and_makes_progress(data in prop::collection::vec(any::<u8>(), 0..2048), fin in any::<bool>()) {
        let mut pos = 0;
        let mut steps = 0;
        while let Some(item) = frame::scan(&data, &mut pos, fin) {
            steps += 1;
            prop_assert!(pos <= data.len());
            if let Scanned::Frame(f) = item {
                if let Ok(msg) = f.decode() {
                    let _ = m::decode(&f.header, &msg);
                }
            }
        }
        prop_assert!(steps <= data.len());
        if fin {
            prop_assert_eq!(pos, data.len());
        }
    }

    #[test]
    fn frames_survive_marker_free_garbage_between_them(
        msgs in prop::collection::vec((header(), any_message()), 1..8),
        gaps in prop::collection::vec(prop::collection::vec(0u8..0xFD, 0..40), 8),
    ) {
        let mut stream = Vec::new();
        let mut want = Vec::new();
        for (i, (h, msg)) in msgs.iter().enumerate() {
            stream.extend_from_slice(&gaps[i]);
            let b = encode_v2(h, msg);
            stream.extend_from_slice(&b);
            want.push(b);
        }
        let mut pos = 0;
        let mut got = Vec::new();
        while let Some(item) = frame::scan(&stream, &mut pos, true) {
            if let Scanned::Frame(f) = item {
                got.push(f.bytes.to_vec());
            }
        }
        prop_assert_eq!(got, want);
    }

    #[test]
    fn tlog_write_read_round_trip(
        recs in prop::collection::vec((1_000_000_000_000_000u64..4_000_000_000_000_000u64, header(), any_message()), 0..40),
    ) {
        let mut w = TlogWriter::new(Vec::new());
        let mut want = Vec::new();
        for (t, h, msg) in &recs {
            let raw = encode_v2(h, msg);
            w.write(*t, &raw).unwrap();
            want.push((*t, raw));
        }
        let (got, counts) = TlogReader::from_bytes(w.into_inner().unwrap()).read_all();
        prop_assert!(counts.is_clean(), "{:?}", counts);
        let got: Vec<_> = got.into_iter().map(|r| (r.timestamp_us, r.raw)).collect();
        prop_assert_eq!(got, want);
    }

    #[test]
    fn tlog_reader_resyncs_past_garbage_between_records(
        recs in prop::collection::vec((header(), any_message()), 1..20),
        gaps in prop::collection::vec(prop::collection::vec(0u8..0xFD, 0..60), 20),
    ) {
        let t0 = 1_765_000_000_000_000u64;
        let mut file = Vec::new();
        let mut want = Vec::new();
        let mut garbage = 0u64;
        for (i, (h, msg)) in recs.iter().enumerate() {
            let raw = encode_v2(h, msg);
            file.extend_from_slice(&(t0 + i as u64).to_be_bytes());
            file.extend_from_slice(&raw);
            want.push((t0 + i as u64, raw));
            // Garbage after every record but the last.
            if i + 1 < recs.len() {
                file.extend_from_slice(&gaps[i]);
                garbage += gaps[i].len() as u64;
            }
        }
        let (got, c) = TlogReader::from_bytes(file).read_all();
        let got: Vec<_> = got.into_iter().map(|r| (r.timestamp_us, r.raw)).collect();
        prop_assert_eq!(got, want);
        prop_assert_eq!(c.garbage_bytes, garbage);
        prop_assert!(!c.truncated_tail);
    }

    #[test]
    fn tlog_reader_survives_any_bytes(data in prop::collection::vec(any::<u8>(), 0..4096)) {
        let (got, c) = TlogReader::from_bytes(data).read_all();
        prop_assert_eq!(got.len() as u64, c.records);
    }

    #[test]
    fn commands_are_finite_and_within_limits_or_refused(
        p in prop_oneof![any::<f64>(), -10.0..10.0f64],
        q in prop_oneof![any::<f64>(), -10.0..10.0f64],
        r in prop_oneof![any::<f64>(), -10.0..10.0f64],
        t in prop_oneof![any::<f64>(), -1.0..2.0f64],
    ) {
        let l = CommandLimits::default();
        match RateThrustCommand::new(p, q, r, t, &l) {
            Ok(c) => {
                prop_assert!(p.is_finite() && q.is_finite() && r.is_finite() && t.is_finite());
                let [a, b, y] = c.rates();
                prop_assert!(a.abs() <= l.max_roll_pitch_rate && b.abs() <= l.max_roll_pitch_rate);
                prop_assert!(y.abs() <= l.max_yaw_rate);
                prop_assert!((0.0..=1.0).contains(&c.thrust()));
                let MavMessage::SET_ATTITUDE_TARGET(d) = c.to_message(m::Target { system: 1, component: 1 }, 0) else {
                    unreachable!()
                };
                prop_assert_eq!(d.type_mask.bits(), 128);
                prop_assert!(d.thrust.is_finite() && d.body_roll_rate.is_finite());
            }
            Err(_) => prop_assert!(!(p.is_finite() && q.is_finite() && r.is_finite() && t.is_finite())),
        }
    }

    #[test]
    fn thrust_models_map_into_unit_interval(f in any::<f64>(), fmax in 1.0..50.0f64) {
        for model in [ThrustModel::linear(fmax), ThrustModel::quadratic(fmax), ThrustModel::polynomial(vec![0.0, 0.3 * fmax, 0.7 * fmax])] {
            model.validate("t").unwrap();
            match model.normalise(f) {
                Ok(u) => {
                    prop_assert!((0.0..=1.0).contains(&u));
                    if (0.0..=model.max_thrust_n()).contains(&f) {
                        prop_assert!((model.thrust_n(u) - f).abs() <= 1e-9 * fmax.max(f));
                    }
                }
                Err(_) => prop_assert!(!f.is_finite()),
            }
        }
    }
}
