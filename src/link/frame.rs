//! Sans-I/O MAVLink framing: find, check and classify one MAVLink 1 or 2 frame in a byte
//! buffer, and serialise outgoing MAVLink 2 frames. Owns the byte-level rules shared by the
//! UDP/TCP/serial connections (`conn`) and the tlog reader (`tlog`), so that every path
//! counts bad CRCs, unknown ids and truncation the same way and none of them can panic.
//!
//! Unlike the mavlink crate's own readers (which silently skip what they cannot use), every
//! rejected candidate here is reported with its reason, so callers can count it.

use mavlink::dialects::ardupilotmega::MavMessage;
use mavlink::{MavHeader, MavlinkVersion, Message};

/// MAVLink 1 start-of-frame marker.
pub const STX_V1: u8 = 0xFE;
/// MAVLink 2 start-of-frame marker.
pub const STX_V2: u8 = 0xFD;
/// MAVLink 2 incompatibility flag: the frame carries a 13-byte signature.
pub const IFLAG_SIGNED: u8 = 0x01;
/// Largest MAVLink 2 frame: 10-byte header, 255-byte payload, CRC, 13-byte signature.
pub const MAX_FRAME_LEN: usize = 10 + 255 + 2 + 13;
/// Length of the MAVLink 2 signature block (link id, 48-bit timestamp, 48-bit signature).
pub const SIGNATURE_LEN: usize = 13;

/// Why the bytes at the start of a buffer are not a usable frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FrameError {
    /// The first byte is not a start marker (0xFD or 0xFE).
    NoMarker,
    /// A marker is present but the buffer ends before the frame does.
    Truncated {
        /// Bytes the frame needs, as far as the header tells.
        need: usize,
        /// Bytes available.
        have: usize,
    },
    /// MAVLink 2 incompatibility flags we do not understand (anything but signing).
    BadFlags(u8),
    /// The message id is not in the ardupilotmega dialect, so its CRC cannot be checked.
    UnknownMessage {
        /// The message id from the header.
        msgid: u32,
        /// Length the frame would have, from its header.
        len: usize,
    },
    /// The checksum does not match.
    BadCrc {
        /// The message id from the header.
        msgid: u32,
    },
}

impl std::fmt::Display for FrameError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            FrameError::NoMarker => write!(f, "no MAVLink start marker"),
            FrameError::Truncated { need, have } => {
                write!(f, "truncated frame: need {need} bytes, have {have}")
            }
            FrameError::BadFlags(x) => write!(f, "unsupported incompatibility flags 0x{x:02x}"),
            FrameError::UnknownMessage { msgid, .. } => write!(f, "unknown message id {msgid}"),
            FrameError::BadCrc { msgid } => write!(f, "bad CRC on message id {msgid}"),
        }
    }
}

impl std::error::Error for FrameError {}

/// One frame whose CRC checked out, borrowed from the input buffer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RawFrame<'a> {
    /// Every byte of the frame, from the start marker to the end of the CRC or signature.
    pub bytes: &'a [u8],
    /// MAVLink 1 or 2.
    pub version: MavlinkVersion,
    /// Sender header (system id, component id, sequence).
    pub header: MavHeader,
    /// Message id.
    pub msgid: u32,
    /// Payload bytes as sent (MAVLink 2 may have truncated trailing zeros).
    pub payload: &'a [u8],
    /// True when the MAVLink 2 signed flag is set (the signature is not checked here).
    pub signed: bool,
}

impl RawFrame<'_> {
    /// Decode the payload into the dialect's message enum. Never panics; unknown enum values,
    /// oversize payloads and the like come back as the crate's `ParserError`.
    pub fn decode(&self) -> Result<MavMessage, mavlink::error::ParserError> {
        MavMessage::parse(self.version, self.msgid, self.payload)
    }
}

