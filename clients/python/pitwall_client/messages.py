"""The messages of protocol.md §7, encoded and decoded exactly as the spec says.

Decoding is as strict as the server's (protocol.md §1.3, §8.1): one JSON value and nothing after
it, ``"v": 2`` at the top level (§1.4), every field required and no unknown or duplicate field at
any level, integers where the spec says *integer*, ids by the grammar of §1.2, size limits of
§1.5 checked before parsing. Errors are :class:`~pitwall_client.errors.DecodeError` with the
server's ``decoding <kind>: ...`` shape.

Encoding is compact JSON (no spaces), floats in their shortest round-trip form (Python's
``repr``), no NaN or Infinity (§1.3).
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

PROTOCOL_VERSION = 2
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
class CarSlot:
    """A car of the race as ``RaceInfo.cars`` lists it (protocol.md §7.1)."""

    id: str
    profile: str
    taken: bool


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


def decode_race_info(payload: bytes | str) -> RaceInfo:
    """Decodes a ``RaceInfo`` (protocol.md §7.1; ``plans`` optional, default false, §1.3)."""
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
        b = _Obj(kind, f"cars[{i}]: ", c, ["id", "profile", "taken"])
        cars.append(CarSlot(b.id("id"), b.str("profile"), b.bool("taken")))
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
    """

    id: str
    state: np.ndarray
    status: str
    reason: str | None
    laps: int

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


def decode_tick(payload: bytes | str) -> Tick:
    """Decodes a ``Tick`` (protocol.md §7.4)."""
    kind = "tick"
    obj = parse_json(kind, payload)
    _version(kind, obj)
    o = _Obj(kind, "", obj, ["v", "tick", "t", "cars"])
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
    return Tick(o.int("tick"), o.float("t"), cars)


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
    ``{"v": 2, "t": ..., "data": {"ticks", "over", "leaderboard": [...]}}``."""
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
    if not 0.0 <= d <= 1.0:
        raise CommandError("d", d, "is outside [0, 1]: the duty must be in [0, 1] (protocol.md §4.2); clamp it in your controller")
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
