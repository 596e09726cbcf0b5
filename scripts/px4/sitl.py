#!/usr/bin/env python3
"""PX4 SITL (SIH) test harness for slung, with a virtual slung load (module + CLI).

Run:  MAVLINK20=1 .venv/bin/python scripts/px4/sitl.py --mocap 127.0.0.1:PORT [options]

What it does (issue 18; ../shared/px4/README.md describes the firmware):

1. Starts PX4 v1.15 SITL (`bin/px4 -d -w WORKDIR -i N ETC`, PX4_SIM_MODEL=sihsim_quadx,
   PX4_SIMULATOR=sihsim) in a fresh temporary working directory.  The `px4-*` command
   files shipped beside `bin/px4` are plain files naming `px4` (symlinks flattened by a
   copy), which PX4's start script cannot run, so the harness makes a `bin/` of real
   symlinks in WORKDIR and puts it first in PATH.  PX4 dies with the harness
   (PR_SET_PDEATHSIG) and is stopped with SIGTERM on exit.  `-i N` shifts every port, so
   harnesses with different N run side by side.
2. Binds 127.0.0.1:19410+N, where PX4's SIH link sends HIL_STATE_QUATERNION (the SIH
   ground truth), asks for it at --truth-hz (default 100 Hz, SET_MESSAGE_INTERVAL), and
   also for LOCAL_POSITION_NED at 50 Hz (EKF2's own estimate, logged beside the truth).
3. Sets parameters (--param NAME=VALUE, repeatable) twice: at boot, before any module
   starts, through a `px4-rc.params` in WORKDIR's bin/ (PX4's rcS sources the first one on
   its PATH), so that EKF2 starts with them; and once running, over that link with
   PARAM_SET, each checked against its PARAM_VALUE echo (the type is read from PX4 first,
   integers are sent the way PX4 expects them: the int32's bytes in the float field).
4. The virtual load: a point mass on a massless cable of --cable m from the vehicle's
   centre, with the model's quadratic air drag (C_D A = --drag-area m², m_L = --load-mass
   kg) and flat ground at the vehicle's start altitude.  Position-based dynamics at 1 kHz:
   gravity and drag, then the ground (a landed load stops), then the cable (a taut cable
   projects the load back onto the sphere around the vehicle; a slack one does nothing).
   The vehicle's path between two truth samples is its truth position moved along its
   truth velocity.  It starts resting on the ground below the vehicle.  **It pulls nothing:
   SIH's vehicle feels no cable tension**, which is why the load's mass is only used for
   its drag.
5. Test-only mocap: ATT_POS_MOCAP to --mocap HOST:PORT (slung's `--mocap udpin:...`), for
   every truth sample: the vehicle as system 200 component 1, the load as component 2
   (identity quaternion).  Frame: local NED [m] about the vehicle's first truth position
   (on the ground at start), x north, y east, z down; lat/lon by PX4's flat-earth radius
   6371000 m.  The truth's lat/lon are integers of 1e-7° (1.1 cm north, 0.76 cm east
   here), so the horizontal position sent is a complementary filter of the quantised
   position and the truth velocity (1 cm/s) with a 0.1 s time constant: within 3 mm of
   the unquantised truth, without the quantum's steps.  The altitude is the truth's (mm).
   time_usec: the truth sample's own time_usec (PX4's boot clock), i.e. when it was true;
   the load is computed for that same instant.  --mocap-offset X,Y,Z adds a constant to
   what is sent (a mocap frame whose origin is not the vehicle's start), not to the log.
6. SIGUSR1 drops the load's mocap for 2 s; SIGUSR2 drops both bodies for 2 s.
7. A JSON-lines log (--log), one object per line, "t" = harness monotonic s since PX4
   started, "tb" = PX4 boot s (the truth's time_usec), "k" = kind:
     veh   {ned, vned, q}      vehicle truth (what was sent as mocap)
     load  {ned, vned}         virtual load
     lpos  {ned}               PX4's LOCAL_POSITION_NED (EKF2), in PX4's own local frame
     hb    {mode, armed, status}   PX4's HEARTBEAT on change
     info  {...}               parameters set, timings
   stdout: "STARTED {json}" once the truth flows and the parameters are set, "READY {json}"
   when PX4's HEARTBEAT first reports MAV_STATE_STANDBY (its preflight checks pass).
"""

