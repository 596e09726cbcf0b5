//! fly's time base: seconds since the start of `run`, in whole microseconds, read by the I/O
//! loop and the control thread alike. Three kinds:
//!
//! - **wall** (`[fly] clock = "wall"`, the default): the monotonic wall clock, for a real
//!   vehicle;
//! - **vehicle** (`[fly] clock = "vehicle"`): the autopilot's own clock (ATTITUDE
//!   `time_boot_ms`), for a SITL that runs faster or slower than real time (ArduPilot's
//!   `--speedup`, PX4's speed factor, `slung sitl --speed K`). Between two stamps it runs on
//!   at the measured speed K̂ (vehicle seconds per wall second, over the last second or
//!   more), so ticks come at 80 Hz of vehicle time; before the first stamp it is the wall
//!   clock, and it never runs back. Without stamps it coasts for `VEHICLE_COAST_S` of wall
//!   time, holds, and after [`VEHICLE_STALL_S`] runs on at K̂ (a dead vehicle must not
//!   stop fly's clock, and with it the link-loss failsafe and the shutdown);
//! - **lockstep** (`fly --lockstep`, see [`crate::link::lockstep`]): the plant time of
//!   `slung sitl --lockstep`, set by each marker; the control thread waits for it instead
//!   of sleeping.
//!
//! A lockstep clock that hears no marker for [`STALL_S`] of wall time (the SITL was stopped;
//! [`FIRST_MARKER_S`] before the first marker: the SITL is not in lockstep) runs on with the wall clock from the last marker's time, so
//! that heartbeat and failsafe timeouts still fire; a later marker is followed again, from
//! an offset that keeps the clock monotonic.

use crate::link::lockstep::STALL_S;
use std::sync::{Condvar, Mutex};
use std::time::{Duration, Instant};

/// Longest a waiting control thread sleeps between looks at a lockstep clock [s].
const POLL_S: f64 = 0.005;
/// Wall time a lockstep clock waits for its first marker before it runs on the wall clock
/// [s] (start-up of both sides; after the first marker, [`STALL_S`]).
pub const FIRST_MARKER_S: f64 = 10.0;

/// Longest wall time a vehicle clock extrapolates its last stamp at the measured speed
/// before it waits for the next (the vehicle paused) [s].
const VEHICLE_COAST_S: f64 = 0.5;
/// Wall time without a stamp after which a vehicle clock runs on at the measured speed
/// from where its coast stopped (the vehicle stopped sending, or died) [s]: fly's link-loss
/// failsafe and its shutdown's timeouts, measured on this clock, must still fire. The next
/// stamp is followed from where the clock is then (as after a reboot).
pub const VEHICLE_STALL_S: f64 = 2.0;
/// The speed K̂ is measured over at least this much wall time [s].
const SPEED_WINDOW_S: f64 = 1.0;

/// fly's clock. Cheap to share (`Arc`); see the module doc.
#[derive(Debug)]
pub struct TimeBase {
    t0: Instant,
    lockstep: Option<(Mutex<Lockstep>, Condvar)>,
    vehicle: Option<Mutex<VehicleClock>>,
}

/// The vehicle clock's state. Times [s]: `fly` = fly's clock, `v` = the vehicle's.
#[derive(Debug, Clone, Copy)]
struct VehicleClock {
    /// fly − vehicle time, set at the first stamp [s].
    offset: Option<f64>,
    /// The last stamp: vehicle time, and the wall time since `t0` it came.
    last: (f64, f64),
    /// The start of the speed window: vehicle time, wall time.
    window: (f64, f64),
    /// Measured speed K̂ [vehicle s / wall s].
    speed: f64,
    /// The last value returned (the clock never runs back) [s].
    returned: f64,
    /// Whether `speed` has been measured (a whole window of stamps), not assumed.
    measured: bool,
}

#[derive(Debug, Clone, Copy)]
struct Lockstep {
    /// fly time of the last marker [s].
    base: f64,
    /// When it came (wall).
    at: Instant,
    /// fly time − plant time [s] (≥ 0; grows only after a stall).
    offset: f64,
    /// A marker has been released.
    started: bool,
}

impl Lockstep {
    /// Wall time without a marker after which the clock runs on [s].
    fn patience(&self) -> f64 {
        if self.started {
            STALL_S
        } else {
            FIRST_MARKER_S
        }
    }
}

impl TimeBase {
    /// The wall clock, starting now.
    pub fn wall() -> Self {
        TimeBase {
            t0: Instant::now(),
            lockstep: None,
            vehicle: None,
        }
    }

