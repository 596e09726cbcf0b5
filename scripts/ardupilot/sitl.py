#!/usr/bin/env python3
"""ArduCopter SITL test harness for slung (module + CLI).

Run:  MAVLINK20=1 .venv/bin/python scripts/ardupilot/sitl.py [options]

What it does (see FINDINGS.md next to this file for what was measured with it):

1. Starts /work/shared/ardupilot/arducopter in a fresh temporary directory (frame-paper.json
   copied there as frame.json; `--model quad:frame.json -w --defaults copter.parm -I0
   --speedup N --serial1 udpclient:127.0.0.1:PORT`; N = --speedup, default 1).  This process stays the SITL's parent
   for the whole run (the SITL exits silently when its parent dies).  The SITL is killed on
   normal exit, on SIGTERM/SIGINT, and (Linux PR_SET_PDEATHSIG = SIGKILL) if this process is
   killed outright.  With --die-with-parent (CLI default) the harness itself gets SIGTERM
   when *its* parent dies, so a crashed test runner does not leave a SITL behind.
2. Connects to TCP 5760 (SERIAL0; the simulation does not run until a client connects) as
   system 246, component 190 (NOT 255, so that this link never counts as "the GCS" for
   ArduPilot's GCS failsafe, which watches SYSID_MYGCS = 255), and answers every
   TERRAIN_REQUEST with TERRAIN_DATA for flat ground at --terrain-alt (default 584 m, the
   default home's altitude).  The simulated slung payload needs terrain for its
   landed/lift-off logic.
3. Sets parameters with PARAM_SET and verifies each against the PARAM_VALUE echo
   (--param NAME=VALUE, repeatable, applied in order after the defaults
   SIM_SLUP_ENABLE=1, SIM_SLUP_WEIGHT=0.2, SIM_SLUP_LINELEN=1.0, GUID_OPTIONS=8; the SIM_SLUP_*
   parameters other than ENABLE are hidden until ENABLE=1 and are retried until they appear).
4. Waits for the EKF (EKF_STATUS_REPORT flags containing 0x33f's required bits and not
   const-pos mode, or the "EKF3 IMU0 is using GPS" STATUSTEXT, or LOCAL_POSITION_NED), and
   prints when each of the three happened, in seconds since the SITL process started.
5. Test-only mocap source.  From the SITL truth it sends ATT_POS_MOCAP over UDP to
   --mocap HOST:PORT (slung's `--mocap udpin:0.0.0.0:PORT`):
     * vehicle: system 200, component 1, from SIM_STATE (ardupilotmega dialect; requested at
       --vehicle-hz, default 50 Hz, with SET_MESSAGE_INTERVAL on the 5760 link): position
       from lat_int/lon_int (1e-7 deg, int32; NOT the float `lat`/`lon` fields, which carry
       deg*1e7 in a float32 and are quantised to ~0.3 m) and `alt` (m AMSL, float32); the
       quaternion q1..q4 = (w, x, y, z) rotating body FRD vectors into NED (ArduPilot's
       convention, the same as slung's).
     * load: system 200, component 2, identity quaternion (1, 0, 0, 0), from the payload's
       own GLOBAL_POSITION_INT (system SIM_SLUP_SYSID = 2, component 35), which it sends
       every 100 ms (10 Hz) and ArduPilot routes to 5760.  Its alt is in mm but only
       cm-resolved (ArduPilot builds it from an altitude in cm).
   Frame, exactly: local NED, metres, x north, y east, z down.  Origin: the vehicle's first
   valid SIM_STATE position (lat_int, lon_int, alt), i.e. where the vehicle stands on the
   ground at start (the SITL's home), or --origin LAT,LON,ALT.  Conversion: ArduPilot's own
   flat-earth ("Location::offset") approximation around the origin,
       x = (lat - lat0) * 1e-7 deg * LOCATION_SCALING_FACTOR,
       y = (lon - lon0) * 1e-7 deg * LOCATION_SCALING_FACTOR * cos(lat0),
       z = -(alt - alt0),
   with LOCATION_SCALING_FACTOR = 0.011131884502145034 m per 1e-7 deg (R = 6378100 m),
   the same constants the SITL used to turn its NED positions into lat/lon, so the
   round trip is exact to the 1e-7 deg (about 1.1 cm north, 0.9 cm east) quantisation.
   time_usec: the SITL's own boot clock (AP_HAL::micros, 1 ms resolution) at which the
   sample was true:
     * load: its GLOBAL_POSITION_INT.time_boot_ms, which the payload sim stamps with
       AP_HAL::millis() of the same SITL process at the instant the position was computed;
     * vehicle: SIM_STATE has no time field, so the harness also requests ATTITUDE at the
       same interval; ArduPilot puts messages with equal intervals in the same deferred
       "bucket" and sends them in the same scheduler pass, so the time_boot_ms of the
       ATTITUDE that arrived with it (within --pair-window, default 4 ms, of arrival) dates
       the SIM_STATE.  Without such a partner the stamp is the harness arrival time mapped
       onto the boot clock by the smallest (arrival - time_boot_ms) offset seen so far
       (ATTITUDE, payload GLOBAL_POSITION_INT, SYSTEM_TIME), flagged "src": "arrival".
   Both bodies are therefore on one clock (the SITL's), which is what slung's mocap
   mapping needs (it maps stamps onto its own clock by the smallest stamp-to-arrival
   delay); over TCP loopback at --speedup 1 the true latency is well below 1 ms.
6. SIGUSR1 drops the load's mocap for 2 s (a dropout, for slung's stale-mocap failsafe);
   logged as "drop".
7. Runs until SIGTERM/SIGINT or --duration, writing a JSON-lines log (--log): one object per
   line with "t" (harness monotonic s since SITL start), "tb" (SITL boot s) and "k" (kind):
     veh   {ned, vned, rpy, q, src}       vehicle truth (SIM_STATE)
     load  {ned, vned, relalt}            payload truth (its GLOBAL_POSITION_INT)
     hb    {sys, comp, mode, mode_name, armed, status}   on change of mode/armed
     text  {sys, comp, sev, text}         STATUSTEXT
     ekf   {flags}                        on change
     param {name, value, type}            PARAM_VALUE seen on 5760
     info  {...}                          origin, timings, events

API:  from sitl import Sitl, Gcs
      with Sitl(udp_port=14551, mocap=("127.0.0.1", 14550), log_path="run.jsonl") as s:
          s.wait_ekf()                      # -> seconds since start
          s.set_params({"GUID_TIMEOUT": 0.5})
          s.vehicle / s.load                # latest truth dicts (see "veh"/"load" above)
          g = Gcs(14551); g.wait_heartbeat(); g.set_mode("GUIDED"); g.arm(); ...
"""

