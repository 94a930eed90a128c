"""The messages of protocol.md §7, encoded and decoded exactly as the spec says.

Decoding is as strict as the server's (protocol.md §1.3, §8.1): one JSON value and nothing after
it, ``"v": 3`` at the top level (§1.4), every field required and no unknown or duplicate field at
any level, integers where the spec says *integer*, ids by the grammar of §1.2, size limits of
§1.5 checked before parsing. Errors are :class:`~pitwall_client.errors.DecodeError` with the
server's ``decoding <kind>: ...`` shape.

Encoding is compact JSON (no spaces), floats in their shortest round-trip form (Python's
``repr``), no NaN or Infinity (§1.3).

Lidar scans (``car/<car>/scan``, §10) are binary, not JSON: :func:`decode_scan` applies the
checks of pitwall's own decoder (``src/proto/scan.rs``) and raises a ``decoding scan: ...``
:class:`~pitwall_client.errors.DecodeError` naming what is wrong.
"""

from __future__ import annotations

import hashlib
import hmac
import json
import math
import re
import struct
from dataclasses import dataclass, field
from typing import Any, Iterable, Sequence

import numpy as np

from .errors import CommandError, DecodeError

PROTOCOL_VERSION = 3
"""protocol.md §1.4."""

SMALL_LIMIT = 65_536
MEDIUM_LIMIT = 1_048_576
LARGE_LIMIT = 4_194_304
"""Payload size limits in bytes, protocol.md §1.5."""

LIMITS = {
    "race info": LARGE_LIMIT,
    "join request": SMALL_LIMIT,
    "join reply": SMALL_LIMIT,
    "tick": MEDIUM_LIMIT,
    "command": SMALL_LIMIT,
    "plan": SMALL_LIMIT,
    "event": SMALL_LIMIT,
    "standings": MEDIUM_LIMIT,
}

MAX_PLAN_LEN = 150
"""Positions a plan may hold (protocol.md §5.2)."""

HALF_PI = math.pi / 2
SOLVE_MS_MAX = 60_000.0
SOLVER_STATUSES = ("converged", "max_iterations", "out_of_time", "failed")
"""``stats.status`` values, protocol.md §4.2."""
CAR_STATUSES = ("running", "finished", "retired")
CLOCKS = ("lockstep", "realtime")

_ID = re.compile(r"[A-Za-z0-9_-]+")


def check_id(what: str, value: str) -> str:
    """Checks the id grammar of protocol.md §1.2; raises ValueError with the server's wording."""
    if not isinstance(value, str):
        raise ValueError(f"{what} id must be a string, got {value!r}")
    if value == "":
        raise ValueError(f"{what} id is empty: use letters, digits, '_' or '-'")
    n = len(value.encode("utf-8"))
    if n > 64:
        raise ValueError(f"{what} id is {n} bytes long: at most 64 are allowed")
    if not _ID.fullmatch(value):
        bad = next(c for c in value if not _ID.fullmatch(c))
        raise ValueError(
            f"{what} id {value!r} contains {bad!r}: only letters, digits, '_' and '-' are "
            "allowed (it becomes part of a Zenoh key expression)"
        )
    return value


# ----------------------------------------------------------------------------------------------
# Parsing: one strict JSON value (§1.3)


class _Bad(Exception):
    pass


