//! STATUSTEXT texts longer than one message: MAVLink 2's chunking by `id` and `chunk_seq`,
//! both ways ([`text_messages`] splits, [`TextAssembler`] joins). Used by fly's tlog records
//! and by the session, which reads the autopilot's words.

use super::apm;
use super::MavMessage;

/// `text` as STATUSTEXT chunks of 50 bytes (MAVLink 2 `id` and `chunk_seq`): a chunk shorter
/// than 50 bytes (an empty one after an exact multiple) ends the text; at most 255 chunks.
/// Chunks split bytes, not characters: [`TextAssembler`] joins the bytes back.
pub fn text_messages(id: u16, severity: apm::MavSeverity, text: &str) -> Vec<MavMessage> {
    let bytes = text.as_bytes();
    let mut out = Vec::new();
    let mut pos = 0;
    loop {
        let n = (bytes.len() - pos).min(50);
        let mut chunk = [0u8; 50];
        chunk[..n].copy_from_slice(&bytes[pos..pos + n]);
        out.push(MavMessage::STATUSTEXT(apm::STATUSTEXT_DATA {
            severity,
            text: mavlink::types::CharArray::new(chunk),
            id,
            chunk_seq: out.len() as u8,
        }));
        pos += n;
        if n < 50 || out.len() == 255 {
            break;
        }
    }
    out
}

/// Reassembles [`text_messages`] chunks (untrusted input: bounded, never panics).
#[derive(Debug, Default)]
pub struct TextAssembler {
    parts: std::collections::BTreeMap<u16, (u8, Vec<u8>)>,
}

impl TextAssembler {
    /// Feed one STATUSTEXT; returns (id, text) when it completes a text (id 0: a text of
    /// one chunk). Chunks must come in order; an out-of-order chunk drops that id's text.
    pub fn push(&mut self, d: &apm::STATUSTEXT_DATA) -> Option<(u16, String)> {
        let raw: &[u8; 50] = &d.text;
        let len = raw.iter().position(|b| *b == 0).unwrap_or(50);
        self.push_chunk(d.id, d.chunk_seq, &raw[..len])
    }

    /// [`Self::push`] on a chunk's fields: `chunk` is its text up to the first NUL (at most
    /// 50 bytes; a shorter one ends its text).
    pub fn push_chunk(&mut self, id: u16, chunk_seq: u8, chunk: &[u8]) -> Option<(u16, String)> {
        let chunk = &chunk[..chunk.len().min(50)];
        if id == 0 {
            return Some((0, String::from_utf8_lossy(chunk).into_owned()));
        }
        if self.parts.len() > 64 && !self.parts.contains_key(&id) {
            return None;
        }
        let entry = self.parts.entry(id).or_insert((0, Vec::new()));
        if chunk_seq != entry.0 {
            *entry = (0, Vec::new());
            if chunk_seq != 0 {
                self.parts.remove(&id);
                return None;
            }
        }
        entry.1.extend_from_slice(chunk);
        entry.0 = entry.0.wrapping_add(1);
        if chunk.len() < 50 || entry.0 == 255 {
            let (_, s) = self.parts.remove(&id).unwrap_or_default();
            return Some((id, String::from_utf8_lossy(&s).into_owned()));
        }
        None
    }
}