    /// The vehicle's clock (wall until its first stamp, see [`TimeBase::vehicle_stamp`]).
    pub fn vehicle() -> Self {
        TimeBase {
            t0: Instant::now(),
            lockstep: None,
            vehicle: Some(Mutex::new(VehicleClock {
                offset: None,
                last: (0.0, 0.0),
                window: (0.0, 0.0),
                speed: 1.0,
                returned: 0.0,
                measured: false,
            })),
        }
    }

    /// A stamp of the vehicle's clock [s] (ATTITUDE `time_boot_ms`), just received; ignored
    /// unless this is a vehicle clock. A stamp that runs back (a reboot) re-seats the offset
    /// so that fly's clock goes on from where it is, and restarts the speed window.
    pub fn vehicle_stamp(&self, v: f64) {
        let Some(m) = &self.vehicle else { return };
        if !v.is_finite() {
            return;
        }
        let w = self.wall_s();
        let mut c = m.lock().unwrap_or_else(|e| e.into_inner());
        match c.offset {
            None => {
                c.offset = Some(w - v);
                c.window = (v, w);
            }
            Some(_) if v < c.last.0 || w - c.last.1 > VEHICLE_STALL_S => {
                // The vehicle's clock ran back (a reboot), or it comes back after a stall
                // in which fly's clock ran on: go on from where fly's clock is, rather than
                // hold it until the vehicle's catches up.
                c.offset = Some(c.returned - v);
                c.window = (v, w);
            }
            Some(_) => {
                let (v0, w0) = c.window;
                if w - w0 >= SPEED_WINDOW_S && v > v0 {
                    c.speed = ((v - v0) / (w - w0)).clamp(0.01, 1000.0);
                    c.measured = true;
                    // Slide: the window keeps about its length.
                    c.window = (c.last.0, c.last.1);
                }
            }
        }
        c.last = (v, w);
    }

    /// Whether the clock runs at the rate of the one it follows, so that another system
    /// may sync to it (fly's TIMESYNC answers, [`crate::link::timesync`]): the wall clock
    /// always; a vehicle clock once it has the vehicle's stamps and their measured speed
    /// (before, it runs on the wall clock: an autopilot that synced to it then would track
    /// a clock that later changes its rate, as PX4 at 2× did, dating the forwarded mocap
    /// up to 0.1 s off); a lockstep clock never (its markers are the sync).
    pub fn steady(&self) -> bool {
        match (&self.vehicle, &self.lockstep) {
            (Some(m), _) => {
                let c = m.lock().unwrap_or_else(|e| e.into_inner());
                c.offset.is_some() && c.measured
            }
            (None, Some(_)) => false,
            (None, None) => true,
        }
    }

    /// The measured speed of the vehicle's clock K̂ [vehicle s / wall s] (1 on the wall
    /// and lockstep clocks).
    pub fn vehicle_speed(&self) -> f64 {
        match &self.vehicle {
            Some(m) => m.lock().unwrap_or_else(|e| e.into_inner()).speed,
            None => 1.0,
        }
    }

    fn wall_s(&self) -> f64 {
        self.t0.elapsed().as_secs_f64()
    }

    /// A lockstep clock at 0, waiting for markers.
    pub fn lockstep() -> Self {
        let now = Instant::now();
        TimeBase {
            t0: now,
            lockstep: Some((
                Mutex::new(Lockstep {
                    base: 0.0,
                    at: now,
                    offset: 0.0,
                    started: false,
                }),
                Condvar::new(),
            )),
            vehicle: None,
        }
    }

    /// Whether this clock follows lockstep markers.
    pub fn is_lockstep(&self) -> bool {
        self.lockstep.is_some()
    }

    /// Now [s since start], in whole microseconds.
    pub fn now(&self) -> f64 {
        if let Some(m) = &self.vehicle {
            let w = self.wall_s();
            let mut c = m.lock().unwrap_or_else(|e| e.into_inner());
            let t = match c.offset {
                None => w,
                Some(off) => {
                    // Coast, hold, and after a stall run on (see VEHICLE_STALL_S).
                    let silent = w - c.last.1;
                    let coast =
                        silent.clamp(0.0, VEHICLE_COAST_S) + (silent - VEHICLE_STALL_S).max(0.0);
                    c.last.0 + off + c.speed * coast
                }
            };
            let t = micros(t.max(c.returned));
            c.returned = t;
            return t;
        }
        match &self.lockstep {
            None => self.t0.elapsed().as_micros() as f64 * 1e-6,
            Some((m, _)) => {
                let s = *m.lock().unwrap_or_else(|e| e.into_inner());
                micros(s.base + (s.at.elapsed().as_secs_f64() - s.patience()).max(0.0))
            }
        }
    }