import argparse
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
from pymavlink.dialects.v20 import ardupilotmega as mav  # noqa: E402

PX4_DIR = os.environ.get("PX4_DIR", "/work/shared/px4")
EARTH_RADIUS_M = 6371000.0  # PX4's CONSTANTS_RADIUS_OF_EARTH
G = 9.81
AIR_DENSITY = 1.184


def _pdeathsig(sig):
    """Ask Linux to send `sig` to the calling process when its parent (thread) dies."""
    try:
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(1, int(sig), 0, 0, 0)  # PR_SET_PDEATHSIG
    except OSError:
        pass


def _child_setup():
    os.setpgrp()
    _pdeathsig(signal.SIGKILL)


class Load:
    """The virtual load (see the module docstring, 4), NED [m], [m/s]."""

    def __init__(self, cable, mass, drag_area, ground_z):
        self.l, self.m, self.cda, self.ground = cable, mass, drag_area, ground_z
        self.p = None
        self.v = [0.0, 0.0, 0.0]

    def start(self, veh):
        self.p = [veh[0], veh[1], self.ground]

    def step(self, veh, dt):
        p0 = list(self.p)
        k = 0.5 * AIR_DENSITY * self.cda / self.m
        sp = math.sqrt(sum(x * x for x in self.v))
        a = [-k * sp * self.v[0], -k * sp * self.v[1], G - k * sp * self.v[2]]
        v = [self.v[i] + a[i] * dt for i in range(3)]
        p = [self.p[i] + v[i] * dt for i in range(3)]
        if p[2] >= self.ground:  # on the ground: it stops there
            p = [p0[0], p0[1], self.ground]
        d = [p[i] - veh[i] for i in range(3)]
        n = math.sqrt(sum(x * x for x in d))
        if n > self.l:  # taut
            p = [veh[i] + d[i] * self.l / n for i in range(3)]
            if p[2] > self.ground:
                p[2] = self.ground
        self.v = [(p[i] - p0[i]) / dt for i in range(3)]
        self.p = p


