"""Lidar scans (protocol.md §10) and the race info's ``cars[].lidar`` (§7.1): the binary
encoding against the doc's table, every refusal of pitwall's decoder (src/proto/scan.rs), and
the client's slot that keeps the newest valid scan of a car."""

from __future__ import annotations

import json
import math
import re
import struct
import threading

import numpy as np
import pytest

import pitwall_client as pc
from pitwall_client import messages as m
from pitwall_client.client import ScanSlot

from test_messages import RACE_INFO

LIDAR = {"beams": 1080, "fov_rad": 4.7, "range_m": 10.0, "sigma_m": 0.0, "mount_m": 0.2, "every": 1}


def table_bytes(tick: int, amin: float, astep: float, range_m: float, mount_m: float,
                ranges: list[float], header: int = 56, reserved: int = 0, extra: bytes = b"") -> bytes:
    """A scan laid out field by field as the table of protocol.md §10.2 says (not with the
    client's encoder)."""
    out = b"PWLS"                                   # 0: magic
    out += (1).to_bytes(2, "little")                # 4: version u16
    out += header.to_bytes(2, "little")             # 6: header length u16
    out += tick.to_bytes(8, "little")               # 8: tick u64
    for v in (amin, astep, range_m, mount_m):       # 16, 24, 32, 40: f64
        out += struct.pack("<d", v)
    out += len(ranges).to_bytes(4, "little")        # 48: beams u32
    out += reserved.to_bytes(4, "little")           # 52: reserved
    out += extra                                    # a longer header's fields
    for r in ranges:                                # 56: f32 each
        out += struct.pack("<f", r)
    return out


# tick 42, beams 3: -1.0 rad, 1.0 rad apart, 10 m range, lidar 0.2 m ahead, [1.5, 0, 10] m.
VECTOR = bytes.fromhex(
    "50574c53" "0100" "3800" "2a00000000000000"
    "000000000000f0bf" "000000000000f03f" "0000000000002440" "9a9999999999c93f"
    "03000000" "00000000"
    "0000c03f" "00000000" "00002041"
)


def test_a_scan_laid_out_as_the_table_decodes_field_by_field():
    assert VECTOR == table_bytes(42, -1.0, 1.0, 10.0, 0.2, [1.5, 0.0, 10.0])
    s = m.decode_scan(VECTOR)
    assert (s.tick, s.angle_min_rad, s.angle_step_rad, s.range_m, s.mount_m) == (42, -1.0, 1.0, 10.0, 0.2)
    assert s.ranges.dtype == np.float32 and s.ranges.tolist() == [1.5, 0.0, 10.0] and s.beams == 3
    assert not s.ranges.flags.writeable
    assert s.angles.tolist() == [-1.0, 0.0, 1.0]
    assert np.allclose(s.points(), [[0.2 + 1.5 * math.cos(-1), 1.5 * math.sin(-1)], [0.2, 0.0], [0.2 + 10 * math.cos(1), 10 * math.sin(1)]])
    assert m.encode_scan(s) == VECTOR  # and the client's encoder lays it out the same
    # The doc's size: a 1080-beam scan is 4376 bytes; f32 ranges keep every bit.
    ranges = [(i % 100) * 0.1 for i in range(1080)]
    big = table_bytes(2**40 + 3, -2.35, 4.7 / 1079, 10.0, 0.2, ranges)
    assert len(big) == 4376
    s = m.decode_scan(big)
    assert s.tick == 2**40 + 3 and s.angle_step_rad == 4.7 / 1079
    assert s.ranges.tobytes() == np.array(ranges, dtype="<f4").tobytes()


def test_a_longer_header_is_skipped_and_reserved_is_not_read():
    # As pitwall's decoder: a later version's extra header fields are skipped, not misread.
    longer = table_bytes(7, -1.0, 1.0, 10.0, 0.2, [1.5, 2.5], header=60, reserved=9, extra=b"\xff" * 4)
    s = m.decode_scan(longer)
    assert s.tick == 7 and s.ranges.tolist() == [1.5, 2.5]


GOOD = table_bytes(42, -2.35, 4.7 / 1079, 10.0, 0.2, [(i % 100) * 0.1 for i in range(1080)])


def patched(offset: int, data: bytes, base: bytes = GOOD) -> bytes:
    return base[:offset] + data + base[offset + len(data):]


