#!/usr/bin/env python3
"""A pymavlink ground station flying one mission on one simulated vehicle.

Connects over UDP to a `droneport-sim` vehicle port (PX4's API link: the
simulator answers the address that spoke last), checks its HEARTBEAT,
uploads a mission built around the vehicle's home (take-off, waypoints, a
DO_CHANGE_SPEED, a landing at home), downloads it back and compares it item
by item, arms (MAV_CMD_COMPONENT_ARM_DISARM), starts it
(MAV_CMD_MISSION_START) and follows the flight through MISSION_ITEM_REACHED,
MISSION_CURRENT, GLOBAL_POSITION_INT, BATTERY_STATUS, EXTENDED_SYS_STATE and
HEARTBEAT until the vehicle has landed and disarmed.

Prints one JSON object on stdout (`"ok": true` and the observations). Any
check that fails, or any wait that times out, ends the run with exit code 1,
a JSON object with `"ok": false` and `"failed": "<what>"` on stdout, and the
same message on stderr. Exit code 2: bad command line.

Every wait is bounded: `--timeout` (connect, mission transfers, commands)
and `--flight-timeout` (the flight), both wall-clock seconds.
"""

import argparse
import json
import math
import os
import socket
import sys
import time

os.environ["MAVLINK20"] = "1"  # before the dialect is loaded: speak MAVLink 2

from pymavlink import mavutil  # noqa: E402
from peer_common import (MODE_HOLD, MODE_MISSION, Failure, f32, ground_m, model_flight_s,
                         offset, same_float)

mavutil.set_dialect("common")
mavlink = mavutil.mavlink

ARMED = mavlink.MAV_MODE_FLAG_SAFETY_ARMED
# What the protocols below wait for; other messages are only observed.
INBOX = {"COMMAND_ACK", "MISSION_ACK", "MISSION_COUNT", "MISSION_ITEM_INT",
         "MISSION_REQUEST", "MISSION_REQUEST_INT"}