class Sitl:
    """One PX4 SITL instance, its truth link, the virtual load, the mocap source, the log."""

    def __init__(self, instance=0, mocap=None, log_path=None, params=(), truth_hz=100.0,
                 cable=1.0, load_mass=0.05, drag_area=0.0142 * 1.2, keep_dir=False, quiet=False,
                 mocap_offset=(0.0, 0.0, 0.0), ekf_origin=None):
        self.instance, self.mocap, self.params = instance, mocap, list(params)
        self.ekf_origin = ekf_origin  # (lat deg, lon deg, alt m AMSL) or None
        self.sysid = instance + 1  # PX4's MAV_SYS_ID for instance N (rcS)
        self.truth_hz, self.keep_dir, self.quiet = truth_hz, keep_dir, quiet
        self.mocap_offset = list(mocap_offset)
        self.load = Load(cable, load_mass, drag_area, 0.0)
        self.log_f = open(log_path, "w", buffering=1) if log_path else None
        self.lock = threading.Lock()
        self.t0 = time.monotonic()
        self.proc = None
        self.sock = None
        self.px4_addr = None
        self.mav = mav.MAVLink(None, srcSystem=247, srcComponent=190)
        self.origin = None
        self.filt = None  # (t_us, [x, y]) complementary filter state
        self.prev = None  # (t_us, ned, vned) previous truth sample
        self.clock_ref = None  # (PX4 boot time [us], arrival monotonic [s]) of the newest
        self.speed = float(os.environ.get("PX4_SIM_SPEED_FACTOR", "1") or 1)
        self.ready_at = None
        self.last_hb = None
        self.drop_until = {1: 0.0, 2: 0.0}
        self.truth_n = 0
        self.running = True
        self.mocap_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.mocap_mav = mav.MAVLink(None, srcSystem=200, srcComponent=1)

    # -- plumbing -------------------------------------------------------------------------
    def now(self):
        return time.monotonic() - self.t0

    def log(self, kind, tb=None, **kw):
        if self.log_f:
            rec = {"t": round(self.now(), 4), "k": kind}
            if tb is not None:
                rec["tb"] = round(tb, 6)
            rec.update(kw)
            with self.lock:
                self.log_f.write(json.dumps(rec) + "\n")

    def say(self, msg):
        if not self.quiet:
            print(f"[px4 {self.now():6.1f}] {msg}", file=sys.stderr, flush=True)

    def send(self, msg):
        if self.px4_addr:
            self.sock.sendto(msg.pack(self.mav), self.px4_addr)
            self.mav.seq = (self.mav.seq + 1) % 256  # pack() does not advance it

    def start(self):
        self.dir = tempfile.mkdtemp(prefix="slung-px4-")
        bindir = os.path.join(self.dir, "bin")
        os.mkdir(bindir)
        src = os.path.join(PX4_DIR, "bin")
        exe = os.path.join(src, "px4")
        for name in os.listdir(src):
            target = os.path.join(src, name) if name.endswith(".sh") else exe
            os.symlink(target, os.path.join(bindir, name))
        # The parameters also at boot, before any module starts: PX4's rcS sources the
        # first px4-rc.params on its PATH ("user defined params"), and bindir comes first.
        # Set only once running, EKF2 has already chosen its height reference (baro) by then.
        with open(os.path.join(bindir, "px4-rc.params"), "w") as f:
            f.write("#!/bin/sh\n# slung's PX4 harness: --param, set before the modules start\n")
            for name, value in self.params:
                f.write(f"param set {name} {value}\n")
        env = dict(os.environ, PX4_SIM_MODEL="sihsim_quadx", PX4_SIMULATOR="sihsim",
                   PATH=bindir + ":" + os.environ.get("PATH", ""))
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 19410 + self.instance))
        self.sock.settimeout(0.2)
        out = open(os.path.join(self.dir, "px4.out"), "w")
        self.t0 = time.monotonic()
        self.proc = subprocess.Popen(
            [os.path.join(bindir, "px4"), "-d", "-w", self.dir, "-i", str(self.instance),
             os.path.join(PX4_DIR, "etc")],
            cwd=self.dir, env=env, stdout=out, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
            preexec_fn=_child_setup)
        self.say(f"px4 -i {self.instance} started in {self.dir} (pid {self.proc.pid})")
        threading.Thread(target=self._read_loop, daemon=True).start()
        self.wait(lambda: self.truth_n > 0, 30.0, "PX4's ground truth (HIL_STATE_QUATERNION)")
        self._request_streams()
        for name, value in self.params:
            self.set_param(name, value)
        if self.ekf_origin is not None:
            # Without GPS, EKF2 has no global origin, and PX4 then refuses its AUTO modes
            # (AUTO.LOITER: "Switching to Hold is currently not available"); a vision-only
            # lab sets one (QGC's "Set EKF origin", or this).
            self.px4_command("commander", "set_ekf_origin", *self.ekf_origin)
            self.say(f"EKF origin set to {self.ekf_origin}")
        self.log("info", started=self.now(), params=dict(self.params), ekf_origin=self.ekf_origin)

    def px4_command(self, *args):
        """Run a PX4 shell command (`px4-NAME ARGS` through PX4's own client) on this instance."""
        exe = os.path.join(self.dir, "bin", "px4-" + args[0])
        r = subprocess.run([exe, "--instance", str(self.instance), *map(str, args[1:])],
                           cwd=self.dir, capture_output=True, text=True, timeout=10)
        if r.returncode != 0:
            raise RuntimeError(f"px4-{' '.join(map(str, args))}: exit {r.returncode}: "
                               f"{(r.stdout + r.stderr).strip()[-300:]}")
        return r.stdout

    def _request_streams(self):
        # SET_MESSAGE_INTERVAL on this (custom-mode) link is refused (MAV_RESULT_FAILED),
        # so the streams are set through PX4's own `mavlink stream` command.
        port = 19450 + self.instance
        self.px4_command("mavlink", "stream", "-u", port, "-s", "HIL_STATE_QUATERNION", "-r", self.truth_hz)
        self.px4_command("mavlink", "stream", "-u", port, "-s", "LOCAL_POSITION_NED", "-r", 50)
        n0, t = self.truth_n, time.monotonic()
        time.sleep(1.0)
        rate = (self.truth_n - n0) / (time.monotonic() - t)
        self.say(f"truth at {rate:.0f} Hz")
        if rate < 0.8 * self.truth_hz:
            raise RuntimeError(f"HIL_STATE_QUATERNION at {rate:.0f} Hz, asked for {self.truth_hz:.0f}")

    def wait(self, pred, timeout, what):
        end = time.monotonic() + timeout
        while not pred():
            if self.proc.poll() is not None:
                raise RuntimeError(f"px4 exited with {self.proc.returncode} (see {self.dir}/px4.out)")
            if time.monotonic() > end:
                raise RuntimeError(f"no {what} within {timeout} s")
            time.sleep(0.02)

    def set_param(self, name, value):
        """`param set NAME VALUE` through PX4's own client, then read back with `param show`."""
        self.px4_command("param", "set", name, value)
        shown = self.px4_command("param", "show", "-q", name).strip()
        if not shown or abs(float(shown) - float(value)) > 1e-6 * max(1.0, abs(float(value))):
            raise RuntimeError(f"PX4 did not take {name} = {value} (it shows {shown!r})")
        self.say(f"{name} = {shown}")

    def stop(self):
        self.running = False
        if self.proc and self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
        if not self.keep_dir and getattr(self, "dir", None):
            shutil.rmtree(self.dir, ignore_errors=True)

    # -- reading --------------------------------------------------------------------------
    def _read_loop(self):
        parser = mav.MAVLink(None)
        parser.robust_parsing = True
        while self.running:
            try:
                data, addr = self.sock.recvfrom(4096)
            except socket.timeout:
                continue
            except OSError:
                return
            self.px4_addr = addr
            try:
                msgs = parser.parse_buffer(data) or []
            except Exception:
                continue
            for m in msgs:
                try:
                    self._handle(m)
                except Exception as e:  # a bad sample must not stop the harness
                    self.say(f"{m.get_type()}: {e}")

    def _handle(self, m):
        t = m.get_type()
        if t == "HIL_STATE_QUATERNION":
            self._truth(m)
        elif t == "HIL_ACTUATOR_CONTROLS" and m.time_usec > 0:
            # PX4's boot clock (200 Hz of it): the newest stamp and when it arrived.
            now = time.monotonic()
            if self.clock_ref is None or m.time_usec > self.clock_ref[0]:
                self.clock_ref = (m.time_usec, now)
        elif t == "LOCAL_POSITION_NED":
            self.log("lpos", tb=m.time_boot_ms * 1e-3, ned=[m.x, m.y, m.z])
        elif t == "HEARTBEAT" and m.get_srcSystem() == self.sysid and m.get_srcComponent() == 1:
            armed = bool(m.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED)
            key = (m.custom_mode, armed, m.system_status)
            if key != self.last_hb:
                self.last_hb = key
                self.log("hb", mode=m.custom_mode, armed=armed, status=m.system_status)
                self.say(f"heartbeat: mode {m.custom_mode:#x} armed {armed} status {m.system_status}")
            if self.ready_at is None and m.system_status == mav.MAV_STATE_STANDBY:
                self.ready_at = self.now()

    def _ned(self, lat_e7, lon_e7, alt_mm):
        lat0, lon0, alt0 = self.origin
        d = math.radians(1e-7)
        return [(lat_e7 - lat0) * d * EARTH_RADIUS_M,
                (lon_e7 - lon0) * d * EARTH_RADIUS_M * math.cos(math.radians(lat0 * 1e-7)),
                -(alt_mm - alt0) * 1e-3]

    def _truth(self, m):
        if self.origin is None:
            self.origin = (m.lat, m.lon, m.alt)
            self.log("info", origin=[m.lat * 1e-7, m.lon * 1e-7, m.alt * 1e-3])
        q_ned = self._ned(m.lat, m.lon, m.alt)
        vel = [m.vx * 0.01, m.vy * 0.01, m.vz * 0.01]
        # PX4 sends HIL_STATE_QUATERNION with time_usec = 0: the sample is dated by its
        # arrival on PX4's boot clock, from the newest HIL_ACTUATOR_CONTROLS (200 Hz of PX4
        # time, which carries that clock) and the time since it came, at the sim's speed.
        if self.clock_ref is None:
            return
        tu = self.clock_ref[0] + int((time.monotonic() - self.clock_ref[1]) * self.speed * 1e6)
        if self.filt is None or tu <= self.filt[0] or tu - self.filt[0] > 1_000_000:
            self.filt = (tu, q_ned[:2])
        else:
            dt = (tu - self.filt[0]) * 1e-6
            a = min(1.0, dt / 0.1)
            xy = [self.filt[1][i] + vel[i] * dt for i in range(2)]
            xy = [xy[i] + a * (q_ned[i] - xy[i]) for i in range(2)]
            self.filt = (tu, xy)
        ned = [self.filt[1][0], self.filt[1][1], q_ned[2]]
        if self.load.p is None:
            self.load.start(ned)
        elif self.prev is not None and 0 < tu - self.prev[0] <= 1_000_000:
            n = max(1, round((tu - self.prev[0]) / 1000))
            dt = (tu - self.prev[0]) * 1e-6 / n
            p0, v0 = self.prev[1], self.prev[2]
            for k in range(1, n + 1):
                veh = [p0[i] + v0[i] * k * dt for i in range(3)]
                self.load.step(veh, dt)
            # The end of the interval is the new truth itself.
            d = [self.load.p[i] - ned[i] for i in range(3)]
            nd = math.sqrt(sum(x * x for x in d))
            if nd > self.load.l:
                self.load.p = [ned[i] + d[i] * self.load.l / nd for i in range(3)]
        self.prev = (tu, ned, vel)
        self.truth_n += 1
        q = list(m.attitude_quaternion)
        tb = tu * 1e-6
        self.log("veh", tb=tb, ned=[round(x, 5) for x in ned], vned=vel, q=q)
        self.log("load", tb=tb, ned=[round(x, 5) for x in self.load.p],
                 vned=[round(x, 4) for x in self.load.v])
        if self.mocap:
            now = time.monotonic()
            if now >= self.drop_until[1]:
                self._send_mocap(1, tu, q, ned)
            if now >= self.drop_until[2]:
                self._send_mocap(2, tu, [1.0, 0.0, 0.0, 0.0], self.load.p)

    def _send_mocap(self, comp, tu, q, ned):
        self.mocap_mav.srcComponent = comp
        p = [ned[i] + self.mocap_offset[i] for i in range(3)]
        msg = mav.MAVLink_att_pos_mocap_message(tu, q, p[0], p[1], p[2])
        self.mocap_sock.sendto(msg.pack(self.mocap_mav), self.mocap)
        self.mocap_mav.seq = (self.mocap_mav.seq + 1) % 256  # pack() does not advance it

    def drop_mocap(self, comps, seconds):
        for c in comps:
            self.drop_until[c] = time.monotonic() + seconds
        self.log("info", drop=list(comps), seconds=seconds)