def _pairs(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in pairs:
        if k in out:
            raise _Bad(f"duplicate field `{k}`")
        out[k] = v
    return out


def _constant(name: str) -> Any:
    raise _Bad(f"{name} is not JSON")


def _big_float(text: str) -> float:
    v = float(text)
    if not math.isfinite(v):
        raise _Bad("number out of range")
    return v


_DECODER = json.JSONDecoder(
    object_pairs_hook=_pairs, parse_constant=_constant, parse_float=_big_float
)


def parse_json(kind: str, payload: bytes | bytearray | memoryview | str) -> Any:
    """The one JSON value of ``payload``, checked as protocol.md §1.3 and §1.5 say."""
    raw = bytes(payload) if not isinstance(payload, str) else payload.encode("utf-8")
    limit = LIMITS[kind]
    if len(raw) > limit:
        raise DecodeError(kind, f"payload is {len(raw)} bytes, more than the {limit} allowed")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as e:
        raise DecodeError(kind, f"not UTF-8: {e}") from None
    if text.strip() == "":
        raise DecodeError(kind, "empty payload")
    start = len(text) - len(text.lstrip(" \t\n\r"))
    try:
        value, end = _DECODER.raw_decode(text, start)
    except _Bad as e:
        raise DecodeError(kind, str(e)) from None
    except json.JSONDecodeError as e:
        raise DecodeError(kind, str(e)) from None
    if end != len(text):
        nbytes = len(text[:end].encode("utf-8"))
        raise DecodeError(
            kind, f"{len(raw)} bytes, but the JSON value ends at byte {nbytes}: trailing bytes refused"
        )
    return value


def _version(kind: str, obj: Any) -> None:
    """§1.4: ``v`` must be the integer 1."""
    if not isinstance(obj, dict):
        raise DecodeError(kind, f"expected an object, got {type(obj).__name__}")
    if "v" not in obj:
        raise DecodeError(kind, f'the message has no protocol version field "v" (expected v = {PROTOCOL_VERSION})')
    v = obj["v"]
    if isinstance(v, int) and not isinstance(v, bool):
        if v != PROTOCOL_VERSION:
            raise DecodeError(
                kind,
                f"protocol version mismatch: the message has v = {v}, this build speaks "
                f"v = {PROTOCOL_VERSION}; run matching versions of server and agent",
            )
    else:
        raise DecodeError(kind, f"invalid type for `v`: {v!r}, expected the integer {PROTOCOL_VERSION}")


class _Obj:
    """Field access with the strictness of §1.3."""

    def __init__(self, kind: str, where: str, obj: Any, fields: Sequence[str], optional: Sequence[str] = ()):
        self.kind, self.where = kind, where
        if not isinstance(obj, dict):
            self.fail(f"expected an object, got {json.dumps(obj)[:40]}")
        allowed = set(fields) | set(optional)
        for k in obj:
            if k not in allowed:
                self.fail(f"unknown field `{k}`, expected one of " + ", ".join(f"`{f}`" for f in fields))
        for f in fields:
            if f not in obj:
                self.fail(f"missing field `{f}`")
        self.obj = obj

    def fail(self, why: str) -> None:
        raise DecodeError(self.kind, f"{self.where}{why}" if self.where else why)

    def float(self, name: str) -> float:
        v = self.obj[name]
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            self.fail(f"invalid type for `{name}`: {json.dumps(v)}, expected a number")
        return float(v)

    def int(self, name: str) -> int:
        v = self.obj[name]
        if isinstance(v, bool) or not isinstance(v, int) or v < 0:
            self.fail(f"invalid value for `{name}`: {json.dumps(v)}, expected a non-negative integer")
        return v

    def str(self, name: str) -> str:
        v = self.obj[name]
        if not isinstance(v, str):
            self.fail(f"invalid type for `{name}`: {json.dumps(v)}, expected a string")
        return v

    def id(self, name: str, what: str = "car") -> str:
        v = self.str(name)
        try:
            return check_id(what, v)
        except ValueError as e:
            self.fail(str(e))
        raise AssertionError

    def bool(self, name: str) -> bool:
        v = self.obj[name]
        if not isinstance(v, bool):
            self.fail(f"invalid type for `{name}`: {json.dumps(v)}, expected a boolean")
        return v

    def list(self, name: str) -> list:
        v = self.obj[name]
        if not isinstance(v, list):
            self.fail(f"invalid type for `{name}`: {json.dumps(v)[:40]}, expected an array")
        return v

    def enum(self, name: str, values: Sequence[str]) -> str:
        v = self.str(name)
        if v not in values:
            self.fail(f"unknown variant `{v}` of `{name}`, expected one of " + ", ".join(f"`{x}`" for x in values))
        return v


def _floats(o: _Obj, name: str, n: int) -> list[float]:
    v = o.list(name)
    if len(v) != n or any(isinstance(x, bool) or not isinstance(x, (int, float)) for x in v):
        o.fail(f"invalid value for `{name}`: expected an array of {n} numbers")
    return [float(x) for x in v]


# ----------------------------------------------------------------------------------------------
# Messages from the server


@dataclass(frozen=True)
class Obstacle:
    """A parked obstacle: a disc of ``radius`` m at (``x``, ``y``) (protocol.md §7.1)."""

    x: float
    y: float
    radius: float


@dataclass(frozen=True)
class LidarInfo:
    """A car's lidar as ``RaceInfo.cars[].lidar`` describes it (protocol.md §7.1, §10): its
    scans hold ``beams`` ranges over ``fov_rad`` (beam 0 at -fov/2, the rightmost), up to
    ``range_m`` (what a beam that meets nothing reads), with Gaussian noise of ``sigma_m``,
    from ``mount_m`` ahead of the centre of gravity; one scan at every tick divisible by
    ``every``."""

    beams: int
    fov_rad: float
    range_m: float
    sigma_m: float
    mount_m: float
    every: int

    def due(self, tick: int) -> bool:
        """Whether the server scans at ``tick`` (a car that is running then, §10.1)."""
        return tick % max(self.every, 1) == 0


@dataclass(frozen=True)
class CarSlot:
    """A car of the race as ``RaceInfo.cars`` lists it (protocol.md §7.1). ``lidar`` is set
    only for a car that carries one (the key is optional on the wire)."""

    id: str
    profile: str
    taken: bool
    lidar: LidarInfo | None = None


@dataclass(frozen=True)
class RaceInfo:
    """The reply to ``get pitwall/<race>/info`` (protocol.md §7.1)."""

    race: str
    track_name: str
    track_csv: str
    obstacles: list[Obstacle]
    laps: int
    ts: float
    time_limit_s: float
    clock: str
    cars: list[CarSlot]
    plans: bool = False

    def car(self, car: str) -> CarSlot | None:
        """The slot of car ``car``, or None if the race has no such car."""
        return next((c for c in self.cars if c.id == car), None)


U32_MAX = 2**32 - 1

LIDAR_FIELDS = ("beams", "fov_rad", "range_m", "sigma_m", "mount_m", "every")


def _lidar(kind: str, where: str, raw: Any) -> LidarInfo:
    o = _Obj(kind, where, raw, LIDAR_FIELDS)
    beams, every = o.int("beams"), o.int("every")
    for name, v in (("beams", beams), ("every", every)):
        if v > U32_MAX:
            o.fail(f"invalid value for `{name}`: {v}, expected a u32")
    return LidarInfo(beams, o.float("fov_rad"), o.float("range_m"), o.float("sigma_m"),
                     o.float("mount_m"), every)


def decode_race_info(payload: bytes | str) -> RaceInfo:
    """Decodes a ``RaceInfo`` (protocol.md §7.1; ``plans`` optional, default false, and
    ``cars[].lidar`` optional, absent for a car without a lidar, §1.3)."""
    kind = "race info"
    obj = parse_json(kind, payload)
    _version(kind, obj)
    o = _Obj(kind, "", obj, ["v", "race", "track", "obstacles", "laps", "ts", "time_limit_s", "clock", "cars"], ["plans"])
    t = _Obj(kind, "track: ", obj["track"], ["name", "csv"])
    obstacles = []
    for i, ob in enumerate(o.list("obstacles")):
        b = _Obj(kind, f"obstacles[{i}]: ", ob, ["x", "y", "radius"])
        obstacles.append(Obstacle(b.float("x"), b.float("y"), b.float("radius")))
    cars = []
    for i, c in enumerate(o.list("cars")):
        b = _Obj(kind, f"cars[{i}]: ", c, ["id", "profile", "taken"], ["lidar"])
        # Absent or null: no lidar (the server's decoder takes null as none too).
        lidar = _lidar(kind, f"cars[{i}].lidar: ", c["lidar"]) if c.get("lidar") is not None else None
        cars.append(CarSlot(b.id("id"), b.str("profile"), b.bool("taken"), lidar))
    return RaceInfo(
        race=o.id("race", "race"),
        track_name=t.str("name"),
        track_csv=t.str("csv"),
        obstacles=obstacles,
        laps=o.int("laps"),
        ts=o.float("ts"),
        time_limit_s=o.float("time_limit_s"),
        clock=o.enum("clock", CLOCKS),
        cars=cars,
        plans=o.bool("plans") if "plans" in obj else False,
    )


@dataclass(frozen=True)
class JoinReply:
    """The reply to a join (protocol.md §7.3): ``session_key`` when accepted, else ``reason``."""

    car: str
    accepted: bool
    session_key: str | None = None
    reason: str | None = None


def decode_join_reply(payload: bytes | str) -> JoinReply:
    """Decodes a ``JoinReply`` (protocol.md §7.3)."""
    kind = "join reply"
    obj = parse_json(kind, payload)
    _version(kind, obj)
    o = _Obj(kind, "", obj, ["v", "car", "outcome"])
    car = o.id("car")
    raw = obj["outcome"]
    if not isinstance(raw, dict) or "result" not in raw:
        o.fail("outcome: missing field `result`")
    result = raw["result"]
    if result == "accepted":
        r = _Obj(kind, "outcome: ", raw, ["result", "session_key"])
        return JoinReply(car, True, session_key=r.str("session_key"))
    if result == "refused":
        r = _Obj(kind, "outcome: ", raw, ["result", "reason"])
        return JoinReply(car, False, reason=r.str("reason"))
    o.fail(f"outcome: unknown variant `{result}`, expected `accepted` or `refused`")
    raise AssertionError


@dataclass(frozen=True)
class CarState:
    """One car of a tick (protocol.md §4.1, §7.4).

    ``state`` is ``[px, py, phi, vx, vy, omega]`` (m, m, rad, m/s body frame, m/s, rad/s); ``phi``
    is not wrapped (§4.1). ``reason`` is set only when ``status == "retired"``.

    ``scan`` is not on the wire in a tick: :meth:`pitwall_client.Race.next_tick` sets it, for a
    claimed car that carries a lidar, to the :class:`Scan` the tick is answered with (§10): in
    lockstep the scan taken at this tick when one is due, else the newest held (None before
    the first). It is None for every other car.
    """

    id: str
    state: np.ndarray
    status: str
    reason: str | None
    laps: int
    scan: "Scan | None" = field(default=None, repr=False, compare=False)

    @property
    def px(self) -> float:
        return float(self.state[0])

    @property
    def py(self) -> float:
        return float(self.state[1])

    @property
    def phi(self) -> float:
        return float(self.state[2])

    @property
    def vx(self) -> float:
        return float(self.state[3])

    @property
    def vy(self) -> float:
        return float(self.state[4])

    @property
    def omega(self) -> float:
        return float(self.state[5])

    @property
    def running(self) -> bool:
        return self.status == "running"


@dataclass(frozen=True)
class Tick:
    """A ``Tick`` (protocol.md §4.1, §7.4): ``cars`` by id, in starting order."""

    tick: int
    t: float
    cars: dict[str, CarState]
    #: The server's clock when it published the tick (ns since the Unix epoch).
    sent_ns: int = 0


def decode_tick(payload: bytes | str) -> Tick:
    """Decodes a ``Tick`` (protocol.md §7.4)."""
    kind = "tick"
    obj = parse_json(kind, payload)
    _version(kind, obj)
    o = _Obj(kind, "", obj, ["v", "tick", "t", "sent_ns", "cars"])
    cars: dict[str, CarState] = {}
    for i, c in enumerate(o.list("cars")):
        b = _Obj(kind, f"cars[{i}]: ", c, ["id", "state", "status", "laps"])
        raw = c["status"]
        kind_ = raw.get("kind") if isinstance(raw, dict) else None
        if kind_ == "retired":
            s = _Obj(kind, f"cars[{i}].status: ", raw, ["kind", "reason"])
            reason: str | None = s.str("reason")
        else:
            s = _Obj(kind, f"cars[{i}].status: ", raw, ["kind"])
            s.enum("kind", CAR_STATUSES)
            reason = None
        cid = b.id("id")
        state = np.array(_floats(b, "state", 6), dtype=np.float64)
        state.setflags(write=False)
        cars[cid] = CarState(cid, state, kind_, reason, b.int("laps"))
    return Tick(o.int("tick"), o.float("t"), cars, o.int("sent_ns"))


@dataclass(frozen=True)
class Event:
    """An ``Event`` (protocol.md §6.1, §7.7). ``data`` is free-form: ignore what you do not know."""

    kind: str
    t: float
    data: dict = field(default_factory=dict)


def decode_event(payload: bytes | str) -> Event:
    """Decodes an ``Event`` (protocol.md §6.1; ``data`` is not schema-checked)."""
    kind = "event"
    obj = parse_json(kind, payload)
    _version(kind, obj)
    o = _Obj(kind, "", obj, ["v", "kind", "t", "data"])
    data = obj["data"]
    return Event(o.str("kind"), o.float("t"), data if isinstance(data, dict) else {"value": data})


def decode_standings(payload: bytes | str) -> dict:
    """Decodes a ``Standings`` message (protocol.md §6.4, §7.8): the whole object,
    ``{"v": 3, "t": ..., "data": {"ticks", "over", "leaderboard": [...]}}``."""
    kind = "standings"
    obj = parse_json(kind, payload)
    _version(kind, obj)
    o = _Obj(kind, "", obj, ["v", "t", "data"])
    o.float("t")
    return obj


def decode_plan(payload: bytes | str) -> tuple[str, int, np.ndarray]:
    """Decodes a ``Plan`` (protocol.md §7.6): (car, tick, positions as an (n, 2) array)."""
    kind = "plan"
    obj = parse_json(kind, payload)
    _version(kind, obj)
    o = _Obj(kind, "", obj, ["v", "car", "tick", "positions"])
    pos = o.list("positions")
    for p in pos:
        if not isinstance(p, list) or len(p) != 2 or any(isinstance(x, bool) or not isinstance(x, (int, float)) for x in p):
            o.fail("invalid value for `positions`: expected [x, y] pairs of numbers")
    return o.id("car"), o.int("tick"), np.array(pos, dtype=np.float64).reshape(-1, 2)


# ----------------------------------------------------------------------------------------------
# Lidar scans (§10): binary


SCAN_MAGIC = b"PWLS"
SCAN_VERSION = 1
"""The scan encoding's own version (not ``"v"`` of the JSON messages), protocol.md §10.2."""
SCAN_HEADER_BYTES = 56
"""Header bytes before the ranges (a longer header is skipped: its length says where the
ranges start)."""
SCAN_MAX_BEAMS = 10_000
_SCAN_HEADER = struct.Struct("<4sHHQddddII")


def _rust_float(v: float) -> str:
    """A float as pitwall's error texts print it (``NaN``, ``inf``)."""
    return "NaN" if math.isnan(v) else ("inf" if v == math.inf else ("-inf" if v == -math.inf else repr(v)))


@dataclass(frozen=True, eq=False)
class Scan:
    """One lidar scan (protocol.md §10): taken at ``tick``; beam i points at
    ``angle_min_rad + i * angle_step_rad`` from the car's heading (counter-clockwise positive:
    beam 0 is the rightmost), from ``mount_m`` ahead of the centre of gravity; ``ranges`` are
    the distances (m, read-only float32), ``range_m`` where a beam met nothing."""

    tick: int
    angle_min_rad: float
    angle_step_rad: float
    range_m: float
    mount_m: float
    ranges: np.ndarray

    __hash__ = None  # type: ignore[assignment]

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Scan):
            return NotImplemented
        return (self.tick, self.angle_min_rad, self.angle_step_rad, self.range_m, self.mount_m) == \
            (other.tick, other.angle_min_rad, other.angle_step_rad, other.range_m, other.mount_m) and \
            self.ranges.shape == other.ranges.shape and \
            self.ranges.tobytes() == other.ranges.tobytes()

    def __repr__(self) -> str:
        return (f"Scan(tick={self.tick}, beams={self.beams}, angle_min_rad={self.angle_min_rad!r}, "
                f"angle_step_rad={self.angle_step_rad!r}, range_m={self.range_m!r}, mount_m={self.mount_m!r})")

    @property
    def beams(self) -> int:
        return len(self.ranges)

    @property
    def angles(self) -> np.ndarray:
        """Every beam's bearing from the heading (rad, float64)."""
        return self.angle_min_rad + self.angle_step_rad * np.arange(self.beams, dtype=np.float64)

    def points(self) -> np.ndarray:
        """The returns as ``(beams, 2)`` points in the car's body frame (x forward, y left, m,
        from the centre of gravity)."""
        a, r = self.angles, self.ranges.astype(np.float64)
        return np.stack([self.mount_m + r * np.cos(a), r * np.sin(a)], axis=1)


