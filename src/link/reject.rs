//! Rate-limited reporting of rejected input (issue 8): a pure struct that watches cumulative
//! rejection counters (one per reason, e.g. "unsigned frame", "mocap from a wrong sender")
//! and says when a log line is due. The first rejection of a reason is reported at once;
//! after that at most one summary line per `period_s` per reason, carrying how many were
//! rejected since the previous line. A flood therefore costs one line per reason per period,
//! and nothing rejected goes unreported: counts that arrive inside a quiet period are
//! carried into the next line. Time is an input [s]; the task adapters (`fly`, the SITL
//! server) read the clock and do the logging.

/// One log line that is due.
#[derive(Debug, Clone, PartialEq)]
pub struct RejectLine {
    /// The reason, as given to [`RejectLog::update`].
    pub reason: &'static str,
    /// Rejections since the previous line of this reason (all of them for the first line).
    pub new: u64,
    /// Rejections of this reason so far.
    pub total: u64,
    /// True for the first line of this reason.
    pub first: bool,
    /// Time covered by `new`: since the previous line [s] (0 for the first line).
    pub window_s: f64,
}

impl std::fmt::Display for RejectLine {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        if self.first {
            write!(f, "rejected {}: {}", self.new, self.reason)
        } else {
            write!(
                f,
                "rejected {} more in {:.1} s: {} ({} in total)",
                self.new, self.window_s, self.reason, self.total
            )
        }
    }
}

#[derive(Debug, Clone)]
struct Entry {
    reason: &'static str,
    /// Total covered by lines so far.
    logged: u64,
    /// When the previous line was due [s].
    last_line: Option<f64>,
}

/// Rate limiter of rejection log lines. See the module doc.
#[derive(Debug, Clone)]
pub struct RejectLog {
    period_s: f64,
    entries: Vec<Entry>,
}

/// The default quiet period between two summary lines of one reason [s].
pub const DEFAULT_PERIOD_S: f64 = 5.0;

impl Default for RejectLog {
    fn default() -> Self {
        Self::new(DEFAULT_PERIOD_S)
    }
}

impl RejectLog {
    /// A limiter allowing one summary line per `period_s` [s] per reason (non-finite or
    /// negative periods are taken as 0: every increase is reported).
    pub fn new(period_s: f64) -> Self {
        RejectLog {
            period_s: if period_s.is_finite() {
                period_s.max(0.0)
            } else {
                0.0
            },
            entries: Vec::new(),
        }
    }

    /// The cumulative count of `reason` is `total` at time `t` [s]: returns the line to log,
    /// if one is due. Call it as often as convenient (e.g. every I/O tick); a count that
    /// does not grow never produces a line. A count that goes down (a reset) restarts the
    /// reason.
    pub fn update(&mut self, reason: &'static str, total: u64, t: f64) -> Option<RejectLine> {
        let i = match self.entries.iter().position(|e| e.reason == reason) {
            Some(i) => i,
            None => {
                self.entries.push(Entry {
                    reason,
                    logged: 0,
                    last_line: None,
                });
                self.entries.len() - 1
            }
        };
        let period = self.period_s;
        let e = &mut self.entries[i];
        if total < e.logged {
            e.logged = 0;
            e.last_line = None;
        }
        if total == e.logged {
            return None;
        }
        let (first, window_s) = match e.last_line {
            None => (true, 0.0),
            Some(last) if t - last >= period => (false, t - last),
            Some(_) => return None,
        };
        let line = RejectLine {
            reason,
            new: total - e.logged,
            total,
            first,
            window_s,
        };
        e.logged = total;
        e.last_line = Some(t);
        Some(line)
    }

    /// Rejections counted but not yet carried by a line, per reason (e.g. for the last
    /// line at the end of a run).
    pub fn pending(&self, reason: &'static str, total: u64) -> u64 {
        self.entries
            .iter()
            .find(|e| e.reason == reason)
            .map_or(total, |e| total.saturating_sub(e.logged))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn first_rejection_is_reported_at_once_then_one_summary_per_period() {
        let mut log = RejectLog::new(5.0);
        assert_eq!(log.update("unsigned", 0, 0.0), None, "nothing rejected");
        let l = log
            .update("unsigned", 1, 0.5)
            .expect("the first one at once");
        assert!(l.first);
        assert_eq!((l.new, l.total), (1, 1));
        assert_eq!(l.to_string(), "rejected 1: unsigned");
        // A flood inside the period: silent.
        for k in 2..=1000 {
            assert_eq!(log.update("unsigned", k, 0.5 + k as f64 * 0.004), None);
        }
        assert_eq!(log.pending("unsigned", 1000), 999);
        // 5 s after the first line: one summary with everything since.
        let l = log.update("unsigned", 1000, 5.5).expect("the summary");
        assert!(!l.first);
        assert_eq!((l.new, l.total), (999, 1000));
        assert!((l.window_s - 5.0).abs() < 1e-12);
        assert_eq!(
            l.to_string(),
            "rejected 999 more in 5.0 s: unsigned (1000 in total)"
        );
        assert_eq!(log.pending("unsigned", 1000), 0);
        // Nothing new: no line, however long we wait.
        assert_eq!(log.update("unsigned", 1000, 60.0), None);
        // New after a long quiet spell: reported at once (the period has passed).
        let l = log.update("unsigned", 1001, 61.0).unwrap();
        assert_eq!((l.new, l.first), (1, false));
        // …and the next one waits for the period again.
        assert_eq!(log.update("unsigned", 1002, 62.0), None);
        assert_eq!(log.update("unsigned", 1002, 65.9), None);
        assert_eq!(log.update("unsigned", 1002, 66.0).unwrap().new, 1);
    }

    #[test]
    fn reasons_are_limited_independently() {
        let mut log = RejectLog::new(5.0);
        assert!(log.update("a", 3, 0.0).unwrap().first);
        assert!(log.update("b", 1, 0.1).unwrap().first, "b is not held by a");
        assert_eq!(log.update("a", 4, 1.0), None);
        assert_eq!(log.update("b", 2, 1.0), None);
        assert_eq!(log.update("a", 4, 5.0).unwrap().new, 1);
        assert_eq!(log.update("b", 2, 5.0), None, "b's period started at 0.1 s");
        assert_eq!(log.update("b", 2, 5.1).unwrap().new, 1);
    }

    #[test]
    fn a_counter_reset_restarts_the_reason() {
        let mut log = RejectLog::new(5.0);
        log.update("x", 10, 0.0).unwrap();
        let l = log
            .update("x", 2, 1.0)
            .expect("reset: reported as a first line");
        assert!(l.first);
        assert_eq!((l.new, l.total), (2, 2));
    }

    #[test]
    fn a_zero_or_bad_period_reports_every_increase() {
        for p in [0.0, -1.0, f64::NAN] {
            let mut log = RejectLog::new(p);
            assert!(log.update("x", 1, 0.0).is_some());
            assert_eq!(log.update("x", 3, 0.0).unwrap().new, 2);
        }
    }
}