/// True when `msgid` is part of the ardupilotmega dialect (which includes common).
pub fn is_known_message(msgid: u32) -> bool {
    // The generated `extra_crc` returns 0 for unknown ids, and 0 is not a valid CRC_EXTRA
    // test on its own (some real messages may hash to 0), so ask for a default message.
    MavMessage::default_message_from_id(msgid).is_some()
}

/// CRC_EXTRA of a known message id.
fn extra_crc(msgid: u32) -> Option<u8> {
    if is_known_message(msgid) {
        Some(MavMessage::extra_crc(msgid))
    } else {
        None
    }
}

/// X.25 / MCRF4XX CRC-16 as MAVLink uses it.
pub fn crc16(data: &[u8], extra: u8) -> u16 {
    let mut crc: u16 = 0xFFFF;
    let mut acc = |b: u8| {
        let mut tmp = b ^ (crc as u8);
        tmp ^= tmp << 4;
        crc = (crc >> 8) ^ ((tmp as u16) << 8) ^ ((tmp as u16) << 3) ^ ((tmp as u16) >> 4);
    };
    for &b in data {
        acc(b);
    }
    acc(extra);
    crc
}

/// Length the frame at the start of `buf` claims to have, from its header only, or `None`
/// when there is no marker or not enough header to tell.
pub fn claimed_len(buf: &[u8]) -> Option<usize> {
    match *buf.first()? {
        STX_V1 => Some(6 + *buf.get(1)? as usize + 2),
        STX_V2 => {
            let len = *buf.get(1)? as usize;
            let flags = *buf.get(2)?;
            let sig = if flags & IFLAG_SIGNED != 0 {
                SIGNATURE_LEN
            } else {
                0
            };
            Some(10 + len + 2 + sig)
        }
        _ => None,
    }
}

/// Check the frame that starts at `buf[0]`. Bytes after the frame are ignored.
pub fn parse_frame(buf: &[u8]) -> Result<RawFrame<'_>, FrameError> {
    let have = buf.len();
    match buf.first() {
        Some(&STX_V1) => {
            if have < 6 {
                return Err(FrameError::Truncated { need: 8, have });
            }
            let plen = buf[1] as usize;
            let len = 6 + plen + 2;
            let msgid = buf[5] as u32;
            let Some(extra) = extra_crc(msgid) else {
                return Err(FrameError::UnknownMessage { msgid, len });
            };
            if have < len {
                return Err(FrameError::Truncated { need: len, have });
            }
            let crc = u16::from_le_bytes([buf[6 + plen], buf[7 + plen]]);
            if crc16(&buf[1..6 + plen], extra) != crc {
                return Err(FrameError::BadCrc { msgid });
            }
            Ok(RawFrame {
                bytes: &buf[..len],
                version: MavlinkVersion::V1,
                header: MavHeader {
                    sequence: buf[2],
                    system_id: buf[3] as u32,
                    component_id: buf[4],
                },
                msgid,
                payload: &buf[6..6 + plen],
                signed: false,
            })
        }
        Some(&STX_V2) => {
            if have < 10 {
                return Err(FrameError::Truncated { need: 12, have });
            }
            let plen = buf[1] as usize;
            let flags = buf[2];
            if flags & !IFLAG_SIGNED != 0 {
                // IFLAG_SYSID32 (0x02) exists in the crate but not in the MAVLink standard
                // that PX4/ArduPilot/pymavlink speak; treat it, and anything else, as garbage.
                return Err(FrameError::BadFlags(flags));
            }
            let signed = flags & IFLAG_SIGNED != 0;
            let sig = if signed { SIGNATURE_LEN } else { 0 };
            let len = 10 + plen + 2 + sig;
            let msgid = u32::from_le_bytes([buf[7], buf[8], buf[9], 0]);
            let Some(extra) = extra_crc(msgid) else {
                return Err(FrameError::UnknownMessage { msgid, len });
            };
            if have < len {
                return Err(FrameError::Truncated { need: len, have });
            }
            let crc = u16::from_le_bytes([buf[10 + plen], buf[11 + plen]]);
            if crc16(&buf[1..10 + plen], extra) != crc {
                return Err(FrameError::BadCrc { msgid });
            }
            Ok(RawFrame {
                bytes: &buf[..len],
                version: MavlinkVersion::V2,
                header: MavHeader {
                    sequence: buf[4],
                    system_id: buf[5] as u32,
                    component_id: buf[6],
                },
                msgid,
                payload: &buf[10..10 + plen],
                signed,
            })
        }
        _ => Err(FrameError::NoMarker),
    }
}

