#!/usr/bin/env python3
"""A MAVSDK ground station flying one mission on one simulated vehicle.

Uses PyPI `mavsdk` 4 (the native binding: its C++ core is bundled and
called through ctypes). Connects with `udpout://HOST:PORT` to a
`droneport-sim` vehicle port, waits for the autopilot (`first_autopilot`),
checks what MAVSDK made of it (PX4, multicopter) and its HEARTBEAT, uploads
a mission around the vehicle's home with MissionRaw (take-off, three
waypoints, RETURN_TO_LAUNCH), downloads it back and compares it item by
item, arms with Action, starts with MissionRaw and follows the flight with
Telemetry (position, battery, armed, landed state, flight mode), MissionRaw
progress and MavlinkDirect (raw HEARTBEAT, MISSION_ITEM_REACHED,
MISSION_CURRENT, GLOBAL_POSITION_INT for the simulated clock) until the
vehicle has landed and disarmed.

MAVSDK sends its own HEARTBEAT at 1 Hz of wall time; the simulator's
data-link check runs on simulated time (10 s), so with `--speedup` above a
few we add GCS heartbeats through MavlinkDirect at 2 Hz of simulated time.

Prints one JSON object on stdout (`"ok": true` and the observations);
MAVSDK's own log goes to stderr. A failed check or a wait that timed out
ends the run with exit code 1, `"ok": false` and `"failed": "<what>"` in the
JSON and the message on stderr; a watchdog ends the process the same way if
anything at all hangs past `--total-timeout`. Exit code 2: bad command line.
"""

import argparse
import json
import math
import os
import sys
import threading
import time

from mavsdk import ComponentType, Configuration, Mavsdk, log_subscribe
from mavsdk.autopilot import Autopilot
from mavsdk.plugins.action import Action, ActionResult
from mavsdk.plugins.mavlink_direct import MavlinkDirect, MavlinkMessage
from mavsdk.plugins.mission_raw import MissionItem, MissionRaw, MissionRawResult
from mavsdk.plugins.telemetry import FlightMode, LandedState, Telemetry
from mavsdk.vehicle import Vehicle
from peer_common import (MODE_HOLD, MODE_MISSION, Failure, f32, ground_m, model_flight_s,
                         offset, same_float)

ARMED = 128  # MAV_MODE_FLAG_SAFETY_ARMED
FRAME_MISSION = 2
FRAME_GLOBAL_RELATIVE_ALT_INT = 6
CMD_WAYPOINT, CMD_RTL, CMD_TAKEOFF = 16, 20, 22
MISSION_STATE_COMPLETE = 5


class Observed:
    """Everything the callbacks (on MAVSDK's thread) saw, under one lock."""

    def __init__(self, sysid):
        self.sysid = sysid
        self.lock = threading.Lock()
        self.sim_ms = None
        self.heartbeats = []  # (wall_s, sim_ms, custom_mode, base_mode)
        self.hb_fields = set()  # (type, autopilot, mavlink_version)
        self.hb_from = set()  # (sysid, compid)
        self.reached = []
        self.reached_ms = []
        self.current = []  # (seq, mission_state, mission_id, total) changes
        self.progress = []  # MissionRaw (current, total) changes
        self.positions = []  # Telemetry: (sim_ms, lat, lon, rel_alt)
        self.battery = []  # Telemetry remaining_percent
        self.armed = None
        self.landed = None
        self.modes = []  # Telemetry flight modes, changes
        self.first_up_ms = None  # GLOBAL_POSITION_INT: first sample above home
        self.last_up_ms = None
        self.callback_errors = []

    def guard(self, fn):
        """A callback that records its exceptions instead of losing them."""

        def cb(*a):
            try:
                with self.lock:
                    fn(*a)
            except Exception as e:  # noqa: BLE001 - reported as a failure
                self.callback_errors.append(f"{fn.__name__}: {e!r}")

        return cb


# PX4's RTL_RETURN_ALT, which the simulator uses: RTL climbs to at least this.
RTL_RETURN_ALT_M = 60.0


