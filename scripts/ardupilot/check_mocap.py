#!/usr/bin/env python3
"""Smoke test of the harness CLI's mocap output, as slung's `--mocap udpin:` would see it.

    MAVLINK20=1 .venv/bin/python scripts/ardupilot/check_mocap.py [--seconds 30]

Runs `sitl.py --no-wait-ekf --duration N --mocap 127.0.0.1:14560 --log /tmp/ap/mocap.jsonl`
as a child, listens on UDP 14560, and reports per (sysid, compid): count, rate, time_usec
monotonicity, stamp-to-arrival delay spread, quaternion norm and the last position.  Then
sends SIGTERM to the harness and checks that the SITL is gone.
"""
import argparse
import collections
import os
import signal
import socket
import subprocess
import sys
import time

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import ardupilotmega as mav  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--port", type=int, default=14560)
    a = ap.parse_args()
    os.makedirs("/tmp/ap", exist_ok=True)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", a.port))
    sock.settimeout(0.2)
    child = subprocess.Popen([sys.executable, os.path.join(HERE, "sitl.py"), "--no-wait-ekf", "--quiet",
                              "--mocap", f"127.0.0.1:{a.port}", "--log", "/tmp/ap/mocap.jsonl"])
    parser = mav.MAVLink(None)
    parser.robust_parsing = True
    stats = collections.defaultdict(lambda: {"n": 0, "t": [], "stamp": [], "last": None, "qn": []})
    t_end = time.monotonic() + a.seconds
    while time.monotonic() < t_end:
        try:
            data, _ = sock.recvfrom(2048)
        except socket.timeout:
            continue
        now = time.monotonic()
        for m in parser.parse_buffer(data) or []:
            if m.get_type() != "ATT_POS_MOCAP":
                continue
            st = stats[(m.get_srcSystem(), m.get_srcComponent())]
            st["n"] += 1
            st["t"].append(now)
            st["stamp"].append(m.time_usec)
            st["qn"].append(sum(c * c for c in m.q) ** 0.5)
            st["last"] = (m.time_usec, list(m.q), m.x, m.y, m.z)
    child.send_signal(signal.SIGTERM)
    rc = child.wait(15)
    time.sleep(0.5)
    alive = subprocess.run(["pgrep", "-f", "shared/ardupilot/arducopter"], capture_output=True, text=True).stdout.strip()
    for key, st in sorted(stats.items()):
        t, s = st["t"], st["stamp"]
        span = t[-1] - t[0] if len(t) > 1 else 0
        delays = [ti - si * 1e-6 for ti, si in zip(t, s)]
        dmin = min(delays)
        mono = all(b > a_ for a_, b in zip(s, s[1:]))
        print(f"sys {key[0]} comp {key[1]}: {st['n']} msgs, {((len(t) - 1) / span if span else 0):.1f} Hz, "
              f"time_usec strictly increasing {mono}, stamp-to-arrival delay spread "
              f"{(max(delays) - dmin) * 1e3:.1f} ms (p50 {(sorted(delays)[len(delays) // 2] - dmin) * 1e3:.1f} ms), "
              f"|q| {min(st['qn']):.6f}..{max(st['qn']):.6f}, last {st['last']}")
    print(f"harness exit code {rc}; arducopter still running: {bool(alive)}")


if __name__ == "__main__":
    main()
