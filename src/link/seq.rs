//! Packet loss from MAVLink sequence numbers: one pure tracker per link, keyed by sender
//! (system id, component id), for the status line's link health and for replay's link
//! statistics. Each sender numbers its frames 0..=255, wrapping; a forward jump of d means
//! d − 1 frames were lost; a jump back by more than half the range is taken as a reordering
//! or a sender restart, not as 200-odd losses.

use std::collections::BTreeMap;

use mavlink::MavHeader;

/// Per-sender counts.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SeqCounts {
    /// Frames seen.
    pub received: u64,
    /// Frames missing from the sequence.
    pub lost: u64,
    /// Frames repeating the previous sequence number.
    pub duplicates: u64,
    /// Backward jumps (reordering or a restarted sender).
    pub resets: u64,
}

impl SeqCounts {
    /// lost / (received + lost), 0 when nothing was seen.
    pub fn loss_ratio(&self) -> f64 {
        let total = self.received + self.lost;
        if total == 0 {
            0.0
        } else {
            self.lost as f64 / total as f64
        }
    }
}

/// Sequence tracker over all senders of a link.
#[derive(Debug, Clone, Default)]
pub struct SeqTracker {
    last: BTreeMap<(u8, u8), u8>,
    counts: BTreeMap<(u8, u8), SeqCounts>,
}

impl SeqTracker {
    /// New, empty.
    pub fn new() -> Self {
        Self::default()
    }

    /// Account for one received frame.
    pub fn observe(&mut self, h: &MavHeader) {
        let key = (h.system_id as u8, h.component_id);
        let c = self.counts.entry(key).or_default();
        c.received += 1;
        if let Some(prev) = self.last.insert(key, h.sequence) {
            let d = h.sequence.wrapping_sub(prev);
            match d {
                0 => c.duplicates += 1,
                1..=127 => c.lost += (d - 1) as u64,
                _ => c.resets += 1,
            }
        }
    }

    /// Counts of one sender.
    pub fn sender(&self, sysid: u8, compid: u8) -> SeqCounts {
        self.counts
            .get(&(sysid, compid))
            .copied()
            .unwrap_or_default()
    }

    /// Counts per sender, ordered by (sysid, compid).
    pub fn senders(&self) -> impl Iterator<Item = ((u8, u8), SeqCounts)> + '_ {
        self.counts.iter().map(|(k, v)| (*k, *v))
    }

    /// Sum over senders.
    pub fn total(&self) -> SeqCounts {
        self.counts
            .values()
            .fold(SeqCounts::default(), |a, c| SeqCounts {
                received: a.received + c.received,
                lost: a.lost + c.lost,
                duplicates: a.duplicates + c.duplicates,
                resets: a.resets + c.resets,
            })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn h(s: u8, c: u8, q: u8) -> MavHeader {
        MavHeader {
            system_id: s as u32,
            component_id: c,
            sequence: q,
        }
    }

    #[test]
    fn counts_losses_across_wrap_per_sender() {
        let mut t = SeqTracker::new();
        // Sender (1,1): 250..=255, 0..=9 with 3 and 4 missing -> 2 lost over the wrap.
        for q in (250u16..266)
            .map(|q| (q % 256) as u8)
            .filter(|q| *q != 3 && *q != 4)
        {
            t.observe(&h(1, 1, q));
        }
        // Sender (200,1) interleaved: perfect.
        for q in 0..10 {
            t.observe(&h(200, 1, q));
        }
        let a = t.sender(1, 1);
        assert_eq!((a.received, a.lost, a.duplicates, a.resets), (14, 2, 0, 0));
        assert!((a.loss_ratio() - 2.0 / 16.0).abs() < 1e-12);
        assert_eq!(t.sender(200, 1).lost, 0);
        assert_eq!(t.total().received, 24);
    }

    #[test]
    fn duplicates_and_restarts_are_not_losses() {
        let mut t = SeqTracker::new();
        for q in [10, 11, 11, 12, 3, 4] {
            t.observe(&h(1, 1, q));
        }
        let c = t.sender(1, 1);
        assert_eq!((c.lost, c.duplicates, c.resets), (0, 1, 1));
    }
}
