#!/usr/bin/env python3
"""A third-party autopilot for the bridge's tests: PyPI `mavsdk` (4.x, the
ctypes wrapper of the C++ core) playing a vehicle on one UDP link.

What it does:

- MAVSDK's server component of type AUTOPILOT sends HEARTBEAT at 1 Hz
  (MAVSDK's own; sysid --sysid, compid 1).
- Its MissionRawServer holds a mission that a ground station can download
  (MISSION_REQUEST_LIST -> MISSION_COUNT -> MISSION_REQUEST_INT ->
  MISSION_ITEM_INT -> MISSION_ACK). MissionRawServer has no call to set a
  mission: it serves the last mission *uploaded* to it. So this script
  uploads the mission to its own server first, with pymavlink over a second,
  private UDP connection of the same MAVSDK instance (the "loader"), and
  only then says READY.
- TelemetryServer publishes GLOBAL_POSITION_INT (publish_position), HOME,
  EXTENDED_SYS_STATE (on ground) and BATTERY_STATUS (publish_battery,
  remaining as a fraction 0..1) at --rate-hz.
- After each upload MAVSDK itself sends one MISSION_CURRENT(seq 0) with
  total 0 and mission_id 0 (MAVLink's "not supported"): that is all a
  MAVSDK-based autopilot announces of a mission change. With --announce
  full the script also sends, at 1 Hz through MavlinkDirectServer, the
  MISSION_CURRENT a PX4 would: the current seq, total = the item count and
  mission_id = a CRC32 of the items.

MAVSDK 4.1.0 quirks (seen on the wire): BATTERY_STATUS battery_remaining
is (int)(remaining * 100), truncated, so the script publishes soc + 0.005
to get round(soc * 100); positions are truncated to degE7 (up to 1e-7 deg
low); HOME_POSITION altitude is scaled by 1e-3 instead of 1e3 (arrives as
about 0); MISSION_COUNT has opaque_id 0; the heartbeat says type 0,
autopilot 0 (generic).

Mission: --mission FILE (QGC WPL 110; `nan` params allowed) or --waypoints
"LAT,LON,ALT;..." (NAV_WAYPOINT items in MAV_FRAME_GLOBAL_RELATIVE_ALT).

With --commands it reads commands from stdin, one a line, and answers each
on stdout with `OK <command>` or `ERROR <command>: <why>`:

    mission FILE               upload a new mission (QGC WPL 110)
    waypoints LAT,LON,ALT;...  upload a new mission of NAV_WAYPOINTs
    current SEQ                MISSION_SET_CURRENT to its own server
    soc FRACTION               battery remaining, 0..1
    position LAT LON ALT_AMSL REL_ALT
    quit                       exit 0
End of stdin also exits 0 (so a test that dies takes this process along).

stdout, one line each (flushed): `READY sysid=.. items=.. mission_id=..`
once the mission is on the server and telemetry runs; `MISSION items=..
mission_id=..` after each further upload. MAVSDK's own log and errors go to
stderr. Exit codes: 0 done (--duration-s reached, quit, end of stdin); 1 a
failure at run time (MAVSDK connection, an upload refused or timed out);
2 bad arguments or input files.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import queue
import signal
import struct
import sys
import threading
import time
import zlib
from dataclasses import dataclass

EXIT_OK = 0
EXIT_FAIL = 1
EXIT_USAGE = 2

# MAVLink numbers used here.
MAV_FRAME_GLOBAL_RELATIVE_ALT = 3
MAV_CMD_NAV_WAYPOINT = 16
MAV_MISSION_ACCEPTED = 0
MAV_MISSION_TYPE_MISSION = 0
LOADER_SYSID = 250
LOADER_COMPID = 190


class Failure(Exception):
    """A run-time failure: exit 1 with this message."""


class UsageError(Exception):
    """Bad arguments or input: exit 2 with this message."""


def log(msg: str) -> None:
    print(f"mavsdk_autopilot: {msg}", file=sys.stderr, flush=True)


def say(line: str) -> None:
    print(line, flush=True)


@dataclass
class Item:
    """One MISSION_ITEM_INT as the script holds it."""

    seq: int
    current: int
    frame: int
    command: int
    params: list  # param1..param4 (float), x, y (degrees or plain), z
    autocontinue: int

    def wire_xy(self) -> tuple[int, int]:
        """x/y as MISSION_ITEM_INT carries them (the bridge's convention)."""
        if self.frame in (0, 3, 5, 6, 10, 11):
            scale = 1e7
        elif self.frame in (1, 4, 7, 8, 9, 12, 20, 21):
            scale = 1e4
        else:
            scale = 1.0

        def enc(v: float) -> int:
            if math.isnan(v):
                return 0x7FFFFFFF  # INT32_MAX: "unset"
            return int(round(v * scale))

        return enc(self.params[4]), enc(self.params[5])


def parse_wpl(path: str) -> list[Item]:
    try:
        with open(path, encoding="utf-8") as f:
            lines = [ln.strip() for ln in f]
    except OSError as e:
        raise UsageError(f"{path}: cannot read: {e}") from e
    lines = [ln for ln in lines if ln and not ln.startswith("#")]
    if not lines or not lines[0].startswith("QGC WPL 110"):
        raise UsageError(f"{path}: line 1: expected the header 'QGC WPL 110'")
    items = []
    for n, ln in enumerate(lines[1:], start=2):
        cols = ln.split()
        if len(cols) != 12:
            raise UsageError(
                f"{path}: line {n}: expected 12 columns "
                f"(seq current frame command p1..p4 x y z autocontinue), got {len(cols)}"
            )
        try:
            seq, current, frame, command = (int(c) for c in cols[:4])
            params = [float(c) for c in cols[4:11]]
            autocontinue = int(cols[11])
        except ValueError as e:
            raise UsageError(f"{path}: line {n}: {e}") from e
        if seq != len(items):
            raise UsageError(f"{path}: line {n}: seq {seq}, expected {len(items)}")
        items.append(Item(seq, current, frame, command, params, autocontinue))
    return items


def parse_waypoints(text: str) -> list[Item]:
    items = []
    for n, part in enumerate(p for p in text.split(";") if p.strip()):
        try:
            lat, lon, alt = (float(v) for v in part.split(","))
        except ValueError as e:
            raise UsageError(
                f"--waypoints: waypoint {n}: expected LAT,LON,ALT, got {part!r}"
            ) from e
        if not (-90 <= lat <= 90 and -180 <= lon <= 180 and math.isfinite(alt)):
            raise UsageError(f"--waypoints: waypoint {n}: {part!r} out of range")
        items.append(
            Item(
                n,
                1 if n == 0 else 0,
                MAV_FRAME_GLOBAL_RELATIVE_ALT,
                MAV_CMD_NAV_WAYPOINT,
                [0.0, 0.0, 0.0, float("nan"), lat, lon, alt],
                1,
            )
        )
    if not items:
        raise UsageError("--waypoints: no waypoint given")
    return items


def mission_id(items: list[Item]) -> int:
    """A CRC32 of the items as they go on the wire; never 0 (0 = unknown)."""
    crc = 0
    for it in items:
        x, y = it.wire_xy()
        p = [float(v) for v in it.params[:4]] + [float(it.params[6])]
        crc = zlib.crc32(
            struct.pack(
                "<HBBH4fiifB",
                it.seq,
                it.current,
                it.frame,
                it.command,
                *p[:4],
                x,
                y,
                p[4],
                it.autocontinue,
            ),
            crc,
        )
    return crc or 1


class Loader:
    """pymavlink on a private UDP link to our own MAVSDK: uploads missions
    to the MissionRawServer and sets its current item."""

    def __init__(self, mavutil, timeout_s: float):
        self.timeout_s = timeout_s
        # Bound to an ephemeral port; MAVSDK sends to it (udpout), and we
        # answer to the address it sends from.
        self.conn = mavutil.mavlink_connection(
            "udpin:127.0.0.1:0",
            source_system=LOADER_SYSID,
            source_component=LOADER_COMPID,
            dialect="common",
        )
        self.port = self.conn.port.getsockname()[1]
        self.next_heartbeat = 0.0

    def wait_peer(self, target_sysid: int) -> None:
        """Until MAVSDK's first HEARTBEAT arrives (then we can send)."""
        deadline = time.monotonic() + self.timeout_s
        while time.monotonic() < deadline:
            msg = self.conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.2)
            if msg is not None and msg.get_srcSystem() == target_sysid:
                # Be a ground station MAVSDK knows about.
                self.conn.mav.heartbeat_send(6, 8, 0, 0, 4)
                return
        raise Failure(
            f"no HEARTBEAT from our own MAVSDK on the loader link within {self.timeout_s} s"
        )

    def upload(self, target: tuple[int, int], items: list[Item]) -> None:
        sysid, compid = target
        mav = self.conn.mav
        # Restarts need room: a 6-item transfer takes milliseconds when it
        # goes well, seconds only when MAVSDK is starved of CPU.
        deadline = time.monotonic() + 3 * self.timeout_s
        # Drain stale messages.
        while self.conn.recv_match(blocking=False) is not None:
            pass
        mav.mission_count_send(sysid, compid, len(items), MAV_MISSION_TYPE_MISSION)
        # The transfer starts again from MISSION_COUNT whenever the server
        # has been silent for a second: before its first request (it may
        # not be listening yet) and after one (a request or item lost, or
        # the server gave the transfer up under load).
        last_progress = time.monotonic()
        got_request = False
        restarts = 0
        seen: list[str] = []
        while True:
            now = time.monotonic()
            if now > deadline:
                raise Failure(
                    f"mission upload of {len(items)} items timed out after {restarts} restarts "
                    f"(last requests seen: {seen[-8:]})"
                )
            msg = self.conn.recv_match(
                type=["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"],
                blocking=True,
                timeout=0.2,
            )
            if now - last_progress > 1.0:
                mav.mission_count_send(sysid, compid, len(items), MAV_MISSION_TYPE_MISSION)
                last_progress = now
                got_request = False
                restarts += 1
            if msg is None:
                continue
            if msg.get_srcSystem() != sysid or msg.target_system != LOADER_SYSID:
                continue
            if getattr(msg, "mission_type", 0) != MAV_MISSION_TYPE_MISSION:
                continue
            if msg.get_type() == "MISSION_ACK":
                if msg.type != MAV_MISSION_ACCEPTED:
                    if restarts > 0:
                        continue  # the server ending a transfer we restarted
                    raise Failure(f"mission upload refused: MISSION_ACK type {msg.type}")
                if len(items) == 0 or got_request:
                    return
                continue  # an ACK of something older
            got_request = True
            last_progress = time.monotonic()
            seen.append(f"{msg.get_type()}:{msg.seq}")
            if not 0 <= msg.seq < len(items):
                raise Failure(f"mission upload: server asked for seq {msg.seq} of {len(items)}")
            it = items[msg.seq]
            x, y = it.wire_xy()
            p = it.params
            mav.mission_item_int_send(
                sysid,
                compid,
                it.seq,
                it.frame,
                it.command,
                it.current,
                it.autocontinue,
                p[0],
                p[1],
                p[2],
                p[3],
                x,
                y,
                p[6],
                MAV_MISSION_TYPE_MISSION,
            )

    def set_current(self, target: tuple[int, int], seq: int) -> None:
        self.conn.mav.mission_set_current_send(target[0], target[1], seq)

    def pump(self) -> None:
        """Reads what MAVSDK sends us (it would pile up otherwise) and keeps
        our GCS heartbeat going at 1 Hz."""
        while self.conn.recv_match(blocking=False) is not None:
            pass
        now = time.monotonic()
        if now >= self.next_heartbeat:
            self.next_heartbeat = now + 1.0
            self.conn.mav.heartbeat_send(6, 8, 0, 0, 4)  # GCS, autopilot INVALID