def build_mission(home_lat, home_lon, alt, speed, climb, descent):
    """Take-off over home, three waypoints (the middle one 10 m higher),
    RETURN_TO_LAUNCH (frame MISSION, as PX4 wants). Returns (items,
    positional targets (lat, lon, rel alt), path length in metres, flight
    time in seconds as the planning model budgets it)."""
    nan = float("nan")
    pts = [
        offset(home_lat, home_lon, 0.0, 50.0) + (alt,),
        offset(home_lat, home_lon, 50.0, 50.0) + (alt + 10.0,),
        offset(home_lat, home_lon, 50.0, 0.0) + (alt,),
    ]

    def e7(d):
        return int(round(d * 1e7))

    def item(seq, command, frame, p, x=0, y=0, z=0.0):
        return MissionItem(seq=seq, frame=frame, command=command, current=int(seq == 0),
                           autocontinue=1, param1=p[0], param2=p[1], param3=p[2],
                           param4=p[3], x=x, y=y, z=z, mission_type=0)

    rel = FRAME_GLOBAL_RELATIVE_ALT_INT
    items = [
        item(0, CMD_TAKEOFF, rel, [0.0, 0.0, 0.0, nan], e7(home_lat), e7(home_lon), alt),
        item(1, CMD_WAYPOINT, rel, [0.0, 1.0, 0.0, nan], e7(pts[0][0]), e7(pts[0][1]), pts[0][2]),
        item(2, CMD_WAYPOINT, rel, [0.0, 1.0, 0.0, 90.0], e7(pts[1][0]), e7(pts[1][1]),
             pts[1][2]),
        item(3, CMD_WAYPOINT, rel, [0.0, 1.0, 0.0, nan], e7(pts[2][0]), e7(pts[2][1]), pts[2][2]),
        item(4, CMD_RTL, FRAME_MISSION, [0.0, 0.0, 0.0, 0.0]),
    ]
    targets = [(home_lat, home_lon, alt)] + pts + [(home_lat, home_lon, 0.0)]
    # Vertical take-off, straight legs, then RTL as PX4 (and the planner's
    # model) flies it: straight up to the return altitude (60 m above home,
    # never down), back over home at it, descent; all at one speed.
    ret = max(pts[-1][2], RTL_RETURN_ALT_M)
    legs = ([(home_lat, home_lon, 0.0), (home_lat, home_lon, alt)] + pts
            + [(pts[-1][0], pts[-1][1], ret), (home_lat, home_lon, ret), (home_lat, home_lon, 0.0)])
    length = sum(math.hypot(ground_m(a[0], a[1], b[0], b[1]), b[2] - a[2])
                 for a, b in zip(legs, legs[1:]))
    return items, targets, length, model_flight_s(legs, speed, climb, descent)


def compare(sent, got):
    diffs = []
    if len(sent) != len(got):
        diffs.append(f"count {len(sent)} uploaded, {len(got)} downloaded")
    for s, g in zip(sent, got):
        for k in ("seq", "frame", "command", "autocontinue", "x", "y", "mission_type"):
            if getattr(s, k) != getattr(g, k):
                diffs.append(f"item {s.seq} {k}: sent {getattr(s, k)}, got {getattr(g, k)}")
        for k in ("param1", "param2", "param3", "param4", "z"):
            if not same_float(f32(getattr(s, k)), getattr(g, k)):
                diffs.append(f"item {s.seq} {k}: sent {getattr(s, k)}, got {getattr(g, k)}")
    return diffs