/// Serialise `msg` as an unsigned MAVLink 2 frame with `header` (system id must fit in a
/// byte; larger ids are truncated to their low byte, as the standard has no 32-bit ids).
/// The payload's trailing zero bytes are truncated, as the MAVLink 2 spec (and pymavlink)
/// do, keeping at least one byte.
pub fn encode_v2(header: &MavHeader, msg: &MavMessage) -> Vec<u8> {
    let mut out = Vec::with_capacity(MAX_FRAME_LEN);
    encode_v2_into(header, msg, &mut out);
    out
}

/// As [`encode_v2`], appending to `out`.
pub fn encode_v2_into(header: &MavHeader, msg: &MavMessage, out: &mut Vec<u8>) {
    let mut payload = [0u8; 255];
    let plen = msg.ser(MavlinkVersion::V2, &mut payload);
    let msgid = msg.message_id();
    let id = msgid.to_le_bytes();
    let start = out.len();
    out.extend_from_slice(&[
        STX_V2,
        plen as u8,
        0,
        0,
        header.sequence,
        header.system_id as u8,
        header.component_id,
        id[0],
        id[1],
        id[2],
    ]);
    out.extend_from_slice(&payload[..plen]);
    let crc = crc16(&out[start + 1..], MavMessage::extra_crc(msgid));
    out.extend_from_slice(&crc.to_le_bytes());
}

/// What a scan of a byte stream found at one position.
#[derive(Debug)]
pub enum Scanned<'a> {
    /// A valid frame.
    Frame(RawFrame<'a>),
    /// Bytes skipped because they were not a valid frame, with the reason for the first
    /// rejected candidate (`NoMarker` for plain garbage).
    Skipped {
        /// Number of bytes skipped.
        bytes: usize,
        /// Why.
        reason: FrameError,
    },
}

/// Scan `buf` from `*pos`: return the next valid frame or a run of skipped bytes, and
/// advance `*pos` past it. Returns `None` at the end of the buffer, or when the rest is the
/// beginning of a frame that may still be completed (`final_chunk == false`); with
/// `final_chunk == true` an incomplete tail is reported as `Skipped` with `Truncated`.
///
/// Resynchronisation: a rejected candidate (bad CRC, unknown id, bad flags) advances by one
/// byte, so a start marker inside garbage or inside a corrupt frame is never lost.
pub fn scan<'a>(buf: &'a [u8], pos: &mut usize, final_chunk: bool) -> Option<Scanned<'a>> {
    let rest = buf.get(*pos..)?;
    if rest.is_empty() {
        return None;
    }
    match parse_frame(rest) {
        Ok(frame) => {
            *pos += frame.bytes.len();
            Some(Scanned::Frame(frame))
        }
        Err(FrameError::Truncated { need, have }) => {
            if final_chunk {
                // Maybe a marker inside the tail starts a complete frame: skip one byte.
                *pos += 1;
                Some(Scanned::Skipped {
                    bytes: 1,
                    reason: FrameError::Truncated { need, have },
                })
            } else {
                None
            }
        }
        Err(FrameError::NoMarker) => {
            let skip = rest
                .iter()
                .position(|&b| b == STX_V1 || b == STX_V2)
                .unwrap_or(rest.len());
            *pos += skip;
            Some(Scanned::Skipped {
                bytes: skip,
                reason: FrameError::NoMarker,
            })
        }
        Err(reason) => {
            *pos += 1;
            Some(Scanned::Skipped { bytes: 1, reason })
        }
    }
}