class Link:
    """One UDP MAVLink link to one vehicle, with everything it observed."""

    def __init__(self, args):
        self.args = args
        self.sysid = args.sysid
        self.conn = mavutil.mavlink_connection(
            f"udpout:{args.host}:{args.port}",
            source_system=args.gcs_sysid,
            source_component=mavlink.MAV_COMP_ID_MISSIONPLANNER,
            dialect="common",
        )
        if self.conn.mavlink20() is not True:
            raise Failure("pymavlink did not select MAVLink 2")
        # Heartbeats at 2 Hz of simulated time keep the vehicle's data-link
        # check (10 s simulated) happy whatever the speed-up.
        self.hb_period = min(0.5, 0.5 / args.speedup)
        self.next_hb = 0.0
        self.sim_ms = None  # latest GLOBAL_POSITION_INT time_boot_ms
        self.heartbeats = []  # (wall_s, sim_ms, custom_mode, base_mode)
        self.hb_fields = set()  # (type, autopilot, mavlink_version)
        self.frames = 0
        self.non_v2 = 0
        self.bad = 0
        self.other_systems = set()
        self.positions = []  # (sim_ms, lat, lon, rel_alt_m)
        self.battery = []  # (sim_ms, remaining %)
        self.reached = []
        self.reached_ms = []  # simulated time of each MISSION_ITEM_REACHED
        self.current = []  # (seq, mission_state) changes
        self.landed_state = None
        self.landed_changes = []  # (sim_ms, landed_state)
        self.home = None
        self.inbox = []  # messages for the protocol in progress

    # ------------------------------------------------------------ plumbing

    def send_heartbeat(self):
        self.conn.mav.heartbeat_send(
            mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0
        )

    def pump(self, wall_s):
        """Receive (and observe) for up to wall_s seconds; send heartbeats."""
        end = time.monotonic() + wall_s
        while True:
            now = time.monotonic()
            if now >= self.next_hb:
                self.send_heartbeat()
                self.next_hb = now + self.hb_period
            left = min(end, self.next_hb) - now
            try:
                msg = self.conn.recv_match(blocking=True, timeout=max(left, 0.0))
            except (ConnectionRefusedError, ConnectionResetError, socket.error):
                msg = None  # ICMP port unreachable before the simulator binds
            if msg is not None:
                self.observe(msg)
            if time.monotonic() >= end:
                return

    def observe(self, msg):
        t = msg.get_type()
        if t == "BAD_DATA":
            self.bad += 1
            return
        self.frames += 1
        if msg.get_msgbuf()[0] != mavlink.PROTOCOL_MARKER_V2:
            self.non_v2 += 1
        if msg.get_srcSystem() != self.sysid:
            self.other_systems.add(msg.get_srcSystem())
            return
        if t == "HEARTBEAT":
            self.heartbeats.append(
                (time.monotonic(), self.sim_ms, msg.custom_mode, msg.base_mode)
            )
            self.hb_fields.add((msg.type, msg.autopilot, msg.mavlink_version))
            return
        if t == "GLOBAL_POSITION_INT":
            self.sim_ms = msg.time_boot_ms
            self.positions.append(
                (msg.time_boot_ms, msg.lat / 1e7, msg.lon / 1e7, msg.relative_alt / 1e3)
            )
            return
        if t == "BATTERY_STATUS":
            self.battery.append((self.sim_ms, msg.battery_remaining))
            return
        if t == "MISSION_ITEM_REACHED":
            self.reached.append(msg.seq)
            self.reached_ms.append(self.sim_ms)
            return
        if t == "MISSION_CURRENT":
            cur = (msg.seq, msg.mission_state)
            if not self.current or self.current[-1] != cur:
                self.current.append(cur)
            return
        if t == "EXTENDED_SYS_STATE":
            if msg.landed_state != self.landed_state:
                self.landed_changes.append((self.sim_ms, msg.landed_state))
            self.landed_state = msg.landed_state
            return
        if t == "HOME_POSITION":
            self.home = (msg.latitude / 1e7, msg.longitude / 1e7, msg.altitude / 1e3)
            return
        if t in INBOX:
            self.inbox.append(msg)

    def wait(self, what, timeout, cond):
        """Pump until cond() is truthy; Failure naming `what` on timeout."""
        end = time.monotonic() + timeout
        while True:
            r = cond()
            if r:
                return r
            left = end - time.monotonic()
            if left <= 0:
                raise Failure(f"timed out after {timeout:.1f} s waiting for {what}")
            self.pump(min(left, 0.02))

    def take(self, kinds, pred=lambda m: True):
        """The first inbox message of one of `kinds` matching pred, removed."""
        for i, m in enumerate(self.inbox):
            if m.get_type() in kinds and pred(m):
                return self.inbox.pop(i)
        return None

    # ------------------------------------------------------------ protocols

    def connect(self):
        def got():
            return (len(self.heartbeats) >= 3 and self.home is not None
                    and self.landed_state is not None)

        self.wait(
            f"HEARTBEAT, HOME_POSITION and EXTENDED_SYS_STATE from sysid {self.sysid} on "
            f"{self.args.host}:{self.args.port}",
            self.args.timeout,
            got,
        )

    def command(self, cmd, *params):
        """COMMAND_LONG with retries; returns the COMMAND_ACK result."""
        p = list(params) + [0.0] * (7 - len(params))
        for attempt in range(5):
            self.conn.mav.command_long_send(self.sysid, 1, cmd, attempt, *p)
            try:
                ack = self.wait(
                    f"COMMAND_ACK of command {cmd}",
                    self.args.timeout / 5,
                    lambda: self.take(("COMMAND_ACK",), lambda m: m.command == cmd),
                )
                return ack.result
            except Failure:
                continue
        raise Failure(f"no COMMAND_ACK for command {cmd} after 5 attempts")

    def upload(self, items):
        """Mission upload; returns the request message types seen.

        (pymavlink 2.4.50's common.xml predates the opaque_id fields of
        MISSION_ACK, MISSION_COUNT and MISSION_CURRENT: they are not checked.)
        """
        self.inbox.clear()
        kinds = []
        sent_count = 0
        deadline = time.monotonic() + self.args.timeout
        last_activity = 0.0
        while True:
            if time.monotonic() > deadline:
                raise Failure(f"mission upload timed out (requests seen: {kinds})")
            if time.monotonic() - last_activity > 1.0:
                if sent_count >= 5:
                    raise Failure("mission upload: the vehicle stopped requesting items")
                self.conn.mav.mission_count_send(
                    self.sysid, 1, len(items), mavlink.MAV_MISSION_TYPE_MISSION
                )
                sent_count += 1
                last_activity = time.monotonic()
            self.pump(0.01)
            while True:
                m = self.take(("MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ACK"))
                if m is None:
                    break
                if m.mission_type != mavlink.MAV_MISSION_TYPE_MISSION:
                    continue
                last_activity = time.monotonic()
                if m.get_type() == "MISSION_ACK":
                    if m.type != mavlink.MAV_MISSION_ACCEPTED:
                        raise Failure(f"mission upload refused: MISSION_ACK type {m.type}")
                    return kinds
                if not 0 <= m.seq < len(items):
                    raise Failure(f"mission upload: request for seq {m.seq} of {len(items)}")
                kinds.append(m.get_type())
                it = items[m.seq]
                self.conn.mav.mission_item_int_send(
                    self.sysid,
                    1,
                    it["seq"],
                    it["frame"],
                    it["command"],
                    it["current"],
                    it["autocontinue"],
                    it["param1"],
                    it["param2"],
                    it["param3"],
                    it["param4"],
                    it["x"],
                    it["y"],
                    it["z"],
                    mavlink.MAV_MISSION_TYPE_MISSION,
                )

    def download(self):
        """Mission download with per-request retries; the items."""
        self.inbox.clear()
        count_msg = None
        for _ in range(5):
            self.conn.mav.mission_request_list_send(
                self.sysid, 1, mavlink.MAV_MISSION_TYPE_MISSION
            )
            try:
                count_msg = self.wait(
                    "MISSION_COUNT",
                    self.args.timeout / 5,
                    lambda: self.take(("MISSION_COUNT",)),
                )
                break
            except Failure:
                continue
        if count_msg is None:
            raise Failure("mission download: no MISSION_COUNT after 5 requests")
        got = []
        for seq in range(count_msg.count):
            item = None
            for _ in range(5):
                self.conn.mav.mission_request_int_send(
                    self.sysid, 1, seq, mavlink.MAV_MISSION_TYPE_MISSION
                )
                try:
                    item = self.wait(
                        f"MISSION_ITEM_INT {seq}",
                        self.args.timeout / 5,
                        lambda: self.take(
                            ("MISSION_ITEM_INT", "MISSION_ACK"),
                            lambda m, s=seq: m.get_type() == "MISSION_ACK" or m.seq == s,
                        ),
                    )
                    break
                except Failure:
                    continue
            if item is None:
                raise Failure(f"mission download: no MISSION_ITEM_INT {seq} after 5 requests")
            if item.get_type() == "MISSION_ACK":
                raise Failure(f"mission download: MISSION_ACK type {item.type} for seq {seq}")
            got.append(item)
        self.conn.mav.mission_ack_send(
            self.sysid, 1, mavlink.MAV_MISSION_ACCEPTED, mavlink.MAV_MISSION_TYPE_MISSION
        )
        return got


