"""A MAVLink 2 peer in another process for tests/system/security.rs: pymavlink sends
SET_ATTITUDE_TARGET streams and an OFFBOARD request to a SITL that requires signing,
first unsigned, then signed with a wrong key, then signed with the right key; then it
replays its last signed frame byte for byte. It prints what it sent and every COMMAND_ACK
it received (pymavlink drops frames whose signature does not verify under the key, so an
ACK here means the SITL's signatures verified).

usage: signing_peer.py PORT KEY_HEX WRONG_KEY_HEX LINK_ID
"""

import os
import sys
import time

os.environ["MAVLINK20"] = "1"  # must be set before pymavlink is imported
from pymavlink import mavutil  # noqa: E402

port = int(sys.argv[1])
key = bytes.fromhex(sys.argv[2])
wrong = bytes.fromhex(sys.argv[3])
link_id = int(sys.argv[4])

conn = mavutil.mavlink_connection(
    f"udpout:127.0.0.1:{port}", source_system=255, source_component=190, dialect="ardupilotmega"
)
mav = conn.mav

SETPOINTS_BEFORE_MODE = 75  # 1.5 s at 50 Hz: longer than PX4's 1 s pre-stream
SETPOINTS_AFTER_MODE = 50
HOVER = 0.7918  # (m_F + m_L) g / 14 N


def now_ts():
    """Signing timestamp now: 10 µs units since 2015-01-01."""
    return int((time.time() - 1420070400) * 100_000)


def pump(seconds):
    """Sleep `seconds` while reading what arrives (the SITL's telemetry would overflow the
    socket buffer otherwise); print each COMMAND_ACK."""
    end = time.time() + seconds
    while True:
        m = conn.recv_match(blocking=False)
        while m is not None:
            if m.get_type() == "COMMAND_ACK":
                print(f"ACK {m.command} {m.result}", flush=True)
            m = conn.recv_match(blocking=False)
        if time.time() >= end:
            return
        time.sleep(0.002)


def setpoint(yaw_rate):
    # type_mask 128: ATTITUDE_IGNORE (rates and thrust used).
    msg = mav.set_attitude_target_encode(0, 1, 1, 128, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, yaw_rate, HOVER)
    mav.send(msg)
    return msg


def offboard():
    # MAV_CMD_DO_SET_MODE (176): custom mode enabled (1), PX4 main mode OFFBOARD (6).
    mav.command_long_send(1, 1, 176, 0, 1, 6, 0, 0, 0, 0, 0)


def phase(name, yaw_rate, after_mode=0):
    for _ in range(SETPOINTS_BEFORE_MODE):
        setpoint(yaw_rate)
        pump(0.02)
    offboard()
    last = None
    for _ in range(after_mode):
        last = setpoint(yaw_rate)
        pump(0.02)
    print(f"SENT {name} {SETPOINTS_BEFORE_MODE + 1 + after_mode}", flush=True)
    return last


# A: unsigned.
phase("unsigned", -0.5)
pump(0.3)
# B: signed with the wrong key.
conn.setup_signing(wrong, sign_outgoing=True, link_id=link_id, initial_timestamp=now_ts())
phase("wrong_key", -0.7)
pump(0.3)
# C: signed with the right key: obeyed.
conn.setup_signing(key, sign_outgoing=True, link_id=link_id, initial_timestamp=now_ts())
last = phase("signed", 0.2, SETPOINTS_AFTER_MODE)
# D: replay the last signed frame, byte for byte.
buf = last.get_msgbuf()
for _ in range(10):
    conn.write(buf)
    pump(0.01)
print("SENT replay 10", flush=True)
pump(0.5)
