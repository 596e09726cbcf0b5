#!/usr/bin/env python3
"""Print the golden MAVLink frames of tests/suite/link_golden.rs as Rust constants.

Every message slung sends or parses is encoded here by pymavlink (ardupilotmega dialect,
MAVLink 2; one MAVLink 1 frame for the v1 path) with a fixed sequence number, system id and
component id. The Rust test pastes this output verbatim, so it needs no Python at test time.

    .venv/bin/python scripts/golden_vectors.py > /tmp/golden.rs

Values are chosen exactly representable in f32 so both encoders agree bit for bit.
pymavlink 2.4.50's SET_ATTITUDE_TARGET has no `thrust_body` extension; we send it as zeros,
which MAVLink 2 truncates from the payload, so the frames are identical.
"""
import math
import os

os.environ["MAVLINK20"] = "1"  # must be set before pymavlink is imported

from pymavlink.dialects.v20 import ardupilotmega as m2  # noqa: E402
from pymavlink.dialects.v10 import ardupilotmega as m1  # noqa: E402

NAN = float("nan")
COV_UNKNOWN = [NAN] + [0.0] * 20


def frame(mod, sysid, compid, seq, build):
    mav = mod.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    mav.seq = seq
    msg = build(mav)
    return msg.pack(mav)


S = math.sqrt(0.5)

