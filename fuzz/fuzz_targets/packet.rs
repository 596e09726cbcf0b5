//! Fuzz the receive path of a link: `frame::scan` over arbitrary bytes in datagram mode
//! (one UDP datagram, `final_chunk = true`) and in stream mode (TCP/serial chunks appended to
//! a buffer, `final_chunk = false`, consumed bytes drained, as `conn::Link::recv` does), the
//! payload decode of every frame, the typed, validated decode of `messages`, and signature
//! verification.
//!
//! Input layout: byte 0 chooses the stream chunk sizes (see `chunks`), the rest is the data.
//!
//! Invariants checked (any violation panics, which libFuzzer reports as a crash):
//! - every `scan` step that returns something advances the position by ≥ 1 and by exactly
//!   the frame's length or the skipped count; frames are the input bytes at that position;
//!   datagram mode ends only at the end of the buffer, and frames + skipped bytes account
//!   for every input byte;
//! - stream mode, whatever the chunking, finds exactly the frames datagram mode finds on the
//!   concatenation, and never keeps more than one frame's worth of bytes buffered;
//! - a frame's fields are consistent with its bytes (marker, length, signed flag, header);
//! - a decoded message re-encodes (`encode_v2`) to a frame that parses and decodes to the
//!   same message, and re-encodes to the same bytes (canonical after one round);
//! - everything `messages::decode` (and the SITL/replay decoders) accept is finite and
//!   within the documented limits, quaternions of unit norm;
//! - `Signer::verify` never panics; a frame we sign verifies once under the same key and is
//!   then rejected as a replay, and fails with any signature byte flipped; unsigned frames
//!   follow the unsigned policy.

#![no_main]

use libfuzzer_sys::fuzz_target;
use slung::link::frame::{self, RawFrame, Scanned, MAX_FRAME_LEN, STX_V1, STX_V2};
use slung::link::messages::{self, Inbound};
use slung::link::signing::{Signer, SigningConfig, SigningKey, UnsignedPolicy, VerifyError};
use slung::link::MavMessage;

const KEY: SigningKey = SigningKey([0x5a; 32]);

fn signer(unsigned: UnsignedPolicy) -> Signer {
    Signer::new(SigningConfig {
        key: KEY,
        link_id: 7,
        unsigned,
    })
}

/// Chunk lengths for stream mode, cycling through a pattern chosen by `sel`.
fn chunks(sel: u8, len: usize) -> Vec<usize> {
    let pattern: &[usize] = match sel % 6 {
        0 => &[1],
        1 => &[2, 3, 5, 7],
        2 => &[17, 1, 64],
        3 => &[280, 9],
        4 => &[4096],
        _ => &[(sel as usize) + 1],
    };
    let mut out = Vec::new();
    let mut done = 0;
    let mut i = 0;
    while done < len {
        let n = pattern[i % pattern.len()].min(len - done);
        out.push(n);
        done += n;
        i += 1;
    }
    out
}

/// Datagram mode: every frame's (offset, bytes).
fn scan_datagram(data: &[u8]) -> Vec<(usize, Vec<u8>)> {
    let mut pos = 0;
    let mut frames = Vec::new();
    let mut accounted = 0usize;
    while let Some(item) = frame::scan(data, &mut pos, true) {
        let before = accounted;
        match item {
            Scanned::Frame(f) => {
                assert!(!f.bytes.is_empty());
                assert_eq!(&data[before..before + f.bytes.len()], f.bytes);
                accounted += f.bytes.len();
                frames.push((before, f.bytes.to_vec()));
            }
            Scanned::Skipped { bytes, .. } => {
                assert!(bytes >= 1, "scan skipped 0 bytes");
                accounted += bytes;
            }
        }
        assert_eq!(
            pos, accounted,
            "scan position and reported lengths disagree"
        );
        assert!(pos <= data.len());
    }
    assert_eq!(pos, data.len(), "datagram scan stopped before the end");
    frames
}

/// Stream mode as `Link::recv` does it, then a final flush with `final_chunk = true`.
fn scan_stream(data: &[u8], sel: u8) -> Vec<(usize, Vec<u8>)> {
    let mut buf: Vec<u8> = Vec::new();
    let mut base = 0usize; // offset in `data` of buf[0]
    let mut frames = Vec::new();
    let mut fed = 0usize;
    let drain = |buf: &mut Vec<u8>, base: &mut usize, final_chunk: bool, frames: &mut Vec<_>| {
        let mut pos = 0;
        while let Some(item) = frame::scan(buf, &mut pos, final_chunk) {
            if let Scanned::Frame(f) = item {
                frames.push((*base + pos - f.bytes.len(), f.bytes.to_vec()));
            }
        }
        buf.drain(..pos);
        *base += pos;
    };
    for n in chunks(sel, data.len()) {
        buf.extend_from_slice(&data[fed..fed + n]);
        fed += n;
        drain(&mut buf, &mut base, false, &mut frames);
        assert!(
            buf.len() < MAX_FRAME_LEN,
            "stream buffer holds {} bytes after a scan",
            buf.len()
        );
        if let Some(&b) = buf.first() {
            assert!(b == STX_V1 || b == STX_V2, "stream kept a non-marker byte");
        }
    }
    drain(&mut buf, &mut base, true, &mut frames);
    assert!(buf.is_empty());
    frames
}

