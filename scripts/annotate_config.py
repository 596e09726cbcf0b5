#!/usr/bin/env python3
"""Annotate TOML (from `cargo run --example dump_config`) with the doc comment of every
field, taken from the Rust settings structs. Used to write the later sections of
config/default.toml so that every field's unit is documented next to it."""
import re, sys

STRUCTS = {
    "estimator": ("src/estimator/config.rs", "EstimatorConfig"),
    "mocap": ("src/sitl/mocap.rs", "MocapConfig"),
    "sitl": ("src/sitl/vehicle.rs", "SitlConfig"),
    "sitl.params": ("src/model/params.rs", "Params"),
    "sitl.plant": ("src/sitl/plant.rs", "PlantSettings"),
    "sitl.autopilot": ("src/sitl/autopilot/settings.rs", "AutopilotSettings"),
    "sitl.autopilot.thrust": ("src/link/thrust.rs", "ThrustModel"),
    "sitl.autopilot.rates": ("src/sitl/autopilot/settings.rs", "StreamRates"),
    "sitl.mocap": ("src/sitl/mocap.rs", "MocapConfig"),
    "sitl.downlink": ("src/sitl/netsim.rs", "LinkFaults"),
    "sitl.uplink": ("src/sitl/netsim.rs", "LinkFaults"),
    "fly": ("src/fly/config.rs", "FlyConfig"),
    "fly.z_integrator": ("src/fly/config.rs", "ZIntegratorConfig"),
    "fly.offset_free": ("src/mpc/offset_free.rs", "OffsetFreeConfig"),
    "fly.thrust": ("src/link/thrust.rs", "ThrustModel"),
    "fly.session": ("src/link/session/mod.rs", "SessionConfig"),
}

def docs(path, name):
    src = open(path).read()
    m = re.search(r"pub struct " + name + r"\b[^{]*\{(.*?)\n\}", src, re.S)
    if not m:
        sys.exit(f"struct {name} not found in {path}")
    out, doc = {}, []
    for line in m.group(1).splitlines():
        s = line.strip()
        if s.startswith("///"):
            doc.append(s[3:].strip())
        elif s.startswith("pub "):
            f = s[4:].split(":")[0].strip()
            out[f] = " ".join(doc)
            doc = []
        elif not s.startswith("#"):
            doc = []
    return out

section = None
table = {}
for line in sys.stdin.read().splitlines():
    m = re.match(r"^\[(.*)\]$", line)
    if m:
        section = m.group(1)
        table = docs(*STRUCTS[section]) if section in STRUCTS else {}
        print(line)
        continue
    m = re.match(r"^(\w+) = ", line)
    if m and m.group(1) in table and table[m.group(1)]:
        print(f"# {table[m.group(1)]}")
    print(line)