def main() -> int:
    ap = argparse.ArgumentParser(
        description="MAVSDK (PyPI mavsdk 4) as an autopilot with a mission and telemetry, "
        "for testing a ground-side MAVLink peer.",
    )
    ap.add_argument(
        "--url",
        required=True,
        help="MAVSDK connection for the peer under test, e.g. udpin://127.0.0.1:24550 "
        "(the peer then uses udpout:127.0.0.1:24550) or udpout://127.0.0.1:PORT",
    )
    m = ap.add_mutually_exclusive_group(required=True)
    m.add_argument("--mission", help="mission file, QGC WPL 110")
    m.add_argument("--waypoints", help='NAV_WAYPOINTs "LAT,LON,ALT;LAT,LON,ALT;..." (ALT above home)')
    ap.add_argument("--sysid", type=int, default=1, help="our MAVLink system id (default 1)")
    ap.add_argument("--lat", type=float, required=True, help="position latitude, degrees")
    ap.add_argument("--lon", type=float, required=True, help="position longitude, degrees")
    ap.add_argument("--alt", type=float, default=0.0, help="position altitude AMSL, m (default 0)")
    ap.add_argument("--rel-alt", type=float, default=0.0, help="altitude above home, m (default 0)")
    ap.add_argument("--soc", type=float, required=True, help="battery remaining, fraction 0..1")
    ap.add_argument("--voltage", type=float, default=16.2, help="battery voltage, V (default 16.2)")
    ap.add_argument("--rate-hz", type=float, default=10.0, help="telemetry rate (default 10)")
    ap.add_argument("--duration-s", type=float, default=60.0, help="exit 0 after this long (default 60)")
    ap.add_argument(
        "--announce",
        choices=["mavsdk", "full"],
        default="mavsdk",
        help="mavsdk: only MAVSDK's own MISSION_CURRENT (total 0, mission_id 0) after an upload; "
        "full: also MISSION_CURRENT at 1 Hz with total and mission_id, as PX4 sends it",
    )
    ap.add_argument("--commands", action="store_true", help="read commands from stdin (see the module doc)")
    ap.add_argument("--timeout-s", type=float, default=10.0, help="limit for start-up and each upload (default 10)")
    a = ap.parse_args()

    try:
        if not 1 <= a.sysid <= 255:
            raise UsageError("--sysid must be 1..255")
        if not 0.0 <= a.soc <= 1.0:
            raise UsageError("--soc is a fraction 0..1 (MAVSDK's Battery.remaining_percent is too)")
        if not (-90 <= a.lat <= 90 and -180 <= a.lon <= 180):
            raise UsageError("--lat/--lon out of range")
        if not (a.rate_hz > 0 and a.duration_s >= 0 and a.timeout_s > 0):
            raise UsageError("--rate-hz and --timeout-s must be > 0, --duration-s >= 0")
        items = parse_wpl(a.mission) if a.mission else parse_waypoints(a.waypoints)
        return run(a, items)
    except UsageError as e:
        log(f"error: {e}")
        return EXIT_USAGE
    except Failure as e:
        log(f"failed: {e}")
        return EXIT_FAIL


