#!/usr/bin/env python3
"""(B) GUID_TIMEOUT behaviour and (D) the normalised thrust that hovers the frame-paper
vehicle with the 0.2 kg payload, in GUIDED_NOGPS with GUID_OPTIONS=8 (thrust as thrust).

    MAVLINK20=1 .venv/bin/python scripts/ardupilot/measure_timeout.py [--out /tmp/ap/timeout.json]

A small controller stands in for slung: it streams SET_ATTITUDE_TARGET (type_mask 128: body
rates + thrust) at 80 Hz, computed from the SITL truth (SIM_STATE via the harness): a P loop
on roll/pitch with a weak velocity/position damping, and a PI-D loop on height for the
thrust.  The integrator's settled value is the hover thrust.  About 3.5 minutes of SITL.

D configurations, each a 12 s GUIDED_NOGPS hover at 2 m:
  a. defaults: ATC_ANGLE_BOOST=1, MOT_BAT_VOLT_MAX=12.8, MOT_THST_EXPO=0.65, MOT_THST_HOVER=0.39
  b. ATC_ANGLE_BOOST=0, MOT_BAT_VOLT_MAX=0
  c. b + MOT_THST_EXPO=0, MOT_THST_HOVER=0.39, MOT_HOVER_LEARN=0
B: in configuration b, for GUID_TIMEOUT = 3 and 0.5: hover 8 s, then 0.5 s with a yaw rate
of 0.3 rad/s commanded (a harmless marker: if the last setpoint persists, the vehicle keeps
yawing), then the stream stops; 12 s recorded.
MOT_THST_HOVER is read back after every phase (MOT_HOVER_LEARN=2 by default).
"""
import argparse
import json
import math
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from sitl import Sitl, Gcs, mav  # noqa: E402
from flight import ensure_hover, record, Streamer  # noqa: E402

ALT = 2.0


class HoverController:
    def __init__(self, s, g, t_init=0.47, h_ref=ALT):
        self.s, self.g = s, g
        self.ti = t_init
        self.h_ref = h_ref
        self.p0 = list(s.vehicle["ned"][:2])
        self.yaw_rate = 0.0
        self.last = None
        self.thr_log = []
        self.enabled_i = True

    def step(self):
        v = self.s.vehicle
        now = time.monotonic()
        dt = 0.0125 if self.last is None else min(now - self.last, 0.05)
        self.last = now
        roll, pitch, yaw = v["rpy"]
        n, e, d = v["ned"]
        vn, ve, vd = v["vned"]
        h, vup = -d, -vd
        # horizontal: desired tilt from velocity and position error, in the heading frame
        an = -0.25 * vn - 0.08 * (n - self.p0[0])
        ae = -0.25 * ve - 0.08 * (e - self.p0[1])
        fwd = math.cos(yaw) * an + math.sin(yaw) * ae
        right = -math.sin(yaw) * an + math.cos(yaw) * ae
        pitch_des = max(-0.15, min(0.15, -fwd))
        roll_des = max(-0.15, min(0.15, right))
        p = 4.0 * (roll_des - roll)
        q = 4.0 * (pitch_des - pitch)
        eh = self.h_ref - h
        if self.enabled_i:
            self.ti += 0.05 * eh * dt
        thr = max(0.05, min(0.9, self.ti + 0.10 * eh - 0.12 * vup))
        self.thr_log.append((now, thr, self.ti, h))
        self.g.attitude_target(p, q, self.yaw_rate, thr, type_mask=128)