def decode_scan(payload: bytes | bytearray | memoryview) -> Scan:
    """Decodes the bytes of ``car/<car>/scan`` (protocol.md §10.2) with the checks of pitwall's
    decoder (§10.3): the magic ``PWLS``, version 1, a header length of at least 56, at most
    10000 beams, a length of exactly the header plus 4 bytes a beam, finite header numbers
    (``range_m`` and ``angle_step_rad`` > 0), every range in ``[0, range_m]``. Raises
    :class:`~pitwall_client.errors.DecodeError` (``decoding scan: ...``) naming what is wrong.
    Whether the beams are the race info's, and the tick newer than the last, is the receiver's
    check (the client makes both)."""
    kind = "scan"
    b = bytes(payload)
    if len(b) < SCAN_HEADER_BYTES:
        raise DecodeError(kind, f"{len(b)} bytes, fewer than the {SCAN_HEADER_BYTES}-byte header")
    magic, version, header, tick, amin, astep, range_m, mount_m, beams, _reserved = \
        _SCAN_HEADER.unpack_from(b)
    if magic != SCAN_MAGIC:
        raise DecodeError(kind, 'the payload does not start with "PWLS"')
    if version != SCAN_VERSION:
        raise DecodeError(kind, f"encoding version {version}, this build reads {SCAN_VERSION}")
    if header < SCAN_HEADER_BYTES:
        raise DecodeError(kind, f"header length {header}, expected at least {SCAN_HEADER_BYTES}")
    if beams > SCAN_MAX_BEAMS:
        raise DecodeError(kind, f"{beams} beams (at most {SCAN_MAX_BEAMS})")
    want = header + 4 * beams
    if len(b) != want:
        raise DecodeError(kind, f"{len(b)} bytes, but {beams} beams after a {header}-byte header are {want}")
    for name, value, ok in (("range_m", range_m, range_m > 0.0), ("angle_min_rad", amin, True),
                            ("angle_step_rad", astep, astep > 0.0), ("mount_m", mount_m, True)):
        if not (math.isfinite(value) and ok):
            raise DecodeError(kind, f"{name} is {_rust_float(value)}, not a finite number in range")
    ranges = np.frombuffer(b, dtype="<f4", count=beams, offset=header).astype(np.float32)
    # NaN fails both comparisons, as in pitwall's `!(r >= 0 && r <= range_m)`.
    bad = np.flatnonzero(~((ranges >= 0.0) & (ranges.astype(np.float64) <= range_m)))
    if bad.size:
        i = int(bad[0])
        raise DecodeError(kind, f"beam {i} reads {_rust_float(float(ranges[i]))}, outside [0, {_rust_float(range_m)}] m")
    ranges.setflags(write=False)
    return Scan(tick, amin, astep, range_m, mount_m, ranges)


