"""Write a tlog with pymavlink (MAVLink 2 and 1 frames, several senders), read it back
with pymavlink, and print the per-message counts pymavlink reports as one JSON line.

Usage: python scripts/replay_pymavlink_tlog.py OUT.tlog
Used by tests/suite/replay.rs (slung's reader must report the same counts).
"""
import json
import os
import struct
import sys

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import ardupilotmega as mav2  # noqa: E402
from pymavlink.dialects.v10 import ardupilotmega as mav1  # noqa: E402


def main(path):
    t0 = 1_700_000_000_000_000
    vehicle = mav2.MAVLink(None, srcSystem=1, srcComponent=1)
    mocap = mav2.MAVLink(None, srcSystem=200, srcComponent=1)
    load = mav2.MAVLink(None, srcSystem=200, srcComponent=2)
    gcs = mav2.MAVLink(None, srcSystem=255, srcComponent=190)
    old = mav1.MAVLink(None, srcSystem=7, srcComponent=1)
    with open(path, "wb") as f:

        def put(t_us, msg, link):
            f.write(struct.pack(">Q", t0 + t_us) + msg.pack(link))

        for k in range(400):  # 4 s at 100 Hz
            t = k * 10_000
            x = 0.5 * (k / 400.0)
            q = [1.0, 0.0, 0.0, 0.0]
            put(t, mocap.att_pos_mocap_encode(t0 + t, q, x, 0.0, -1.5), mocap)
            put(t + 100, load.att_pos_mocap_encode(t0 + t, q, x, 0.0, -0.5), load)
            if k % 2 == 0:
                put(t + 200, vehicle.attitude_encode(t // 1000, 0.0, 0.0, 0.0, 0.01, -0.02, 0.0), vehicle)
            if k % 100 == 0:
                put(t + 300, vehicle.heartbeat_encode(2, 12, 129, 6 << 16, 4, 3), vehicle)
                put(t + 400, old.heartbeat_encode(6, 8, 0, 0, 0, 3), old)
                put(t + 500, vehicle.statustext_encode(6, b"pymavlink test"), vehicle)
            if k % 8 == 0:
                put(t + 600, gcs.set_attitude_target_encode(t // 1000, 1, 1, 128, [1, 0, 0, 0], 0.01, 0.0, 0.0, 0.62), gcs)
            if k % 10 == 0:
                put(t + 700, vehicle.named_value_float_encode(t // 1000, b"swing_deg", 1.5), vehicle)
    counts = {}
    m = mavutil.mavlink_connection(path, dialect="ardupilotmega")
    while True:
        msg = m.recv_match()
        if msg is None:
            break
        if msg.get_type() == "BAD_DATA":
            continue
        counts[msg.get_type()] = counts.get(msg.get_type(), 0) + 1
    print(json.dumps(counts, sort_keys=True))


if __name__ == "__main__":
    main(sys.argv[1])
