#!/usr/bin/env python3
"""Measure (C) telemetry rates on the --serial1 UDP link, (D) parameter defaults and types,
(E) the payload's traffic as seen on serial1, (F) start-up timings and arming refusals.

    MAVLINK20=1 .venv/bin/python scripts/ardupilot/measure_link.py [--out /tmp/ap/link.json]

One SITL run of about 2.5 minutes, vehicle on the ground the whole time.  A GCS (system 255,
component 190) listens on udpin:127.0.0.1:14551 where the SITL's serial1 sends.
"""
import argparse
import collections
import json
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from sitl import Sitl, Gcs, mav, PARAM_TYPES  # noqa: E402

D_PARAMS = ["ATC_ANGLE_BOOST", "MOT_BAT_VOLT_MAX", "MOT_BAT_VOLT_MIN", "MOT_THST_HOVER", "MOT_THST_EXPO",
            "MOT_SPIN_MIN", "MOT_SPIN_MAX", "MOT_SPIN_ARM", "MOT_HOVER_LEARN", "GUID_TIMEOUT", "GUID_OPTIONS",
            "FS_GCS_ENABLE", "FS_GCS_TIMEOUT", "FS_THR_ENABLE", "FS_THR_VALUE", "FS_OPTIONS", "ARMING_CHECK",
            "MAV_GCS_SYSID", "SERIAL1_PROTOCOL", "SERIAL1_BAUD", "SERIAL0_BAUD", "SERIAL2_PROTOCOL",
            "SIM_SLUP_SYSID", "SIM_SLUP_WEIGHT", "SIM_SLUP_LINELEN", "SIM_SLUP_DRAG", "TERRAIN_ENABLE",
            "BATT_MONITOR", "MOT_BAT_CURR_MAX", "PILOT_THR_BHV", "RC_OPTIONS", "MOT_THST_HOVER", "ANGLE_MAX",
            "PSC_ACCZ_P", "WPNAV_SPEED_DN", "PILOT_SPEED_DN", "LAND_SPEED", "DISARM_DELAY", "BRD_SAFETY_DEFLT"]


def rates(g, window):
    """{(sys, comp, type): msgs/s} over `window` seconds from now."""
    c0 = collections.Counter(g.counts)
    time.sleep(window)
    c1 = collections.Counter(g.counts)
    return {f"{k[0]}/{k[1]}/{k[2]}": round((c1[k] - c0.get(k, 0)) / window, 2) for k in c1 if c1[k] - c0.get(k, 0) > 0}


