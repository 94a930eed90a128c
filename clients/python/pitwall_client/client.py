"""A race as a client sees it: connect, race info, claim, ticks, commands, plans, lidar scans,
events (protocol.md §3, §4, §5, §6, §10). :func:`connect` returns a :class:`Race`;
:meth:`Race.claim` returns a :class:`Car`.
"""

from __future__ import annotations

import atexit
import dataclasses
import logging
import math
import os
import sys
import threading
import time
import weakref
from typing import Callable, Iterable, Sequence

import numpy as np
import zenoh

from . import messages as m
from .errors import ConnectError, DecodeError, JoinRefused, PitwallError, ProtocolError
from .messages import CarState, Event, LidarInfo, RaceInfo, Scan, Tick
from .session import DEFAULT_LEASE_MS, make_config, open_session
from .track import Track, TrackError

log = logging.getLogger("pitwall_client")

AGENT_NAME = "pitwall_client 0.1.0"
QUERY_TIMEOUT_S = 2.0
"""One ``info`` or ``join`` query (protocol.md §3.7)."""
MATCH_TIMEOUT_S = 10.0
"""Wait for the server's command subscriber (protocol.md §3.1 step 4)."""
RETRY_EVERY_S = 0.1
"""Between two ``info`` queries, and two joins refused for now (protocol.md §3.1, §3.3)."""
TAKEN = "is taken"
"""A refusal worth retrying: the car's previous agent is still seen (protocol.md §3.3, refusal 8)."""
RATE_LIMITED = "too many wrong credentials"
"""A refusal worth retrying: a guesser spent the car's budget of wrong credentials, and the
server refused the join unread (protocol.md §3.3, refusal 9)."""
REALTIME_SCAN_WAIT_S = 0.01
"""Realtime: how long a tick waits for a due scan that is not here yet (a lost one never
comes, and the clock does not wait) before it is returned with the newest scan held."""

_JSON = zenoh.Encoding.APPLICATION_JSON

_OPEN: "weakref.WeakSet[Race]" = weakref.WeakSet()
"""Every Race not closed yet: closed at interpreter exit, before Python finalizes. A Zenoh
session left open until finalization can call a subscriber back into a dying interpreter and
hang the exit."""


@atexit.register
def _close_open_races() -> None:
    for race in list(_OPEN):
        race.close()


def _control_publisher(session: zenoh.Session, key: str) -> zenoh.Publisher:
    """The control QoS class of protocol.md §2.2: Drop, RealTime, not express."""
    return session.declare_publisher(
        key,
        encoding=_JSON,
        congestion_control=zenoh.CongestionControl.DROP,
        priority=zenoh.Priority.REAL_TIME,
        express=False,
    )


class ScanSlot:
    """The newest lidar scan of one claimed car, as it arrives on ``car/<car>/scan``
    (protocol.md §10). A scan is untrusted input: it must decode (:func:`messages.decode_scan`),
    have the beams the race info announced and be newer than the one held; anything else is
    dropped and counted (§10.3), as pitwall's agent does."""

    def __init__(self, car: str, lidar: LidarInfo, cond: threading.Condition) -> None:
        self.car = car
        self.lidar = lidar
        self._cond = cond
        self.latest: Scan | None = None
        """The newest scan kept."""
        self.received = 0
        """Scans kept."""
        self.dropped = 0
        """Scans dropped: malformed, another beam count, or not newer than the one held."""
        self.last_drop: str | None = None
        """Why the last dropped scan was dropped."""

    def offer(self, payload: bytes) -> str | None:
        """Keeps ``payload`` as the newest scan if it is one of this lidar, newer than the one
        held; returns None, or why it was dropped. Wakes a :meth:`Race.next_tick` waiting."""
        why = None
        try:
            scan = m.decode_scan(payload)
        except DecodeError as e:
            why = str(e)
        else:
            if scan.beams != self.lidar.beams:
                why = f"{scan.beams} beams, the race info says {self.lidar.beams}"
        with self._cond:
            if why is None and self.latest is not None and self.latest.tick >= scan.tick:
                why = f"tick {scan.tick} is not newer than the scan held (tick {self.latest.tick})"
            if why is None:
                self.latest = scan
                self.received += 1
                self._cond.notify_all()
                return None
            self.dropped += 1
            self.last_drop = why
        log.debug("car %s: dropping a scan: %s", self.car, why)
        return why


