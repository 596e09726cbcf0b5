//! Link fault injection for the SITL: a pure delay line that delays and drops packets
//! (latency, jitter, packet loss) from a seeded generator. Latency delays delivery only; the
//! samples inside keep the plant-time stamps they were made with. Time is an input [s].

use super::mocap::Prng;
use crate::validate::{self, ConfigError};
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;

/// Faults of one direction of a link.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LinkFaults {
    /// Added one-way latency [s].
    pub latency: f64,
    /// Extra latency drawn uniformly from [0, jitter] per packet [s]; order is kept.
    pub jitter: f64,
    /// Probability that a packet is dropped [-], in [0, 1).
    pub loss: f64,
    /// Seed of the loss/jitter generator [-].
    pub seed: u64,
}

impl Default for LinkFaults {
    fn default() -> Self {
        LinkFaults {
            latency: 0.0,
            jitter: 0.0,
            loss: 0.0,
            seed: 7,
        }
    }
}

impl LinkFaults {
    /// Check every field; `prefix` is the TOML section name used in messages.
    pub fn validate(&self, prefix: &str) -> Result<(), ConfigError> {
        let f = |n: &str| format!("{prefix}.{n}");
        validate::within(&f("latency"), self.latency, 0.0, 10.0)?;
        validate::within(&f("jitter"), self.jitter, 0.0, 10.0)?;
        validate::finite(&f("loss"), self.loss)?;
        if !(0.0..1.0).contains(&self.loss) {
            return Err(ConfigError::new(
                f("loss"),
                self.loss,
                "must be within [0, 1)",
            ));
        }
        Ok(())
    }
}

/// A FIFO that delivers each pushed item `latency` (+ jitter) after it was pushed, or
/// drops it with probability `loss`.
#[derive(Debug, Clone)]
pub struct DelayLine<T> {
    faults: LinkFaults,
    rng: Prng,
    queue: VecDeque<(f64, T)>,
    dropped: u64,
    passed: u64,
}

impl<T> DelayLine<T> {
    pub fn new(faults: LinkFaults) -> Self {
        DelayLine {
            rng: Prng::new(faults.seed),
            faults,
            queue: VecDeque::new(),
            dropped: 0,
            passed: 0,
        }
    }

    /// Offer `item` at time `t` [s]. Returns false when the packet was lost.
    pub fn push(&mut self, t: f64, item: T) -> bool {
        if self.faults.loss > 0.0 && self.rng.uniform() < self.faults.loss {
            self.dropped += 1;
            return false;
        }
        let jitter = if self.faults.jitter > 0.0 {
            self.rng.range(0.0, self.faults.jitter)
        } else {
            0.0
        };
        // Keep the order: never deliver before the packet ahead of it.
        let mut due = t + self.faults.latency + jitter;
        if let Some((last, _)) = self.queue.back() {
            due = due.max(*last);
        }
        self.queue.push_back((due, item));
        true
    }

    /// Take the next item due by time `t` [s].
    pub fn pop_due(&mut self, t: f64) -> Option<T> {
        if self.queue.front().is_some_and(|(due, _)| *due <= t + 1e-12) {
            self.passed += 1;
            self.queue.pop_front().map(|(_, x)| x)
        } else {
            None
        }
    }

    /// Packets dropped so far.
    pub fn dropped(&self) -> u64 {
        self.dropped
    }

    /// Packets delivered so far.
    pub fn delivered(&self) -> u64 {
        self.passed
    }

    /// Packets waiting.
    pub fn in_flight(&self) -> usize {
        self.queue.len()
    }
}