def encode_scan(scan: Scan) -> bytes:
    """The bytes of ``car/<car>/scan`` for ``scan`` (protocol.md §10.2), as the server encodes
    them: unchecked, for tests that play a server (or a rogue publisher)."""
    ranges = np.asarray(scan.ranges, dtype="<f4")
    return _SCAN_HEADER.pack(SCAN_MAGIC, SCAN_VERSION, SCAN_HEADER_BYTES, scan.tick, scan.angle_min_rad,
                             scan.angle_step_rad, scan.range_m, scan.mount_m, len(ranges), 0) + ranges.tobytes()


# ----------------------------------------------------------------------------------------------
# Messages to the server


def dumps(obj: Any) -> bytes:
    """Compact JSON, no NaN/Infinity (protocol.md §1.3)."""
    return json.dumps(obj, separators=(",", ":"), allow_nan=False, ensure_ascii=False).encode("utf-8")


def encode_join_request(car: str, credential: str = "", agent: str = "pitwall_client 0.1.0") -> bytes:
    """A ``JoinRequest`` (protocol.md §3.3, §7.2). Use ``credential=""`` for a car without one."""
    return dumps({"v": PROTOCOL_VERSION, "car": car, "credential": credential, "agent": agent})


def _finite(name: str, value: Any) -> float:
    if isinstance(value, bool):
        raise CommandError(name, value, "is a bool: give a number")
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise CommandError(name, value, "is not a number") from None
    if not math.isfinite(v):
        raise CommandError(name, value, "is not finite: JSON cannot carry it and the server would drop the command as malformed (protocol.md §4.3)")
    return v


