#!/usr/bin/env python3
"""pymavlink side of the tlog cross-checks in tests/suite/link_tlog.rs.

    tlog_pymavlink.py write PATH   write a tlog with pymavlink (MAVLink 2, ardupilotmega,
                                   plus one MAVLink 1 packet), the way MAVProxy does:
                                   8-byte big-endian µs timestamp, then msg.get_msgbuf()
    tlog_pymavlink.py read PATH    read a tlog with mavutil.mavlink_connection

Both print one JSON object: {"counts": {MSG_NAME: n, ...}, "bad_data": n, "first_us": t}.
"""
import json
import os
import struct
import sys

os.environ["MAVLINK20"] = "1"  # before importing pymavlink

from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import ardupilotmega as m2  # noqa: E402
from pymavlink.dialects.v10 import ardupilotmega as m1  # noqa: E402

T0_US = 1_700_000_000_000_000


def write(path):
    gcs = m2.MAVLink(None, srcSystem=255, srcComponent=190)
    fc = m2.MAVLink(None, srcSystem=1, srcComponent=1)
    mocap = m2.MAVLink(None, srcSystem=200, srcComponent=1)
    v1 = m1.MAVLink(None, srcSystem=1, srcComponent=1)
    counts = {}
    t = T0_US
    with open(path, "wb") as f:
        def put(mav, msg):
            nonlocal t
            buf = msg.pack(mav)
            mav.seq = (mav.seq + 1) % 256
            f.write(struct.pack(">Q", t) + buf)
            t += 12_500
            counts[msg.get_type()] = counts.get(msg.get_type(), 0) + 1

        for i in range(200):
            if i % 50 == 0:
                put(fc, fc.heartbeat_encode(2, 12, 129, 6 << 16, 4, 3))
                put(gcs, gcs.heartbeat_encode(6, 8, 0, 0, 4, 3))
            put(mocap, mocap.att_pos_mocap_encode(i * 12_500, [1, 0, 0, 0], 0.01 * i, 0, -1.0))
            put(gcs, gcs.set_attitude_target_encode(i, 1, 1, 128, [1, 0, 0, 0], 0.0, 0.1, 0.0, 0.79))
            if i % 4 == 0:
                put(fc, fc.attitude_encode(i, 0.01, -0.02, 0.5, 0.0, 0.0, 0.0))
                put(fc, fc.local_position_ned_encode(i, 0.01 * i, 0, -1.0, 0.1, 0, 0))
            if i % 20 == 0:
                put(gcs, gcs.named_value_float_encode(i, b"swing", 0.05))
        put(v1, v1.heartbeat_encode(2, 12, 129, 6 << 16, 4, 3))
    print(json.dumps({"counts": counts, "bad_data": 0, "first_us": T0_US}))


def read(path):
    mlog = mavutil.mavlink_connection(path, dialect="ardupilotmega")
    counts = {}
    bad = 0
    first = None
    while True:
        msg = mlog.recv_match()
        if msg is None:
            break
        t = msg.get_type()
        if t == "BAD_DATA":
            bad += 1
            continue
        if first is None:
            first = int(round(msg._timestamp * 1e6))
        counts[t] = counts.get(t, 0) + 1
    print(json.dumps({"counts": counts, "bad_data": bad, "first_us": first}))


if __name__ == "__main__":
    {"write": write, "read": read}[sys.argv[1]](sys.argv[2])