def run(a, items: list[Item]) -> int:
    try:
        from pymavlink import mavutil
        from mavsdk import ComponentType, Configuration, Mavsdk, log_subscribe, LogLevel
        from mavsdk.plugins.mavlink_direct_server import MavlinkDirectServer, MavlinkMessage
        from mavsdk.plugins.mission_raw_server import MissionRawServer
        from mavsdk.plugins import telemetry_server as ts
    except ImportError as e:
        raise Failure(f"{e}: run with the venv that has mavsdk 4 and pymavlink") from e

    def on_log(level, message, _file, _line):
        if level >= LogLevel.INFO:
            log(f"mavsdk {level.name.lower()}: {message}")
        return True  # keep stdout for our own lines

    log_subscribe(on_log)

    # Last resort: whatever hangs (MAVSDK's teardown included), the process
    # is gone shortly after --duration-s.
    def watchdog():
        log(f"watchdog: still running {a.duration_s + 3 * a.timeout_s:.0f} s after start; exiting")
        os._exit(EXIT_FAIL)

    timer = threading.Timer(a.duration_s + 3 * a.timeout_s, watchdog)
    timer.daemon = True
    timer.start()

    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())

    cfg = Configuration.create_with_component_type(ComponentType.AUTOPILOT)
    cfg.system_id = a.sysid
    drone = Mavsdk(cfg)
    compid = cfg.component_id
    res = drone.add_any_connection(a.url)
    if int(res) != 0:
        raise Failure(f"MAVSDK cannot open {a.url}: connection result {res!r}")
    loader = Loader(mavutil, a.timeout_s)
    res = drone.add_any_connection(f"udpout://127.0.0.1:{loader.port}")
    if int(res) != 0:
        raise Failure(f"MAVSDK cannot open the loader link: connection result {res!r}")
    server = drone.server_component()
    missions = MissionRawServer(server)
    telemetry = ts.TelemetryServer(server)
    direct = MavlinkDirectServer(server)

    state = {"seq": 0, "uploads": 0}
    lock = threading.Lock()

    def on_incoming(result, plan, _user_data=None):
        n = len(plan.mission_items) if plan is not None else 0
        log(f"mission server: incoming mission {result!r}, {n} items")
        with lock:
            state["uploads"] += 1

    def on_current(item, _user_data=None):
        with lock:
            state["seq"] = item.seq

    missions.subscribe_incoming_mission(on_incoming)
    missions.subscribe_current_item_changed(on_current)

    target = (a.sysid, compid)
    loader.wait_peer(a.sysid)

    def upload(new_items: list[Item]) -> int:
        loader.upload(target, new_items)
        mid = mission_id(new_items)
        log(f"mission uploaded to our own server: {len(new_items)} items, mission_id {mid}")
        return mid

    held = {"items": items, "id": upload(items), "soc": a.soc}
    pos = {"lat": a.lat, "lon": a.lon, "alt": a.alt, "rel": a.rel_alt}

    def announce() -> None:
        with lock:
            seq = state["seq"]
        fields = {
            "seq": seq,
            "total": len(held["items"]),
            "mission_state": 2 if held["items"] else 1,  # NOT_STARTED / NO_MISSION
            "mission_mode": 0,
            "mission_id": held["id"],
            "fence_id": 0,
            "rally_points_id": 0,
        }
        direct.send_message(
            MavlinkMessage(
                message_name="MISSION_CURRENT",
                system_id=a.sysid,
                component_id=compid,
                fields_json=json.dumps(fields),
            )
        )

    commands: queue.Queue = queue.Queue()
    if a.commands:

        def read_stdin():
            for line in sys.stdin:
                if line.strip():
                    commands.put(line.strip())
            commands.put(None)  # end of stdin

        threading.Thread(target=read_stdin, daemon=True).start()

    def command(line: str) -> bool:
        """Runs one command; False to stop."""
        word, _, rest = line.partition(" ")
        try:
            if word == "quit":
                say("OK quit")
                return False
            if word in ("mission", "waypoints"):
                new = parse_wpl(rest.strip()) if word == "mission" else parse_waypoints(rest)
                held["id"] = upload(new)
                held["items"] = new
                if a.announce == "full":
                    announce()
                say(f"MISSION items={len(new)} mission_id={held['id']}")
            elif word == "current":
                seq = int(rest)
                if not 0 <= seq < len(held["items"]):
                    raise UsageError(f"seq {seq} not in the mission of {len(held['items'])}")
                loader.set_current(target, seq)
            elif word == "soc":
                soc = float(rest)
                if not 0.0 <= soc <= 1.0:
                    raise UsageError("a fraction 0..1")
                held["soc"] = soc
            elif word == "position":
                lat, lon, alt, rel = (float(v) for v in rest.split())
                pos.update(lat=lat, lon=lon, alt=alt, rel=rel)
            else:
                raise UsageError(f"unknown command {word!r}")
        except (UsageError, Failure, ValueError) as e:
            say(f"ERROR {line}: {e}")
            return True
        say(f"OK {line}")
        return True

    period = 1.0 / a.rate_hz
    start = time.monotonic()
    next_announce = start
    home = ts.Position(a.lat, a.lon, a.alt - a.rel_alt, 0.0)
    ready = False
    while not stop.is_set():
        now = time.monotonic()
        if now - start >= a.duration_s:
            log("--duration-s reached")
            break
        try:
            telemetry.publish_position(
                ts.Position(pos["lat"], pos["lon"], pos["alt"], pos["rel"]),
                ts.VelocityNed(0.0, 0.0, 0.0),
                ts.Heading(0.0),
            )
            telemetry.publish_home(home)
            telemetry.publish_extended_sys_state(ts.VtolState.UNDEFINED, ts.LandedState.ON_GROUND)
            # MAVSDK sends battery_remaining = (int)(float(remaining) * 100),
            # a truncation: 0.42 would arrive as 41 %. Half a percent more
            # makes it round(soc * 100).
            telemetry.publish_battery(ts.Battery(a.voltage, held["soc"] + 0.005))
        except Exception as e:  # MAVSDK raises its own error types
            raise Failure(f"publishing telemetry: {e}") from e
        if a.announce == "full" and now >= next_announce:
            next_announce = now + 1.0
            announce()
        if not ready:
            ready = True
            say(
                f"READY sysid={a.sysid} compid={compid} items={len(held['items'])} "
                f"mission_id={held['id']} url={a.url}"
            )
        loader.pump()
        while True:
            try:
                line = commands.get_nowait()
            except queue.Empty:
                break
            if line is None or not command(line):
                stop.set()
                break
        time.sleep(max(0.0, period - (time.monotonic() - now)))
    drone.destroy()
    return EXIT_OK


if __name__ == "__main__":
    sys.exit(main())