def _parse_param(s):
    name, sep, value = s.partition("=")
    if not sep or not name:
        raise argparse.ArgumentTypeError(f"expected NAME=VALUE, got {s!r}")
    return name, float(value)


def _parse_addr(s):
    host, _, port = s.rpartition(":")
    return host or "127.0.0.1", int(port)


def main(argv=None):
    ap = argparse.ArgumentParser(description="PX4 SITL (SIH) harness for slung (see module docstring)")
    ap.add_argument("--instance", "-i", type=int, default=0, help="PX4 instance N (ports shifted by N)")
    ap.add_argument("--mocap", type=_parse_addr, default=None, help="HOST:PORT to send ATT_POS_MOCAP to")
    ap.add_argument("--log", default=None, help="JSON-lines log file")
    ap.add_argument("--param", type=_parse_param, action="append", default=[], help="NAME=VALUE (repeatable)")
    ap.add_argument("--truth-hz", type=float, default=100.0)
    ap.add_argument("--cable", type=float, default=1.0, help="the virtual load's cable [m]")
    ap.add_argument("--load-mass", type=float, default=0.05, help="the virtual load's mass [kg] (drag only)")
    ap.add_argument("--drag-area", type=float, default=0.0142 * 1.2, help="the load's C_D A [m^2]")
    ap.add_argument("--mocap-offset", default="0,0,0",
                    help="X,Y,Z [m]: added to both bodies' mocap (a mocap origin elsewhere); not to the log")
    ap.add_argument("--ekf-origin", default=None,
                    help="LAT,LON,ALT (deg, deg, m AMSL): EKF2's global origin, for flight without GPS")
    ap.add_argument("--duration", type=float, default=None)
    ap.add_argument("--keep-dir", action="store_true")
    ap.add_argument("--quiet", action="store_true")
    a = ap.parse_args(argv)
    _pdeathsig(signal.SIGTERM)

    def _term(signum, frame):
        raise KeyboardInterrupt(signal.Signals(signum).name)

    signal.signal(signal.SIGTERM, _term)
    signal.signal(signal.SIGINT, _term)
    holder = {}
    signal.signal(signal.SIGUSR1, lambda *_: holder["s"].drop_mocap([2], 2.0) if "s" in holder else None)
    signal.signal(signal.SIGUSR2, lambda *_: holder["s"].drop_mocap([1, 2], 2.0) if "s" in holder else None)
    s = Sitl(instance=a.instance, mocap=a.mocap, log_path=a.log, params=a.param, truth_hz=a.truth_hz,
             cable=a.cable, load_mass=a.load_mass, drag_area=a.drag_area, keep_dir=a.keep_dir,
             quiet=a.quiet, mocap_offset=[float(v) for v in a.mocap_offset.split(",")],
             ekf_origin=[float(v) for v in a.ekf_origin.split(",")] if a.ekf_origin else None)
    holder["s"] = s
    try:
        s.start()
        print("STARTED", json.dumps({"t": round(s.now(), 2), "dir": s.dir}), flush=True)
        said = False
        end = None if a.duration is None else time.monotonic() + a.duration
        while end is None or time.monotonic() < end:
            if s.proc.poll() is not None:
                print(f"px4 exited with {s.proc.returncode}", file=sys.stderr)
                return 1
            if s.ready_at is not None and not said:
                print("READY", json.dumps({"t": round(s.ready_at, 2)}), flush=True)
                said = True
            time.sleep(0.05)
    except KeyboardInterrupt as e:
        print(f"stopping ({e})", flush=True)
    finally:
        s.stop()
    return 0


if __name__ == "__main__":
    sys.exit(main())