import argparse
import collections
import ctypes
import json
import math
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import ardupilotmega as mav  # noqa: E402

AP_DIR = os.environ.get("ARDUPILOT_DIR", "/work/shared/ardupilot")
LOCATION_SCALING_FACTOR = 0.011131884502145034  # m per 1e-7 deg, ArduPilot's AP_Common/Location
EKF_READY_BITS = 0x33F & ~0x20  # attitude, vel h/v, pos h rel/abs, pos v abs, pred h rel/abs
EKF_CONST_POS_MODE = 0x80
MODE_NAMES = mavutil.mode_mapping_acm
MODE_NUMBERS = {v: k for k, v in MODE_NAMES.items()}
PARAM_TYPES = {1: "UINT8", 2: "INT8", 3: "UINT16", 4: "INT16", 5: "UINT32", 6: "INT32",
               7: "UINT64", 8: "INT64", 9: "REAL32", 10: "REAL64"}
DEFAULT_PARAMS = [("SIM_SLUP_ENABLE", 1), ("SIM_SLUP_WEIGHT", 0.2), ("SIM_SLUP_LINELEN", 1.0),
                  ("GUID_OPTIONS", 8)]

_PR_SET_PDEATHSIG = 1


def _pdeathsig(sig):
    """Ask Linux to send `sig` to the calling process when its parent (thread) dies."""
    try:
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, int(sig), 0, 0, 0)
    except OSError:
        pass


def _child_setup():
    os.setpgrp()  # own process group: a Ctrl-C in the terminal reaches only the harness
    _pdeathsig(signal.SIGKILL)


