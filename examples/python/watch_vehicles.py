#!/usr/bin/env python3
"""Subscribe to the Droneport vehicle-state service and print each sample.

Layout and type name are the contract's (shared_types/README.md); a sample
of another schema version is refused, never misread.
"""

import argparse
import ctypes
import sys
import time

import iceoryx2 as iox2

SCHEMA_VERSION = 2


class VehicleState(ctypes.Structure):
    _fields_ = [
        ("schema_version", ctypes.c_uint16),
        ("sysid", ctypes.c_uint8),
        ("armed", ctypes.c_uint8),
        ("landed_state", ctypes.c_uint8),
        ("base_mode", ctypes.c_uint8),
        ("link_ok", ctypes.c_uint8),
        ("_pad0", ctypes.c_uint8),
        ("stamp_us", ctypes.c_uint64),
        ("lat_deg", ctypes.c_double),
        ("lon_deg", ctypes.c_double),
        ("alt_amsl_m", ctypes.c_double),
        ("rel_alt_m", ctypes.c_double),
        ("local_enu_m", ctypes.c_double * 3),
        ("state_version", ctypes.c_uint64),
        ("vel_ned_mps", ctypes.c_float * 3),
        ("soc", ctypes.c_float),
        ("battery_v", ctypes.c_float),
        ("custom_mode", ctypes.c_uint32),
        ("mission_opaque_id", ctypes.c_uint32),
        ("mission_version", ctypes.c_uint32),
        ("heartbeat_age_ms", ctypes.c_uint32),
        ("mission_seq", ctypes.c_uint16),
        ("mission_count", ctypes.c_uint16),
        ("home_lat_deg", ctypes.c_double),
        ("home_lon_deg", ctypes.c_double),
        ("home_alt_amsl_m", ctypes.c_double),
        ("mpc_xy_cruise", ctypes.c_float),
        ("mpc_tko_speed", ctypes.c_float),
        ("mpc_z_v_auto_up", ctypes.c_float),
        ("mpc_z_v_auto_dn", ctypes.c_float),
        ("mpc_land_speed", ctypes.c_float),
        ("rtl_return_alt", ctypes.c_float),
        ("bat_crit_thr", ctypes.c_float),
        ("bat_emergen_thr", ctypes.c_float),
    ]

    @staticmethod
    def type_name() -> str:
        return "droneport::VehicleState::v2"


assert ctypes.sizeof(VehicleState) == 176, "layout differs from the contract"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--prefix", default="droneport/")
    ap.add_argument("--count", type=int, default=0, help="exit 0 after this many samples")
    ap.add_argument("--timeout", type=float, default=0.0, help="exit 1 after this many seconds")
    ap.add_argument("--iox-root")
    ap.add_argument("--iox-prefix")
    a = ap.parse_args()

    cfg = iox2.config.default()
    if a.iox_root:
        root = a.iox_root if a.iox_root.endswith("/") else a.iox_root + "/"
        cfg.global_cfg.root_path = iox2.Path.new(root)
    if a.iox_prefix:
        cfg.global_cfg.prefix = iox2.FileName.new(a.iox_prefix)
    node = (
        iox2.NodeBuilder.new()
        .config(cfg)
        .signal_handling_mode(iox2.SignalHandlingMode.Disabled)
        .create(iox2.ServiceType.Ipc)
    )
    name = iox2.ServiceName.new(a.prefix + "v3/vehicle_state")
    started = time.monotonic()
    while True:
        try:
            service = node.service_builder(name).publish_subscribe(VehicleState).open()
            break
        except Exception as e:  # the bridge has not created it yet
            if a.timeout and time.monotonic() - started > a.timeout:
                print(f"error: cannot open {a.prefix}v3/vehicle_state: {e}", file=sys.stderr)
                return 1
            time.sleep(0.1)
    sub = service.subscriber_builder().create()
    seen = 0
    while True:
        sample = sub.receive()
        if sample is None:
            if a.timeout and time.monotonic() - started > a.timeout:
                print(f"error: {seen} of {a.count} samples within {a.timeout} s", file=sys.stderr)
                return 1
            time.sleep(0.02)
            continue
        v = sample.payload().contents
        if v.schema_version != SCHEMA_VERSION:
            print(f"refused: schema version {v.schema_version}, expected {SCHEMA_VERSION}", file=sys.stderr)
            continue
        print(
            f"uav {v.sysid} soc {v.soc:.3f} item {v.mission_seq}/{v.mission_count} "
            f"lat {v.lat_deg:.7f} lon {v.lon_deg:.7f} rel_alt {v.rel_alt_m:.1f} "
            f"armed {v.armed} version {v.state_version}",
            flush=True,
        )
        seen += 1
        if a.count and seen >= a.count:
            return 0


if __name__ == "__main__":
    sys.exit(main())
