"""What the third-party peer scripts share: flat-earth offsets near home,
float32 comparison as the wire carries it, PX4 mode numbers, and the
exception every failed check raises."""

import math
import struct

EARTH_R = 6378137.0
MODE_HOLD = 0x03040000  # PX4 AUTO.LOITER (custom_mode)
MODE_MISSION = 0x04040000  # PX4 AUTO.MISSION


class Failure(Exception):
    """A check that failed or a wait that timed out; the message says which."""


def offset(lat, lon, north_m, east_m):
    """The point north_m / east_m from (lat, lon), degrees (local flat earth)."""
    dlat = math.degrees(north_m / EARTH_R)
    dlon = math.degrees(east_m / (EARTH_R * math.cos(math.radians(lat))))
    return lat + dlat, lon + dlon


def ground_m(lat1, lon1, lat2, lon2):
    """Horizontal distance in metres between two nearby points."""
    n = math.radians(lat2 - lat1) * EARTH_R
    e = math.radians(lon2 - lon1) * EARTH_R * math.cos(math.radians(lat1))
    return math.hypot(n, e)


def f32(x):
    """x as the float32 of a MAVLink field."""
    return struct.unpack("<f", struct.pack("<f", x))[0]


def same_float(a, b):
    """Equal, NaN equal to NaN."""
    if math.isnan(a) or math.isnan(b):
        return math.isnan(a) and math.isnan(b)
    return a == b


def model_flight_s(legs, speed, climb, descent):
    """Seconds to fly `legs` ((lat, lon, rel alt) points, one after another)
    as FORMAT.md's model with vertical rates flies a mission: every leg a
    straight line with each axis capped (horizontal at `speed`, rising at
    `climb`, sinking at `descent`), so the slowest axis decides. Written
    from FORMAT.md here, not taken from the Rust model."""
    total = 0.0
    for a, b in zip(legs, legs[1:]):
        h, dz = ground_m(a[0], a[1], b[0], b[1]), b[2] - a[2]
        total += max(h / speed, dz / climb if dz > 0 else -dz / descent)
    return total