    /// A lockstep clock that has heard no marker for [`STALL_S`] ([`FIRST_MARKER_S`]
    /// before the first; always false on the wall clock): fly then ticks on the wall clock.
    pub fn stalled(&self) -> bool {
        match &self.lockstep {
            None => false,
            Some((m, _)) => {
                let s = m.lock().unwrap_or_else(|e| e.into_inner());
                s.at.elapsed().as_secs_f64() > s.patience()
            }
        }
    }

    /// Whether a control tick due at `t` [s] may run: the clock has reached it (and a
    /// lockstep clock has had its first marker, or has stalled).
    pub fn due(&self, t: f64) -> bool {
        let now = self.now();
        match &self.lockstep {
            None => now + 1e-9 >= t,
            Some((m, _)) => {
                let s = *m.lock().unwrap_or_else(|e| e.into_inner());
                (s.started || s.at.elapsed().as_secs_f64() > s.patience()) && now + 1e-9 >= t
            }
        }
    }

    /// Whether a lockstep clock has had its first marker (true on the wall clock).
    pub fn started(&self) -> bool {
        match &self.lockstep {
            None => true,
            Some((m, _)) => m.lock().unwrap_or_else(|e| e.into_inner()).started,
        }
    }

    /// The fly time of a marker for plant time `t_plant` [s]: `t_plant` plus the offset,
    /// raised (and the offset with it) so that the clock never runs back. Not yet visible
    /// to [`TimeBase::now`]: see [`TimeBase::release`].
    pub fn marker_time(&self, t_plant: f64) -> f64 {
        let cur = self.now();
        let Some((m, _)) = &self.lockstep else {
            return cur;
        };
        let mut s = m.lock().unwrap_or_else(|e| e.into_inner());
        let t = micros(t_plant + s.offset);
        if t < cur {
            s.offset += cur - t;
            return cur;
        }
        t
    }

    /// Move a lockstep clock to `t` [s] (from [`TimeBase::marker_time`]) and wake the
    /// waiting control thread.
    pub fn release(&self, t: f64) {
        if let Some((m, cv)) = &self.lockstep {
            let mut s = m.lock().unwrap_or_else(|e| e.into_inner());
            s.base = s.base.max(t);
            s.at = Instant::now();
            s.started = true;
            cv.notify_all();
        }
    }

    /// The wall time to sleep towards `t` [s] on the wall or vehicle clock: until then (0
    /// once reached); on the vehicle's clock its time turned into wall time, at most
    /// [`POLL_S`] (a stamp may change the speed).
    pub fn nap_until(&self, t: f64) -> Duration {
        let now = self.now();
        if t <= now {
            return Duration::ZERO;
        }
        let wall = (t - now) / self.vehicle_speed();
        Duration::from_secs_f64(if self.vehicle.is_some() {
            wall.min(POLL_S)
        } else {
            wall
        })
    }

    /// Block the calling (control) thread until about `t` [s]: a sleep on the wall clock; on
    /// a lockstep clock, until a marker releases a time ≥ `t`, or at most [`POLL_S`] (the
    /// caller looks again).
    pub fn wait_until(&self, t: f64) {
        match &self.lockstep {
            None => {
                let nap = self.nap_until(t);
                if !nap.is_zero() {
                    std::thread::sleep(nap);
                }
            }
            Some((m, cv)) => {
                let s = m.lock().unwrap_or_else(|e| e.into_inner());
                if !s.started || s.base < t {
                    let _ = cv.wait_timeout(s, Duration::from_secs_f64(POLL_S));
                }
            }
        }
    }
}