def build_mission(home_lat, home_lon, alt, speed, climb, descent):
    """Take-off over home, three waypoints (one higher), a DO_CHANGE_SPEED,
    back over home and a landing there. Returns (items, positional targets
    (lat, lon, rel alt), path length in metres, flight time in seconds as
    the planning model budgets it at `speed` with the vertical rates)."""
    nan = float("nan")
    relative = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    pts = [
        offset(home_lat, home_lon, 60.0, 0.0) + (alt,),
        offset(home_lat, home_lon, 60.0, 60.0) + (alt + 10.0,),
        offset(home_lat, home_lon, 0.0, 60.0) + (alt,),
    ]

    def item(command, frame, p, x=0, y=0, z=0.0):
        return {
            "frame": frame,
            "command": command,
            "current": 0,
            "autocontinue": 1,
            "param1": p[0],
            "param2": p[1],
            "param3": p[2],
            "param4": p[3],
            "x": x,
            "y": y,
            "z": z,
        }

    def e7(d):
        return int(round(d * 1e7))

    items = [
        item(mavlink.MAV_CMD_NAV_TAKEOFF, relative, [0.0, 0.0, 0.0, nan],
             e7(home_lat), e7(home_lon), alt),
        item(mavlink.MAV_CMD_NAV_WAYPOINT, relative, [0.0, 2.0, 0.0, nan],
             e7(pts[0][0]), e7(pts[0][1]), pts[0][2]),
        item(mavlink.MAV_CMD_DO_CHANGE_SPEED, mavlink.MAV_FRAME_MISSION,
             [1.0, 8.0, -1.0, 0.0]),
        item(mavlink.MAV_CMD_NAV_WAYPOINT, relative, [0.0, 2.0, 0.0, nan],
             e7(pts[1][0]), e7(pts[1][1]), pts[1][2]),
        item(mavlink.MAV_CMD_NAV_WAYPOINT, relative, [0.0, 2.0, 0.0, 45.0],
             e7(pts[2][0]), e7(pts[2][1]), pts[2][2]),
        item(mavlink.MAV_CMD_NAV_WAYPOINT, relative, [0.0, 2.0, 0.0, nan],
             e7(home_lat), e7(home_lon), alt),
        item(mavlink.MAV_CMD_NAV_LAND, relative, [0.0, 0.0, 0.0, nan],
             e7(home_lat), e7(home_lon), 0.0),
    ]
    for i, it in enumerate(items):
        it["seq"] = i
    items[0]["current"] = 1
    over_home = (home_lat, home_lon, alt)
    targets = [over_home] + pts + [over_home, (home_lat, home_lon, 0.0)]
    # The model of FORMAT.md with vertical rates: a vertical take-off, then
    # every leg a straight line with each axis capped (horizontal at
    # `speed`, rising at `climb`, sinking at `descent`); the landing is
    # straight down. DO_CHANGE_SPEED sets the vehicle's own speed again.
    legs = [(home_lat, home_lon, 0.0), over_home] + pts + [over_home, (home_lat, home_lon, 0.0)]
    length = sum(math.hypot(ground_m(a[0], a[1], b[0], b[1]), b[2] - a[2])
                 for a, b in zip(legs, legs[1:]))
    return items, targets, length, model_flight_s(legs, speed, climb, descent)