class Sitl:
    """One ArduCopter SITL, its 5760 link, the terrain server, the mocap source and the log."""

    def __init__(self, udp_port=14551, mocap=None, log_path=None, params=None,
                 default_params=True, vehicle_hz=50.0, terrain_alt=584.0, origin=None,
                 pair_window=0.004, speedup=1, keep_dir=False, quiet=False, extra_args=()):
        self.udp_port = udp_port
        self.mocap_addr = mocap
        self.vehicle_hz = vehicle_hz
        self.terrain_alt = terrain_alt
        self.origin = origin  # (lat_e7, lon_e7, alt_m) or None: first SIM_STATE
        self.pair_window = pair_window
        self.speedup = speedup
        self.keep_dir = keep_dir
        self.quiet = quiet
        self.extra_args = list(extra_args)
        self.params = (list(DEFAULT_PARAMS) if default_params else []) + list(params or [])
        self.proc = None
        self.dir = None
        self.conn = None
        self.t0 = None
        self._log = open(log_path, "w", buffering=1) if log_path else None
        self._log_lock = threading.Lock()
        self._send_lock = threading.Lock()
        self._stop = threading.Event()
        self._reader = None
        self._cv = threading.Condition()
        self.param_values = {}  # name -> (value, type, t)
        self.vehicle = None
        self.load = None
        self.heartbeats = {}  # (sys, comp) -> (custom_mode, armed, t)
        self.mode = None
        self.armed = None
        self.ekf_flags = None
        self.events = {}  # name -> t (first occurrence)
        self.texts = collections.deque(maxlen=500)
        self.counts = collections.Counter()  # (sys, comp, type) -> n on 5760
        self.acks = {}  # command -> MAV_RESULT of the last COMMAND_ACK on 5760
        self.terrain_answered = 0
        self._boot_offset = None  # min(arrival - time_boot) [s]
        self._last_att = None  # (arrival, time_boot_ms)
        self._mocap_sock = None
        self._mocap_mav = {}
        self.mocap_drop_until = {}  # comp -> harness time [s] until which its mocap is not sent
        self._callbacks = []

    # ------------------------------------------------------------------ lifecycle
    def __enter__(self):
        self.start()
        return self

    def __exit__(self, *exc):
        self.stop()
        return False

    def now(self):
        """Seconds since the SITL process was started (harness monotonic clock)."""
        return time.monotonic() - self.t0

    def log(self, kind, **kw):
        if self._log is None:
            return
        rec = {"t": round(self.now(), 4), "k": kind}
        rec.update(kw)
        with self._log_lock:
            self._log.write(json.dumps(rec, separators=(",", ":")) + "\n")

    def say(self, msg):
        if not self.quiet:
            print(f"[sitl {self.now():7.2f}s] {msg}", flush=True)

    def start(self):
        self.dir = tempfile.mkdtemp(prefix="slung-ardupilot-")
        shutil.copy(os.path.join(AP_DIR, "frame-paper.json"), os.path.join(self.dir, "frame.json"))
        cmd = [os.path.join(AP_DIR, "arducopter"), "--model", "quad:frame.json", "-w",
               "--defaults", os.path.join(AP_DIR, "copter.parm"), "-I0",
               "--speedup", f"{self.speedup:g}",
               "--serial1", f"udpclient:127.0.0.1:{self.udp_port}"] + self.extra_args
        self._out = open(os.path.join(self.dir, "arducopter.out"), "w")
        self.t0 = time.monotonic()
        self.proc = subprocess.Popen(cmd, cwd=self.dir, stdout=self._out, stderr=subprocess.STDOUT,
                                     stdin=subprocess.DEVNULL, preexec_fn=_child_setup)
        self.log("info", event="start", pid=self.proc.pid, dir=self.dir, cmd=cmd)
        self.say(f"arducopter pid {self.proc.pid} in {self.dir}")
        self._connect()
        self._reader = threading.Thread(target=self._read_loop, name="sitl-5760", daemon=True)
        self._reader.start()
        if self.mocap_addr:
            self._mocap_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            for comp in (1, 2):
                self._mocap_mav[comp] = mav.MAVLink(None, srcSystem=200, srcComponent=comp)
        # streams on 5760: truth at vehicle_hz, ATTITUDE in the same bucket, EKF status 2 Hz.
        # Requests sent before ArduPilot's GCS is up are lost, so a keeper thread re-sends
        # every request whose measured rate is below 80 % of the target.
        self.streams = {"SIM_STATE": (mav.MAVLINK_MSG_ID_SIM_STATE, self.vehicle_hz),
                        "ATTITUDE": (mav.MAVLINK_MSG_ID_ATTITUDE, self.vehicle_hz),
                        "EKF_STATUS_REPORT": (mav.MAVLINK_MSG_ID_EKF_STATUS_REPORT, 2.0),
                        "SYSTEM_TIME": (mav.MAVLINK_MSG_ID_SYSTEM_TIME, 1.0)}
        self.wait(lambda: self.mode is not None, 10)
        for msg_id, hz in self.streams.values():
            self.set_message_interval(msg_id, hz)
        # ArduPilot sends TERRAIN_REQUEST only on links where that message is scheduled (the
        # SITL's default stream rates are zero on 5760): ask for it, and check the ACK.
        for _ in range(5):
            if self.command_ack(mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_TERRAIN_REQUEST,
                                200_000) == mav.MAV_RESULT_ACCEPTED:
                break
        threading.Thread(target=self._stream_keeper, name="sitl-streams", daemon=True).start()
        self.set_params(self.params)

    def _stream_keeper(self, period=2.0):
        prev = {}
        while not self._stop.wait(period):
            for typ, (msg_id, hz) in self.streams.items():
                n = self.counts[(1, 1, typ)]
                if typ in prev and (n - prev[typ]) < 0.8 * hz * period:
                    self.set_message_interval(msg_id, hz)
                prev[typ] = n

    def stop(self):
        self._stop.set()
        if self._reader is not None:
            self._reader.join(1.0)  # quiet the reader before its socket goes away
        if self.proc is not None and self.proc.poll() is None:
            self.proc.kill()
            try:
                self.proc.wait(5)
            except subprocess.TimeoutExpired:
                pass
            self.say(f"arducopter pid {self.proc.pid} killed")
        if self.conn is not None:
            try:
                self.conn.close()
            except Exception:
                pass
        if self._log:
            self.log("info", event="stop")
            self._log.close()
            self._log = None
        if self.dir and not self.keep_dir:
            shutil.rmtree(self.dir, ignore_errors=True)

    def _connect(self):
        deadline = time.monotonic() + 20
        while True:
            if self.proc.poll() is not None:
                raise RuntimeError(f"arducopter exited with {self.proc.returncode}; see {self.dir}")
            try:
                self.conn = mavutil.mavlink_connection("tcp:127.0.0.1:5760", source_system=246,
                                                       source_component=190, dialect="ardupilotmega",
                                                       retries=0, reconnect_delay=0.1)
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise RuntimeError("TCP 5760 never accepted a connection")
                time.sleep(0.1)
        self.say("connected to TCP 5760")

    # ------------------------------------------------------------------ sending
    def send(self, msg):
        with self._send_lock:
            self.conn.mav.send(msg)

    def command_long(self, cmd, *p):
        p = list(p) + [0.0] * (7 - len(p))
        self.send(mav.MAVLink_command_long_message(1, 1, cmd, 0, *p))

    def command_ack(self, cmd, *p, timeout=2.0):
        """COMMAND_LONG, then wait for its COMMAND_ACK; returns the MAV_RESULT or None."""
        with self._cv:
            self.acks.pop(cmd, None)
        self.command_long(cmd, *p)
        return self.acks[cmd] if self.wait(lambda: cmd in self.acks, timeout) else None

    def set_message_interval(self, msg_id, hz):
        self.command_long(mav.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 1e6 / hz if hz > 0 else -1)

    def on_message(self, fn):
        """Register fn(sitl, msg, arrival_t) called from the reader thread for every message."""
        self._callbacks.append(fn)

    # ------------------------------------------------------------------ parameters
    def get_param(self, name, timeout=3.0, tries=3):
        for _ in range(tries):
            with self._cv:
                self.param_values.pop(name, None)
            self.send(mav.MAVLink_param_request_read_message(1, 1, name.encode(), -1))
            got = self.wait(lambda: name in self.param_values, timeout)
            if got:
                return self.param_values[name]
        return None

    def set_param(self, name, value, timeout=2.0, tries=10, ptype=mav.MAV_PARAM_TYPE_REAL32):
        """PARAM_SET, then wait for the PARAM_VALUE echo with the value; returns the echo."""
        for _ in range(tries):
            with self._cv:
                self.param_values.pop(name, None)
            self.send(mav.MAVLink_param_set_message(1, 1, name.encode(), float(value), ptype))
            ok = self.wait(lambda: name in self.param_values, timeout)
            if ok and math.isclose(self.param_values[name][0], float(value), rel_tol=1e-6, abs_tol=1e-6):
                self.say(f"param {name} = {self.param_values[name][0]:g} (verified)")
                return self.param_values[name]
            time.sleep(0.5)  # hidden parameter (not yet enabled) or lost packet: retry
        raise RuntimeError(f"parameter {name} = {value} was not confirmed")

    def set_params(self, items):
        if isinstance(items, dict):
            items = list(items.items())
        for name, value in items:
            self.set_param(name, value)

    # ------------------------------------------------------------------ waiting
    def wait(self, pred, timeout):
        deadline = time.monotonic() + timeout
        with self._cv:
            while not pred():
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._cv.wait(min(left, 0.1))
        return True

    def wait_ekf(self, timeout=120.0, need="flags"):
        """Wait until the EKF is ready; need = "flags" | "text" | "lpos" | "any".
        Prints progress every 5 s.  Returns seconds since the process started."""
        key = {"flags": "ekf_flags_ready", "text": "ekf_using_gps", "lpos": "local_position",
               "any": None}[need]
        deadline = time.monotonic() + timeout
        last = 0
        while True:
            ev = self.events
            done = (key in ev) if key else any(k in ev for k in ("ekf_flags_ready", "ekf_using_gps", "local_position"))
            if done:
                t = ev[key] if key else min(ev[k] for k in ("ekf_flags_ready", "ekf_using_gps", "local_position") if k in ev)
                self.say(f"EKF ready ({need}) at {t:.1f} s after start; events {self.timings()}")
                return t
            if time.monotonic() > deadline:
                raise TimeoutError(f"EKF not ready after {timeout} s; flags {self.ekf_flags}")
            if self.now() - last >= 5:
                last = self.now()
                f = self.ekf_flags
                self.say(f"waiting for EKF: flags {('0x%x' % f) if f is not None else '-'}, "
                         f"terrain answered {self.terrain_answered}")
            time.sleep(0.2)

    def timings(self):
        return {k: round(v, 2) for k, v in sorted(self.events.items(), key=lambda kv: kv[1])}

    def _event(self, name):
        if name not in self.events:
            self.events[name] = self.now()
            self.log("info", event=name)

    # ------------------------------------------------------------------ reading
    def _read_loop(self):
        while not self._stop.is_set():
            try:
                msg = self.conn.recv_match(blocking=True, timeout=0.2)
            except Exception as e:  # socket closed at stop
                if self._stop.is_set():
                    return
                self.say(f"5760 read error: {e}")
                time.sleep(0.1)
                continue
            if msg is None:
                continue
            arrival = self.now()
            try:
                self._handle(msg, arrival)
            except Exception as e:
                self.say(f"handler error on {msg.get_type()}: {e!r}")
            for fn in self._callbacks:
                try:
                    fn(self, msg, arrival)
                except Exception as e:
                    self.say(f"callback error: {e!r}")

    def _boot_sample(self, arrival, time_boot_ms):
        off = arrival - time_boot_ms / 1000.0
        if self._boot_offset is None or off < self._boot_offset:
            self._boot_offset = off

    def _handle(self, msg, arrival):
        typ = msg.get_type()
        if typ == "BAD_DATA":
            return
        sys_, comp = msg.get_srcSystem(), msg.get_srcComponent()
        self.counts[(sys_, comp, typ)] += 1
        if typ == "TERRAIN_REQUEST":
            self._answer_terrain(msg)
        elif typ == "SIM_STATE":
            self._vehicle_truth(msg, arrival)
        elif typ == "ATTITUDE" and sys_ == 1:
            self._last_att = (arrival, msg.time_boot_ms)
            self._boot_sample(arrival, msg.time_boot_ms)
        elif typ == "SYSTEM_TIME" and sys_ == 1:
            self._boot_sample(arrival, msg.time_boot_ms)
        elif typ == "GLOBAL_POSITION_INT" and comp == 35:
            self._load_truth(msg, arrival)
        elif typ == "HEARTBEAT":
            armed = bool(msg.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED)
            prev = self.heartbeats.get((sys_, comp))
            self.heartbeats[(sys_, comp)] = (msg.custom_mode, armed, arrival)
            if prev is None or prev[0] != msg.custom_mode or prev[1] != armed:
                self.log("hb", sys=sys_, comp=comp, mode=msg.custom_mode,
                         mode_name=MODE_NAMES.get(msg.custom_mode, str(msg.custom_mode)) if sys_ == 1 else None,
                         armed=armed, status=msg.system_status, type=msg.type, autopilot=msg.autopilot)
            if sys_ == 1 and comp == 1:
                with self._cv:
                    self.mode, self.armed = msg.custom_mode, armed
                    self._cv.notify_all()
        elif typ == "STATUSTEXT":
            text = msg.text
            self.texts.append((arrival, sys_, comp, msg.severity, text))
            self.log("text", sys=sys_, comp=comp, sev=msg.severity, text=text)
            if not self.quiet:
                self.say(f"STATUSTEXT {sys_}/{comp} sev{msg.severity}: {text}")
            if "is using GPS" in text:
                self._event("ekf_using_gps")
            if "ready to fly" in text.lower():
                self._event("text_ready_to_fly")
            if "SlungPayload: liftoff" in text:
                self._event("payload_liftoff")
            if "SlungPayload: landed" in text:
                self._event("payload_landed")
        elif typ == "EKF_STATUS_REPORT":
            if msg.flags != self.ekf_flags:
                self.log("ekf", flags=msg.flags)
                self.ekf_flags = msg.flags
            if (msg.flags & EKF_READY_BITS) == EKF_READY_BITS and not (msg.flags & EKF_CONST_POS_MODE):
                self._event("ekf_flags_ready")
        elif typ == "LOCAL_POSITION_NED" and sys_ == 1:
            self._event("local_position")
        elif typ == "PARAM_VALUE":
            name = msg.param_id
            with self._cv:
                self.param_values[name] = (msg.param_value, msg.param_type, arrival)
                self._cv.notify_all()
            self.log("param", name=name, value=msg.param_value, type=msg.param_type)
        elif typ == "COMMAND_ACK":
            with self._cv:
                self.acks[msg.command] = msg.result
                self._cv.notify_all()

    def _answer_terrain(self, m):
        alt = int(round(self.terrain_alt))
        for bit in range(56):
            if m.mask & (1 << bit):
                self.send(mav.MAVLink_terrain_data_message(m.lat, m.lon, m.grid_spacing, bit, [alt] * 16))
                self.terrain_answered += 1

    def _ned(self, lat_e7, lon_e7, alt_m):
        lat0, lon0, alt0 = self.origin
        x = (lat_e7 - lat0) * LOCATION_SCALING_FACTOR
        y = (lon_e7 - lon0) * LOCATION_SCALING_FACTOR * math.cos(math.radians(lat0 * 1e-7))
        return [x, y, -(alt_m - alt0)]

    def _vehicle_truth(self, m, arrival):
        if m.lat_int == 0 and m.lon_int == 0:
            return
        if self.origin is None:
            self.origin = (m.lat_int, m.lon_int, float(m.alt))
            self.log("info", event="origin", lat_e7=m.lat_int, lon_e7=m.lon_int, alt_m=float(m.alt),
                     frame="NED m, x north, y east, z down; origin = vehicle start point")
            self.say(f"origin lat {m.lat_int*1e-7:.7f} lon {m.lon_int*1e-7:.7f} alt {m.alt:.3f} m")
        if self._last_att is not None and abs(arrival - self._last_att[0]) <= self.pair_window:
            tb, src = self._last_att[1] / 1000.0, "att"
        elif self._boot_offset is not None:
            tb, src = arrival - self._boot_offset, "arrival"
        else:
            return
        ned = self._ned(m.lat_int, m.lon_int, m.alt)
        q = [m.q1, m.q2, m.q3, m.q4]
        v = {"tb": tb, "t": arrival, "ned": ned, "vned": [m.vn, m.ve, m.vd],
             "rpy": [m.roll, m.pitch, m.yaw], "q": q, "gyro": [m.xgyro, m.ygyro, m.zgyro], "src": src}
        with self._cv:
            self.vehicle = v
            self._cv.notify_all()
        self.log("veh", tb=round(tb, 4), ned=[round(a, 4) for a in ned], vned=[round(a, 3) for a in v["vned"]],
                 rpy=[round(a, 4) for a in v["rpy"]], q=[round(a, 6) for a in q],
                 gyro=[round(a, 4) for a in v["gyro"]], src=src)
        self._send_mocap(1, tb, q, ned)

    def _load_truth(self, m, arrival):
        self._boot_sample(arrival, m.time_boot_ms)
        if self.origin is None or (m.lat == 0 and m.lon == 0):
            return
        tb = m.time_boot_ms / 1000.0
        ned = self._ned(m.lat, m.lon, m.alt / 1000.0)
        ld = {"tb": tb, "t": arrival, "ned": ned, "vned": [m.vx / 100, m.vy / 100, m.vz / 100],
              "relalt": m.relative_alt / 1000.0, "sys": m.get_srcSystem()}
        with self._cv:
            self.load = ld
            self._cv.notify_all()
        self.log("load", tb=round(tb, 4), ned=[round(a, 4) for a in ned], vned=ld["vned"], relalt=ld["relalt"])
        self._send_mocap(2, tb, [1.0, 0.0, 0.0, 0.0], ned)

    def drop_mocap(self, comp, seconds):
        """Stop sending component `comp`'s mocap for `seconds` (a dropout, for failsafe tests)."""
        self.mocap_drop_until[comp] = self.now() + seconds
        self.log("drop", comp=comp, seconds=seconds)

    def _send_mocap(self, comp, tb, q, ned):
        if self._mocap_sock is None or self.now() < self.mocap_drop_until.get(comp, -1.0):
            return
        cov = [float("nan")] + [0.0] * 20
        msg = mav.MAVLink_att_pos_mocap_message(int(round(tb * 1e6)), q, ned[0], ned[1], ned[2], cov)
        mav_c = self._mocap_mav[comp]
        buf = msg.pack(mav_c)
        # pack() does not advance the sequence number (send() does): a mocap whose every
        # frame carried the same seq looked, in slung replay's per-sender counts, like one
        # frame and 2996 duplicates.
        mav_c.seq = (mav_c.seq + 1) % 256
        try:
            self._mocap_sock.sendto(buf, self.mocap_addr)
        except OSError:
            pass


