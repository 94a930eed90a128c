"""A pitwall race as a multi-agent environment (PettingZoo ``ParallelEnv``), and one car of it
as a Gymnasium environment.

    from pitwall_client.env import RaceEnv
    env = RaceEnv("scenarios/four-cars.toml", agents=["paper"])
    obs, infos = env.reset(seed=1)
    while env.agents:
        actions = {a: policy(obs[a]) for a in env.agents}
        obs, rewards, terminations, truncations, infos = env.step(actions)
    env.close()

Each :meth:`RaceEnv.reset` starts a fresh **lockstep** race (docs/protocol.md §4.4) with real
processes (:mod:`pitwall_client.launch`): a ``pitwall server`` and ``pitwall agent`` processes
for the scenario's other cars; it connects, claims the env's cars (§3.1 steps 4-5), declares
their presence last (§3.1 step 6) and returns the first tick's observations. Each
:meth:`RaceEnv.step` sends every live agent's command for the current tick (§4.2) and waits for
the next tick (§4.1): in lockstep the race does not move on without them, so an episode is
reproducible whatever the speed of the Python side.

Agents are the scenario's car ids that Python drives (``agents=``, default: the first car).

**Action** (per agent): ``Box([0, -pi/6], [1, pi/6], float32)``, ``[d, delta]``: duty and
steering angle (rad). The protocol accepts delta in [-pi/2, pi/2] but every car today stops at
±pi/6 (0.5236 rad, §4.2), so that is the box. Actions outside it are clipped to it. A live
agent missing from ``actions`` keeps its last action (``[0, 0]`` at first), as the server
itself holds a missing command (§4.6).

**Observation** (per agent): a float32 vector of ``12 + 5 * n_opponents`` numbers
(:data:`OBS_FIELDS` names them):

====  =================  =====================================================================
 0    ``vx``             forward velocity, body frame (m/s)
 1    ``vy``             lateral velocity, body frame, > 0 left (m/s)
 2    ``omega``          yaw rate (rad/s)
 3    ``s``              arc length along the centre line, [0, track length) (m)
 4    ``offset``         signed distance to the centre line, > 0 left (m)
 5    ``heading_error``  heading minus the centre line's heading at ``s``, wrapped to (-pi, pi]
 6    ``width_left``     track half-width to the left at ``s`` (m)
 7    ``width_right``    track half-width to the right at ``s`` (m)
 8-10 ``kappa_1,3,6``    centre-line curvature (1/m, > 0 turning left) 1, 3 and 6 m ahead
 11   ``laps``           laps completed
====  =================  =====================================================================

then, for each of the ``n_opponents`` nearest other running cars (any car of the race other
than this one, nearest first): ``present`` (1, or 0 for an empty slot, whose other numbers
are 0), ``dx``, ``dy`` (its position in this car's body frame: x forward, y left, m),
``dphi`` (its heading minus this car's, wrapped) and ``vx`` (its forward speed, m/s).
The pose along the track comes from :meth:`pitwall_client.Track.project` of the tick's
state (which is what the sensors measure, §4.1).

**Lidar** (§10): for an agent whose car carries a lidar (the scenario's ``[sensors.lidar]``,
unless the car says ``lidar = false``), the observation is a ``Dict`` space instead:
``{"vector": <the vector above>, "scan": Box(0, range_m, (beams,), float32)}``, ``scan`` the
ranges of the car's scan for the tick (beam 0 the rightmost, at ``-fov_rad / 2`` from the
heading, counter-clockwise; :attr:`RaceEnv.lidar` has the lidar of each agent). Every tick at
which a scan is due is observed with the scan taken at that tick (the client waits for it,
:meth:`pitwall_client.Race.next_tick`); with ``every > 1`` the ticks between keep the last
one. ``lidar_obs=False`` keeps the plain vector for every agent.

**Reward** (default): progress along the track since the last step, the arc length gained
(m), with the wrap at the line handled (:meth:`Track.progress`): the sum over an episode is
the distance made along the track. ``reward_fn(ctx) -> float`` replaces it; ``ctx`` is a
:class:`StepContext` (agent, previous and current state and projection, the default
progress, the car's events of this step, terminated, truncated).

**Terminations**: the car finished or was retired (the tick's status, or the ``finished`` /
``retired`` event, §4.6, §6.2). **Truncations**: the race ended for another reason (the
scenario's time limit, the leader's grace after the finish, or an abort: ``race_over``,
§6.3), or ``max_steps`` steps were taken. Agents that terminate or truncate leave
:attr:`RaceEnv.agents`. When none is left, the env closes the race (client and processes) at
once, without waiting for the other cars.

**Infos** (per agent): ``tick``, ``t`` (race time, s), ``lap`` (laps completed), ``status``
(``running``, ``finished``, ``retired``), ``reason`` (the retirement reason or None),
``incidents`` (the ``incident_started`` events of this step that name the car, each a dict of
the event's data plus ``t``), ``events`` (every event of this step that names the car, as
``(kind, t, data)``), ``progress_m`` (the episode's progress so far), ``race_over`` (the
reason, once the race is over, else None) and, for a lidar car, ``scan_tick`` (the tick its
observed scan was taken at, None before the first).

``render_mode`` is None: the env draws nothing (watch a race with ``pitwall view`` instead).
:meth:`RaceEnv.state` is every car's ``[px, py, phi, vx, vy, omega]`` of the current tick.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import os
import shutil
import subprocess
import tempfile
import time
import warnings
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

try:
    import gymnasium
    from gymnasium import spaces
    from pettingzoo import ParallelEnv
except ModuleNotFoundError as e:  # pragma: no cover
    raise ModuleNotFoundError(
        f"pitwall_client.env needs the env extra: pip install 'pitwall-client[env]' ({e})"
    ) from None

from . import client as _client
from .errors import LaunchError, PitwallError
from .launch import RaceProcesses, find_pitwall, load_scenario
from .messages import CarState, Tick
from .track import Projection, Track

__all__ = ["RaceEnv", "SingleCarEnv", "StepContext", "OBS_FIELDS", "STEERING_STOP", "obs_size"]

#: The cars' steering stop (rad): the world clamps every steering angle to it (§4.2).
STEERING_STOP = math.pi / 6
#: Where the curvature preview looks ahead of the car (m).
PREVIEW_M = (1.0, 3.0, 6.0)
OWN_FIELDS = ("vx", "vy", "omega", "s", "offset", "heading_error", "width_left", "width_right",
              "kappa_1", "kappa_3", "kappa_6", "laps")
OPPONENT_FIELDS = ("present", "dx", "dy", "dphi", "vx")
N_OWN = len(OWN_FIELDS)
N_OPP = len(OPPONENT_FIELDS)


def obs_size(n_opponents: int) -> int:
    """The length of an observation vector with ``n_opponents`` opponent slots."""
    return N_OWN + N_OPP * n_opponents


def obs_fields(n_opponents: int) -> list[str]:
    """The names of an observation's numbers, in order (``opp1.dx`` and so on)."""
    return list(OWN_FIELDS) + [f"opp{i + 1}.{f}" for i in range(n_opponents) for f in OPPONENT_FIELDS]