CASES = [
    # name, sysid, compid, seq, builder
    ("HEARTBEAT_GCS", 255, 190, 0, lambda m: m.heartbeat_encode(6, 8, 0, 0, 4, 3)),
    ("HEARTBEAT_PX4_OFFBOARD_ARMED", 1, 1, 17,
     lambda m: m.heartbeat_encode(2, 12, 129, 6 << 16, 4, 3)),
    ("HEARTBEAT_ARDUPILOT_GUIDED_NOGPS", 1, 1, 42,
     lambda m: m.heartbeat_encode(2, 3, 1, 20, 3, 3)),
    ("SET_ATTITUDE_TARGET_RATES", 255, 190, 5,
     lambda m: m.set_attitude_target_encode(12345, 1, 1, 128, [1.0, 0.0, 0.0, 0.0],
                                            0.25, -0.5, 0.125, 0.75)),
    ("COMMAND_LONG_ARM", 255, 190, 6,
     lambda m: m.command_long_encode(1, 1, 400, 0, 1.0, 0, 0, 0, 0, 0, 0)),
    ("COMMAND_LONG_DISARM", 255, 190, 7,
     lambda m: m.command_long_encode(1, 1, 400, 0, 0.0, 0, 0, 0, 0, 0, 0)),
    ("COMMAND_LONG_PX4_OFFBOARD", 255, 190, 8,
     lambda m: m.command_long_encode(1, 1, 176, 0, 1.0, 6.0, 0, 0, 0, 0, 0)),
    ("COMMAND_LONG_ARDUPILOT_GUIDED_NOGPS", 255, 190, 9,
     lambda m: m.command_long_encode(1, 1, 176, 0, 1.0, 20.0, 0, 0, 0, 0, 0)),
    ("COMMAND_LONG_SET_MESSAGE_INTERVAL", 255, 190, 10,
     lambda m: m.command_long_encode(1, 1, 511, 0, 32.0, 20000.0, 0, 0, 0, 0, 0)),
    ("COMMAND_LONG_REQUEST_MESSAGE", 255, 190, 11,
     lambda m: m.command_long_encode(1, 1, 512, 0, 148.0, 0, 0, 0, 0, 0, 0)),
    ("PARAM_REQUEST_READ_GUID_OPTIONS", 255, 190, 12,
     lambda m: m.param_request_read_encode(1, 1, b"GUID_OPTIONS", -1)),
    ("NAMED_VALUE_FLOAT_SWING", 255, 190, 13,
     lambda m: m.named_value_float_encode(1000, b"swing", 0.25)),
    # Forwarded mocap: estimator_type VISION (2), which PX4's EKF2 fuses (MOCAP, 6, it
    # does not read).
    ("ODOMETRY_VISION", 255, 190, 14,
     lambda m: m.odometry_encode(1234567, 1, 1, 1.5, -2.0, -1.25, [0.5, 0.5, 0.5, 0.5],
                                 0.25, 0.0, -0.5, NAN, NAN, NAN, COV_UNKNOWN, COV_UNKNOWN,
                                 0, 2, 100)),
    ("VISION_POSITION_ESTIMATE_YAW90", 255, 190, 15,
     lambda m: m.vision_position_estimate_encode(1234567, 1.5, -2.0, -1.25, 0.0, 0.0,
                                                 math.pi / 2, COV_UNKNOWN, 0)),
    ("POSITION_TARGET_LOCAL_NED_REF", 255, 190, 16,
     lambda m: m.position_target_local_ned_encode(5000, 1, 2048, 1.0, 2.0, -3.0, 0.5, 0.0,
                                                  -0.25, 0.0, 0.0, 0.125, 0.5, 0.0)),
    ("ATT_POS_MOCAP_VEHICLE", 200, 1, 100,
     lambda m: m.att_pos_mocap_encode(987654321, [S, 0.0, 0.0, S], 1.25, -0.5, -2.0,
                                      COV_UNKNOWN)),
    ("ATT_POS_MOCAP_LOAD", 200, 2, 101,
     lambda m: m.att_pos_mocap_encode(987654321, [1.0, 0.0, 0.0, 0.0], 1.25, -0.5, -0.75,
                                      COV_UNKNOWN)),
    ("COMMAND_ACK_TEMP_REJECTED", 1, 1, 18,
     lambda m: m.command_ack_encode(176, 1, 0, 0, 255, 190)),
    ("COMMAND_ACK_ACCEPTED", 1, 1, 19,
     lambda m: m.command_ack_encode(400, 0, 0, 0, 255, 190)),
    ("ATTITUDE_SAMPLE", 1, 1, 20,
     lambda m: m.attitude_encode(2000, 0.125, -0.25, 1.5, 0.5, -0.125, 0.0625)),
    ("LOCAL_POSITION_NED_SAMPLE", 1, 1, 21,
     lambda m: m.local_position_ned_encode(2000, 1.0, 2.0, -3.0, 0.5, -0.5, 0.25)),
    ("SYS_STATUS_SAMPLE", 1, 1, 22,
     lambda m: m.sys_status_encode(35843, 35843, 35843, 0, 16800, 1250, 75, 0, 0, 0, 0, 0,
                                   0, 0, 0, 0)),
    ("PARAM_VALUE_GUID_OPTIONS", 1, 1, 23,
     lambda m: m.param_value_encode(b"GUID_OPTIONS", 8.0, 6, 1000, 42)),
    ("AUTOPILOT_VERSION_SAMPLE", 1, 1, 24,
     lambda m: m.autopilot_version_encode(139328, 0x010D0000, 0, 0, 0, [0] * 8, [0] * 8,
                                          [0] * 8, 0, 0, 0x0102030405060708, [0] * 18)),
    # ArduPilot GUIDED targets: a position hold (velocity, acceleration, yaw and yaw rate
    # ignored: 3576) and a velocity with a heading (position, acceleration, yaw rate
    # ignored: 2503), LOCAL_NED.
    ("SET_POSITION_TARGET_LOCAL_NED_POSITION", 255, 190, 25,
     lambda m: m.set_position_target_local_ned_encode(3000, 1, 1, 1, 3576, 1.5, -2.0, -1.25,
                                                      0, 0, 0, 0, 0, 0, 0, 0)),
    ("SET_POSITION_TARGET_LOCAL_NED_VELOCITY", 255, 190, 26,
     lambda m: m.set_position_target_local_ned_encode(3000, 1, 1, 1, 2503, 0, 0, 0,
                                                      0.5, -0.25, 0.125, 0, 0, 0, 0.5, 0)),
    # ArduPilot's older telemetry request, slung's fallback: EXTRA1 (ATTITUDE) at 50 Hz.
    ("REQUEST_DATA_STREAM_EXTRA1", 255, 190, 27,
     lambda m: m.request_data_stream_encode(1, 1, 10, 50, 1)),
    # The lockstep handshake (src/link/lockstep.rs): the SITL's marker for plant time
    # 12.3875 s, and fly's reply to it (both broadcast: target 0/0, the MAVLink 2
    # extension fields, truncated; pymavlink 2.4.50's TIMESYNC has no target fields).
    ("TIMESYNC_LOCKSTEP_MARKER", 1, 1, 28,
     lambda m: m.timesync_encode(0, 12387500000)),
    ("TIMESYNC_LOCKSTEP_REPLY", 255, 190, 29,
     lambda m: m.timesync_encode(12387500000, 12387500000)),
    # A payload's own telemetry (ArduPilot's SIM_SLUP: system 2, component 35) and the
    # autopilot's local origin, as GPS_GLOBAL_ORIGIN and as HOME_POSITION (issue 15).
    ("GLOBAL_POSITION_INT_PAYLOAD", 2, 35, 30,
     lambda m: m.global_position_int_encode(12300, -353632610, 1491652300, 585250, 1250,
                                            12, -34, 5, 65535)),
    ("GPS_GLOBAL_ORIGIN_SAMPLE", 1, 1, 31,
     lambda m: m.gps_global_origin_encode(-353632610, 1491652300, 584000, 12300000)),
    ("HOME_POSITION_SAMPLE", 1, 1, 32,
     lambda m: m.home_position_encode(-353632610, 1491652300, 584000, 1.5, -2.0, 0.25,
                                      [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, 12300000)),
    # The autopilot's accelerometer (issue 15's observer): PX4's HIGHRES_IMU (m/s²,
    # xacc|yacc|zacc updated) and ArduPilot's SCALED_IMU (mG: 51, -25, -994 for 0.5,
    # -0.25, -9.75 m/s²), the accelerometer fields only.
    ("HIGHRES_IMU_SAMPLE", 1, 1, 33,
     lambda m: m.highres_imu_encode(12345678, 0.5, -0.25, -9.75, 0, 0, 0, 0, 0, 0, 0, 0, 0,
                                    0, 7)),
    ("SCALED_IMU_SAMPLE", 1, 1, 34,
     lambda m: m.scaled_imu_encode(12345, 51, -25, -994, 0, 0, 0, 0, 0, 0)),
]


def main():
    print("// Generated by scripts/golden_vectors.py (pymavlink, ardupilotmega, MAVLink 2).")
    for name, sysid, compid, seq, build in CASES:
        buf = frame(m2, sysid, compid, seq, build)
        print(f'const {name}: &str = "{buf.hex()}";')
    v1 = frame(m1, 1, 1, 3, lambda m: m.heartbeat_encode(2, 12, 129, 6 << 16, 4, 3))
    print("// MAVLink 1 (pymavlink v10 dialect).")
    print(f'const HEARTBEAT_PX4_V1: &str = "{v1.hex()}";')


if __name__ == "__main__":
    main()