class Gcs:
    """A minimal GCS on the SITL's --serial1 UDP port (stands in for slung): system 255,
    component 190, heartbeat at 1 Hz (pausable), a reader thread that tracks the autopilot's
    mode/armed state and counts every message by (sysid, compid, type)."""

    def __init__(self, port=14551, sysid=255, compid=190, heartbeat=True):
        self.conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=sysid,
                                               source_component=compid, dialect="ardupilotmega")
        self.t0 = time.monotonic()
        self.heartbeat_on = heartbeat
        self._stop = threading.Event()
        self._send_lock = threading.Lock()
        self._cv = threading.Condition()
        self.mode = None
        self.armed = None
        self.counts = collections.Counter()
        self.arrivals = collections.defaultdict(list)  # type -> arrival times (sysid 1 only)
        self.acks = {}  # command -> (result, t)
        self.params = {}
        self.texts = []
        self.last = {}  # type -> last message (sysid 1)
        self.last_any = {}  # (sys, comp, type) -> last message
        self._r = threading.Thread(target=self._read, daemon=True)
        self._h = threading.Thread(target=self._hb, daemon=True)
        self._r.start()
        self._h.start()

    def now(self):
        return time.monotonic() - self.t0

    def close(self):
        self._stop.set()
        time.sleep(0.3)
        self.conn.close()

    def send(self, msg):
        with self._send_lock:
            self.conn.mav.send(msg)

    def _hb(self):
        while not self._stop.is_set():
            if self.heartbeat_on and getattr(self.conn, "last_address", None):
                self.send(mav.MAVLink_heartbeat_message(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3))
            time.sleep(1.0)

    def _read(self):
        while not self._stop.is_set():
            try:
                m = self.conn.recv_match(blocking=True, timeout=0.2)
            except Exception:
                if self._stop.is_set():
                    return
                continue
            if m is None:
                continue
            typ = m.get_type()
            if typ == "BAD_DATA":
                continue
            t = self.now()
            s, c = m.get_srcSystem(), m.get_srcComponent()
            with self._cv:
                self.counts[(s, c, typ)] += 1
                self.last_any[(s, c, typ)] = m
                if s == 1:
                    self.arrivals[typ].append(t)
                    self.last[typ] = m
                if typ == "HEARTBEAT" and s == 1 and c == 1:
                    self.mode = m.custom_mode
                    self.armed = bool(m.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED)
                elif typ == "COMMAND_ACK":
                    self.acks[m.command] = (m.result, t)
                elif typ == "PARAM_VALUE":
                    self.params[m.param_id] = (m.param_value, m.param_type, t)
                elif typ == "STATUSTEXT":
                    self.texts.append((t, s, c, m.severity, m.text))
                self._cv.notify_all()

    def wait(self, pred, timeout):
        deadline = time.monotonic() + timeout
        with self._cv:
            while not pred():
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._cv.wait(min(left, 0.1))
        return True

    def wait_heartbeat(self, timeout=30):
        if not self.wait(lambda: self.mode is not None, timeout):
            raise TimeoutError("no autopilot heartbeat on serial1")

    def command(self, cmd, *p, timeout=3.0, tries=3):
        """COMMAND_LONG to 1/1; returns the MAV_RESULT of its COMMAND_ACK (None: no ack)."""
        p = list(p) + [0.0] * (7 - len(p))
        for conf in range(tries):
            with self._cv:
                self.acks.pop(cmd, None)
            self.send(mav.MAVLink_command_long_message(1, 1, cmd, conf, *p))
            if self.wait(lambda: cmd in self.acks, timeout):
                return self.acks[cmd][0]
        return None

    def set_mode(self, name_or_num, timeout=5.0):
        num = MODE_NUMBERS[name_or_num] if isinstance(name_or_num, str) else name_or_num
        res = self.command(mav.MAV_CMD_DO_SET_MODE, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, num)
        ok = res == mav.MAV_RESULT_ACCEPTED and self.wait(lambda: self.mode == num, timeout)
        return res, ok

    def arm(self, on=True, force=False):
        return self.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1 if on else 0, 21196 if force else 0)

    def command_ack(self, cmd, *p, timeout=2.0):
        """COMMAND_LONG, then wait for its COMMAND_ACK; returns the MAV_RESULT or None."""
        with self._cv:
            self.acks.pop(cmd, None)
        self.command_long(cmd, *p)
        return self.acks[cmd] if self.wait(lambda: cmd in self.acks, timeout) else None

    def set_message_interval(self, msg_id, hz):
        return self.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 1e6 / hz if hz > 0 else -1)

    def get_param(self, name, timeout=2.0, tries=3):
        for _ in range(tries):
            with self._cv:
                self.params.pop(name, None)
            self.send(mav.MAVLink_param_request_read_message(1, 1, name.encode(), -1))
            if self.wait(lambda: name in self.params, timeout):
                return self.params[name]
        return None

    def set_param(self, name, value, timeout=2.0, tries=5):
        for _ in range(tries):
            with self._cv:
                self.params.pop(name, None)
            self.send(mav.MAVLink_param_set_message(1, 1, name.encode(), float(value), mav.MAV_PARAM_TYPE_REAL32))
            if self.wait(lambda: name in self.params, timeout) and \
                    math.isclose(self.params[name][0], float(value), rel_tol=1e-6, abs_tol=1e-6):
                return self.params[name]
        raise RuntimeError(f"{name}={value} not confirmed")

    def attitude_target(self, p=0.0, q=0.0, r=0.0, thrust=0.5, type_mask=128, quat=(1, 0, 0, 0)):
        tb = int(self.now() * 1000) & 0xFFFFFFFF
        self.send(mav.MAVLink_set_attitude_target_message(tb, 1, 1, type_mask, list(quat), p, q, r, thrust))

    def position_target(self, x=0.0, y=0.0, z=0.0, vx=0.0, vy=0.0, vz=0.0, type_mask=None, yaw=0.0):
        """SET_POSITION_TARGET_LOCAL_NED in MAV_FRAME_LOCAL_NED (the EKF origin frame)."""
        if type_mask is None:  # position only, yaw set, yaw rate ignored
            type_mask = 0b0000_1001_1111_1000
        tb = int(self.now() * 1000) & 0xFFFFFFFF
        self.send(mav.MAVLink_set_position_target_local_ned_message(
            tb, 1, 1, mav.MAV_FRAME_LOCAL_NED, type_mask, x, y, z, vx, vy, vz, 0, 0, 0, yaw, 0))

    def rate(self, typ, window):
        """Messages/s of `typ` from system 1 over the last `window` seconds."""
        now = self.now()
        with self._cv:
            n = sum(1 for t in self.arrivals.get(typ, []) if t >= now - window)
        return n / window


