#!/usr/bin/env python3
"""Fly a PX4-like vehicle with MAVSDK (v4, the native binding on PyPI) in offboard
attitude-rate mode, and report what MAVSDK saw as one JSON line on stdout.

Used by tests/suite/mavsdk_interop.rs against `slung sitl`, and usable by hand:

    slung sitl --connect udpout:127.0.0.1:14540 &
    .venv/bin/python scripts/mavsdk_fly.py --connect udpin://0.0.0.0:14540

Sequence (every step bounded by a timeout; any failure prints {"ok": false, "error": ...}
and exits 1):
  1. connect, wait for the first autopilot (HEARTBEAT), read telemetry: flight mode,
     armed, LOCAL_POSITION_NED (position_velocity_ned), ATTITUDE (attitude_euler);
  2. arm (action.arm) unless already armed, and wait until telemetry reports armed;
  3. set an attitude-rate setpoint (zero rates; thrust 0 on the ground, --hover in the
     air); MAVSDK then streams it at 20 Hz. After --prestream s (PX4 rejects OFFBOARD until setpoints have streamed),
     offboard.start(), and wait until telemetry reports OFFBOARD;
  4. climb (the take-off, from the ground): thrust --climb-thrust for --climb-time s, then
     --hover; record the height gain seen in position_velocity_ned;
  5. pitch pulse: --pitch-rate deg/s for --pulse-time s at hover thrust, then zero rates;
     record the pitch change seen in attitude_euler;
  6. offboard.stop() (PX4: Hold), and print the summary.

Frames as MAVSDK reports them: NED position [m] (height = -down), Euler angles [deg].
Prints "READY" on stderr once the UDP connection is open (the test starts the SITL then).
"""

import argparse
import asyncio
import json
import sys
import time

from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.offboard import AttitudeRate, OffboardAsync, OffboardError
from mavsdk.asyncio.plugins.telemetry import FlightMode, TelemetryAsync


class Latest:
    """The newest sample of each telemetry stream, with arrival counts."""

    def __init__(self):
        self.pv = None
        self.euler = None
        self.armed = None
        self.mode = None
        self.counts = {"position_velocity_ned": 0, "attitude_euler": 0, "armed": 0, "flight_mode": 0}


async def follow(gen, latest, attr, key):
    async for v in gen:
        setattr(latest, attr, v)
        latest.counts[key] += 1


async def wait_for(pred, timeout, what):
    end = time.monotonic() + timeout
    while not pred():
        if time.monotonic() > end:
            raise TimeoutError(f"timed out after {timeout} s waiting for {what}")
        await asyncio.sleep(0.02)


def height(latest):
    return -latest.pv.position.down_m