class Car:
    """A car this client has claimed (protocol.md §3.1 steps 4-5). Made by :meth:`Race.claim`."""

    def __init__(self, race: "Race", car: str, session_key: str, cmd: zenoh.Publisher,
                 plan: zenoh.Publisher | None, race_id: str | None = None,
                 scans: ScanSlot | None = None, scan_sub: zenoh.Subscriber | None = None) -> None:
        self.race = race
        self.race_id = race_id if race_id is not None else race.id
        """The race the car was joined in: part of what every proof signs (protocol.md §3.4)."""
        self.id = car
        self.session_key = session_key
        """The key of the join (protocol.md §3.4): every command's proof is a MAC under it. It
        never goes on the wire from this side."""
        self._cmd = cmd
        self._plan = plan
        self._lock = threading.Lock()
        self._sent_tick: int | None = None
        self._sent: list[bytes] = []
        self.out: str | None = None
        """None while running, else ``"finished"`` or ``"retired"`` (from ticks or events)."""
        self.reason: str | None = None
        """The retirement reason, once retired."""
        self._token = None
        self._scans = scans
        self._scan_sub = scan_sub
        self.lidar: LidarInfo | None = scans.lidar if scans is not None else None
        """The car's lidar as the race info gives it (§7.1), or None if it carries none."""

    def __repr__(self) -> str:
        return f"Car({self.id!r}, out={self.out!r})"

    @property
    def scan(self) -> Scan | None:
        """The newest valid scan received for this car (protocol.md §10), or None (no lidar,
        or none yet). A controller gets the one its tick is answered with as ``me.scan``."""
        return self._scans.latest if self._scans is not None else None

    @property
    def scans_received(self) -> int:
        """Scans kept for this car (0 without a lidar)."""
        return self._scans.received if self._scans is not None else 0

    @property
    def scans_dropped(self) -> int:
        """Scans dropped for this car: malformed, another beam count than the race info's, or
        not newer than the one held (§10.3). ``scan_drop_reason`` says why the last one was."""
        return self._scans.dropped if self._scans is not None else 0

    @property
    def scan_drop_reason(self) -> str | None:
        return self._scans.last_drop if self._scans is not None else None

    @property
    def publishes_plans(self) -> bool:
        """Whether this car has a plan publisher (protocol.md §5.1)."""
        return self._plan is not None

    def send(self, tick: int | Tick, d: float, delta: float, solve_ms: float = 0.0,
             status: str = "converged", inner_iterations: int = 0, outer_iterations: int = 0) -> bytes:
        """Sends the command for ``tick`` (protocol.md §4.2, §7.5), with ``solve_ms`` the wall
        time of the control step. Raises :class:`~pitwall_client.CommandError` naming the field
        and the value if one is outside what the server accepts (d in [-1, 1], delta in
        [-pi/2, pi/2], finite numbers, §4.2/§8.2): nothing is sent then. The command is kept and
        re-sent unchanged if the same tick comes again (§4.7). Returns the bytes sent."""
        k = tick.tick if isinstance(tick, Tick) else tick
        k, d, delta, solve_ms, status, inner, outer = m.check_command(
            k, d, delta, solve_ms, status, inner_iterations, outer_iterations)
        proof = self.proof(k, d, delta, solve_ms, status, inner, outer)
        payload = m.encode_command(self.id, k, d, delta, proof, solve_ms, status, inner, outer)
        with self._lock:
            if self._sent_tick != k:
                self._sent_tick, self._sent = k, []
            self._sent = [payload]
        self._cmd.put(payload, encoding=_JSON)
        return payload

    def proof(self, tick: int, d: float, delta: float, solve_ms: float = 0.0,
              status: str = "converged", inner_iterations: int = 0, outer_iterations: int = 0) -> str:
        """The proof of a command with these fields (protocol.md §3.4), unchecked: for
        :meth:`send`, and for tests that send a signed but otherwise bad command raw."""
        return m.command_proof(self.session_key, self.race_id, self.id, tick, d, delta, status,
                               solve_ms, inner_iterations, outer_iterations)

    def send_raw(self, payload: bytes | str) -> None:
        """Puts ``payload`` on this car's command key as it is: no check, not kept for resends.
        For tests that play a misbehaving agent (wrong proof, out-of-range input, stale tick)."""
        self._cmd.put(payload.encode("utf-8") if isinstance(payload, str) else bytes(payload), encoding=_JSON)

    def publish_plan(self, tick: int | Tick, positions: Sequence[Sequence[float]] | np.ndarray) -> None:
        """Publishes the plan for ``tick`` (protocol.md §5): ``positions[j]`` is the car's centre
        predicted j + 1 periods ahead, at most 150. Publish it before the command (§5.3). Needs
        ``claim(..., plans=True)`` or a race whose ``RaceInfo.plans`` is true."""
        if self._plan is None:
            raise PitwallError(f"car {self.id} has no plan publisher: claim it with plans=True")
        k = tick.tick if isinstance(tick, Tick) else tick
        self._plan.put(m.encode_plan(self.id, k, positions), encoding=_JSON)

    def _resend(self, k: int) -> None:
        """§4.7: the same tick again, the same commands again."""
        with self._lock:
            sent = list(self._sent) if self._sent_tick == k else []
        for payload in sent:
            self._cmd.put(payload, encoding=_JSON)

    def _undeclare(self) -> None:
        for ent in (self._token, self._cmd, self._plan, self._scan_sub):
            if ent is not None:
                try:
                    ent.undeclare()
                except Exception:
                    pass
        self._token = None