def mean(xs):
    xs = list(xs)
    return sum(xs) / len(xs) if xs else None


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default="/tmp/ap/timeout.json")
    ap.add_argument("--port", type=int, default=14551)
    a = ap.parse_args()
    os.makedirs(os.path.dirname(a.out), exist_ok=True)
    res = {"hover": {}, "timeout": {}, "mot_thst_hover": []}
    g = Gcs(a.port)
    with Sitl(udp_port=a.port, log_path=a.out.replace(".json", ".jsonl"), quiet=True) as s:
        g.wait_heartbeat(30)
        s.wait_ekf(90)
        g.set_message_interval(mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 10)
        g.set_message_interval(mav.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW, 10)
        g.set_message_interval(mav.MAVLINK_MSG_ID_BATTERY_STATUS, 2)
        g.set_message_interval(mav.MAVLINK_MSG_ID_SCALED_PRESSURE, 2)

        def log(msg):
            print(f"[{s.now():6.1f}] {msg}", flush=True)

        def thst_hover(tag):
            v = g.get_param("MOT_THST_HOVER")
            res["mot_thst_hover"].append((round(s.now(), 1), tag, None if v is None else round(v[0], 4)))

        thst_hover("before takeoff")
        ctl_thr = {"t": 0.47}

        def nogps_hover(tag, dur=12.0):
            ensure_hover(s, g, ALT, log)
            c = HoverController(s, g, ctl_thr["t"])
            st = Streamer(c.step, 80)
            time.sleep(0.2)
            r = g.set_mode("GUIDED_NOGPS")
            rec = record(s, g, dur)
            return c, st, r, rec

        def hover_phase(tag, params):
            for k, val in params.items():
                g.set_param(k, val)
            c, st, r, rec = nogps_hover(tag)
            st.stop()
            tail = [x for x in c.thr_log if x[0] >= c.thr_log[-1][0] - 5]
            late = [x for x in rec if x["t"] >= rec[-1]["t"] - 5]
            srv = g.last.get("SERVO_OUTPUT_RAW")
            bat = g.last.get("BATTERY_STATUS")
            pr = g.last.get("SCALED_PRESSURE")
            out = {"params": params, "mode_ack": r,
                   "hover_thrust_mean_last5s": round(mean(x[1] for x in tail), 4),
                   "integrator_last": round(c.ti, 4),
                   "h_mean_last5s": round(mean(x["h"] for x in late), 3),
                   "vz_mean_last5s": round(mean(x["vz"] for x in late), 3),
                   "tilt_max_deg_last5s": round(max(math.degrees(math.hypot(x["rpy"][0], x["rpy"][1])) for x in late), 2),
                   "servo_pwm": None if srv is None else [srv.servo1_raw, srv.servo2_raw, srv.servo3_raw, srv.servo4_raw],
                   "battery_mV": None if bat is None else bat.voltages[0],
                   "press_abs_hPa": None if pr is None else pr.press_abs,
                   "temperature_cdeg": None if pr is None else pr.temperature}
            ctl_thr["t"] = c.ti
            res["hover"][tag] = out
            log(f"  {tag}: {json.dumps(out)}")
            thst_hover(f"after {tag}")

        hover_phase("a_defaults", {})
        hover_phase("b_boost0_batt0", {"ATC_ANGLE_BOOST": 0, "MOT_BAT_VOLT_MAX": 0})

        for timeout in (3.0, 0.5):
            g.set_param("GUID_TIMEOUT", timeout)
            c, st, r, rec0 = nogps_hover(f"timeout {timeout}", dur=8.0)
            c.yaw_rate = 0.3
            time.sleep(0.5)
            c.enabled_i = False
            st.stop()
            t_stop = time.monotonic()
            last_cmd = c.thr_log[-1]
            rec = record(s, g, 12.0)
            dt0 = rec[0]["t"]
            for x in rec:
                x["t"] -= dt0
            before = [x for x in rec if x["t"] < timeout - 0.1]
            after = [x for x in rec if x["t"] > timeout + 1.0]
            h_stop = rec[0]["h"]
            out = {"last_cmd": {"yaw_rate": 0.3, "thrust": round(last_cmd[1], 4)},
                   "yaw_rate_at_stop": round(rec[0]["gyro"][2], 3),
                   "yaw_rate_mean_before_timeout": round(mean(x["gyro"][2] for x in before), 3) if before else None,
                   "dh_before_timeout": round(before[-1]["h"] - h_stop, 3) if before else None,
                   "yaw_rate_mean_after_timeout+1s": round(mean(x["gyro"][2] for x in after), 3),
                   "tilt_max_deg_after_timeout+1s": round(max(math.degrees(math.hypot(x["rpy"][0], x["rpy"][1])) for x in after), 2),
                   "dh_total_12s": round(rec[-1]["h"] - h_stop, 3),
                   "max_abs_dh_12s": round(max(abs(x["h"] - h_stop) for x in rec), 3),
                   "vz_down_mean_after_timeout+1s": round(mean(x["vz"] for x in after), 3),
                   "modes": sorted(set(x["mode"] for x in rec)),
                   "trace_1Hz": [(round(x["t"], 1), round(x["h"], 3), round(x["gyro"][2], 3),
                                  round(math.degrees(x["rpy"][0]), 2), round(math.degrees(x["rpy"][1]), 2))
                                 for x in rec[::20]]}
            yr = [(x["t"], x["gyro"][2]) for x in rec]
            # first time the yaw rate falls below 0.05 rad/s
            out["t_yaw_rate_below_0.05"] = next((round(t, 2) for t, w in yr if abs(w) < 0.05), None)
            res["timeout"][str(timeout)] = out
            log(f"  GUID_TIMEOUT {timeout}: {json.dumps({k: v for k, v in out.items() if k != 'trace_1Hz'})}")
            thst_hover(f"after timeout {timeout}")

        hover_phase("c_expo0_hover0.39_learn0", {"MOT_HOVER_LEARN": 0, "MOT_THST_EXPO": 0, "MOT_THST_HOVER": 0.39})
        g.set_mode("GUIDED")
        res["texts"] = [(round(t, 1), txt) for (t, sy, co, sev, txt) in g.texts if sy == 1]
    g.close()
    with open(a.out, "w") as f:
        json.dump(res, f, indent=1, default=str)


if __name__ == "__main__":
    main()