OBS_FIELDS = obs_fields(3)
"""The observation's fields with the default three opponent slots."""


def _wrap(a: float) -> float:
    w = (a + math.pi) % (2 * math.pi) - math.pi
    return w + 2 * math.pi if w <= -math.pi else w


@dataclasses.dataclass
class StepContext:
    """What a ``reward_fn`` gets for one agent and one step."""

    agent: str
    prev: CarState
    now: CarState
    prev_projection: Projection
    projection: Projection
    progress_m: float
    """The default reward: arc length gained since the last step (m)."""
    events: list
    """This step's events that name the car: ``(kind, t, data)``."""
    terminated: bool
    truncated: bool
    dt: float
    """Race time since the last step (s)."""


class _TrackFeatures:
    """What the observation needs from a track, computed once."""

    def __init__(self, track: Track) -> None:
        self.track = track
        self.length = float(track.length)
        self.spacing = float(track.spacing)
        self.n = len(track)
        self.kappa = [float(k) for k in track.curvature()]
        self.wl = [float(w) for w in track.width_left]
        self.wr = [float(w) for w in track.width_right]

    def index(self, s: float) -> int:
        return int((s % self.length) / self.spacing) % self.n


class RaceEnv(ParallelEnv):
    """A lockstep pitwall race as a PettingZoo ``ParallelEnv`` (see the module doc).

    Parameters:

    - ``scenario``: the scenario TOML (must be ``clock = "lockstep"``).
    - ``agents``: the car ids Python drives (default: the scenario's first car). The others get
      ``pitwall agent`` processes with their profiles.
    - ``n_opponents``: opponent slots in each observation (default 3).
    - ``max_steps``: truncate after this many steps (default: none; the scenario's time limit
      always truncates).
    - ``reward_fn``: ``reward_fn(ctx: StepContext) -> float`` instead of the progress.
    - ``out``: the folder for the episodes' run folders (``episode-0001`` ...); default a new
      temporary folder, removed by :meth:`close` unless ``keep_runs``.
    - ``seed``: passed to the server as ``--seed`` when given here or to :meth:`reset`
      (``reset(seed=...)`` wins); None keeps the scenario's seed.
    - ``agent_processes``: how many ``pitwall agent`` processes drive the other cars (1).
    - ``credentials``: car → secret, over the scenario's ``cars[].credential``; the env's own
      cars claim with these too.
    - ``pitwall``: the binary (default :func:`pitwall_client.launch.find_pitwall`).
    - ``join_timeout_s``: the server's wait for every car before it starts (30 s).
    - ``step_timeout_s``: give up waiting for the next tick after this long (60 s; a lockstep
      tick waits at most the scenario's ``tick_timeout_ms`` for a silent car).
    - ``server_args``, ``agent_args``: more flags for the processes.
    - ``lidar_obs``: observe a lidar car's scan (a ``Dict`` observation, see the module doc;
      default True); False keeps the plain vector.
    """

    metadata = {"name": "pitwall_race_v0", "render_modes": [], "is_parallelizable": True}

    def __init__(
        self,
        scenario: str | os.PathLike,
        agents: Sequence[str] | None = None,
        *,
        n_opponents: int = 3,
        max_steps: int | None = None,
        reward_fn: Callable[[StepContext], float] | None = None,
        out: str | os.PathLike | None = None,
        keep_runs: bool = False,
        seed: int | None = None,
        agent_processes: int | None = 1,
        credentials: Mapping[str, str] | None = None,
        pitwall: str | os.PathLike | None = None,
        join_timeout_s: float = 30.0,
        step_timeout_s: float = 60.0,
        server_args: Sequence[str] = (),
        agent_args: Sequence[str] = (),
        render_mode: str | None = None,
        lidar_obs: bool = True,
    ) -> None:
        if render_mode is not None:
            raise ValueError(f"render_mode {render_mode!r}: this env renders nothing (None only)")
        self.render_mode = None
        self.scenario = load_scenario(scenario)
        if self.scenario.clock != "lockstep":
            raise ValueError(
                f"scenario {scenario}: clock = {self.scenario.clock!r}; RaceEnv needs a lockstep race "
                '(clock = "lockstep"): a realtime race would not wait for the env\'s steps'
            )
        ids = list(agents) if agents is not None else [self.scenario.cars[0].id]
        if not ids:
            raise ValueError("agents: give at least one car id for Python to drive")
        for a in ids:
            self.scenario.car(a)  # LaunchError naming the scenario's cars
        if len(set(ids)) != len(ids):
            raise ValueError(f"agents: a car appears twice: {ids}")
        if n_opponents < 0:
            raise ValueError(f"n_opponents = {n_opponents}: give 0 or more")
        self.possible_agents: list[str] = ids
        self.agents: list[str] = []
        self.n_opponents = n_opponents
        self.max_steps = max_steps
        self.reward_fn = reward_fn
        self.seed = seed
        self.agent_processes = agent_processes
        self.credentials = dict(credentials or {})
        self.pitwall = str(pitwall) if pitwall is not None else find_pitwall()
        self.join_timeout_s = join_timeout_s
        self.step_timeout_s = step_timeout_s
        self.server_args = tuple(server_args)
        self.agent_args = tuple(agent_args)
        self.keep_runs = keep_runs
        if out is None:
            self._out_root = Path(tempfile.mkdtemp(prefix="pitwall-env-"))
            self._own_root = True
        else:
            self._out_root = Path(out)
            self._own_root = False
        self._episode = 0
        self.procs: RaceProcesses | None = None
        self.race: _client.Race | None = None
        self._cars: dict[str, _client.Car] = {}
        self._features: _TrackFeatures | None = None
        self._tick: Tick | None = None
        self._proj: dict[str, Projection] = {}
        self._progress: dict[str, float] = {}
        self._last_action: dict[str, tuple[float, float]] = {}
        self._steps = 0
        self._seed_supported: bool | None = None
        self._closed = False
        self.run_dir: Path | None = None
        """The current (or last) episode's run folder."""

        size = obs_size(n_opponents)
        self._obs_space = spaces.Box(-np.inf, np.inf, shape=(size,), dtype=np.float32)
        self._act_low = np.array([0.0, -STEERING_STOP], dtype=np.float32)
        self._act_high = np.array([1.0, STEERING_STOP], dtype=np.float32)
        self.lidar = {a: self.scenario.car(a).lidar for a in ids if self.scenario.car(a).lidar is not None}
        """The lidar of each agent whose car carries one (as the scenario gives it; checked
        against the race info at every reset)."""
        self.lidar_obs = bool(lidar_obs)
        self._obs_spaces = {a: self._space(a, size) for a in ids}
        self._act_spaces = {a: spaces.Box(self._act_low, self._act_high, dtype=np.float32) for a in ids}
        n = len(self.scenario.cars)
        self.state_space = spaces.Box(-np.inf, np.inf, shape=(6 * n,), dtype=np.float32)

    # --- spaces -----------------------------------------------------------------------------

    def _space(self, agent: str, size: int) -> spaces.Space:
        vector = spaces.Box(-np.inf, np.inf, shape=(size,), dtype=np.float32)
        lidar = self.lidar.get(agent)
        if lidar is None or not self.lidar_obs:
            return vector
        scan = spaces.Box(0.0, np.float32(lidar.range_m), shape=(lidar.beams,), dtype=np.float32)
        return spaces.Dict({"vector": vector, "scan": scan})

    def observation_space(self, agent: str) -> spaces.Box:
        return self._obs_spaces[agent]

    def action_space(self, agent: str) -> spaces.Box:
        return self._act_spaces[agent]

    @property
    def observation_fields(self) -> list[str]:
        """The names of the observation's numbers, in order."""
        return obs_fields(self.n_opponents)

    # --- the episode ------------------------------------------------------------------------

    def _server_has_seed(self) -> bool:
        if self._seed_supported is None:
            try:
                text = subprocess.run([self.pitwall, "server", "--help"], capture_output=True,
                                      text=True, timeout=10).stdout
            except (OSError, subprocess.SubprocessError):
                text = ""
            self._seed_supported = "--seed" in text
        return self._seed_supported

    def reset(self, seed: int | None = None, options: dict | None = None):
        """Ends the previous episode's race, starts a new one and returns the first tick's
        ``(observations, infos)``. ``seed`` (or the constructor's) goes to the server as
        ``--seed`` (if this ``pitwall server`` has it; otherwise a warning, and the scenario's
        seed is used); the action spaces are seeded with it too. ``options`` is not used."""
        if self._closed:
            raise PitwallError("this RaceEnv is closed")
        self._end_race()
        if seed is not None:
            self.seed = seed
            for i, a in enumerate(self.possible_agents):
                self._act_spaces[a].seed(seed + i)
        server_seed = self.seed
        if server_seed is not None and not self._server_has_seed():
            warnings.warn("this pitwall server has no --seed: the scenario's seed is used", stacklevel=2)
            server_seed = None
        self._episode += 1
        self.run_dir = self._out_root / f"episode-{self._episode:04d}"
        self.procs = RaceProcesses(
            self.scenario.path, out=self.run_dir, external_cars=self.possible_agents,
            seed=server_seed, join_timeout_s=self.join_timeout_s,
            agent_processes=self.agent_processes, credentials=self.credentials,
            pitwall=self.pitwall, server_args=self.server_args, agent_args=self.agent_args,
        )
        try:
            self.race = _client.connect(race=self.procs.race_id, endpoint=self.procs.endpoint,
                                        timeout_s=30.0)
            if self.race.info.clock != "lockstep":  # the TOML said lockstep; the server decides
                raise PitwallError(f"race {self.procs.race_id} runs clock {self.race.info.clock!r}: RaceEnv needs lockstep")
            for a in self.possible_agents:  # the spaces were made from the TOML's lidar
                slot = self.race.info.car(a)
                served = slot.lidar if slot is not None else None
                if served != self.lidar.get(a):
                    raise PitwallError(f"car {a}: the server's lidar {served} is not the scenario's "
                                       f"{self.lidar.get(a)} that the observation space was made for")
            creds = {c.id: c.credential for c in self.scenario.cars if c.credential is not None}
            creds.update(self.credentials)
            self._cars = {a: self.race.claim(a, credential=creds.get(a, "")) for a in self.possible_agents}
            self.race.start()  # presence last (§3.1 step 6)
            tick = self._wait_tick(first=True)
            if tick is None:
                raise PitwallError(
                    f"race {self.procs.race_id} ended before its first tick ({self.race.over}); "
                    f"see {self.run_dir / 'server.log'}"
                )
        except BaseException:
            self._end_race()
            raise
        track = self.race.track
        if self._features is None or self._features.track.length != track.length or \
                self._features.track.name != track.name:
            self._features = _TrackFeatures(track)
        self.race.events()  # the gathering's events (none matter to the agents)
        self._tick = tick
        self._steps = 0
        self._proj = {a: track.project(tick.cars[a].px, tick.cars[a].py) for a in self.possible_agents}
        self._progress = dict.fromkeys(self.possible_agents, 0.0)
        self._last_action = {a: (0.0, 0.0) for a in self.possible_agents}
        self.agents = [a for a in self.possible_agents if tick.cars[a].status == "running"]
        obs = {a: self._observe(a, tick) for a in self.possible_agents}
        infos = {a: self._info(a, tick, []) for a in self.possible_agents}
        return obs, infos

    def _wait_tick(self, first: bool = False) -> Tick | None:
        """The next tick, or None once the race is over; raises if a process died or nothing
        came within ``step_timeout_s`` (``join_timeout_s`` more for the first)."""
        race, procs = self.race, self.procs
        limit = self.step_timeout_s + (self.join_timeout_s if first else 0.0)
        deadline = time.monotonic() + limit
        while True:
            tick = race.next_tick(timeout_s=0.5)
            if tick is not None:
                return tick
            if race.over is not None:
                return None
            procs.check()  # LaunchError with the log of a process that died
            if time.monotonic() > deadline:
                raise PitwallError(
                    f"no tick of race {procs.race_id} within {limit} s; see {self.run_dir / 'server.log'}"
                )

    def step(self, actions: Mapping[str, Any]):
        """Sends every live agent's action for the current tick, waits for the next tick and
        returns ``(observations, rewards, terminations, truncations, infos)`` for the agents
        that were live before the step."""
        if self.race is None or not self.agents:
            raise PitwallError("step() without a live episode: call reset()")
        tick = self._tick
        live = list(self.agents)
        for a in live:
            act = actions.get(a) if actions is not None else None
            if act is None:
                d, delta = self._last_action[a]
            else:
                arr = np.asarray(act, dtype=np.float64).reshape(-1)
                if arr.shape != (2,):
                    raise ValueError(f"action of {a}: give [d, delta], got shape {np.shape(act)}")
                d = min(max(float(arr[0]), 0.0), 1.0) if math.isfinite(arr[0]) else 0.0
                delta = min(max(float(arr[1]), -STEERING_STOP), STEERING_STOP) if math.isfinite(arr[1]) else 0.0
            self._last_action[a] = (d, delta)
            self._cars[a].send(tick, d, delta)
        new = self._wait_tick()
        self._steps += 1
        events = self.race.events()
        mine: dict[str, list] = {a: [] for a in live}
        for ev in events:
            data = ev.data if isinstance(ev.data, dict) else {}
            named = set()
            if isinstance(data.get("car"), str):
                named.add(data["car"])
            if isinstance(data.get("cars"), list):
                named.update(c for c in data["cars"] if isinstance(c, str))
            if isinstance(data.get("passed"), str):
                named.add(data["passed"])
            for a in named & mine.keys():
                mine[a].append((ev.kind, ev.t, data))
        over = self.race.over
        cur = new if new is not None else tick
        obs, rew, term, trunc, infos = {}, {}, {}, {}, {}
        track = self._features.track
        for a in live:
            st = cur.cars[a]
            status = st.status
            car = self._cars[a]
            if new is None and car.out is not None:
                status = car.out  # the finish or retirement came as an event, with race_over
            terminated = status != "running"
            truncated = not terminated and (over is not None or (self.max_steps is not None and self._steps >= self.max_steps))
            proj = track.project(st.px, st.py) if new is not None else self._proj[a]
            progress = float(track.progress(self._proj[a].s, proj.s)) if new is not None else 0.0
            if new is None and terminated:
                progress = self._final_progress(a)
            self._progress[a] += progress
            if self.reward_fn is not None:
                ctx = StepContext(a, tick.cars[a], st, self._proj[a], proj, progress, mine[a],
                                  terminated, truncated, cur.t - tick.t)
                rew[a] = float(self.reward_fn(ctx))
            else:
                rew[a] = float(progress)
            self._proj[a] = proj
            obs[a] = self._observe(a, cur)
            term[a], trunc[a] = terminated, truncated
            infos[a] = self._info(a, cur, mine[a], status=status, reason=st.reason or car.reason)
        self._tick = cur
        self.agents = [a for a in live if not (term[a] or trunc[a])]
        if not self.agents:
            self._end_race()
        return obs, rew, term, trunc, infos

    def _final_progress(self, agent: str) -> float:
        """The last step of a car whose race ended with no tick after it (its finish and
        ``race_over`` in one step): from the final standings' ``progress_m`` (§6.4)."""
        try:
            st = self.race.standings(timeout_s=1.0)
        except PitwallError:
            return 0.0
        if not st:
            return 0.0
        for row in st.get("data", {}).get("leaderboard", []):
            if row.get("car") == agent and isinstance(row.get("progress_m"), (int, float)):
                return max(0.0, float(row["progress_m"]) - self._progress[agent])
        return 0.0

    # --- observations and infos ---------------------------------------------------------------

    def _observe(self, agent: str, tick: Tick) -> np.ndarray | dict:
        vector = self._vector(agent, tick)
        lidar = self.lidar.get(agent)
        if lidar is None or not self.lidar_obs:
            return vector
        scan = tick.cars[agent].scan
        if scan is None:  # not in lockstep, where the first tick waits for its scan
            ranges = np.full(lidar.beams, lidar.range_m, dtype=np.float32)
        else:
            ranges = np.array(scan.ranges, dtype=np.float32)
        return {"vector": vector, "scan": ranges}

    def _vector(self, agent: str, tick: Tick) -> np.ndarray:
        f = self._features
        me = tick.cars[agent]
        proj = self._proj[agent]
        s = proj.s
        i = f.index(s)
        out = [me.vx, me.vy, me.omega, s, proj.offset, _wrap(me.phi - proj.heading),
               f.wl[i], f.wr[i]]
        out += [f.kappa[f.index(s + ahead)] for ahead in PREVIEW_M]
        out.append(float(me.laps))
        k = self.n_opponents
        if k:
            px, py, phi = me.px, me.py, me.phi
            c, sn = math.cos(phi), math.sin(phi)
            others = []
            for cid, o in tick.cars.items():
                if cid == agent or o.status != "running":
                    continue
                dx, dy = o.px - px, o.py - py
                others.append((dx * dx + dy * dy, dx, dy, o))
            others.sort(key=lambda r: r[0])
            for _, dx, dy, o in others[:k]:
                out += [1.0, c * dx + sn * dy, -sn * dx + c * dy, _wrap(o.phi - phi), o.vx]
            out += [0.0] * (N_OPP * (k - min(k, len(others))))
        return np.array(out, dtype=np.float32)

    def _info(self, agent: str, tick: Tick, events: list, status: str | None = None,
              reason: str | None = None) -> dict:
        st = tick.cars[agent]
        extra = {}
        if agent in self.lidar:
            extra["scan_tick"] = st.scan.tick if st.scan is not None else None
        # A lap completed in the race's last step has no tick after it: its event counts.
        laps = [d["lap"] for kind, _, d in events
                if kind == "lap_completed" and isinstance(d.get("lap"), int)]
        return {
            "tick": tick.tick,
            "t": tick.t,
            "lap": max([st.laps, *laps]),
            "status": status or st.status,
            "reason": reason if reason is not None else st.reason,
            "incidents": [dict(data, t=t) for kind, t, data in events if kind == "incident_started"],
            "events": events,
            "progress_m": self._progress.get(agent, 0.0),
            "race_over": self.race.over if self.race is not None else None,
            **extra,
        }

    def state(self) -> np.ndarray:
        """Every car's ``[px, py, phi, vx, vy, omega]`` of the current tick, in starting order."""
        if self._tick is None:
            raise PitwallError("state() before reset()")
        return np.concatenate([c.state for c in self._tick.cars.values()]).astype(np.float32)

    def render(self) -> None:
        """Draws nothing (``render_mode`` is None): watch a race with ``pitwall view``."""
        return None

    # --- cleanup ------------------------------------------------------------------------------

    @property
    def pids(self) -> list[int]:
        """The processes of the current episode's race (server first)."""
        return self.procs.pids if self.procs is not None else []

    def _end_race(self) -> None:
        race, procs = self.race, self.procs
        self.race, self.procs, self._cars = None, None, {}
        try:
            if race is not None:
                race.close()
        finally:
            if procs is not None:
                procs.close()

    def close(self) -> None:
        """Ends the race and every process the env started; removes the temporary run folders
        (unless ``keep_runs`` or ``out`` was given). Idempotent."""
        if self._closed:
            return
        self._closed = True
        self.agents = []
        self._end_race()
        if self._own_root and not self.keep_runs:
            shutil.rmtree(self._out_root, ignore_errors=True)

    def __del__(self) -> None:  # the processes have their own finalizer; this is the folder
        try:
            self.close()
        except Exception:
            pass


class SingleCarEnv(gymnasium.Env):
    """One car of a :class:`RaceEnv` as a Gymnasium environment: the same observation, action,
    reward and info; ``terminated``/``truncated`` as the car's. Every other keyword goes to
    :class:`RaceEnv`.

        env = SingleCarEnv("scenarios/four-cars.toml", car="paper")
    """

    metadata = {"render_modes": []}

    def __init__(self, scenario: str | os.PathLike, car: str | None = None, **kwargs) -> None:
        self.env = RaceEnv(scenario, agents=[car] if car is not None else None, **kwargs)
        self.car = self.env.possible_agents[0]
        self.observation_space = self.env.observation_space(self.car)
        self.action_space = self.env.action_space(self.car)
        self.render_mode = None

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        obs, infos = self.env.reset(seed=seed, options=options)
        return obs[self.car], infos[self.car]

    def step(self, action):
        obs, rew, term, trunc, infos = self.env.step({self.car: action})
        c = self.car
        return obs[c], rew[c], term[c], trunc[c], infos[c]

    def render(self) -> None:
        return None

    def close(self) -> None:
        self.env.close()
        super().close()