class Race:
    """A connected race (made by :func:`connect`): info, track, ticks, events, standings.

    Use it as a context manager, or call :meth:`close`.
    """

    def __init__(self, session: zenoh.Session, race: str, info: RaceInfo, track: Track,
                 lease_ms: int, plans: bool) -> None:
        self.session = session
        self.id = race
        self.info = info
        self.track = track
        self.lease_ms = lease_ms
        self.prefix = f"pitwall/{race}/"
        self.cars: dict[str, Car] = {}
        """The cars claimed, by id."""
        self.over: str | None = None
        """None while racing, else the ``race_over`` reason (protocol.md §6.3)."""
        self._closed = False
        self._cond = threading.Condition()
        self._newest: bytes | None = None
        self._last: int | None = None
        self._pending: Tick | None = None
        """The newest tick whose due scans are not all here yet (§10.3)."""
        self._pending_until: float | None = None
        """Realtime: when the pending tick goes without its scans."""
        self._events: list[Event] = []
        self._event_cbs: list[Callable[[Event], None]] = []
        self._standings_cbs: list[Callable[[dict], None]] = []
        self._standings: dict | None = None
        self._plans: dict[str, tuple[int, np.ndarray]] = {}
        self._subs = [
            session.declare_subscriber(self.prefix + "tick", self._on_tick),
            session.declare_subscriber(self.prefix + "events", self._on_event),
            session.declare_subscriber(self.prefix + "standings", self._on_standings),
        ]
        if plans:
            self._subs.append(session.declare_subscriber(self.prefix + "car/*/plan", self._on_plan))
        _OPEN.add(self)

    def __enter__(self) -> "Race":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"Race({self.id!r}, cars={list(self.cars)}, over={self.over!r})"

    # -- Zenoh callbacks (Zenoh's threads) ---------------------------------------------------

    def _on_tick(self, sample: zenoh.Sample) -> None:
        with self._cond:
            self._newest = sample.payload.to_bytes()
            self._cond.notify_all()

    def _on_event(self, sample: zenoh.Sample) -> None:
        try:
            ev = m.decode_event(sample.payload.to_bytes())
        except DecodeError as e:
            log.warning("dropping an event that does not decode: %s", e)
            return
        car = self.cars.get(ev.data.get("car")) if isinstance(ev.data.get("car"), str) else None
        with self._cond:
            self._events.append(ev)
            if ev.kind == "race_over":
                self.over = str(ev.data.get("reason", "unknown"))
            elif ev.kind in ("finished", "retired") and car is not None:
                car.out = ev.kind
                if ev.kind == "retired":
                    car.reason = ev.data.get("reason")
            self._cond.notify_all()
        for cb in list(self._event_cbs):
            try:
                cb(ev)
            except Exception:
                log.exception("event callback failed")

    def _on_standings(self, sample: zenoh.Sample) -> None:
        try:
            st = m.decode_standings(sample.payload.to_bytes())
        except DecodeError as e:
            log.warning("dropping standings that do not decode: %s", e)
            return
        self._standings = st
        for cb in list(self._standings_cbs):
            try:
                cb(st)
            except Exception:
                log.exception("standings callback failed")

    def _on_plan(self, sample: zenoh.Sample) -> None:
        # protocol.md §5.2: the key's car is a car of the race and the payload's car equals it,
        # not too far ahead, at most 150 finite positions.
        key = str(sample.key_expr)
        parts = key[len(self.prefix):].split("/")
        if len(parts) != 3 or parts[0] != "car" or parts[2] != "plan":
            return
        kc = parts[1]
        if kc not in {c.id for c in self.info.cars}:
            return
        try:
            car, k, pos = m.decode_plan(sample.payload.to_bytes())
        except DecodeError:
            return
        if car != kc or len(pos) > m.MAX_PLAN_LEN or not np.all(np.isfinite(pos)):
            return
        if self._last is not None and k > self._last + 1:
            return
        old = self._plans.get(car)
        if old is None or k > old[0]:
            self._plans[car] = (k, pos)

    # -- the public API ----------------------------------------------------------------------

    def claim(self, car: str, credential: str = "", plans: bool | None = None,
              agent: str = AGENT_NAME) -> Car:
        """Claims ``car`` (protocol.md §3.1 steps 4-5): subscribes to its scans if the race info
        gives it a lidar (§10), declares its command publisher (and the plan publisher if
        ``plans``, default ``info.plans``), waits until the server's command subscriber
        matches, then joins with ``credential`` (``""`` for a car without one).
        A refusal as taken or rate-limited is asked again every 100 ms for max(3 s, 2 x lease)
        (§3.3). Two different answers to the join (a rogue queryable beside the server, §2.4)
        raise :class:`~pitwall_client.ProtocolError`.

        Raises :class:`~pitwall_client.JoinRefused` with the server's reason, or
        :class:`~pitwall_client.ConnectError` if the join gets no reply.
        """
        try:
            m.check_id("car", car)
        except ValueError as e:
            raise JoinRefused(car, str(e)) from None
        if car in self.cars:
            return self.cars[car]
        slot_info = self.info.car(car)
        lidar = slot_info.lidar if slot_info is not None else None
        scans = ScanSlot(car, lidar, self._cond) if lidar is not None else None
        # The scan subscriber first, like the routes of §3.1 step 3: the first tick's scan
        # comes just before the first tick.
        scan_sub = (self.session.declare_subscriber(f"{self.prefix}car/{car}/scan",
                                                    lambda sample: scans.offer(sample.payload.to_bytes()))
                    if scans is not None else None)
        cmd = _control_publisher(self.session, f"{self.prefix}car/{car}/cmd")
        use_plans = self.info.plans if plans is None else plans
        plan = _control_publisher(self.session, f"{self.prefix}car/{car}/plan") if use_plans else None
        try:
            deadline = time.monotonic() + MATCH_TIMEOUT_S
            while not cmd.matching_status and time.monotonic() < deadline:
                time.sleep(0.01)
            if not cmd.matching_status:
                log.warning("car %s: the server's command subscriber did not match within %s s", car, MATCH_TIMEOUT_S)
            key = self._join(car, credential, agent)
        except BaseException:
            for p in (cmd, plan, scan_sub):
                if p is not None:
                    p.undeclare()
            raise
        c = Car(self, car, key, cmd, plan, scans=scans, scan_sub=scan_sub)
        self.cars[car] = c
        return c

    def _join(self, car: str, credential: str, agent: str) -> str:
        key = f"{self.prefix}join/{car}"
        request = m.encode_join_request(car, credential, agent)
        give_up = time.monotonic() + max(3.0, 2 * self.lease_ms / 1000)
        while True:
            reply = self._query(key, payload=request, decode=m.decode_join_reply)
            if reply.car != car:
                raise ProtocolError(f"protocol error: asked to join car {car}, the server answered about car {reply.car}")
            if reply.accepted:
                assert reply.session_key is not None
                return reply.session_key
            reason = reply.reason or ""
            if (TAKEN in reason or RATE_LIMITED in reason) and time.monotonic() < give_up:
                time.sleep(RETRY_EVERY_S)
                continue
            raise JoinRefused(car, reason)

    def _query(self, key: str, decode, payload: bytes | None = None, timeout_s: float = QUERY_TIMEOUT_S):
        replies = self.session.get(key, payload=payload, encoding=_JSON if payload is not None else None,
                                   target=zenoh.QueryTarget.ALL, consolidation=zenoh.ConsolidationMode.NONE,
                                   timeout=timeout_s)
        answer = _one_answer(key, replies)
        if answer is None:
            raise ConnectError(f"query on {key}: no reply within {timeout_s} s (is the server up and on this race?)")
        if isinstance(answer, str):
            raise ProtocolError(f"query on {key}: error reply: {answer}")
        try:
            return decode(answer)
        except DecodeError as e:
            raise DecodeError(e.kind, e.why) from None

    def start(self) -> None:
        """Declares the liveliness token ``agents/<car>`` of every claimed car (protocol.md §3.1
        step 6, §3.5): presence last, after everything else is routed."""
        for car in self.cars.values():
            if car._token is None:
                car._token = self.session.liveliness().declare_token(f"{self.prefix}agents/{car.id}")

    def next_tick(self, timeout_s: float | None = 1.0) -> Tick | None:
        """The next tick newer than the last one returned, or None after ``timeout_s`` (or once
        the race is over). A repeated tick is answered here by re-sending, unchanged, the
        commands already sent for it (protocol.md §4.7); older ones are ignored; a tick that
        does not decode is dropped with a warning (§1.6). The status of the claimed cars is
        updated from the tick.

        A claimed car with a lidar gets its scan in the tick: ``tick.cars[car].scan``
        (:class:`~pitwall_client.messages.CarState`). A tick at which a running car's scan is
        due (§10.1) waits for that very scan: the server sends it just before the tick, but
        this client hears each key on its own thread, so the tick can come first. In lockstep
        it waits for as long as it takes: if the scan was lost, for the server's republish of
        the tick and its scans (§4.7, §10.3). In realtime it waits at most
        :data:`REALTIME_SCAN_WAIT_S`, then the scan is the newest held (look at its ``tick``)."""
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        lockstep = self.info.clock == "lockstep"
        while True:
            with self._cond:
                while True:
                    pending = self._pending
                    if pending is not None and (self._scans_in(pending) or (
                            self._pending_until is not None and time.monotonic() >= self._pending_until)):
                        self._pending = None
                        return self._deliver(pending)
                    if self._newest is not None:
                        raw, self._newest = self._newest, None
                        break
                    if self.over is not None:
                        return None  # race over
                    now = time.monotonic()
                    if deadline is not None and now >= deadline:
                        return None
                    waits = [deadline - now] if deadline is not None else []
                    if pending is not None and self._pending_until is not None:
                        waits.append(self._pending_until - now)
                    self._cond.wait(max(0.0, min(waits)) if waits else None)
            try:
                tick = m.decode_tick(raw)
            except DecodeError as e:
                log.warning("dropping a tick that does not decode: %s", e)
                continue
            if self._last is not None and tick.tick < self._last:
                continue
            if self._last is not None and tick.tick == self._last:
                for car in self.cars.values():
                    car._resend(tick.tick)
                continue
            with self._cond:
                if self._pending is not None and tick.tick < self._pending.tick:
                    continue
                if not self._scans_in(tick):
                    # Lockstep: this tick (or its republish) once its scans are here; realtime:
                    # once they are, or a little later without them.
                    self._pending = tick
                    self._pending_until = None if lockstep else time.monotonic() + REALTIME_SCAN_WAIT_S
                    continue
                self._pending = None
                return self._deliver(tick)

    def _scans_in(self, tick: Tick) -> bool:
        """Whether every claimed car that runs at ``tick`` and is due a scan there has it (§10.1:
        the server scans the running cars at the ticks divisible by ``every``). Under the lock."""
        for car in self.cars.values():
            slot = car._scans
            if slot is None or not slot.lidar.due(tick.tick):
                continue
            st = tick.cars.get(car.id)
            if st is None or st.status != "running":
                continue
            if slot.latest is None or slot.latest.tick != tick.tick:
                return False
        return True

    def _deliver(self, tick: Tick) -> Tick:
        """``tick`` as :meth:`next_tick` returns it: the claimed cars' scans in, their status
        updated. Under the lock, so the scans are the ones :meth:`_scans_in` saw."""
        self._last = tick.tick
        for car in self.cars.values():
            st = tick.cars.get(car.id)
            if st is None:
                continue
            if car._scans is not None:
                st = dataclasses.replace(st, scan=car._scans.latest)
                tick.cars[car.id] = st
            if st.status != "running" and car.out is None:
                car.out, car.reason = st.status, st.reason
        return tick

    @property
    def last_tick(self) -> int | None:
        """The number of the last tick :meth:`next_tick` returned."""
        return self._last

    def on_event(self, callback: Callable[[Event], None]) -> None:
        """Calls ``callback(event)`` for every event (protocol.md §6), from Zenoh's thread:
        keep it short. Unknown kinds arrive too: ignore what you do not know (§6.1)."""
        self._event_cbs.append(callback)

    def on_standings(self, callback: Callable[[dict], None]) -> None:
        """Calls ``callback(standings)`` for every published standings message (protocol.md
        §6.4, at most once a second and once at the end), from Zenoh's thread."""
        self._standings_cbs.append(callback)

    def events(self) -> list[Event]:
        """The events received since the last call (thread-safe drain)."""
        with self._cond:
            out, self._events = self._events, []
        return out

    def standings(self, timeout_s: float = QUERY_TIMEOUT_S) -> dict | None:
        """The newest standings (protocol.md §6.4, §7.8), asked with ``get`` on the standings
        key: the whole message, ``{"v": 3, "t": ..., "data": {"ticks", "over", "leaderboard"}}``.
        Falls back to the last one published; None if there is none."""
        try:
            st = self._query(self.prefix + "standings", decode=m.decode_standings, timeout_s=timeout_s)
            self._standings = st
            return st
        except PitwallError:
            return self._standings

    def plans(self) -> dict[str, tuple[int, np.ndarray]]:
        """The newest plan kept of every other car: ``{car: (tick, positions)}`` (protocol.md
        §5.2). Needs ``connect(..., plans=True)``."""
        return dict(self._plans)

    def server_alive(self) -> bool:
        """True while a router is connected (protocol.md §9)."""
        if self._closed:
            return False
        try:
            return len(self.session.info.routers_zid()) > 0
        except Exception:
            return False

    def wait_server_gone(self, checks: int = 3, every_s: float = 0.25) -> bool:
        """True if no router is connected in ``checks`` checks ``every_s`` apart (§3.7: 0.75 s)."""
        for i in range(checks):
            if self.server_alive():
                return False
            if i + 1 < checks:
                time.sleep(every_s)
        return True

    def close(self) -> None:
        """Undeclares the tokens (the server sees the agents leave at once) and closes the
        session. Idempotent."""
        if self._closed:
            return
        self._closed = True
        _OPEN.discard(self)
        for car in self.cars.values():
            car._undeclare()
        for s in self._subs:
            try:
                s.undeclare()
            except Exception:
                pass
        try:
            self.session.close()
        except Exception:
            pass
        with self._cond:
            self._cond.notify_all()


