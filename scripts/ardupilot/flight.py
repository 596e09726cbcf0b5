"""Small flight helpers shared by the measurement scripts (GCS on serial1 + truth from Sitl)."""
import threading
import time

from sitl import mav

POS_ONLY = 0b0000_1101_1111_1000   # SET_POSITION_TARGET_LOCAL_NED: use x, y, z; ignore v, a, yaw, yaw rate
VEL_ONLY = 0b0000_1101_1100_0111   # use vx, vy, vz only


def height(s):
    """Height of the vehicle above its start point [m] (truth, -z NED)."""
    return -s.vehicle["ned"][2]


def lpos(g):
    m = g.last.get("LOCAL_POSITION_NED")
    return None if m is None else (m.x, m.y, m.z)


def settle(s, alt, tol=0.15, vtol=0.1, hold=2.0, timeout=25.0):
    """Wait until |height - alt| < tol and |vz| < vtol for `hold` s."""
    t_ok = None
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        v = s.vehicle
        ok = abs(-v["ned"][2] - alt) < tol and abs(v["vned"][2]) < vtol
        if ok:
            t_ok = t_ok or time.monotonic()
            if time.monotonic() - t_ok >= hold:
                return True
        else:
            t_ok = None
        time.sleep(0.05)
    return False


def ensure_hover(s, g, alt=2.0, log=print):
    """GUIDED position hold `alt` m above the start point; arms and takes off when needed."""
    if g.mode != 4:
        res, ok = g.set_mode("GUIDED")
        log(f"  set GUIDED: ack {res} confirmed {ok}")
    if not g.armed or height(s) < 0.3:
        if g.armed:  # landed but still armed (e.g. after a hold that descended): start afresh
            r = g.arm(False, force=True)
            g.wait(lambda: not g.armed, 3)
            log(f"  on the ground and armed: disarm {r}")
            time.sleep(1)
            if g.mode != 4:
                g.set_mode("GUIDED")
        if not g.armed:
            for _ in range(10):
                r = g.arm(True)
                if r == mav.MAV_RESULT_ACCEPTED and g.wait(lambda: g.armed, 3):
                    break
                log(f"  arm refused ({r}); retrying")
                time.sleep(2)
        r = g.command(mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, alt)
        log(f"  takeoff to {alt} m: ack {r}")
    else:
        p = lpos(g)
        # EKF z is relative to its origin (the ground at start), so -alt is "alt above start"
        g.position_target(p[0], p[1], -alt, type_mask=POS_ONLY)
    ok = settle(s, alt)
    if not ok:  # a takeoff may have ended in a hold with a different height: ask again
        p = lpos(g)
        g.position_target(p[0], p[1], -alt, type_mask=POS_ONLY)
        ok = settle(s, alt)
    log(f"  hover at {height(s):.2f} m (settled {ok}), mode {g.mode}, armed {g.armed}")
    return ok


class Streamer:
    """Calls fn() at `hz` on its own thread until stop()."""

    def __init__(self, fn, hz=80.0):
        self.fn, self.dt = fn, 1.0 / hz
        self._stop = threading.Event()
        self.n = 0
        self.t = threading.Thread(target=self._run, daemon=True)
        self.t.start()

    def _run(self):
        nxt = time.monotonic()
        while not self._stop.is_set():
            self.fn()
            self.n += 1
            nxt += self.dt
            d = nxt - time.monotonic()
            if d > 0:
                time.sleep(d)
            else:
                nxt = time.monotonic()

    def stop(self):
        self._stop.set()
        self.t.join(1)


def record(s, g, dur, stop_below=0.25, stop_above=25.0):
    """Sample truth and mode at 20 Hz for `dur` s. Stops early near the ground / too high."""
    out = []
    t0 = time.monotonic()
    while time.monotonic() - t0 < dur:
        v = s.vehicle
        out.append({"t": time.monotonic() - t0, "h": -v["ned"][2], "vz": v["vned"][2], "ned": v["ned"],
                    "rpy": v["rpy"], "gyro": v["gyro"], "mode": g.mode, "armed": g.armed})
        if out[-1]["t"] > 0.5 and (out[-1]["h"] < stop_below or out[-1]["h"] > stop_above):
            break
        time.sleep(0.05)
    return out


def summarize(rec, horizon=(5.0, 10.0)):
    h0 = rec[0]["h"]
    res = {"h0": round(h0, 3), "duration": round(rec[-1]["t"], 2)}
    for T in horizon:
        pts = [r for r in rec if r["t"] <= T]
        if rec[-1]["t"] >= T - 0.1:
            res[f"dh_{T:g}s"] = round(pts[-1]["h"] - h0, 3)
        res[f"max_abs_dh_{T:g}s"] = round(max(abs(r["h"] - h0) for r in pts), 3)
    T = rec[-1]["t"]
    res["mean_climb_rate"] = round((rec[-1]["h"] - h0) / T, 3) if T > 0 else None
    res["final_vz_down"] = round(rec[-1]["vz"], 3)
    late = [r for r in rec if r["t"] >= T - 2]
    res["vz_down_last2s"] = round(sum(r["vz"] for r in late) / len(late), 3)
    modes = []
    for r in rec:
        if not modes or modes[-1][1] != r["mode"]:
            modes.append((round(r["t"], 2), r["mode"]))
    res["modes"] = modes
    res["armed_end"] = rec[-1]["armed"]
    res["held_0.3m_10s"] = rec[-1]["t"] >= 9.9 and res["max_abs_dh_10s"] <= 0.3
    res["horiz_drift_m"] = round(((rec[-1]["ned"][0] - rec[0]["ned"][0]) ** 2 +
                                  (rec[-1]["ned"][1] - rec[0]["ned"][1]) ** 2) ** 0.5, 3)
    return res
