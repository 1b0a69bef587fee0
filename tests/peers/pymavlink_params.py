#!/usr/bin/env python3
"""A pymavlink ground station using PX4's parameter protocol on one vehicle.

Connects over UDP to a `droneport-sim` vehicle port, then:
- PARAM_REQUEST_LIST: collects every PARAM_VALUE (index 0..param_count-1);
- PARAM_SET of each `--set NAME=VALUE` (REAL32): the PARAM_VALUE echo;
- PARAM_SET of an unknown name, then PARAM_REQUEST_READ of a known one:
  the first PARAM_VALUE after is the known one (PX4 answers no unknown);
- PARAM_SET of `--int-set NAME` as INT32 (PX4: "param types mismatch"),
  then PARAM_REQUEST_READ of it: the value it had;
- PARAM_REQUEST_READ by index of each `--set` parameter.

Prints one JSON object on stdout (`"ok": true` and what it saw). A failed
check or a timed-out wait: exit code 1 and `"ok": false`, `"failed"`.
Every wait is bounded by `--timeout` wall-clock seconds.
"""

import argparse
import json
import os
import socket
import sys
import time

os.environ["MAVLINK20"] = "1"  # before the dialect is loaded: speak MAVLink 2

from pymavlink import mavutil  # noqa: E402
from peer_common import Failure, f32  # noqa: E402

mavutil.set_dialect("common")
mavlink = mavutil.mavlink
REAL32 = mavlink.MAV_PARAM_TYPE_REAL32
INT32 = mavlink.MAV_PARAM_TYPE_INT32


class Link:
    def __init__(self, args):
        self.args = args
        self.conn = mavutil.mavlink_connection(
            f"udpout:{args.host}:{args.port}",
            source_system=255,
            source_component=mavlink.MAV_COMP_ID_MISSIONPLANNER,
            dialect="common",
        )
        self.next_hb = 0.0

    def recv(self, until):
        """The next message from the vehicle before wall time `until`, or None."""
        while time.monotonic() < until:
            now = time.monotonic()
            if now >= self.next_hb:
                self.conn.mav.heartbeat_send(
                    mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
                self.next_hb = now + 0.2
            try:
                msg = self.conn.recv_match(blocking=True, timeout=0.05)
            except (ConnectionRefusedError, ConnectionResetError, socket.error):
                msg = None  # ICMP port unreachable before the simulator binds
            if msg is not None and msg.get_srcSystem() == self.args.sysid:
                return msg
        return None

    def next_param_value(self, what):
        """The next PARAM_VALUE; Failure naming `what` on timeout."""
        until = time.monotonic() + self.args.timeout
        while True:
            msg = self.recv(until)
            if msg is None:
                raise Failure(f"timed out waiting for {what}")
            if msg.get_type() == "PARAM_VALUE":
                return msg

    def wait_heartbeat(self):
        until = time.monotonic() + self.args.timeout
        while True:
            msg = self.recv(until)
            if msg is None:
                raise Failure(f"no HEARTBEAT from sysid {self.args.sysid}")
            if msg.get_type() == "HEARTBEAT":
                return

    def set(self, name, value, kind=REAL32):
        self.conn.mav.param_set_send(self.args.sysid, 1, name.encode(), value, kind)

    def read(self, name=None, index=-1):
        pid = (name or "").encode()
        self.conn.mav.param_request_read_send(self.args.sysid, 1, pid, index)


def pid(msg):
    p = msg.param_id
    return p.decode() if isinstance(p, bytes) else p


def run(args):
    link = Link(args)
    link.wait_heartbeat()
    # The whole table.
    link.conn.mav.param_request_list_send(args.sysid, 1)
    table, count = {}, None
    while count is None or len(table) < count:
        m = link.next_param_value(f"PARAM_VALUE {len(table)} of {count} after the list")
        if m.param_type != REAL32:
            raise Failure(f"{pid(m)} not REAL32: {m.param_type}")
        count = m.param_count
        table[m.param_index] = (pid(m), m.param_value)
    names = [table[i][0] for i in range(count)]
    values = {n: v for n, v in table.values()}
    # Sets, each echoed.
    echoes = {}
    for name, value in args.set:
        link.set(name, value)
        m = link.next_param_value(f"the echo of PARAM_SET {name}")
        if pid(m) != name or m.param_value != f32(value):
            raise Failure(f"PARAM_SET {name}={value} echoed {pid(m)}={m.param_value}")
        echoes[name] = m.param_value
    # Unknown: no answer, so the next PARAM_VALUE is the read after it.
    link.set("NO_SUCH_PARAM", 1.0)
    link.read("MPC_XY_CRUISE")
    after_unknown = pid(link.next_param_value("PARAM_VALUE after an unknown PARAM_SET"))
    # Wrong type: no answer, no change.
    link.set(args.int_set, 42.0, INT32)
    link.read(args.int_set)
    m = link.next_param_value(f"PARAM_VALUE of {args.int_set} after an INT32 set")
    after_int = {"name": pid(m), "value": m.param_value}
    # By index: the values set.
    by_index = {}
    for name, _ in args.set:
        link.read(index=names.index(name))
        m = link.next_param_value(f"PARAM_VALUE of {name} by index")
        by_index[pid(m)] = m.param_value
    return {
        "ok": True,
        "count": count,
        "names": names,
        "values": values,
        "echoes": echoes,
        "after_unknown": after_unknown,
        "after_int": after_int,
        "by_index": by_index,
    }


def name_value(s):
    name, _, value = s.partition("=")
    return name, float(value)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--host", default="127.0.0.1")
    ap.add_argument("--port", type=int, required=True)
    ap.add_argument("--sysid", type=int, default=1)
    ap.add_argument("--timeout", type=float, default=10.0)
    ap.add_argument("--set", type=name_value, action="append", default=[])
    ap.add_argument("--int-set", default="MPC_TKO_SPEED")
    args = ap.parse_args()
    try:
        summary = run(args)
    except Failure as e:
        print(json.dumps({"ok": False, "failed": str(e)}))
        print(f"pymavlink_params: {e}", file=sys.stderr)
        sys.exit(1)
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