def connect(race: str, endpoint: str | None = None, zenoh_config: str | os.PathLike | None = None,
            timeout_s: float = 30.0, lease_ms: int = DEFAULT_LEASE_MS, plans: bool = False) -> Race:
    """Connects to race ``race`` (protocol.md §3.1 steps 1-3).

    Opens a client session to ``endpoint`` (default ``tcp/127.0.0.1:7447``, or the connect
    endpoints of ``zenoh_config``, a Zenoh JSON5 file such as ``agent-CAR.json5``), retrying
    until ``timeout_s``; asks ``info`` every 100 ms until an answer comes; checks it; builds the
    track; subscribes to ticks, events and standings (and other cars' plans if ``plans``).

    Raises :class:`~pitwall_client.ConnectError` when no server answers in time,
    :class:`~pitwall_client.DecodeError` for an answer that does not decode, and
    :class:`~pitwall_client.ProtocolError` for one about another race or a bad period.
    """
    try:
        m.check_id("race", race)
    except ValueError as e:
        raise ConnectError(str(e)) from None
    deadline = time.monotonic() + timeout_s
    session = open_session(make_config(endpoint, zenoh_config, lease_ms), timeout_s)
    try:
        info = _ask_info(session, race, deadline)
        if info.race != race:
            raise ProtocolError(f'protocol error: the server on pitwall/{race}/info answered for race "{info.race}", not {race!r}')
        if not (math.isfinite(info.ts) and info.ts > 0):
            raise ProtocolError(f"protocol error: the server's Ts = {info.ts} s is not a period")
        try:
            track = Track(info.track_name, info.track_csv)
        except TrackError as e:
            raise ProtocolError(f'the track "{info.track_name}" the server sent does not load: {e}') from None
        return Race(session, race, info, track, lease_ms, plans)
    except BaseException:
        session.close()
        raise