fn finite_within(v: f64, limit: f64) {
    assert!(
        v.is_finite() && v.abs() <= limit,
        "decoded value {v} (limit {limit})"
    );
}

fn unit_quat(q: &[f64; 4]) {
    let n = q.iter().map(|c| c * c).sum::<f64>().sqrt();
    assert!((n - 1.0).abs() < 1e-9, "decoded quaternion norm {n}");
}

fn check_inbound(inb: &Inbound) {
    use messages::{MAX_POSITION_M as P, MAX_RATE_RAD_S as W, MAX_SPEED_M_S as V};
    let pi = std::f64::consts::PI;
    match inb {
        Inbound::Heartbeat(_) | Inbound::CommandAck(_) => {}
        Inbound::Mocap(m) => {
            unit_quat(&m.q);
            m.position_ned.iter().for_each(|&v| finite_within(v, P));
        }
        Inbound::Odometry(o) => {
            unit_quat(&o.q);
            o.position.iter().for_each(|&v| finite_within(v, P));
            o.velocity
                .iter()
                .flatten()
                .for_each(|&v| finite_within(v, V));
            o.body_rates
                .iter()
                .flatten()
                .for_each(|&v| finite_within(v, W));
        }
        Inbound::Vision(v) => {
            unit_quat(&v.q);
            v.position_ned.iter().for_each(|&x| finite_within(x, P));
        }
        Inbound::LocalPosition(l) => {
            l.position_ned.iter().for_each(|&v| finite_within(v, P));
            l.velocity_ned.iter().for_each(|&v| finite_within(v, V));
        }
        Inbound::Attitude(a) => {
            unit_quat(&a.q);
            a.euler
                .iter()
                .for_each(|&v| finite_within(v, 2.0 * pi + 1e-3));
            a.body_rates.iter().for_each(|&v| finite_within(v, W));
        }
        Inbound::StatusText(c) => {
            assert!(c.bytes.len() <= 50 && !c.bytes.contains(&0));
            // The session's assembler takes any chunk; what it keeps is bounded.
            let mut w = slung::link::session::readiness::Words::default();
            if let Some(said) = w.push(c) {
                assert!(said.text.len() <= slung::link::session::readiness::MAX_TEXT);
            }
        }
        Inbound::SysStatus(_) => {}
        Inbound::Imu(i) => i
            .specific_force_frd
            .iter()
            .for_each(|&v| finite_within(v, messages::MAX_ACCEL_M_S2)),
        Inbound::GlobalPosition(g) => {
            finite_within(g.lat_deg, 90.0);
            finite_within(g.lon_deg, 180.0);
            g.velocity_ned.iter().for_each(|&v| finite_within(v, 328.0));
            // Whatever the payload says, its NED position is finite (the origin is valid).
            let o = slung::model::geo::Geodetic {
                lat_deg: 47.0,
                lon_deg: 8.5,
                alt_m: 400.0,
            };
            let p = slung::model::geo::Geodetic {
                lat_deg: g.lat_deg,
                lon_deg: g.lon_deg,
                alt_m: g.alt_m,
            };
            assert!(slung::model::geo::ned(&o, &p).iter().all(|c| c.is_finite()));
        }
        Inbound::GlobalOrigin(o) => {
            finite_within(o.lat_deg, 90.0);
            finite_within(o.lon_deg, 180.0);
            o.home_ned
                .iter()
                .flatten()
                .for_each(|&v| finite_within(v, P));
        }
        Inbound::ParamValue(p) => {
            assert!(!p.name.is_empty() && p.name.len() <= 16);
            assert!(p.name.bytes().all(|b| b.is_ascii_graphic()));
            if let Some(f) = p.as_f32() {
                assert!(f.is_finite());
            }
        }
    }
}

fn check_frame(f: &RawFrame<'_>) {
    let b = f.bytes;
    assert_eq!(frame::claimed_len(b), Some(b.len()));
    match b[0] {
        STX_V1 => {
            assert!(!f.signed);
            assert_eq!(f.payload.len(), b[1] as usize);
            assert_eq!(f.msgid, b[5] as u32);
        }
        STX_V2 => {
            assert_eq!(f.payload.len(), b[1] as usize);
            assert_eq!(f.signed, b[2] & frame::IFLAG_SIGNED != 0);
            assert_eq!(f.msgid, u32::from_le_bytes([b[7], b[8], b[9], 0]));
        }
        m => panic!("frame starts with 0x{m:02x}"),
    }
    assert!(frame::is_known_message(f.msgid));
    // Re-parsing the frame's own bytes gives the same frame.
    assert_eq!(frame::parse_frame(b).as_ref(), Ok(f));
}