def total(r, sysid=None):
    return round(sum(v for k, v in r.items() if sysid is None or k.startswith(f"{sysid}/")), 1)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default="/tmp/ap/link.json")
    ap.add_argument("--port", type=int, default=14551)
    a = ap.parse_args()
    os.makedirs(os.path.dirname(a.out), exist_ok=True)
    res = {}
    g = Gcs(a.port)  # listen first so nothing sent by serial1 is missed
    with Sitl(udp_port=a.port, log_path=a.out.replace(".json", ".jsonl"), quiet=True) as s:
        g.wait_heartbeat(30)
        res["t_first_serial1_heartbeat"] = round(s.now(), 2)
        # --- F: try to arm (GUIDED_NOGPS, then GUIDED) every 3 s until accepted; collect PreArm texts
        health = []
        arm_results = []
        t_arm = None
        sysst_seen = 0
        while s.now() < 100:
            ss = g.last.get("SYS_STATUS")
            if ss is not None and ss is not sysst_seen:
                sysst_seen = ss
                health.append({"t": round(s.now(), 1), "present": hex(ss.onboard_control_sensors_present),
                               "enabled": hex(ss.onboard_control_sensors_enabled),
                               "health": hex(ss.onboard_control_sensors_health),
                               "prearm_ok": bool(ss.onboard_control_sensors_health & mav.MAV_SYS_STATUS_PREARM_CHECK)})
            mode = "GUIDED_NOGPS" if s.now() < 60 else "GUIDED"
            if g.mode != {"GUIDED_NOGPS": 20, "GUIDED": 4}[mode]:
                g.set_mode(mode)
            r = g.arm(True)
            arm_results.append((round(s.now(), 1), mode, r))
            if r == mav.MAV_RESULT_ACCEPTED:
                t_arm = s.now()
                g.wait(lambda: g.armed, 3)
                res["arm_accepted"] = {"t": round(t_arm, 2), "mode": mode, "armed_in_heartbeat": g.armed}
                time.sleep(1)
                res["disarm_result"] = g.arm(False)
                g.wait(lambda: not g.armed, 3)
                break
            time.sleep(3)
        res["arm_attempts"] = arm_results
        res["sys_status_samples"] = health[::3] + health[-1:]
        res["events"] = s.timings()
        res["statustext_serial1"] = [(round(t, 1), sy, co, sev, txt) for (t, sy, co, sev, txt) in g.texts]
        # prearm bit over time from the 5760 side is not needed; serial1 SYS_STATUS is above
        # --- D: parameter defaults and types (read on serial1)
        pv = {}
        for n in D_PARAMS:
            v = g.get_param(n)
            pv[n] = None if v is None else {"value": v[0], "type": PARAM_TYPES.get(v[1], v[1])}
        res["params"] = pv
        # stream-rate parameters of serial1
        names = {}
        g.send(mav.MAVLink_param_request_list_message(1, 1))
        t_end = time.monotonic() + 25
        last_n = -1
        while time.monotonic() < t_end:
            time.sleep(2)
            n = len(g.params)
            if n == last_n:
                break
            last_n = n
        for k, v in g.params.items():
            names[k] = v[0]
        res["param_count"] = len(names)
        res["stream_params"] = {k: v for k, v in sorted(names.items())
                                if k.startswith(("SR0_", "SR1_", "SR2_", "MAV1_", "MAV2_", "MAV3_", "MAV_"))
                                or k.startswith(("SERIAL1", "SERIAL0"))}
        # --- C: default rates on serial1 (after the EKF is ready)
        s.wait_ekf(60)
        res["rates_default"] = r0 = rates(g, 10)
        res["rates_default_total"] = {"all": total(r0), "sys1": total(r0, 1), "sys2": total(r0, 2)}
        # REQUEST_DATA_STREAM fallback: all streams at 10 Hz, then EXTRA1 (ATTITUDE) at 50 Hz
        g.send(mav.MAVLink_request_data_stream_message(1, 1, mav.MAV_DATA_STREAM_ALL, 10, 1))
        time.sleep(2)
        res["rates_request_data_stream_all_10"] = rates(g, 5)
        g.send(mav.MAVLink_request_data_stream_message(1, 1, mav.MAV_DATA_STREAM_EXTRA1, 50, 1))
        time.sleep(2)
        res["rates_request_data_stream_extra1_50"] = rates(g, 5)
        # back to the defaults-ish: all streams at 0 except what we ask by interval
        g.send(mav.MAVLink_request_data_stream_message(1, 1, mav.MAV_DATA_STREAM_ALL, 0, 1))
        time.sleep(1)
        res["rates_after_rds_all_0"] = rates(g, 3)
        # SET_MESSAGE_INTERVAL
        req = [(mav.MAVLINK_MSG_ID_ATTITUDE, 50), (mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 30),
               (mav.MAVLINK_MSG_ID_HIGHRES_IMU, 50), (mav.MAVLINK_MSG_ID_SCALED_IMU, 50),
               (mav.MAVLINK_MSG_ID_RAW_IMU, 50), (mav.MAVLINK_MSG_ID_EKF_STATUS_REPORT, 5),
               (mav.MAVLINK_MSG_ID_HEARTBEAT, 2)]
        acks = {}
        for mid, hz in req:
            acks[mid] = g.set_message_interval(mid, hz)
        res["set_message_interval_acks"] = {str(k): v for k, v in acks.items()}
        time.sleep(2)
        res["rates_set_message_interval"] = rates(g, 8)
        # GET_MESSAGE_INTERVAL replies (MESSAGE_INTERVAL) for ATTITUDE
        # max ATTITUDE rate: alone (other requested streams off), then 100/200/400 Hz
        for mid, _ in req[1:5]:
            g.set_message_interval(mid, 0)  # 0 = default rate; -1 = off
        for mid, _ in req[1:5]:
            g.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, mid, -1)
        for hz in (100, 200, 400):
            ack = g.set_message_interval(mav.MAVLINK_MSG_ID_ATTITUDE, hz)
            time.sleep(1.5)
            r = rates(g, 5)
            res[f"rates_attitude_{hz}"] = {"ack": ack, "ATTITUDE": r.get("1/1/ATTITUDE"), "total_sys1": total(r, 1)}
        # with 400 Hz requested, raise SERIAL1_BAUD (bandwidth budget) to 921 and re-measure
        res["serial1_baud_921"] = g.set_param("SERIAL1_BAUD", 921)[0]
        time.sleep(2)
        r = rates(g, 5)
        res["rates_attitude_400_baud921"] = {"ATTITUDE": r.get("1/1/ATTITUDE"), "total_sys1": total(r, 1)}
        # --- E: payload traffic on serial1
        res["payload_messages_serial1"] = {k: v for k, v in r0.items() if k.startswith("2/")}
        res["payload_messages_5760"] = {f"{k[0]}/{k[1]}/{k[2]}": n for k, n in s.counts.items() if k[0] == 2}
        res["payload_truth_at_rest"] = s.load
        res["vehicle_truth_at_rest"] = s.vehicle
        res["origin"] = s.origin
        res["terrain_answered"] = s.terrain_answered
        res["events"] = s.timings()
    g.close()
    with open(a.out, "w") as f:
        json.dump(res, f, indent=1, default=str)
    print(json.dumps(res, indent=1, default=str))


if __name__ == "__main__":
    main()
