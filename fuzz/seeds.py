#!/usr/bin/env python3
"""Writes the fuzz seed corpora into fuzz/corpus/<target>/ at run time:
the shared data read from $DRONEPORT_SHARED (never copied into the repo),
the repo's own config/ files, and small synthetic seeds. Standard library only."""
import os
import struct
import sys
from pathlib import Path

FUZZ = Path(__file__).resolve().parent
REPO = FUZZ.parent
SHARED = Path(os.environ.get("DRONEPORT_SHARED", REPO.parent / "shared"))
CORPUS = FUZZ / "corpus"


def put(target, name, data):
    d = CORPUS / target
    d.mkdir(parents=True, exist_ok=True)
    (d / ("seed-" + name)).write_bytes(data if isinstance(data, bytes) else data.encode())


def shared_files(pattern):
    return sorted(SHARED.glob(pattern)) if SHARED.is_dir() else []


# Loaders: the shared files as they are.
for p in shared_files("scenarios/*/*.toml"):
    put("scenario", p.name, p.read_bytes())
for p in shared_files("scenarios/*/*.waypoints"):
    put("wpl", p.name, p.read_bytes())
for p in shared_files("fixtures/qgc/*.plan"):
    put("qgc_plan", p.name, p.read_bytes())
for p in sorted((REPO / "config").glob("*.toml")):
    if p.read_text().lstrip().startswith("# Deployment"):
        put("deployment", p.name, p.read_bytes())
put("scenario", "synthetic.toml", """name = "s"
frame = "geodetic"
origin = [49.72, 13.36, 0.0]
[planner]
min_soc = 0.2
safety_margin_s = 30.0
[[uav]]
id = 1
speed_mps = 5.0
max_flight_time_s = 600.0
soc = 0.9
position = [49.72, 13.36, 0.0]
mission = "m.waypoints"
[[station]]
id = 201
position = [49.7201, 13.3601, 0.0]
batteries = 2
swap_time_s = 60.0
""")
put("wpl", "synthetic.waypoints", "QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\t49.72\t13.36\t0\t1\n"
    "1\t0\t3\t22\t0\t0\t0\t0\t49.72\t13.36\t20\t1\n2\t0\t3\t177\t1\t2\t0\t0\t0\t0\t0\t1\n")

# IPC messages: header + postcard body (varints), built by hand.
def varint(n):
    out = bytearray()
    while True:
        b = n & 0x7F
        n >>= 7
        out.append(b | (0x80 if n else 0))
        if not n:
            return bytes(out)


def header(kind, version):
    return b"DPRT" + struct.pack("<HBB", version, kind, 0)


item = (varint(0) + b"\x00\x03" + varint(16) + b"\x00\x01" + struct.pack("<4f", 0, 0, 0, 0)
        + struct.pack("<2d", 49.72, 13.36) + struct.pack("<f", 20.0))
mission = header(1, 1) + b"\x01" + varint(3) + varint(7) + varint(2) + item + item
put("ipc_msg", "mission", mission)
swap = b"\x01\xc9" + varint(3) + b"\x01" + varint(4) + struct.pack("<3d", 10.0, 60.0, 180.0)
plan = header(2, 2) + varint(5) + varint(1) + varint(42) + b"\x00" + struct.pack("<2d", 0.1, 0.1) \
    + varint(1) + swap + varint(1000)
put("ipc_msg", "plan", plan)
put("ipc_msg", "bad-kind", header(3, 1) + b"\x00")

# Fixed-size samples: VehicleState (176 bytes), StationState, SwapStatus.
vehicle = bytearray(176)
struct.pack_into("<HBBBBBB", vehicle, 0, 2, 1, 1, 2, 0x80, 1, 0)
struct.pack_into("<Q4d3dQ", vehicle, 8, 1_000_000, 49.72, 13.36, 320.0, 20.0, 0, 0, 20, 5)
put("ipc_state", "vehicle", b"\x80" + bytes(vehicle) + b"\x83\x00")
put("ipc_state", "mission-vehicle", b"\x03" + bytes([len(mission) // 4 + 1]) + mission + b"\x00\x00\x00"
    + b"\x80" + bytes(vehicle))

# Bridge core steps (fuzz/src/lib.rs, `Steps`).
def frame(who, comp, sel, payload):
    return bytes([0, who, comp, sel, len(payload)]) + payload


def wait(ms):
    return b"\x01" + struct.pack("<H", ms)


hb_mission = struct.pack("<IBBBBB", 4 << 16 | 4 << 24, 2, 12, 0x81 | 0x1C, 4, 3)  # armed, AUTO.MISSION
hb_station = struct.pack("<IBBBBB", 0, 0, 8, 0, 4, 3)
pos = struct.pack("<IiiiiHhhhH", 1000, 497200000, 133600000, 340000, 20000, 0, 0, 0, 0, 0)
ext = struct.pack("<BB", 0, 2)  # in air
count = struct.pack("<HBBB", 2, 190, 191, 0)
item_int = struct.pack("<4fiifHHBBBBBB", 0, 0, 0, 0, 497200000, 133600000, 20.0, 0, 16, 190, 191, 3, 0, 1, 0)
battery = struct.pack("<iH10HhbBBB", -1, 0, *([4200] + [65535] * 9), 1000, 60, 0, 0, 0)
vehicle_run = b"".join(
    frame(w, 1, 0, hb_mission) + frame(w, 1, 4, pos) + frame(w, 1, 21, ext) + frame(w, 1, 18, battery)
    for w in range(4)) + frame(4, 1, 0, hb_station) + wait(1500) + frame(0, 1, 9, count) \
    + frame(0, 1, 16, item_int) + wait(3000)
put("bridge_core", "fleet", b"\x00" + vehicle_run)
plan_step = b"\x02\x00\x01\x01" + bytes([0, 4, 1]) + struct.pack("<HHHH", 1, 100, 600, 1800)
put("bridge_core", "fleet-plan", b"\x00" + vehicle_run + plan_step + wait(60000) + b"\x03\x10\x00")
put("bridge_core", "start", b"\x01" + vehicle_run + wait(5000))

# Bridge state file (bridge/src/persist/record.rs): an idle UAV and one
# waiting on a station's pad.
import json
item = {"seq": 0, "current": True, "frame": 3, "command": 16,
        "params": [0, None, 0, None, 49.72, 13.36, 20.0], "autocontinue": True}
swap_rec = {"phase": "WaitPad", "plan_id": 3, "planner_epoch": 7, "station": 201,
            "pad": [10.0, -20.0, 0.0], "swap_time_s": 60.0, "mission_seq": 2, "resume_seq": 2,
            "cruise_amsl_m": 370.0, "home": [49.72, 13.36, 350.0], "soc_landed": None,
            "soc_left": 0.4, "mission": {"opaque_id": 5, "items": [item, item]}}
state = {"format_version": 1, "saved_at_unix_ms": 1, "uavs": [
    {"sysid": 1, "swap": None, "reserved_pad": None, "reserved_battery": None, "mission_started": True},
    {"sysid": 2, "swap": swap_rec, "reserved_pad": 201, "reserved_battery": 1, "mission_started": True}]}
put("bridge_state", "state.json", json.dumps(state, indent=1))
for phase in ("Swapping", "ToStation", "Resuming"):
    swap_rec["phase"] = phase
    put("bridge_state", f"state-{phase}.json", json.dumps(state))

print(f"seeds in {CORPUS} (shared data from {SHARED})", file=sys.stderr)