# ---------------------------------------------------------------------- CLI
def _parse_param(s):
    name, _, val = s.partition("=")
    if not name or not val:
        raise argparse.ArgumentTypeError(f"expected NAME=VALUE, got {s!r}")
    return name.strip().upper(), float(val)


def _parse_addr(s):
    host, _, port = s.rpartition(":")
    return (host or "127.0.0.1", int(port))


def main(argv=None):
    ap = argparse.ArgumentParser(description="ArduCopter SITL harness for slung (see module docstring)")
    ap.add_argument("--port", type=int, default=14551, help="--serial1 udpclient port (slung fly --connect udpin:0.0.0.0:PORT)")
    ap.add_argument("--mocap", type=_parse_addr, default=None, help="HOST:PORT to send ATT_POS_MOCAP to (slung --mocap udpin:...)")
    ap.add_argument("--log", default=None, help="JSON-lines log file")
    ap.add_argument("--param", type=_parse_param, action="append", default=[], help="NAME=VALUE (repeatable, after the defaults)")
    ap.add_argument("--no-default-params", action="store_true", help="do not set SIM_SLUP_*/GUID_OPTIONS defaults")
    ap.add_argument("--duration", type=float, default=None, help="stop after this many seconds (default: until SIGTERM/SIGINT)")
    ap.add_argument("--vehicle-hz", type=float, default=50.0)
    ap.add_argument("--terrain-alt", type=float, default=584.0)
    ap.add_argument("--origin", default=None, help="LAT,LON,ALT (deg, deg, m AMSL); default: vehicle start point")
    ap.add_argument("--no-wait-ekf", action="store_true")
    ap.add_argument("--keep-dir", action="store_true", help="keep the SITL's scratch directory")
    ap.add_argument("--die-with-parent", action=argparse.BooleanOptionalAction, default=True)
    ap.add_argument("--speedup", type=float, default=1.0,
                    help="the SITL's --speedup (simulated s per wall s); the mocap stays on the SITL's clock")
    ap.add_argument("--quiet", action="store_true")
    a = ap.parse_args(argv)
    if a.die_with_parent:
        _pdeathsig(signal.SIGTERM)

    def _term(signum, frame):
        raise KeyboardInterrupt(signal.Signals(signum).name)

    signal.signal(signal.SIGTERM, _term)
    signal.signal(signal.SIGINT, _term)
    holder = {}
    # SIGUSR1: the load's mocap drops out for 2 s (slung's stale-mocap failsafe, 0.5 s).
    signal.signal(signal.SIGUSR1, lambda *_: holder["sitl"].drop_mocap(2, 2.0) if "sitl" in holder else None)
    origin = None
    if a.origin:
        lat, lon, alt = (float(v) for v in a.origin.split(","))
        origin = (int(round(lat * 1e7)), int(round(lon * 1e7)), alt)
    s = Sitl(udp_port=a.port, mocap=a.mocap, log_path=a.log, params=a.param,
             default_params=not a.no_default_params, vehicle_hz=a.vehicle_hz,
             terrain_alt=a.terrain_alt, origin=origin, speedup=a.speedup, keep_dir=a.keep_dir,
             quiet=a.quiet)
    holder["sitl"] = s
    try:
        s.start()
        if not a.no_wait_ekf:
            s.wait_ekf()
        print("READY", json.dumps(s.timings()), flush=True)
        end = None if a.duration is None else time.monotonic() + a.duration
        while end is None or time.monotonic() < end:
            if s.proc.poll() is not None:
                print(f"arducopter exited with {s.proc.returncode}", file=sys.stderr)
                return 1
            time.sleep(0.2)
    except KeyboardInterrupt as e:
        print(f"stopping ({e})", flush=True)
    finally:
        s.stop()
    return 0


if __name__ == "__main__":
    sys.exit(main())
