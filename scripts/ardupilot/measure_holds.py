#!/usr/bin/env python3
"""(A) Which ArduCopter modes hold altitude with no RC, and what the GCS-loss failsafe does.

    MAVLINK20=1 .venv/bin/python scripts/ardupilot/measure_holds.py [--out /tmp/ap/holds.json]

Take off in GUIDED to 2 m (0.2 kg payload on a 1 m line), then from a settled 2 m hover
switch in turn to each candidate hold and record the truth (SIM_STATE) for 10 s (BRAKE 15 s).
No RC_CHANNELS_OVERRIDE is ever sent: the SITL's own simulated RC has throttle at 1000 µs.
About 4-5 minutes of SITL.
"""
import argparse
import json
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from sitl import Sitl, Gcs, mav, MODE_NAMES  # noqa: E402
from flight import ensure_hover, record, summarize, lpos, Streamer, POS_ONLY, VEL_ONLY, height  # noqa: E402

ALT = 2.0


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default="/tmp/ap/holds.json")
    ap.add_argument("--port", type=int, default=14551)
    ap.add_argument("--only", default=None, help="comma list of test names")
    a = ap.parse_args()
    os.makedirs(os.path.dirname(a.out), exist_ok=True)
    res = {"tests": {}}
    only = set(a.only.split(",")) if a.only else None
    g = Gcs(a.port)
    with Sitl(udp_port=a.port, log_path=a.out.replace(".json", ".jsonl"), quiet=True) as s:
        g.wait_heartbeat(30)
        # F: SYS_STATUS from the start, to date the PREARM_CHECK health bit
        g.set_message_interval(mav.MAVLINK_MSG_ID_SYS_STATUS, 2)
        prearm = []

        def watch_prearm():
            last = None
            while s.proc.poll() is None and not g._stop.is_set():
                m = g.last.get("SYS_STATUS")
                if m is not None:
                    ok = bool(m.onboard_control_sensors_health & mav.MAV_SYS_STATUS_PREARM_CHECK)
                    if ok != last:
                        prearm.append({"t": round(s.now(), 2), "prearm_ok": ok,
                                       "present": hex(m.onboard_control_sensors_present),
                                       "enabled": hex(m.onboard_control_sensors_enabled),
                                       "health": hex(m.onboard_control_sensors_health)})
                        last = ok
                time.sleep(0.1)
        import threading
        threading.Thread(target=watch_prearm, daemon=True).start()
        res["prearm_bit"] = prearm
        s.wait_ekf(90)
        res["events_at_ekf"] = s.timings()
        g.set_message_interval(mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 10)
        g.set_message_interval(mav.MAVLINK_MSG_ID_RC_CHANNELS, 2)
        time.sleep(1)
        rc = g.last.get("RC_CHANNELS")
        res["rc_channels"] = None if rc is None else {f"ch{i}": getattr(rc, f"chan{i}_raw") for i in range(1, 9)} | {"rssi": rc.rssi, "chancount": rc.chancount}
        for n in ("FS_GCS_ENABLE", "FS_THR_ENABLE", "FS_THR_VALUE", "PILOT_THR_BHV", "PILOT_SPEED_DN", "GUID_TIMEOUT"):
            v = g.get_param(n)
            res.setdefault("params", {})[n] = None if v is None else v[0]

        def log(msg):
            print(f"[{s.now():6.1f}] {msg}", flush=True)

        def run(name, enter, dur=10.0, stream=None, stream_hz=80.0, after=None, pre=None):
            if only and name not in only:
                return
            log(f"== {name}")
            if not ensure_hover(s, g, ALT, log):
                log("  could not settle; running anyway")
            st = None
            if pre:
                pre()
            if stream:
                st = Streamer(stream, stream_hz)
                time.sleep(0.3)
            texts0 = len(g.texts)
            ack = enter()
            rec = record(s, g, dur)
            if st:
                st.stop()
            r = summarize(rec)
            r["enter"] = ack
            r["texts"] = [t[4] for t in g.texts[texts0:] if t[1] == 1]
            if after:
                r.update(after(rec))
            res["tests"][name] = r
            log(f"  {json.dumps(r)}")

        def goto_mode(m):
            return lambda: g.set_mode(m)

        def pos_hold():
            p = lpos(g)
            g.position_target(p[0], p[1], p[2], type_mask=POS_ONLY)
            return {"target_local_ned": [round(c, 3) for c in p]}

        def vel_zero():
            g.position_target(vx=0, vy=0, vz=0, type_mask=VEL_ONLY)
            return "sent once"

        level = lambda: g.attitude_target(thrust=0.5, type_mask=0b0000_0111, quat=(1, 0, 0, 0))  # noqa: E731

        def nogps():
            return g.set_mode("GUIDED_NOGPS")

        def guid_options(opt):
            return lambda: g.set_param("GUID_OPTIONS", opt)

        run("GUIDED_position_target", pos_hold)
        run("GUIDED_velocity_zero", vel_zero)
        run("BRAKE_from_GUIDED", goto_mode("BRAKE"), dur=15.0)
        # GUID_OPTIONS is set before the stream starts (in GUIDED: the attitude target is
        # accepted there too); the mode switch to GUIDED_NOGPS happens at t = 0
        run("GUIDED_NOGPS_att_level_thrust0.5_GUID_OPTIONS0", nogps, stream=level, pre=guid_options(0))
        run("GUIDED_NOGPS_att_level_thrust0.5_GUID_OPTIONS8", nogps, stream=level, pre=guid_options(8))

        # BRAKE entered from GUIDED_NOGPS (GUID_OPTIONS=8, body-rate hover stream, then BRAKE)
        def brake_from_nogps():
            g.set_param("GUID_OPTIONS", 8)
            hover = {"thr": 0.448}  # measured hover thrust (measure_timeout.py)
            st = Streamer(lambda: g.attitude_target(0, 0, 0, hover["thr"], type_mask=7), 80)
            r1 = g.set_mode("GUIDED_NOGPS")
            time.sleep(1.0)
            r2 = g.set_mode("BRAKE")
            st.stop()
            return {"nogps": r1, "brake": r2}
        run("BRAKE_from_GUIDED_NOGPS", brake_from_nogps, dur=30.0)
        run("ALT_HOLD", goto_mode("ALT_HOLD"))
        run("LOITER", goto_mode("LOITER"))

        # GCS heartbeat loss in GUIDED hover: stop our heartbeat (and everything else) for 15 s
        if not only or "GCS_heartbeat_loss" in only:
            log("== GCS_heartbeat_loss")
            ensure_hover(s, g, ALT, log)
            texts0 = len(g.texts)
            g.heartbeat_on = False
            rec = record(s, g, 15.0)
            g.heartbeat_on = True
            r = summarize(rec)
            r["texts"] = [t[4] for t in g.texts[texts0:] if t[1] == 1]
            res["tests"]["GCS_heartbeat_loss_GUIDED"] = r
            log(f"  {json.dumps(r)}")
        res["payload_events"] = {k: v for k, v in s.timings().items() if "payload" in k}
        res["statustext"] = [(round(t, 1), txt) for (t, sy, co, sev, txt) in g.texts if sy == 1]
        res["load_final"] = s.load
        res["vehicle_final"] = s.vehicle
        res["mode_names"] = {k: MODE_NAMES[k] for k in (2, 4, 5, 9, 17, 20)}
    g.close()
    with open(a.out, "w") as f:
        json.dump(res, f, indent=1, default=str)


if __name__ == "__main__":
    main()