def compare(sent, got):
    """Item-by-item differences between the upload and the download."""
    diffs = []
    if len(sent) != len(got):
        diffs.append(f"count {len(sent)} uploaded, {len(got)} downloaded")
    for s, g in zip(sent, got):
        for k in ("seq", "frame", "command", "autocontinue", "x", "y"):
            if s[k] != getattr(g, k):
                diffs.append(f"item {s['seq']} {k}: sent {s[k]}, got {getattr(g, k)}")
        for k in ("param1", "param2", "param3", "param4", "z"):
            a = f32(s[k])
            if not same_float(a, getattr(g, k)):
                diffs.append(f"item {s['seq']} {k}: sent {s[k]}, got {getattr(g, k)}")
        if g.mission_type != mavlink.MAV_MISSION_TYPE_MISSION:
            diffs.append(f"item {s['seq']} mission_type {g.mission_type}")
    return diffs


def run(args, out):
    t0 = time.monotonic()
    link = Link(args)
    out["link"] = f"udpout:{args.host}:{args.port}"
    link.connect()
    hb_kinds = sorted(link.hb_fields)
    if hb_kinds != [(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, 3)]:
        raise Failure(f"HEARTBEAT (type, autopilot, mavlink_version) {hb_kinds}, "
                      "expected [(2, 12, 3)]")
    mode, base = link.heartbeats[-1][2], link.heartbeats[-1][3]
    out["mode_before"] = f"{mode:#010x}"
    # A fresh vehicle is in Hold; one that has flown a mission stays in Mission.
    if mode not in (MODE_HOLD, MODE_MISSION) or base & ARMED \
            or link.landed_state != mavlink.MAV_LANDED_STATE_ON_GROUND:
        raise Failure(f"before arming: custom_mode {mode:#x}, base_mode {base:#x}, "
                      f"landed state {link.landed_state}; expected Hold or Mission, "
                      "disarmed, on ground")
    home_lat, home_lon, home_amsl = link.home
    out["home"] = [home_lat, home_lon, home_amsl]

    items, targets, length, flight_s = build_mission(
        home_lat, home_lon, args.alt, args.speed, args.climb, args.descent)
    kinds = link.upload(items)
    out["mission"] = {"items": len(items), "path_m": round(length, 3),
                      "model_flight_s": round(flight_s, 3), "upload_requests": kinds}
    got = link.download()
    diffs = compare(items, got)
    out["mission"]["download_equal"] = not diffs
    if diffs:
        raise Failure("downloaded mission differs: " + "; ".join(diffs))

    n = len(items)
    link.reached.clear()
    link.reached_ms.clear()
    link.current.clear()
    bat_before = [b for _, b in link.battery]
    hb_start = len(link.heartbeats)
    pos_start = len(link.positions)
    bat_start = len(link.battery)
    res = link.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
    if res != mavlink.MAV_RESULT_ACCEPTED:
        raise Failure(f"arming refused: COMMAND_ACK result {res}")
    res = link.command(mavlink.MAV_CMD_MISSION_START, 0.0, float(n - 1))
    if res != mavlink.MAV_RESULT_ACCEPTED:
        raise Failure(f"MAV_CMD_MISSION_START refused: COMMAND_ACK result {res}")
    link.wait(f"MISSION_ITEM_REACHED {n - 1}", args.flight_timeout,
              lambda: (n - 1) in link.reached)

    def down():
        hb = link.heartbeats[-1]
        return (link.landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND
                and not hb[3] & ARMED and len(link.heartbeats) > hb_start)

    link.wait("landed and disarmed after the mission", args.timeout, down)
    link.pump(0.2)  # what follows the disarm (MISSION_CURRENT reset)

    # --------------------------------------------------------- heartbeat
    hbs = link.heartbeats
    sim_t = [h[1] for h in hbs if h[1] is not None]
    intervals = [(b - a) / 1000.0 for a, b in zip(sim_t, sim_t[1:])]
    wall = hbs[-1][0] - hbs[0][0]
    modes = sorted({h[2] for h in hbs[hb_start:]})
    out["heartbeat"] = {
        "count": len(hbs),
        "mavlink2_frames": link.frames - link.non_v2,
        "non_mavlink2_frames": link.non_v2,
        "bad_frames": link.bad,
        "type": hb_kinds[0][0],
        "autopilot": hb_kinds[0][1],
        "sim_interval_mean_s": round(sum(intervals) / len(intervals), 4) if intervals else None,
        "sim_interval_min_s": round(min(intervals), 4) if intervals else None,
        "sim_interval_max_s": round(max(intervals), 4) if intervals else None,
        "wall_rate_hz": round((len(hbs) - 1) / wall, 3) if wall > 0 else None,
        "modes_in_flight": [f"{m:#010x}" for m in modes],
        "armed_seen": any(h[3] & ARMED for h in hbs[hb_start:]),
    }
    if link.non_v2 or link.bad:
        raise Failure(f"{link.non_v2} frames not MAVLink 2, {link.bad} undecodable")
    if len(intervals) < 3:
        raise Failure(f"only {len(intervals)} heartbeat intervals with a simulated time")
    mean = sum(intervals) / len(intervals)
    if not (0.9 <= mean <= 1.1) or min(intervals) < 0.5 or max(intervals) > 1.5:
        raise Failure(f"heartbeat not at 1 Hz of simulated time: mean {mean:.3f} s, "
                      f"min {min(intervals):.3f}, max {max(intervals):.3f}")
    if MODE_MISSION not in modes or not out["heartbeat"]["armed_seen"]:
        raise Failure(f"no armed Mission-mode heartbeat in flight (modes {modes})")

    # ------------------------------------------------------------ progress
    current_seqs = [s for s, _ in link.current]
    flight_seqs = []
    after = []
    for i, s in enumerate(current_seqs):
        if flight_seqs and s < flight_seqs[-1]:
            after = current_seqs[i:]  # a reset (PX4 before 2026 reset to 0 on disarm)
            break
        if not flight_seqs or s != flight_seqs[-1]:
            flight_seqs.append(s)
    states = [st for _, st in link.current]
    out["progress"] = {
        "reached": link.reached,
        "mission_current": flight_seqs,
        "mission_current_after_disarm": after,
        "complete_state_seen": mavlink.MISSION_STATE_COMPLETE in states,
    }
    if link.reached != list(range(n)):
        raise Failure(f"MISSION_ITEM_REACHED {link.reached}, expected {list(range(n))}")
    # A DO_* item completes in the step that makes it current, so the
    # simulator (like PX4's streamed MISSION_CURRENT) may skip it; every
    # positional item takes time and must show.
    nav = [i for i, it in enumerate(items) if it["frame"] != mavlink.MAV_FRAME_MISSION]
    if (any(s not in range(n) for s in flight_seqs)
            or any(s not in flight_seqs for s in nav)):
        raise Failure(f"MISSION_CURRENT went {flight_seqs}: expected increasing seqs "
                      f"of 0..{n - 1} with every positional item {nav}")
    if after:
        raise Failure(f"MISSION_CURRENT went back after the flight {after}: "
                      "PX4 (2026) keeps the current item on disarm")

    # ------------------------------------------------------------ position
    pos = link.positions[pos_start:]
    if len(pos) < 100:
        raise Failure(f"only {len(pos)} GLOBAL_POSITION_INT in flight")
    misses = []
    for lat, lon, alt in targets:
        misses.append(round(min(math.hypot(ground_m(lat, lon, p[1], p[2]), p[3] - alt)
                                for p in pos), 3))
    first_up = next((p for p in pos if p[3] > 0.05), None)
    last_up = next((p for p in reversed(pos) if p[3] > 0.05), None)
    end = pos[-1]
    airborne = (last_up[0] - first_up[0]) / 1000.0 if first_up and last_up else 0.0
    out["position"] = {
        "samples": len(pos),
        "max_rel_alt_m": round(max(p[3] for p in pos), 3),
        "max_dist_from_home_m": round(max(ground_m(home_lat, home_lon, p[1], p[2])
                                          for p in pos), 3),
        "target_miss_m": misses,
        "final_dist_from_home_m": round(ground_m(home_lat, home_lon, end[1], end[2]), 3),
        "final_rel_alt_m": end[3],
        "airborne_sim_s": round(airborne, 3),
        "takeoff_sim_s": first_up[0] / 1000.0 if first_up else None,
        "reached_sim_s": [None if t is None else t / 1000.0 for t in link.reached_ms],
    }
    if max(misses) > 1.0:
        raise Failure(f"the flight missed a mission target: misses {misses} m")
    if out["position"]["final_dist_from_home_m"] > 1.0 or abs(end[3]) > 0.1:
        raise Failure(f"did not land at home: {out['position']}")

    # ------------------------------------------------------------- battery
    bat = [b for _, b in link.battery[bat_start:]]
    out["battery"] = {"before_pct": bat_before[-1] if bat_before else None,
                      "start_pct": bat[0] if bat else None,
                      "end_pct": bat[-1] if bat else None, "samples": len(bat)}
    if len(bat) < 3:
        raise Failure(f"only {len(bat)} BATTERY_STATUS in flight")
    if any(b > a for a, b in zip(bat, bat[1:])):
        raise Failure(f"BATTERY_STATUS rose in flight: {bat}")
    if not bat[-1] < bat[0]:
        raise Failure(f"BATTERY_STATUS did not fall: {bat[0]} -> {bat[-1]} %")
    out["landed"] = True
    out["disarmed"] = True
    out["wall_s"] = round(time.monotonic() - t0, 3)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--host", default="127.0.0.1", help="simulator address")
    ap.add_argument("--port", type=int, required=True, help="the vehicle's UDP port")
    ap.add_argument("--sysid", type=int, default=1, help="the vehicle's system id")
    ap.add_argument("--gcs-sysid", type=int, default=255, help="our system id")
    ap.add_argument("--speedup", type=float, default=1.0,
                    help="the simulator's --speedup (sets our heartbeat rate)")
    ap.add_argument("--alt", type=float, default=20.0, help="mission altitude, m above home")
    ap.add_argument("--speed", type=float, default=8.0, help="the vehicle's speed, m/s")
    ap.add_argument("--climb", type=float, default=2.0, help="the vehicle's climb rate, m/s")
    ap.add_argument("--descent", type=float, default=1.0, help="the vehicle's descent rate, m/s")
    ap.add_argument("--timeout", type=float, default=10.0,
                    help="wall seconds for connecting, each transfer and command")
    ap.add_argument("--flight-timeout", type=float, default=60.0,
                    help="wall seconds for the flight")
    args = ap.parse_args()
    if not args.speedup > 0:
        ap.error("--speedup must be positive")
    out = {"client": "pymavlink", "ok": False}
    try:
        run(args, out)
    except Failure as e:
        out["failed"] = str(e)
        print(json.dumps(out), flush=True)
        print(f"pymavlink_client: FAILED: {e}", file=sys.stderr)
        return 1
    out["ok"] = True
    print(json.dumps(out), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