@pytest.mark.parametrize("payload, why", [
    (GOOD[:10], "decoding scan: 10 bytes, fewer than the 56-byte header"),
    (b"", "decoding scan: 0 bytes, fewer than the 56-byte header"),
    (patched(0, b"X"), 'decoding scan: the payload does not start with "PWLS"'),
    (patched(4, (2).to_bytes(2, "little")), "decoding scan: encoding version 2, this build reads 1"),
    (patched(4, (0).to_bytes(2, "little")), "decoding scan: encoding version 0, this build reads 1"),
    (patched(6, (8).to_bytes(2, "little")), "decoding scan: header length 8, expected at least 56"),
    (patched(6, (55).to_bytes(2, "little")), "decoding scan: header length 55, expected at least 56"),
    (patched(48, (20_000).to_bytes(4, "little")), "decoding scan: 20000 beams (at most 10000)"),
    (GOOD[:-1], "decoding scan: 4375 bytes, but 1080 beams after a 56-byte header are 4376"),
    (GOOD + b"\0", "decoding scan: 4377 bytes, but 1080 beams after a 56-byte header are 4376"),
    (patched(48, (1079).to_bytes(4, "little")), "decoding scan: 4376 bytes, but 1079 beams after a 56-byte header are 4372"),
    (patched(6, (60).to_bytes(2, "little")), "decoding scan: 4376 bytes, but 1080 beams after a 60-byte header are 4380"),
    (patched(16, struct.pack("<d", math.nan)), "decoding scan: angle_min_rad is NaN, not a finite number in range"),
    (patched(24, struct.pack("<d", math.nan)), "decoding scan: angle_step_rad is NaN, not a finite number in range"),
    (patched(24, struct.pack("<d", 0.0)), "decoding scan: angle_step_rad is 0.0, not a finite number in range"),
    (patched(24, struct.pack("<d", -0.1)), "decoding scan: angle_step_rad is -0.1, not a finite number in range"),
    (patched(32, struct.pack("<d", 0.0)), "decoding scan: range_m is 0.0, not a finite number in range"),
    (patched(32, struct.pack("<d", math.inf)), "decoding scan: range_m is inf, not a finite number in range"),
    (patched(40, struct.pack("<d", -math.inf)), "decoding scan: mount_m is -inf, not a finite number in range"),
    (patched(56 + 8, struct.pack("<f", 11.0)), "decoding scan: beam 2 reads 11.0, outside [0, 10.0] m"),
    (patched(56, struct.pack("<f", -0.5)), "decoding scan: beam 0 reads -0.5, outside [0, 10.0] m"),
    (patched(56 + 4 * 1079, struct.pack("<f", math.nan)), "decoding scan: beam 1079 reads NaN, outside [0, 10.0] m"),
    (patched(56 + 4 * 5, struct.pack("<f", math.inf)), "decoding scan: beam 5 reads inf, outside [0, 10.0] m"),
])
def test_every_refusal_of_the_decoder_names_what_is_wrong(payload, why):
    with pytest.raises(pc.DecodeError) as e:
        m.decode_scan(payload)
    assert str(e.value) == why
    assert e.value.kind == "scan" and isinstance(e.value, pc.ProtocolError)


def test_the_edges_of_the_range_are_in():
    s = m.decode_scan(table_bytes(1, -1.0, 1.0, 10.0, 0.2, [0.0, 10.0, -0.0]))
    assert s.ranges.tolist() == [0.0, 10.0, 0.0]


def test_race_info_with_a_lidar_car():
    info = dict(RACE_INFO, cars=[dict(RACE_INFO["cars"][0], lidar=LIDAR), RACE_INFO["cars"][1],
                                 dict(RACE_INFO["cars"][2], lidar=None)])
    got = m.decode_race_info(m.dumps(info))
    assert got.cars[0].lidar == pc.LidarInfo(1080, 4.7, 10.0, 0.0, 0.2, 1)
    assert got.cars[1].lidar is None and got.cars[2].lidar is None  # absent, and null as the server reads it
    assert got.car("paper").lidar.due(0) and got.car("paper").lidar.due(7)
    assert pc.LidarInfo(8, 1.0, 10.0, 0.0, 0.2, 3).due(6) and not pc.LidarInfo(8, 1.0, 10.0, 0.0, 0.2, 3).due(7)
    assert got.car("nobody") is None
    for broken, why in [
        (dict(LIDAR, extra=1), "cars[0].lidar: unknown field `extra`"),
        ({k: v for k, v in LIDAR.items() if k != "every"}, "cars[0].lidar: missing field `every`"),
        (dict(LIDAR, beams=1080.5), "cars[0].lidar: invalid value for `beams`"),
        (dict(LIDAR, beams=-1), "cars[0].lidar: invalid value for `beams`"),
        (dict(LIDAR, every=2**32), "cars[0].lidar: invalid value for `every`: 4294967296, expected a u32"),
        (dict(LIDAR, range_m="10"), "cars[0].lidar: invalid type for `range_m`"),
        (7, "cars[0].lidar: expected an object"),
    ]:
        bad = dict(RACE_INFO, cars=[dict(RACE_INFO["cars"][0], lidar=broken)])
        with pytest.raises(pc.DecodeError, match="^decoding race info: " + re.escape(why)):
            m.decode_race_info(json.dumps(bad))
    with pytest.raises(pc.DecodeError, match="cars\\[0\\]: unknown field `lidars`"):  # still strict beside it
        m.decode_race_info(json.dumps(dict(RACE_INFO, cars=[dict(RACE_INFO["cars"][0], lidars=LIDAR)])))


def small(tick: int, beams: int = 3, r: float = 1.5) -> bytes:
    return table_bytes(tick, -1.0, 1.0, 10.0, 0.2, [r] * beams)


def test_the_slot_keeps_the_newest_scan_of_its_lidar_only():
    cond = threading.Condition()
    slot = ScanSlot("py", pc.LidarInfo(3, 2.0, 10.0, 0.0, 0.2, 2), cond)
    assert slot.latest is None
    assert slot.offer(small(4)) is None and slot.latest.tick == 4
    assert "not newer" in slot.offer(small(4))       # a replay
    assert "not newer" in slot.offer(small(2))       # an older scan
    assert slot.offer(small(6, beams=5)) == "5 beams, the race info says 3"  # another lidar's
    assert slot.offer(b"PWLS and then nonsense").startswith("decoding scan: ")
    assert slot.offer(small(8, r=11.0)).startswith("decoding scan: beam 0 reads 11.0")
    assert slot.latest.tick == 4 and (slot.received, slot.dropped) == (1, 5)
    assert slot.offer(small(6)) is None and slot.latest.tick == 6 and (slot.received, slot.dropped) == (2, 5)
    assert slot.last_drop.startswith("decoding scan: beam 0")


def test_scan_equality_is_bitwise():
    a = m.decode_scan(VECTOR)
    assert a == m.decode_scan(VECTOR)
    assert a != m.decode_scan(patched(56, struct.pack("<f", 1.25), VECTOR))
    assert a != m.decode_scan(patched(8, (43).to_bytes(8, "little"), VECTOR))