def _one_answer(key: str, replies: Iterable[zenoh.Reply]) -> bytes | str | None:
    """The one answer of every queryable on ``key``: a reply's payload (bytes), an error
    reply's text (str), or None if none came. Two answers that differ mean that someone besides
    the server answers the key (protocol.md §2.4): :class:`~pitwall_client.ProtocolError`,
    rather than take either."""
    first = None
    for reply in replies:
        answer = reply.ok.payload.to_bytes() if reply.ok is not None else reply.err.payload.to_string()
        if first is None:
            first = answer
        elif answer != first:
            raise ProtocolError(
                f"query on {key}: two different answers, so someone besides the server answers this key, "
                "and neither can be trusted (protocol.md §2.4; in a race secured with `pitwall secure init` "
                f"only the server may answer): {first[:120]!r} | {answer[:120]!r}")
    return first


def _ask_info(session: zenoh.Session, race: str, deadline: float) -> RaceInfo:
    key = f"pitwall/{race}/info"
    querier = session.declare_querier(key, target=zenoh.QueryTarget.ALL,
                                      consolidation=zenoh.ConsolidationMode.NONE, timeout=QUERY_TIMEOUT_S)
    last = "no queryable matched"
    try:
        while time.monotonic() < deadline:
            if not querier.matching_status:
                time.sleep(RETRY_EVERY_S)
                continue
            answer = _one_answer(key, querier.get())
            if isinstance(answer, bytes):
                return m.decode_race_info(answer)
            if isinstance(answer, str):
                last = f"error reply: {answer}"
            else:
                last = f"query on {key}: no reply within {QUERY_TIMEOUT_S} s"
            time.sleep(RETRY_EVERY_S)
    finally:
        querier.undeclare()
    raise ConnectError(f"no race {race} answered before the connect deadline (last: {last}); "
                       "is the server up, and is this its race id?")