def _count(name: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0:
        raise CommandError(name, value, "must be a non-negative integer (protocol.md §1.3)")
    return int(value)


def check_command(
    tick: int,
    d: float,
    delta: float,
    solve_ms: float = 0.0,
    status: str = "converged",
    inner_iterations: int = 0,
    outer_iterations: int = 0,
) -> tuple[int, float, float, float, str, int, int]:
    """Checks a command against protocol.md §4.2 and §8.2; raises :class:`CommandError` naming
    the field and the value. Returns the values as plain Python numbers."""
    tick = _count("tick", tick)
    d = _finite("d", d)
    if not -1.0 <= d <= 1.0:
        raise CommandError("d", d, "is outside [-1, 1]: the duty must be in [-1, 1], negative for reverse (protocol.md §4.2); clamp it in your controller")
    delta = _finite("delta", delta)
    if not -HALF_PI <= delta <= HALF_PI:
        raise CommandError(
            "delta", delta,
            f"is outside [{-HALF_PI!r}, {HALF_PI!r}]: the steering angle must be in [-pi/2, pi/2] rad "
            "(protocol.md §4.2); clamp it in your controller (the car stops at ±pi/6 anyway)",
        )
    solve_ms = _finite("solve_ms", solve_ms)
    if not 0.0 <= solve_ms <= SOLVE_MS_MAX:
        raise CommandError("solve_ms", solve_ms, "is not a number in [0, 60000] (protocol.md §8.2)")
    if status not in SOLVER_STATUSES:
        raise CommandError("status", status, "is not one of " + ", ".join(SOLVER_STATUSES) + " (protocol.md §4.2)")
    return (tick, d, delta, solve_ms, status,
            _count("inner_iterations", inner_iterations), _count("outer_iterations", outer_iterations))


PROOF_DOMAIN = b"pitwall-command-v2"
"""The first bytes of every command's MAC input (protocol.md §3.4)."""


def _short(text: str) -> bytes:
    b = text.encode("ascii")
    if len(b) > 255:
        raise CommandError("proof", text, "a race id, car id or status longer than 255 bytes cannot be signed (protocol.md §3.4)")
    return struct.pack(">B", len(b)) + b


def proof_input(race: str, car: str, tick: int, d: float, delta: float, status: str,
                solve_ms: float, inner_iterations: int, outer_iterations: int) -> bytes:
    """The bytes a command's proof signs (protocol.md §3.4): the domain, the race and car ids
    (each with a one-byte length), the tick, the input, the solver status (with its length),
    solve_ms and the two iteration counts; integers big-endian u64, floats as their IEEE-754
    binary64 bits, big-endian."""
    return b"".join((
        PROOF_DOMAIN, _short(race), _short(car), struct.pack(">Qdd", tick, d, delta),
        _short(status), struct.pack(">dQQ", solve_ms, inner_iterations, outer_iterations),
    ))


def command_proof(session_key: str, race: str, car: str, tick: int, d: float, delta: float,
                  status: str, solve_ms: float, inner_iterations: int, outer_iterations: int) -> str:
    """A command's ``proof`` (protocol.md §3.4): HMAC-SHA256 under the session key (its ASCII
    bytes, as the join reply gave it) of :func:`proof_input`, in lowercase hex. The key itself
    never goes on the wire again, so a proof lifted from one command signs nothing else."""
    msg = proof_input(race, car, tick, float(d), float(delta), status, float(solve_ms),
                      inner_iterations, outer_iterations)
    return hmac.new(session_key.encode("ascii"), msg, hashlib.sha256).hexdigest()


def encode_command(
    car: str,
    tick: int,
    d: float,
    delta: float,
    proof: str,
    solve_ms: float = 0.0,
    status: str = "converged",
    inner_iterations: int = 0,
    outer_iterations: int = 0,
    check: bool = True,
) -> bytes:
    """A ``Command`` (protocol.md §4.2, §7.5) carrying ``proof`` as given (make it with
    :func:`command_proof`; :meth:`pitwall_client.Car.send` does). With ``check=False`` nothing is
    validated (values must still be JSON-able): for tests that play a misbehaving agent."""
    if check:
        tick, d, delta, solve_ms, status, inner_iterations, outer_iterations = check_command(
            tick, d, delta, solve_ms, status, inner_iterations, outer_iterations)
    else:
        d, delta, solve_ms = float(d), float(delta), float(solve_ms)
    return dumps({
        "v": PROTOCOL_VERSION,
        "car": car,
        "tick": tick,
        "input": [d, delta],
        "stats": {
            "status": status,
            "solve_ms": solve_ms,
            "inner_iterations": inner_iterations,
            "outer_iterations": outer_iterations,
        },
        "proof": proof,
    })


def encode_plan(car: str, tick: int, positions: Iterable[Sequence[float]] | np.ndarray) -> bytes:
    """A ``Plan`` (protocol.md §5.1, §7.6): ``positions[j]`` is the car's centre predicted j + 1
    periods after ``tick``. Raises :class:`CommandError` on more than 150 positions or a
    non-finite coordinate (receivers refuse those, §5.2)."""
    arr = np.asarray(positions, dtype=np.float64)
    if arr.size == 0:
        arr = arr.reshape(0, 2)
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise CommandError("positions", arr.shape, "must be an (n, 2) array of [x, y] (protocol.md §5.1)")
    if len(arr) > MAX_PLAN_LEN:
        raise CommandError("positions", len(arr), f"positions are more than the {MAX_PLAN_LEN} every receiver accepts (protocol.md §5.2)")
    if not np.all(np.isfinite(arr)):
        raise CommandError("positions", arr.tolist(), "holds a non-finite coordinate (protocol.md §5.2)")
    return dumps({"v": PROTOCOL_VERSION, "car": car, "tick": _count("tick", tick),
                  "positions": [[float(x), float(y)] for x, y in arr]})