async def fly(args, mavsdk):
    out = {"ok": False}
    t0 = time.monotonic()
    await mavsdk.add_any_connection(args.connect)
    print("READY", file=sys.stderr, flush=True)
    system = await mavsdk.first_autopilot(timeout_s=args.connect_timeout)
    if system is None:
        raise TimeoutError(f"no autopilot heartbeat within {args.connect_timeout} s on {args.connect}")
    out["system_id"] = await system.get_system_id()
    out["autopilot"] = (await system.autopilot_type()).name
    out["t_connected"] = round(time.monotonic() - t0, 3)

    tel = TelemetryAsync(system)
    action = ActionAsync(system)
    offboard = OffboardAsync(system)
    latest = Latest()
    tasks = [
        asyncio.create_task(follow(tel.subscribe_position_velocity_ned(), latest, "pv", "position_velocity_ned")),
        asyncio.create_task(follow(tel.subscribe_attitude_euler(), latest, "euler", "attitude_euler")),
        asyncio.create_task(follow(tel.subscribe_armed(), latest, "armed", "armed")),
        asyncio.create_task(follow(tel.subscribe_flight_mode(), latest, "mode", "flight_mode")),
    ]
    try:
        await wait_for(
            lambda: None not in (latest.pv, latest.euler, latest.armed, latest.mode),
            args.step_timeout,
            "position, attitude, armed and flight-mode telemetry",
        )
        out["initial"] = {
            "mode": latest.mode.name,
            "armed": bool(latest.armed),
            "height_m": round(height(latest), 3),
            "pitch_deg": round(latest.euler.pitch_deg, 2),
        }

        # 2. Arm.
        out["armed_by_us"] = not latest.armed
        if not latest.armed:
            await action.arm()
        await wait_for(lambda: latest.armed, args.step_timeout, "armed telemetry")

        # 3. Offboard with attitude-rate setpoints: idle thrust on the ground (the climb
        # below is the take-off), hover thrust when already flying.
        on_ground = height(latest) < 0.05
        out["on_ground"] = on_ground
        await offboard.set_attitude_rate(AttitudeRate(0.0, 0.0, 0.0, 0.0 if on_ground else args.hover))
        await asyncio.sleep(args.prestream)
        attempts = 0
        while True:
            attempts += 1
            try:
                await offboard.start()
                break
            except OffboardError as e:
                # PX4 answers TEMPORARILY_REJECTED (COMMAND_DENIED here) while the setpoint
                # stream is too young; anything else, or too many tries, is a failure.
                if attempts >= 5:
                    raise RuntimeError(f"offboard.start failed {attempts} times: {e}") from e
                await asyncio.sleep(0.3)
        out["offboard_start_attempts"] = attempts
        await wait_for(lambda: latest.mode == FlightMode.OFFBOARD, args.step_timeout, "OFFBOARD flight mode")
        out["offboard_active"] = bool(await offboard.is_active())

        # 4. Climb on thrust alone (zero rates keep the attitude).
        h0 = height(latest)
        await offboard.set_attitude_rate(AttitudeRate(0.0, 0.0, 0.0, args.climb_thrust))
        await asyncio.sleep(args.climb_time)
        await offboard.set_attitude_rate(AttitudeRate(0.0, 0.0, 0.0, args.hover))
        # Telemetry lags the command by a LOCAL_POSITION_NED period or two.
        await asyncio.sleep(0.1)
        h1 = height(latest)
        out["climb"] = {"thrust": args.climb_thrust, "secs": args.climb_time, "h0_m": round(h0, 3), "h1_m": round(h1, 3), "dh_m": round(h1 - h0, 3)}

        # 5. Pitch-rate pulse, then hold the new attitude.
        p0 = latest.euler.pitch_deg
        await offboard.set_attitude_rate(AttitudeRate(0.0, args.pitch_rate, 0.0, args.hover))
        await asyncio.sleep(args.pulse_time)
        await offboard.set_attitude_rate(AttitudeRate(0.0, 0.0, 0.0, args.hover))
        await asyncio.sleep(0.1)
        p1 = latest.euler.pitch_deg
        out["pitch"] = {"rate_deg_s": args.pitch_rate, "secs": args.pulse_time, "p0_deg": round(p0, 2), "p1_deg": round(p1, 2), "dp_deg": round(p1 - p0, 2)}

        # 6. Leave offboard (MAVSDK sends PX4 Hold).
        await offboard.stop()
        await wait_for(lambda: latest.mode == FlightMode.HOLD, args.step_timeout, "HOLD flight mode after offboard.stop")
        out["final_mode"] = latest.mode.name
        out["counts"] = dict(latest.counts)
        out["t_total"] = round(time.monotonic() - t0, 3)
        out["ok"] = True
        return out
    finally:
        for t in tasks:
            t.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)


async def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--connect", default="udpin://0.0.0.0:14540", help="MAVSDK connection URL")
    ap.add_argument("--connect-timeout", type=float, default=8.0, help="wait for the autopilot [s]")
    ap.add_argument("--step-timeout", type=float, default=4.0, help="wait for each state change [s]")
    ap.add_argument("--hover", type=float, default=0.79, help="hover thrust, normalised [0, 1]")
    ap.add_argument("--prestream", type=float, default=1.3, help="setpoint stream before offboard.start [s]")
    ap.add_argument("--climb-thrust", type=float, default=0.9, help="normalised thrust of the climb")
    ap.add_argument("--climb-time", type=float, default=1.5, help="[s]")
    ap.add_argument("--pitch-rate", type=float, default=20.0, help="pitch rate of the pulse [deg/s]")
    ap.add_argument("--pulse-time", type=float, default=0.5, help="[s]")
    args = ap.parse_args()

    mavsdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    try:
        out = await fly(args, mavsdk)
    except Exception as e:  # noqa: BLE001 - reported to the test as JSON
        print(json.dumps({"ok": False, "error": f"{type(e).__name__}: {e}"}), flush=True)
        return 1
    finally:
        mavsdk.destroy()
    print(json.dumps(out), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(asyncio.run(main()))
