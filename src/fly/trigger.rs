//! When a control tick runs with `[fly] tick_on = "sample"`: on the arrival of a vehicle
//! sample near its nominal time, so that the command answers the newest measurement at
//! once instead of waiting for a fixed 80 Hz grid (up to one mocap period). It owns the
//! window rule ([`SampleTrigger`], pure) and the bell the I/O loop rings on each vehicle
//! sample ([`SampleBell`]); the control thread ([`super::control`]) waits on both. Times
//! are seconds of fly's clock.
//!
//! The rule, for the tick whose nominal time is `t_k` (the 80 Hz grid, period `p`): it runs
//! at the first vehicle sample that arrives once its window has opened, at
//! max(`t_k` − p/2, last tick + p/2), and is newer than the sample the last tick used; if
//! none has come by `t_k` + p/2 (a lost sample, no stream yet), it runs then on the
//! estimator's prediction. So every tick has a fresh sample whenever the vehicle's stream
//! runs at 80 Hz or faster, two ticks are never closer than p/2, and the ticks keep 80 Hz
//! on average (the grid advances by `p` whatever the tick's actual time). The price is
//! jitter: against a 200 Hz stream the intervals are 10 and 15 ms instead of 12.5.

use std::sync::{Condvar, Mutex};
use std::time::Duration;

/// The window rule of `tick_on = "sample"` (see the module doc). Times [s of fly's clock].
#[derive(Debug, Clone, Copy)]
pub struct SampleTrigger {
    /// The control period p [s].
    period: f64,
    /// When the last tick ran [s] (−∞ before the first).
    last_tick: f64,
    /// The arrival of the newest sample the last tick had [s] (−∞: none).
    last_arrival: f64,
}

impl SampleTrigger {
    /// The rule for control period `period` [s] (> 0).
    pub fn new(period: f64) -> Self {
        SampleTrigger {
            period,
            last_tick: f64::NEG_INFINITY,
            last_arrival: f64::NEG_INFINITY,
        }
    }

    /// The window of the tick nominally at `t_k` [s]: (opens, closes) [s]. It never closes
    /// before it opens: after a late tick (a stall) the next waits until half a period
    /// after it, even when its own grid time has passed, so two ticks are never closer.
    pub fn window(&self, t_k: f64) -> (f64, f64) {
        let half = 0.5 * self.period;
        let opens = (t_k - half).max(self.last_tick + half);
        (opens, (t_k + half).max(opens))
    }

    /// Whether the tick nominally at `t_k` runs at `now` [s], given the arrival time [s] of
    /// the newest vehicle sample handed to the estimator (`None`: none yet).
    pub fn due(&self, t_k: f64, now: f64, newest_arrival: Option<f64>) -> bool {
        let (opens, closes) = self.window(t_k);
        if now + 1e-9 >= closes {
            return true;
        }
        now + 1e-9 >= opens
            && newest_arrival.is_some_and(|a| a + 1e-9 >= opens && a > self.last_arrival)
    }

    /// When the tick nominally at `t_k` is expected to run [s]: a period after the last
    /// tick, within its window (the time `solve_ahead` predicts the state for).
    pub fn expected(&self, t_k: f64) -> f64 {
        let (opens, closes) = self.window(t_k);
        (self.last_tick + self.period).clamp(opens, closes)
    }

    /// The tick ran at `now` [s] with this newest sample (its arrival [s]).
    pub fn ran(&mut self, now: f64, newest_arrival: Option<f64>) {
        self.last_tick = now;
        if let Some(a) = newest_arrival {
            self.last_arrival = self.last_arrival.max(a);
        }
    }
}

/// Rung by the I/O loop each time a vehicle sample has been handed to the estimator (and
/// [`super::control::SharedView::newest_vehicle`] updated); the control thread waits on
/// it. A counter under a mutex with a condition variable: a ring between the waiter's look
/// and its wait is not lost.
#[derive(Debug, Default)]
pub struct SampleBell {
    rings: Mutex<u64>,
    cv: Condvar,
}

impl SampleBell {
    /// A sample has arrived.
    pub fn ring(&self) {
        let mut n = self.rings.lock().unwrap_or_else(|e| e.into_inner());
        *n = n.wrapping_add(1);
        self.cv.notify_all();
    }

