#!/usr/bin/env python3
"""A vehicle played by pymavlink for the bridge's signing tests.

Listens on `--connect udpin:127.0.0.1:PORT` (the bridge's `udpout`
vehicle endpoint) and answers whoever spoke last, MAVLink 2, optionally signed with `--key` (64 hex digits, the
deployment's key file format) through pymavlink's own signing
(`setup_signing`, which also drops incoming frames it cannot verify). For
`--seconds` it sends at 10 Hz a PX4 quadrotor HEARTBEAT, GLOBAL_POSITION_INT
at (`--lat`, `--lon`) and SYS_STATUS at `--battery` %; `--mavlink1` sends
MAVLink 1 instead. It counts the bridge's HEARTBEATs (system `--bridge-sysid`)
that pymavlink accepted, and pymavlink's signing counters, and prints one
JSON line: {"ok": true, "bridge_heartbeats": N, "badsig": N,
"unsigned": N, "signed_sent": bool, "bridge_timestamp": N}.
"""

import argparse
import json
import os
import sys
import time

# Before pymavlink is imported: MAVLink 2 unless MAVLink 1 is asked for.
if "--mavlink1" in sys.argv:
    os.environ.pop("MAVLINK20", None)
else:
    os.environ["MAVLINK20"] = "1"

from pymavlink import mavutil  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--connect", required=True, help="udpin:127.0.0.1:PORT (or udpout: to the bridge)")
    ap.add_argument("--sysid", type=int, default=1)
    ap.add_argument("--key", help="file with the 32-byte key as 64 hex digits")
    ap.add_argument("--link-id", type=int, default=0)
    ap.add_argument("--mavlink1", action="store_true")
    ap.add_argument("--seconds", type=float, default=4.0)
    ap.add_argument("--lat", type=float, required=True)
    ap.add_argument("--lon", type=float, required=True)
    ap.add_argument("--battery", type=int, default=80)
    ap.add_argument("--bridge-sysid", type=int, default=191)
    a = ap.parse_args()

    conn = mavutil.mavlink_connection(
        a.connect, source_system=a.sysid, source_component=1, dialect="common"
    )
    if a.key:
        with open(a.key) as f:
            key = bytes.fromhex(f.read().strip())
        # No allow_unsigned_callback: unsigned frames are rejected.
        conn.setup_signing(key, sign_outgoing=True, link_id=a.link_id)
    m = conn.mav
    heartbeats = 0
    t0 = time.monotonic()
    next_send = t0
    while time.monotonic() - t0 < a.seconds:
        now = time.monotonic()
        if now >= next_send:
            next_send = now + 0.1
            boot_ms = int((now - t0) * 1000)
            m.heartbeat_send(
                mavutil.mavlink.MAV_TYPE_QUADROTOR,
                mavutil.mavlink.MAV_AUTOPILOT_PX4,
                mavutil.mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                0x03040000,
                mavutil.mavlink.MAV_STATE_STANDBY,
            )
            m.global_position_int_send(
                boot_ms, int(a.lat * 1e7), int(a.lon * 1e7), 350000, 0, 0, 0, 0, 0
            )
            m.sys_status_send(0, 0, 0, 500, 16000, -1, a.battery, 0, 0, 0, 0, 0, 0)
        msg = conn.recv_match(blocking=True, timeout=0.02)
        if (
            msg is not None
            and msg.get_type() == "HEARTBEAT"
            and msg.get_srcSystem() == a.bridge_sysid
        ):
            heartbeats += 1
    s = getattr(m, "signing", None)
    print(
        json.dumps(
            {
                "ok": True,
                "bridge_heartbeats": heartbeats,
                "badsig": getattr(s, "badsig_count", 0),
                "unsigned": getattr(s, "unsigned_count", 0),
                "signed_sent": bool(a.key),
                # The newest signature timestamp pymavlink accepted from
                # the bridge (10 us units since 2015; 0: none).
                "bridge_timestamp": max(
                    (
                        t
                        for (_link, sysid, _comp), t in getattr(s, "stream_timestamps", {}).items()
                        if sysid == a.bridge_sysid
                    ),
                    default=0,
                ),
            }
        ),
        flush=True,
    )


if __name__ == "__main__":
    main()