/// decode → encode_v2 → parse → decode → encode_v2 gives the same bytes twice.
fn check_reencode(f: &RawFrame<'_>, msg: &MavMessage) {
    let once = frame::encode_v2(&f.header, msg);
    let g = frame::parse_frame(&once).expect("our own encoding parses");
    assert_eq!(g.bytes.len(), once.len());
    assert_eq!(g.msgid, f.msgid);
    let msg2 = g.decode().expect("our own encoding decodes");
    // Debug text compares every field, NaN included (NaN != NaN under PartialEq).
    assert_eq!(
        format!("{msg:?}"),
        format!("{msg2:?}"),
        "decode(encode(m)) != m"
    );
    let twice = frame::encode_v2(&g.header, &msg2);
    assert_eq!(
        once, twice,
        "encoding is not canonical for msgid {}",
        f.msgid
    );
}

fn check_signing(f: &RawFrame<'_>, accept_any: &mut Signer, reject_unsigned: &mut Signer) {
    // Arbitrary frames: never panic; unsigned ones follow the policy.
    let a = accept_any.verify(f);
    let r = reject_unsigned.verify(f);
    if !f.signed {
        assert_eq!(a, Ok(()));
        if f.msgid != 109 {
            assert_eq!(r, Err(VerifyError::Unsigned));
        }
    } else {
        // Both signers share key and stream state, so they judge a signed frame alike.
        // (libFuzzer's comparison tracing can feed the expected signature back, so a valid
        // signature is not assumed unreachable.)
        assert_eq!(a, r, "signers with the same key and history disagree");
    }
    // Our own signature over an unsigned MAVLink 2 frame verifies once, then is a replay.
    if f.bytes[0] == STX_V2 && !f.signed {
        let mut tx = signer(UnsignedPolicy::Reject);
        let signed = tx
            .sign(f.bytes)
            .expect("an unsigned v2 frame can be signed");
        let g = frame::parse_frame(&signed).expect("a signed frame parses");
        assert!(g.signed);
        assert_eq!(g.payload, f.payload);
        let mut rx = signer(UnsignedPolicy::Reject);
        assert_eq!(rx.verify(&g), Ok(()));
        assert_eq!(rx.verify(&g), Err(VerifyError::Replay));
        // Any single flipped signature byte breaks it (the CRC does not cover the signature).
        let mut bad = signed.clone();
        let n = bad.len();
        bad[n - 1] ^= 0x01;
        let h = frame::parse_frame(&bad).expect("CRC is unaffected by the signature");
        let mut rx2 = signer(UnsignedPolicy::Reject);
        assert_eq!(rx2.verify(&h), Err(VerifyError::BadSignature));
    }
}

fuzz_target!(|input: &[u8]| {
    let Some((&sel, data)) = input.split_first() else {
        return;
    };
    let dgram = scan_datagram(data);
    let stream = scan_stream(data, sel);
    assert_eq!(dgram, stream, "stream and datagram framing disagree");

    let mut accept_any = signer(UnsignedPolicy::Accept);
    let mut reject_unsigned = signer(UnsignedPolicy::Reject);
    for (_, bytes) in &dgram {
        let f = frame::parse_frame(bytes).expect("a scanned frame parses on its own");
        check_frame(&f);
        check_signing(&f, &mut accept_any, &mut reject_unsigned);
        let Ok(msg) = f.decode() else {
            continue;
        };
        check_reencode(&f, &msg);
        if let Ok(Some(inb)) = messages::decode(&f.header, &msg) {
            check_inbound(&inb);
        }
        match &msg {
            MavMessage::SET_ATTITUDE_TARGET(d) => {
                if let Ok(t) = messages::decode_attitude_target(&f.header, d) {
                    t.rates
                        .iter()
                        .for_each(|&v| finite_within(v, messages::MAX_RATE_RAD_S));
                    assert!((0.0..=1.0).contains(&t.thrust));
                    assert_eq!(t.type_mask, 128);
                }
            }
            MavMessage::POSITION_TARGET_LOCAL_NED(d) => {
                if let Ok(t) = messages::decode_position_target(d) {
                    t.position_ned
                        .iter()
                        .for_each(|&v| finite_within(v, messages::MAX_POSITION_M));
                    t.velocity_ned
                        .iter()
                        .for_each(|&v| finite_within(v, messages::MAX_SPEED_M_S));
                    t.acceleration_ned
                        .iter()
                        .for_each(|&v| finite_within(v, 1e4));
                    finite_within(t.yaw, 2.0 * std::f64::consts::PI + 1e-3);
                }
            }
            _ => {}
        }
    }
});