    /// Rings so far (read before looking at the shared state, then passed to
    /// [`SampleBell::wait`]).
    pub fn rings(&self) -> u64 {
        *self.rings.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Block until the count differs from `seen` or `timeout` (wall time) has passed.
    pub fn wait(&self, seen: u64, timeout: Duration) {
        let n = self.rings.lock().unwrap_or_else(|e| e.into_inner());
        if *n == seen {
            let _ = self.cv.wait_timeout(n, timeout);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn after_a_late_tick_the_next_waits_half_a_period_even_past_its_window() {
        // ci-main32: a stalled tick ran late, the next one 1.2 ms after it (its window had
        // closed). Now the window closes no earlier than it opens.
        let p = 0.0125;
        let mut tr = SampleTrigger::new(p);
        // The tick of grid time 0.1 ran 6 ms late, at 0.106 (just before its window's end).
        tr.ran(0.106, None);
        let (opens, closes) = tr.window(0.1125);
        assert!((opens - (0.106 + p / 2.0)).abs() < 1e-12, "{opens}");
        assert!(closes >= opens, "{opens} {closes}");
        // Behind schedule (the next grid time already past): not before half a period.
        let (o2, c2) = tr.window(0.1);
        assert!(
            c2 >= o2 && (o2 - (0.106 + p / 2.0)).abs() < 1e-12,
            "{o2} {c2}"
        );
        assert!(!tr.due(0.1, 0.1072, Some(0.107)));
        assert!(tr.due(0.1, 0.106 + p / 2.0, None));
    }

    const P: f64 = 0.0125;

    /// Ticks of the rule against vehicle samples arriving at `arrivals` [s, ascending],
    /// looking every 0.1 ms up to `until` [s]: their times.
    fn ticks_on(arrivals: &[f64], until: f64) -> Vec<f64> {
        let mut tr = SampleTrigger::new(P);
        let (mut next, mut now, mut i) = (0.0, 0.0, 0);
        let mut newest = None;
        let mut out = Vec::new();
        while now < until {
            while i < arrivals.len() && arrivals[i] <= now + 1e-12 {
                newest = Some(arrivals[i]);
                i += 1;
            }
            if tr.due(next, now, newest) {
                tr.ran(now, newest);
                out.push(now);
                next += P;
            }
            now += 1e-4;
        }
        out
    }

    /// A regular stream: `t0` + k·`dt` [s] for k < `n`, without the samples `lost` says.
    fn stream(t0: f64, dt: f64, n: usize, lost: impl Fn(usize) -> bool) -> Vec<f64> {
        (0..n)
            .filter(|&k| !lost(k))
            .map(|k| t0 + k as f64 * dt)
            .collect()
    }

    #[test]
    fn against_a_200_hz_stream_every_tick_runs_on_a_fresh_sample_at_80_hz_on_average() {
        // Samples at 1.3 ms + k·5 ms.
        let t = ticks_on(&stream(0.0013, 0.005, 1000, |_| false), 5.0);
        assert!(t.len() >= 399, "{} ticks", t.len());
        for &tk in &t[1..] {
            // Each tick runs within 0.1 ms (the look step) of a sample's arrival.
            let k = ((tk - 0.0013 + 1e-9) / 0.005).floor();
            let since = tk - 0.0013 - k * 0.005;
            assert!(
                since < 1.0e-4 + 1e-9,
                "tick at {tk}: {since} s after a sample"
            );
        }
        let iv: Vec<f64> = t.windows(2).map(|w| w[1] - w[0]).collect();
        for d in &iv {
            assert!(
                (d - 0.010).abs() < 2e-4 || (d - 0.015).abs() < 2e-4,
                "interval {d}"
            );
        }
        let mean = (t[t.len() - 1] - t[0]) / (t.len() - 1) as f64;
        assert!((mean - P).abs() < 1e-4, "mean interval {mean}");
    }

    #[test]
    fn without_samples_the_ticks_run_at_the_window_end_on_the_80_hz_grid() {
        let t = ticks_on(&[], 0.62);
        assert_eq!(t.len(), 50);
        for (k, &tk) in t.iter().enumerate() {
            assert!(
                (tk - (k as f64 * P + 0.5 * P)).abs() < 1.5e-4,
                "tick {k} at {tk}"
            );
        }
    }

    #[test]
    fn a_lost_sample_delays_its_tick_to_the_window_end_and_the_next_is_half_a_period_later() {
        // 80 Hz stream at the grid's time + 1 ms; sample 10 lost.
        let t = ticks_on(&stream(0.001, P, 20, |k| k == 10), 0.25);
        let iv: Vec<f64> = t.windows(2).map(|w| w[1] - w[0]).collect();
        // Tick 10 runs at its window's end (t_10 + p/2), tick 11 on its sample.
        assert!((t[10] - (10.0 * P + 0.5 * P)).abs() < 1.5e-4, "{}", t[10]);
        assert!((t[11] - (11.0 * P + 0.001)).abs() < 1.5e-4, "{}", t[11]);
        assert!(iv.iter().all(|&d| d >= 0.5 * P - 1e-4), "{iv:?}");
    }

    #[test]
    fn two_ticks_are_never_closer_than_half_a_period() {
        // An irregular stream: bursts of three samples 0.2 ms apart every 17 ms.
        let arrivals: Vec<f64> = (0..200)
            .flat_map(|k| (0..3).map(move |j| 0.017 * k as f64 + 0.0002 * j as f64))
            .collect();
        let ticks = ticks_on(&arrivals, 3.0);
        assert!(ticks.windows(2).all(|w| w[1] - w[0] >= 0.5 * P - 1e-9));
        let mean = (ticks[ticks.len() - 1] - ticks[0]) / (ticks.len() - 1) as f64;
        assert!((mean - P).abs() < 2e-4, "mean interval {mean}");
    }

    #[test]
    fn a_ring_wakes_a_waiter_and_a_ring_before_the_wait_is_not_lost() {
        let bell = std::sync::Arc::new(SampleBell::default());
        let seen = bell.rings();
        bell.ring();
        // Rung between the look and the wait: returns at once rather than after 10 s.
        let started = std::time::Instant::now();
        bell.wait(seen, Duration::from_secs(10));
        assert!(started.elapsed() < Duration::from_secs(5));
        let seen = bell.rings();
        let b = bell.clone();
        let h = std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(20));
            b.ring();
        });
        bell.wait(seen, Duration::from_secs(10));
        assert!(started.elapsed() < Duration::from_secs(5));
        assert_eq!(bell.rings(), seen + 1);
        h.join().unwrap();
    }
}