Controller = Callable[[Tick, CarState, dict], Sequence]
"""``controller(tick, me, others) -> (d, delta)`` or ``(d, delta, plan_positions)``. For a car
with a lidar, ``me.scan`` is the :class:`~pitwall_client.messages.Scan` the tick is answered
with (protocol.md §10; None for a car without one)."""


def drive(race: Race, car: Car, controller: Controller) -> int:
    """The tick loop for one claimed car (protocol.md §4, §9), after :meth:`Race.start`.

    Calls ``controller(tick, me, others)`` for every new tick in which the car runs (``others``:
    the other cars by id, in starting order; ``me.scan``: the car's lidar scan for the tick, see
    :meth:`Race.next_tick`) and sends its ``(d, delta)`` with ``solve_ms`` the
    wall time of the call; a third element, if returned, is a plan published first (§5.3).
    Returns 0 on ``race_over`` or when the car is finished or retired, 3 when the server is
    gone (no router for 0.75 s). Errors (:class:`~pitwall_client.CommandError` among them)
    propagate.
    """
    while True:
        if race.over is not None or car.out is not None:
            return 0
        tick = race.next_tick(timeout_s=0.25)
        if tick is None:
            if race.over is None and car.out is None and race.wait_server_gone():
                return 3
            continue
        me = tick.cars.get(car.id)
        if me is None:
            raise ProtocolError(f"protocol error: tick {tick.tick} has no car {car.id}")
        if me.status != "running":
            return 0
        others = {k: v for k, v in tick.cars.items() if k != car.id}
        t0 = time.perf_counter()
        out = controller(tick, me, others)
        solve_ms = (time.perf_counter() - t0) * 1000.0
        if len(out) == 3 and out[2] is not None and car.publishes_plans:
            car.publish_plan(tick, out[2])
        car.send(tick, out[0], out[1], solve_ms=min(solve_ms, m.SOLVE_MS_MAX))