class Client:
    def __init__(self, args, out):
        self.args = args
        self.out = out
        self.obs = Observed(args.sysid)
        self.stop = threading.Event()
        self.mavsdk = None

    # ------------------------------------------------------------ plumbing

    def wait(self, what, timeout, cond):
        end = time.monotonic() + timeout
        while True:
            with self.obs.lock:
                r = cond()
            if r:
                return r
            if self.obs.callback_errors:
                raise Failure(f"callback failed: {self.obs.callback_errors[0]}")
            if time.monotonic() >= end:
                raise Failure(f"timed out after {timeout:.1f} s waiting for {what}")
            time.sleep(0.005)

    def call(self, what, start, timeout=None):
        """Run a MAVSDK *_async call; its callback's first argument, bounded."""
        timeout = timeout or self.args.timeout
        done = threading.Event()
        res = []

        def cb(*a):
            res.append(a)
            done.set()

        start(cb)
        if not done.wait(timeout):
            raise Failure(f"{what}: no result from MAVSDK within {timeout:.1f} s")
        return res[0]

    def heartbeats(self, md):
        """Extra GCS heartbeats at 2 Hz of simulated time (see the module doc)."""
        period = 0.5 / self.args.speedup
        msg = MavlinkMessage(
            message_name="HEARTBEAT", system_id=245, component_id=190,
            target_system_id=0, target_component_id=0,
            fields_json=json.dumps({"type": 6, "autopilot": 8, "base_mode": 0,
                                    "custom_mode": 0, "system_status": 4,
                                    "mavlink_version": 3}))
        while not self.stop.wait(period):
            try:
                md.send_message(msg)
            except Exception as e:  # noqa: BLE001 - reported as a failure
                self.obs.callback_errors.append(f"heartbeat send: {e!r}")
                return

    # ------------------------------------------------------------ the run

    def run(self):
        a, out, obs = self.args, self.out, self.obs
        t0 = time.monotonic()
        cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
        m = self.mavsdk = Mavsdk(cfg)
        out["mavsdk_version"] = m.version()
        url = f"udpout://{a.host}:{a.port}"
        out["link"] = url
        r = m.add_any_connection(url)
        if r != 0:
            raise Failure(f"add_any_connection({url}): {r!r}")
        system = m.first_autopilot(a.timeout)
        if system is None:
            raise Failure(f"no autopilot found on {url} within {a.timeout:.1f} s")
        out["autopilot"] = {
            "sysid": system.get_system_id(),
            "autopilot_type": system.autopilot_type().name,
            "vehicle_type": system.vehicle_type().name,
            "component_ids": system.component_ids(),
        }
        if (system.get_system_id() != a.sysid or system.autopilot_type() != Autopilot.PX4
                or system.vehicle_type() != Vehicle.MULTICOPTER):
            raise Failure(f"MAVSDK sees {out['autopilot']}: expected sysid {a.sysid}, "
                          "PX4, MULTICOPTER")

        md = MavlinkDirect(system)
        tel = Telemetry(system)
        act = Action(system)
        mr = MissionRaw(system)
        hb_thread = threading.Thread(target=self.heartbeats, args=(md,), daemon=True)
        hb_thread.start()

        def on_gpi(msg, _ud):
            if msg.system_id != a.sysid:
                return
            f = json.loads(msg.fields_json)
            obs.sim_ms = f["time_boot_ms"]
            if f["relative_alt"] > 50:
                if obs.first_up_ms is None:
                    obs.first_up_ms = f["time_boot_ms"]
                obs.last_up_ms = f["time_boot_ms"]

        def on_hb(msg, _ud):
            if msg.system_id != a.sysid:
                return
            f = json.loads(msg.fields_json)
            obs.heartbeats.append((time.monotonic(), obs.sim_ms, f["custom_mode"],
                                   f["base_mode"]))
            obs.hb_fields.add((f["type"], f["autopilot"], f["mavlink_version"]))
            obs.hb_from.add((msg.system_id, msg.component_id))

        def on_reached(msg, _ud):
            if msg.system_id == a.sysid:
                obs.reached.append(json.loads(msg.fields_json)["seq"])
                obs.reached_ms.append(obs.sim_ms)

        def on_current(msg, _ud):
            if msg.system_id != a.sysid:
                return
            f = json.loads(msg.fields_json)
            c = (f["seq"], f["mission_state"], f["mission_id"], f["total"])
            if not obs.current or obs.current[-1] != c:
                obs.current.append(c)

        def on_progress(p, _ud):
            c = (p.current, p.total)
            if not obs.progress or obs.progress[-1] != c:
                obs.progress.append(c)

        def on_position(p, _ud):
            obs.positions.append((obs.sim_ms, p.latitude_deg, p.longitude_deg,
                                  p.relative_altitude_m))

        def on_battery(b, _ud):
            obs.battery.append(b.remaining_percent)

        def on_armed(x, _ud):
            obs.armed = x

        def on_landed(x, _ud):
            obs.landed = x

        def on_mode(x, _ud):
            if not obs.modes or obs.modes[-1] != x:
                obs.modes.append(x)

        for name, fn in (("GLOBAL_POSITION_INT", on_gpi), ("HEARTBEAT", on_hb),
                         ("MISSION_ITEM_REACHED", on_reached),
                         ("MISSION_CURRENT", on_current)):
            md.subscribe_message(name, obs.guard(fn))
        mr.subscribe_mission_progress(obs.guard(on_progress))
        tel.subscribe_position(obs.guard(on_position))
        tel.subscribe_battery(obs.guard(on_battery))
        tel.subscribe_armed(obs.guard(on_armed))
        tel.subscribe_landed_state(obs.guard(on_landed))
        tel.subscribe_flight_mode(obs.guard(on_mode))

        self.wait("3 HEARTBEATs with a simulated time, a position, the battery and "
                  "the landed state", a.timeout,
                  lambda: len([h for h in obs.heartbeats if h[1] is not None]) >= 3
                  and obs.positions and obs.battery and obs.landed is not None
                  and obs.current)
        home = tel.home()
        if not math.isfinite(home.latitude_deg) or not math.isfinite(home.longitude_deg):
            raise Failure(f"Telemetry has no home position: {home}")
        out["home"] = [home.latitude_deg, home.longitude_deg, home.absolute_altitude_m]
        with obs.lock:
            hb = obs.heartbeats[-1]
            landed, armed = obs.landed, obs.armed
            id_before = obs.current[-1][2]
        out["mode_before"] = f"{hb[2]:#010x}"
        # A fresh vehicle is in Hold; one that has flown a mission stays in Mission.
        if hb[2] not in (MODE_HOLD, MODE_MISSION) or hb[3] & ARMED or armed \
                or landed != LandedState.ON_GROUND:
            raise Failure(f"before arming: custom_mode {hb[2]:#x}, base_mode {hb[3]:#x}, "
                          f"armed {armed}, landed {landed!r}; expected Hold or Mission, "
                          "disarmed, on ground")

        # ----------------------------------------------------- mission
        items, targets, length, flight_s = build_mission(
            home.latitude_deg, home.longitude_deg, a.alt, a.speed, a.climb, a.descent)
        n = len(items)
        out["mission"] = {"items": n, "path_m": round(length, 3),
                          "model_flight_s": round(flight_s, 3)}
        (r,) = self.call("MissionRaw.upload_mission",
                         lambda cb: mr.upload_mission_async(items, lambda res, ud: cb(res)))
        out["mission"]["upload"] = r.name
        if r != MissionRawResult.SUCCESS:
            raise Failure(f"MissionRaw.upload_mission: {r.name}")
        r, got = self.call("MissionRaw.download_mission",
                           lambda cb: mr.download_mission_async(
                               lambda res, data, ud: cb(res, data)))
        out["mission"]["download"] = r.name
        if r != MissionRawResult.SUCCESS:
            raise Failure(f"MissionRaw.download_mission: {r.name}")
        diffs = compare(items, got)
        out["mission"]["download_equal"] = not diffs
        if diffs:
            raise Failure("downloaded mission differs: " + "; ".join(diffs))
        self.wait(f"MISSION_CURRENT with total {n}", a.timeout,
                  lambda: obs.current and obs.current[-1][3] == n)
        with obs.lock:
            mission_id = obs.current[-1][2]
        out["mission"]["mission_id_before"] = id_before
        out["mission"]["mission_id"] = mission_id
        if mission_id == 0:
            raise Failure("MISSION_CURRENT mission_id is 0 with a mission stored")

        # ----------------------------------------------------- fly
        with obs.lock:
            obs.reached.clear()
            obs.reached_ms.clear()
            obs.current.clear()
            obs.progress.clear()
            obs.first_up_ms = obs.last_up_ms = None
            hb_start = len(obs.heartbeats)
            pos_start = len(obs.positions)
            bat_start = len(obs.battery)
            modes_start = len(obs.modes)
        (r,) = self.call("Action.arm", lambda cb: act.arm_async(lambda res, ud: cb(res)))
        if r != ActionResult.SUCCESS:
            raise Failure(f"Action.arm: {r.name}")
        (r,) = self.call("MissionRaw.start_mission",
                         lambda cb: mr.start_mission_async(lambda res, ud: cb(res)))
        if r != MissionRawResult.SUCCESS:
            raise Failure(f"MissionRaw.start_mission: {r.name}")
        self.wait(f"MISSION_ITEM_REACHED {n - 1}", a.flight_timeout,
                  lambda: (n - 1) in obs.reached)
        self.wait(f"MissionRaw progress {n}/{n}", a.timeout,
                  lambda: obs.progress and obs.progress[-1] == (n, n))
        # MAVSDK calls a mission finished while the last item is the last
        # reached one; the vehicle resets its current item when it disarms.
        finished = False
        end = time.monotonic() + a.timeout
        while not finished and time.monotonic() < end:
            finished = mr.is_mission_finished()
            with obs.lock:
                if obs.current and obs.current[-1][0] == 0 and obs.armed is False:
                    break
            time.sleep(0.002)
        self.wait("Telemetry: landed and disarmed", a.timeout,
                  lambda: obs.landed == LandedState.ON_GROUND and obs.armed is False
                  and len(obs.heartbeats) > hb_start
                  and not obs.heartbeats[-1][3] & ARMED)
        time.sleep(min(0.5, 2.0 / a.speedup))  # what follows the disarm
        self.stop.set()
        hb_thread.join(timeout=2.0)

        with obs.lock:
            self.check(obs, items, targets, home, n, finished, mission_id,
                       hb_start, pos_start, bat_start, modes_start)
        out["wall_s"] = round(time.monotonic() - t0, 3)

    def check(self, obs, items, targets, home, n, finished, mission_id,
              hb_start, pos_start, bat_start, modes_start):
        out = self.out
        # --------------------------------------------------- heartbeat
        hbs = obs.heartbeats
        sim_t = [h[1] for h in hbs if h[1] is not None]
        iv = [(b - a) / 1000.0 for a, b in zip(sim_t, sim_t[1:])]
        wall = hbs[-1][0] - hbs[0][0]
        modes = sorted({h[2] for h in hbs[hb_start:]})
        out["heartbeat"] = {
            "count": len(hbs),
            "from": sorted(obs.hb_from),
            "type_autopilot_version": sorted(obs.hb_fields),
            "sim_interval_mean_s": round(sum(iv) / len(iv), 4) if iv else None,
            "sim_interval_min_s": round(min(iv), 4) if iv else None,
            "sim_interval_max_s": round(max(iv), 4) if iv else None,
            "wall_rate_hz": round((len(hbs) - 1) / wall, 3) if wall > 0 else None,
            "modes_in_flight": [f"{m:#010x}" for m in modes],
            "armed_seen": any(h[3] & ARMED for h in hbs[hb_start:]),
        }
        if sorted(obs.hb_fields) != [(2, 12, 3)] or sorted(obs.hb_from) != [(self.args.sysid, 1)]:
            raise Failure(f"HEARTBEAT {out['heartbeat']}: expected type 2, autopilot 12, "
                          f"from ({self.args.sysid}, 1)")
        if len(iv) < 3:
            raise Failure(f"only {len(iv)} heartbeat intervals with a simulated time")
        mean = sum(iv) / len(iv)
        if not (0.9 <= mean <= 1.1) or min(iv) < 0.5 or max(iv) > 1.5:
            raise Failure(f"heartbeat not at 1 Hz of simulated time: mean {mean:.3f} s, "
                          f"min {min(iv):.3f}, max {max(iv):.3f}")
        if MODE_MISSION not in modes or not out["heartbeat"]["armed_seen"]:
            raise Failure(f"no armed Mission-mode heartbeat in flight (modes {modes})")

        # --------------------------------------------------- progress
        seqs = [c[0] for c in obs.current]
        flight, after = [], []
        for i, s in enumerate(seqs):
            if flight and s < flight[-1]:
                after = seqs[i:]
                break
            if not flight or s != flight[-1]:
                flight.append(s)
        ids = sorted({c[2] for c in obs.current})
        # The mode at arming and every change after.
        tel_modes = [m.name for m in obs.modes[max(modes_start - 1, 0):]]
        out["progress"] = {
            "reached": obs.reached,
            "mission_current": flight,
            "mission_current_after_disarm": after,
            "mission_ids_in_flight": ids,
            "complete_state_seen": any(c[1] == MISSION_STATE_COMPLETE for c in obs.current),
            "mission_raw_progress": [list(p) for p in obs.progress],
            "mission_finished": finished,
            "telemetry_flight_modes": tel_modes,
        }
        if obs.reached != list(range(n)):
            raise Failure(f"MISSION_ITEM_REACHED {obs.reached}, expected {list(range(n))}")
        nav = [i for i, it in enumerate(items) if it.frame != FRAME_MISSION]
        if any(s not in range(n) for s in flight) or any(s not in flight for s in nav):
            raise Failure(f"MISSION_CURRENT went {flight}: expected increasing seqs of "
                          f"0..{n - 1} with every positional item {nav}")
        if after:
            raise Failure(f"MISSION_CURRENT went back after the flight {after}: "
                          "PX4 (2026) keeps the current item on disarm")
        if ids != [mission_id]:
            raise Failure(f"MISSION_CURRENT mission_id changed in flight: {ids}")
        if not out["progress"]["complete_state_seen"]:
            raise Failure("no MISSION_CURRENT with MISSION_STATE_COMPLETE")
        prog = [c for c, _ in obs.progress]
        done = prog.index(n) if n in prog else None
        if (done is None or prog[:done + 1] != sorted(prog[:done + 1])
                or any(t != n for _, t in obs.progress)):
            raise Failure(f"MissionRaw progress {obs.progress}: expected rising to "
                          f"({n}, {n})")
        if not finished:
            raise Failure("MissionRaw.is_mission_finished() false after the last item")
        if FlightMode.MISSION.name not in tel_modes:
            raise Failure(f"Telemetry flight modes {tel_modes}: no MISSION")

        # --------------------------------------------------- position
        pos = obs.positions[pos_start:]
        if len(pos) < 100:
            raise Failure(f"only {len(pos)} Telemetry positions in flight")
        misses = [round(min(math.hypot(ground_m(lat, lon, p[1], p[2]), p[3] - alt)
                            for p in pos), 3) for lat, lon, alt in targets]
        end = pos[-1]
        hl, ho = home.latitude_deg, home.longitude_deg
        airborne = ((obs.last_up_ms - obs.first_up_ms) / 1000.0
                    if obs.first_up_ms is not None else 0.0)
        out["position"] = {
            "samples": len(pos),
            "max_rel_alt_m": round(max(p[3] for p in pos), 3),
            "max_dist_from_home_m": round(max(ground_m(hl, ho, p[1], p[2]) for p in pos), 3),
            "target_miss_m": misses,
            "final_dist_from_home_m": round(ground_m(hl, ho, end[1], end[2]), 3),
            "final_rel_alt_m": round(end[3], 3),
            "airborne_sim_s": round(airborne, 3),
            "takeoff_sim_s": obs.first_up_ms / 1000.0 if obs.first_up_ms else None,
            "reached_sim_s": [None if t is None else t / 1000.0 for t in obs.reached_ms],
        }
        if max(misses) > 1.0:
            raise Failure(f"the flight missed a mission target: misses {misses} m")
        if out["position"]["final_dist_from_home_m"] > 1.0 or abs(end[3]) > 0.1:
            raise Failure(f"did not land at home: {out['position']}")

        # --------------------------------------------------- battery
        bat = obs.battery[bat_start:]
        out["battery"] = {"start_pct": bat[0] if bat else None,
                          "end_pct": bat[-1] if bat else None, "samples": len(bat)}
        if len(bat) < 3:
            raise Failure(f"only {len(bat)} Telemetry battery updates in flight")
        if any(y > x for x, y in zip(bat, bat[1:])):
            raise Failure(f"battery rose in flight: {bat}")
        if not bat[-1] < bat[0]:
            raise Failure(f"battery did not fall: {bat[0]} -> {bat[-1]} %")
        out["landed"] = obs.landed == LandedState.ON_GROUND
        out["disarmed"] = obs.armed is False


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--host", default="127.0.0.1", help="simulator address")
    ap.add_argument("--port", type=int, required=True, help="the vehicle's UDP port")
    ap.add_argument("--sysid", type=int, default=1, help="the vehicle's system id")
    ap.add_argument("--speedup", type=float, default=1.0,
                    help="the simulator's --speedup (sets our extra heartbeat rate)")
    ap.add_argument("--alt", type=float, default=25.0, help="mission altitude, m above home")
    ap.add_argument("--speed", type=float, default=8.0, help="the vehicle's speed, m/s")
    ap.add_argument("--climb", type=float, default=2.0, help="the vehicle's climb rate, m/s")
    ap.add_argument("--descent", type=float, default=1.0, help="the vehicle's descent rate, m/s")
    ap.add_argument("--timeout", type=float, default=10.0,
                    help="wall seconds for connecting, each transfer and command")
    ap.add_argument("--flight-timeout", type=float, default=60.0,
                    help="wall seconds for the flight")
    ap.add_argument("--total-timeout", type=float, default=120.0,
                    help="watchdog: wall seconds for the whole run")
    ap.add_argument("--mavsdk-log", choices=["debug", "info", "warn", "error"],
                    default="info", help="MAVSDK log messages at or above this go to stderr")
    args = ap.parse_args()
    if not args.speedup > 0:
        ap.error("--speedup must be positive")

    levels = ["debug", "info", "warn", "error"]
    min_level = levels.index(args.mavsdk_log)

    def on_log(level, message, _file, _line):
        if int(level) >= min_level:
            print(f"mavsdk {level.name}: {message}", file=sys.stderr, flush=True)
        return True  # instead of MAVSDK's own printing to stdout

    log_subscribe(on_log)
    out = {"client": "mavsdk", "ok": False}
    printed = threading.Lock()

    def finish(code, failed=None):
        if not printed.acquire(blocking=False):
            return
        if failed is not None:
            out["failed"] = failed
            print(f"mavsdk_client: FAILED: {failed}", file=sys.stderr, flush=True)
        else:
            out["ok"] = True
        print(json.dumps(out), flush=True)
        if code:
            os._exit(code)  # a hung MAVSDK thread must not keep us alive

    def watchdog():
        finish(1, f"watchdog: the run took longer than {args.total_timeout:.0f} s "
                  f"(last stage: {sorted(out)})")

    dog = threading.Timer(args.total_timeout, watchdog)
    dog.daemon = True
    dog.start()
    client = Client(args, out)
    try:
        client.run()
    except Failure as e:
        finish(1, str(e))
    except Exception as e:  # noqa: BLE001 - any MAVSDK error is a failure too
        finish(1, f"{type(e).__name__}: {e}")
    client.stop.set()
    if client.mavsdk is not None:
        client.mavsdk.destroy()
    dog.cancel()
    finish(0)
    return 0


if __name__ == "__main__":
    sys.exit(main())