fn micros(t: f64) -> f64 {
    (t * 1e6).round() * 1e-6
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_lockstep_clock_follows_markers_only_once_released() {
        let close = |a: f64, b: f64| (a - b).abs() < 1e-12;
        let c = TimeBase::lockstep();
        assert_eq!(c.now(), 0.0);
        assert!(!c.due(0.0), "no tick before the first marker");
        let t = c.marker_time(0.0125);
        assert!(close(t, 0.0125), "{t}");
        assert_eq!(c.now(), 0.0, "not visible before release");
        c.release(t);
        assert!(close(c.now(), 0.0125));
        assert!(c.due(0.0125) && !c.due(0.025));
        assert!(!c.stalled());
        // A marker repeated or from the past never turns the clock back.
        let t2 = c.marker_time(0.0);
        assert!(close(t2, 0.0125), "{t2}");
        c.release(t2);
        assert!(close(c.now(), 0.0125));
        let t3 = c.marker_time(0.025);
        assert!((t3 - 0.0375).abs() < 1e-9, "offset 12.5 ms kept: {t3}");
    }

    #[test]
    fn a_vehicle_clock_follows_the_stamps_at_their_speed() {
        let c = TimeBase::vehicle();
        // Before the first stamp: the wall clock, not steady (no TIMESYNC answers on it).
        let a = c.now();
        assert!(a < 0.1, "{a}");
        assert!(!c.steady());
        // A vehicle at 5x: stamps 100 s + 5 × wall, every 2 ms of wall for 1.2 s.
        let w0 = Instant::now();
        let mut last = 0.0;
        while w0.elapsed().as_secs_f64() < 1.2 {
            let v = 100.0 + 5.0 * w0.elapsed().as_secs_f64();
            c.vehicle_stamp(v);
            // Steady only once the vehicle's speed has been measured over a window.
            if w0.elapsed().as_secs_f64() < 0.9 * SPEED_WINDOW_S {
                assert!(!c.steady(), "at {} s of stamps", w0.elapsed().as_secs_f64());
            }
            last = v;
            let t = c.now();
            assert!(t >= a, "monotonic");
            std::thread::sleep(Duration::from_millis(2));
        }
        assert!(
            (c.vehicle_speed() - 5.0).abs() < 0.5,
            "speed {}",
            c.vehicle_speed()
        );
        assert!(c.steady(), "the speed measured");
        assert!(TimeBase::wall().steady() && !TimeBase::lockstep().steady());
        // fly time advances as the vehicle's does: 1.2 s of wall ≈ 6 s.
        let fly_span = c.now() - a;
        assert!((fly_span - (last - 100.0)).abs() < 0.1, "{fly_span}");
        // A vehicle that pauses: the clock coasts at most VEHICLE_COAST_S × K̂.
        let t1 = c.now();
        std::thread::sleep(Duration::from_secs_f64(VEHICLE_COAST_S + 0.2));
        let t2 = c.now();
        assert!(
            t2 - t1 <= VEHICLE_COAST_S * c.vehicle_speed() + 0.05,
            "{t1} {t2}"
        );
        // A vehicle that reboots (its clock back to 0): fly's clock goes on with it.
        let before = c.now();
        c.vehicle_stamp(0.0);
        std::thread::sleep(Duration::from_millis(20));
        c.vehicle_stamp(0.5);
        let after = c.now();
        assert!(
            after - before > 0.4 && after - before < 0.8,
            "{before} -> {after}"
        );
    }

    #[test]
    fn a_vehicle_clock_whose_stamps_stop_runs_on_after_the_stall() {
        let c = TimeBase::vehicle();
        // A vehicle at 2x for 1.1 s of wall, then silent.
        let w0 = Instant::now();
        while w0.elapsed().as_secs_f64() < 1.1 {
            c.vehicle_stamp(50.0 + 2.0 * w0.elapsed().as_secs_f64());
            std::thread::sleep(Duration::from_millis(5));
        }
        let k = c.vehicle_speed();
        assert!((k - 2.0).abs() < 0.3, "speed {k}");
        let t1 = c.now();
        // Within the stall: it coasted VEHICLE_COAST_S × K̂ and holds.
        std::thread::sleep(Duration::from_secs_f64(VEHICLE_STALL_S - 0.3));
        let t2 = c.now();
        assert!(t2 - t1 <= VEHICLE_COAST_S * k + 0.05, "{t1} -> {t2}");
        // Past it: running on at K̂.
        std::thread::sleep(Duration::from_secs_f64(0.8));
        let t3 = c.now();
        assert!(
            t3 - t2 >= 0.3 * k,
            "stood still after the stall: {t2} -> {t3}"
        );
        // A stamp after the stall (the vehicle's time went on meanwhile, or not): followed
        // from where fly's clock is, which never runs back.
        c.vehicle_stamp(52.3);
        let t4 = c.now();
        assert!(t4 >= t3, "{t3} -> {t4}");
        std::thread::sleep(Duration::from_millis(50));
        c.vehicle_stamp(52.4);
        let t5 = c.now();
        assert!(
            t5 - t4 > 0.05 && t5 - t4 < 0.25,
            "follows the stamps again: {t4} -> {t5}"
        );
    }

    #[test]
    fn a_silent_lockstep_clock_runs_on_with_the_wall_clock() {
        let c = TimeBase::lockstep();
        c.release(c.marker_time(3.0));
        std::thread::sleep(Duration::from_secs_f64(STALL_S + 0.1));
        assert!(c.stalled());
        let t = c.now();
        assert!(t > 3.05 && t < 3.5, "{t}");
        // The next marker (plant time 3.0125) is followed from where the clock is.
        let m = c.marker_time(3.0125);
        assert!(m >= t, "monotonic: {m} < {t}");
    }
}