def run(controller: Controller, race: str, car: str, endpoint: str | None = None,
        credential: str = "", plans: bool | None = None, zenoh_config: str | os.PathLike | None = None,
        timeout_s: float = 30.0, lease_ms: int = DEFAULT_LEASE_MS,
        on_event: Callable[[Event], None] | None = None,
        on_standings: Callable[[dict], None] | None = None) -> int:
    """Connects, claims ``car``, drives it with ``controller`` until the end, closes; returns
    the exit status of ``pitwall agent`` (protocol.md §8.5): 0 race over or car out, 3 server
    gone, 1 on an error (printed, with what to do, to the log).

    If ``controller`` has a ``setup(race)`` method, it is called once connected, before the
    claim: the place to read ``race.track`` and ``race.info``.
    """
    r: Race | None = None
    try:
        r = connect(race, endpoint=endpoint, zenoh_config=zenoh_config, timeout_s=timeout_s, lease_ms=lease_ms)
        if on_event is not None:
            r.on_event(on_event)
        if on_standings is not None:
            r.on_standings(on_standings)
        setup = getattr(controller, "setup", None)
        if callable(setup):
            setup(r)
        c = r.claim(car, credential=credential, plans=plans)
        r.start()
        code = drive(r, c, controller)
        if code == 3:
            print("pitwall_client: the server went away before the end of the race", file=sys.stderr)
        return code
    except PitwallError as e:
        print(f"pitwall_client: {e}", file=sys.stderr)
        return 1
    except Exception as e:
        log.exception("the agent stopped on an error")
        print(f"pitwall_client: the agent stopped on an error: {e!r}", file=sys.stderr)
        return 1
    finally:
        if r is not None:
            r.close()
