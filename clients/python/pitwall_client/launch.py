"""Start a real race from Python: a ``pitwall server`` and ``pitwall agent`` processes for the
scenario's cars that Python does not drive, each started the way a user starts it.

    from pitwall_client.launch import RaceProcesses, free_endpoint

    with RaceProcesses("scenarios/four-cars.toml", out=run_dir, race_id="demo",
                       endpoint=free_endpoint(), external_cars=["paper"]) as procs:
        race = pitwall_client.connect(race="demo", endpoint=procs.endpoint)
        ...                      # claim "paper", start, answer its ticks
        procs.wait(120.0)        # the server's exit status
        procs.results()          # the run folder's results.json

What is started (docs/protocol.md §1.1, §3.7):

- ``pitwall server SCENARIO --listen EP --out OUT --race-id ID --no-multicast-scouting
  --lease-ms 1000 --join-timeout-s S [--seed N] [server_args...]``. The launcher waits for the
  server's ready line (``race ID: ready on EP``) before it starts any agent, so that no agent
  knocks on a port that is not open yet.
- for every car of the scenario not in ``external_cars``, in the scenario's order, split over
  ``agent_processes`` processes whose sizes differ by at most one:
  ``pitwall agent --race ID --connect EP --no-multicast-scouting --lease-ms 1000
  --car C --profile P [--car C2 --profile P2 ...] [agent_args...]``. Profiles are the
  scenario's ``cars[].profile``, relative to the scenario file. Credentials (the scenario's
  ``cars[].credential``, overridden by ``credentials=``) go through the environment variable
  ``PITWALL_CREDENTIALS`` (one ``CAR=SECRET`` a line), never the command line, which every
  user of the machine can read.

Logs: the server's stdout and stderr go to ``OUT/server.log``, each agent process's to
``OUT/agent-<n>.log`` (n from 1). The server refuses a run folder that is not empty, so its
first lines are held in memory until it has created the folder (before its ready line) and
written then. A process that exits before its time raises :class:`LaunchError` with the last
lines of its log.

Cleanup: :meth:`RaceProcesses.close` (also leaving the ``with`` block) sends SIGTERM to every
process still running, waits, then sends SIGKILL; it is idempotent, and it also runs when
the object is garbage-collected and at interpreter exit (a :func:`weakref.finalize`), so that
no process is left behind by a test or a script that forgets it. A process killed with
SIGKILL (the Python process itself) cannot run anything: then the agents see their server go
(exit status 3) and the server retires the cars whose agents are gone.
"""

from __future__ import annotations

import dataclasses
import json
import os
import re
import secrets
import shutil
import signal
import socket
import subprocess
import threading
import time
import weakref
from collections import deque
from pathlib import Path
from typing import Iterable, Mapping, Sequence

from .errors import LaunchError
from .messages import LidarInfo

try:  # Python >= 3.11
    import tomllib as _toml
except ModuleNotFoundError:  # pragma: no cover - Python 3.10
    try:
        import tomli as _toml  # type: ignore[no-redef]
    except ModuleNotFoundError:
        _toml = None  # type: ignore[assignment]

__all__ = [
    "CREDENTIALS_ENV",
    "LEASE_MS",
    "LIDAR_DEFAULTS",
    "RaceProcesses",
    "Scenario",
    "ScenarioCar",
    "agent_groups",
    "find_pitwall",
    "free_endpoint",
    "load_scenario",
]

#: The environment variable ``pitwall agent`` reads ``CAR=SECRET`` lines from.
CREDENTIALS_ENV = "PITWALL_CREDENTIALS"
#: The transport lease pitwall uses on both sides (docs/protocol.md §1.1).
LEASE_MS = 1000
#: How long close() waits after SIGTERM before SIGKILL (s).
TERM_WAIT_S = 5.0
#: How long the launcher waits for the server's ready line (s): it loads the scenario first.
READY_WITHIN_S = 60.0
#: How many log lines a LaunchError quotes.
TAIL_LINES = 20

_ID = re.compile(r"^[A-Za-z0-9_-]{1,64}$")

#: What a ``[sensors.lidar]`` key left out is (pitwall's default scanner: 1080 beams over
#: 4.7 rad, 10 m, no noise, 0.2 m ahead of the centre of gravity, every tick).
LIDAR_DEFAULTS = {"beams": 1080, "fov_rad": 4.7, "range_m": 10.0, "sigma_m": 0.0, "mount_m": 0.2, "every": 1}


# --- finding the binary and a port ------------------------------------------------------------


def find_pitwall() -> str:
    """The ``pitwall`` binary: ``$PITWALL_BIN`` if set, else ``pitwall`` on ``PATH``.

    Raises :class:`LaunchError` saying how to get one when there is none (or ``$PITWALL_BIN``
    names a file that is not an executable)."""
    env = os.environ.get("PITWALL_BIN")
    if env:
        return _check_binary(env, "PITWALL_BIN")
    found = shutil.which("pitwall")
    if found:
        return found
    raise LaunchError(
        "no pitwall binary: set PITWALL_BIN to its path, or put `pitwall` on PATH "
        "(build it with `cargo build --release` in the repository; it is target/release/pitwall)"
    )


def _check_binary(path: str, what: str) -> str:
    p = Path(path)
    if not p.is_file():
        raise LaunchError(
            f"{what} = {path}: no such file; point it at a pitwall binary "
            "(`cargo build --release` makes target/release/pitwall)"
        )
    if not os.access(p, os.X_OK):
        raise LaunchError(f"{what} = {path}: the file is not executable (chmod +x it)")
    return str(p)


def free_endpoint() -> str:
    """``"tcp/127.0.0.1:<port>"`` with a port that was free a moment ago (loopback only)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


# --- the scenario -----------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class ScenarioCar:
    """One ``[[cars]]`` entry: its id, its profile's absolute path, its credential or None, and
    the lidar it carries (the scenario's ``[sensors.lidar]`` unless ``lidar = false``) or None."""

    id: str
    profile: Path
    credential: str | None = None
    lidar: LidarInfo | None = None


@dataclasses.dataclass(frozen=True)
class Scenario:
    """What the launcher (and the env) read from a scenario TOML. The server reads and checks
    the whole file itself; this is only the part Python needs before the race starts."""

    path: Path
    name: str
    clock: str
    laps: int
    ts: float
    time_limit_s: float
    cars: tuple[ScenarioCar, ...]

    def car(self, car_id: str) -> ScenarioCar:
        for c in self.cars:
            if c.id == car_id:
                return c
        raise LaunchError(
            f"{self.path}: no car {car_id!r}; its cars are {', '.join(c.id for c in self.cars)}"
        )


def load_scenario(path: str | os.PathLike) -> Scenario:
    """Reads a scenario TOML: its name, clock, laps, Ts, time limit and cars (profiles resolved
    relative to the file, checked to exist). Defaults as the server's (clock ``lockstep``,
    1 lap, Ts 0.033 s, time limit 600 s). Raises :class:`LaunchError` with the file and the
    problem."""
    p = Path(path)
    if not p.is_file():
        raise LaunchError(f"scenario {path}: no such file")
    if _toml is None:  # pragma: no cover
        raise LaunchError("reading a scenario needs tomllib (Python >= 3.11) or the tomli package")
    try:
        with open(p, "rb") as f:
            raw = _toml.load(f)
    except (OSError, ValueError) as e:
        raise LaunchError(f"scenario {path}: does not parse as TOML: {e}") from None
    lidar = _lidar_spec(path, raw)
    cars_raw = raw.get("cars", [])
    if not isinstance(cars_raw, list) or not cars_raw:
        raise LaunchError(f"scenario {path}: no [[cars]]; add at least one car (id and profile)")
    cars = []
    for i, c in enumerate(cars_raw):
        if not isinstance(c, dict) or not isinstance(c.get("id"), str):
            raise LaunchError(f"scenario {path}: cars[{i}] has no id")
        cid = c["id"]
        if not _ID.match(cid):
            raise LaunchError(
                f"scenario {path}: car id {cid!r}: only letters, digits, '_' and '-', 1-64 bytes"
            )
        prof = c.get("profile")
        if not isinstance(prof, str):
            raise LaunchError(f"scenario {path}: car {cid} has no profile")
        prof_path = (p.parent / prof).resolve()
        if not prof_path.is_file():
            raise LaunchError(
                f"scenario {path}: car {cid}: profile {prof} not found "
                f"(looked for {prof_path}; profiles are relative to the scenario file)"
            )
        cred = c.get("credential")
        carries = c.get("lidar")
        if carries is not None and not isinstance(carries, bool):
            raise LaunchError(f"scenario {path}: car {cid}: lidar = {carries!r}; give true or false")
        if carries is True and lidar is None:
            raise LaunchError(f"scenario {path}: car {cid} asks for a lidar but the scenario has no [sensors.lidar]")
        cars.append(ScenarioCar(cid, prof_path, cred if isinstance(cred, str) else None,
                                None if carries is False else lidar))
    ids = [c.id for c in cars]
    if len(set(ids)) != len(ids):
        raise LaunchError(f"scenario {path}: a car id appears twice: {', '.join(ids)}")
    return Scenario(
        path=p.resolve(),
        name=str(raw.get("name") or p.stem),
        clock=str(raw.get("clock", "lockstep")),
        laps=int(raw.get("laps", 1)),
        ts=float(raw.get("ts", 0.033)),
        time_limit_s=float(raw.get("time_limit_s", 600.0)),
        cars=tuple(cars),
    )


def _lidar_spec(path, raw: dict) -> LidarInfo | None:
    """The scenario's ``[sensors.lidar]``, its keys defaulted as the server defaults them (the
    server checks the values; this only reads them), or None without one."""
    sensors = raw.get("sensors", {})
    table = sensors.get("lidar") if isinstance(sensors, dict) else None
    if table is None:
        return None
    if not isinstance(table, dict):
        raise LaunchError(f"scenario {path}: sensors.lidar must be a table")
    unknown = sorted(set(table) - set(LIDAR_DEFAULTS))
    if unknown:
        raise LaunchError(f"scenario {path}: sensors.lidar: unknown key {unknown[0]!r}, expected one of "
                          + ", ".join(LIDAR_DEFAULTS))
    spec = {**LIDAR_DEFAULTS, **table}
    try:
        return LidarInfo(int(spec["beams"]), float(spec["fov_rad"]), float(spec["range_m"]),
                         float(spec["sigma_m"]), float(spec["mount_m"]), int(spec["every"]))
    except (TypeError, ValueError) as e:
        raise LaunchError(f"scenario {path}: sensors.lidar: {e}") from None


def agent_groups(n: int, processes: int | None) -> list[range]:
    """``n`` cars (by index) over ``processes`` agent processes: the scenario's order, sizes
    differing by at most one, never more processes than cars; ``None``: one per car (the
    same split as ``pitwall race --agent-processes``)."""
    if processes is not None and processes < 1:
        raise LaunchError(f"agent_processes = {processes}: give at least 1 (or None: one per car)")
    k = n if processes is None else min(processes, n)
    return [range(i * n // k, (i + 1) * n // k) for i in range(k)]


def _default_race_id(name: str) -> str:
    base = re.sub(r"[^A-Za-z0-9_-]", "-", name)[:48] or "race"
    return f"{base}-{secrets.token_hex(4)}"


# --- the processes ----------------------------------------------------------------------------


class _ServerLog(threading.Thread):
    """Copies the server's output (stdout and stderr, one pipe) into ``out/server.log``.

    Lines are held in memory until the server has created its run folder (it does so before
    its ready line), because the server refuses a folder that is not empty; then, and at
    the end in any case, they are written. ``ready`` is set on the ready line, ``ended`` on
    end of file."""

    def __init__(self, pipe, out: Path, race_id: str) -> None:
        super().__init__(name=f"pitwall-server-log-{race_id}", daemon=True)
        self.pipe = pipe
        self.path = out / "server.log"
        self.prefix = f"race {race_id}: ready on "
        self.ready = threading.Event()
        self.ended = threading.Event()
        self.held: list[bytes] = []
        self.file = None
        self.tail: deque[str] = deque(maxlen=TAIL_LINES)

    def _open(self) -> None:
        if self.file is None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self.file = open(self.path, "ab")
            self.file.writelines(self.held)
            self.file.flush()
            self.held = []

    def run(self) -> None:
        try:
            for line in iter(self.pipe.readline, b""):
                self.tail.append(line.decode(errors="replace").rstrip("\n"))
                if self.file is not None:
                    self.file.write(line)
                    self.file.flush()
                else:
                    self.held.append(line)
                if not self.ready.is_set() and line.decode(errors="replace").startswith(self.prefix):
                    self._open()
                    self.ready.set()
        except (OSError, ValueError):
            pass
        finally:
            try:
                self._open()
                self.file.close()
            except OSError:
                pass
            self.ended.set()


def _terminate(procs: list[subprocess.Popen], threads: list[threading.Thread], files: list) -> None:
    """SIGTERM every process still running, wait up to TERM_WAIT_S in all, SIGKILL the rest,
    reap them all. Safe to call twice, and from a finalizer (it holds no reference to the
    RaceProcesses)."""
    alive = [p for p in procs if p.poll() is None]
    for p in alive:
        try:
            p.send_signal(signal.SIGTERM)
        except OSError:
            pass
    deadline = time.monotonic() + TERM_WAIT_S
    for p in alive:
        try:
            p.wait(max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            pass
    for p in procs:
        if p.poll() is None:
            try:
                p.kill()
            except OSError:
                pass
            try:
                p.wait(5.0)
            except subprocess.TimeoutExpired:  # pragma: no cover - a process in D state
                pass
    for t in threads:
        t.join(2.0)
    for f in files:
        try:
            f.close()
        except OSError:
            pass
    procs.clear()
    threads.clear()
    files.clear()


class RaceProcesses:
    """A ``pitwall server`` and the ``pitwall agent`` processes of one race (see the module
    doc). Starts them at construction; :meth:`close` (or leaving the ``with`` block) ends
    them all.

    Parameters: ``scenario`` the scenario TOML; ``out`` the run folder (must not exist or be
    empty: the server's rule); ``race_id`` (default: the scenario's name and a random
    suffix); ``endpoint`` (default :func:`free_endpoint`); ``external_cars`` the cars
    something else drives (no agent is started for them); ``seed`` passed as ``--seed`` when
    not None; ``join_timeout_s`` the server's ``--join-timeout-s``; ``agent_processes`` how
    many agent processes share the other cars (None: one per car); ``credentials`` car →
    secret, over the scenario's; ``pitwall`` the binary (default :func:`find_pitwall`);
    ``server_args``, ``agent_args`` more flags for each; ``ready_timeout_s`` how long to wait
    for the server's ready line.

    Attributes: ``endpoint``, ``race_id``, ``out``, ``scenario`` (a :class:`Scenario`),
    ``server`` (its :class:`subprocess.Popen`), ``agents`` (a list of ``(car ids, Popen)``),
    ``pids`` (every process started).
    """

    def __init__(
        self,
        scenario: str | os.PathLike,
        out: str | os.PathLike,
        race_id: str | None = None,
        endpoint: str | None = None,
        external_cars: Iterable[str] = (),
        seed: int | None = None,
        join_timeout_s: float = 30.0,
        agent_processes: int | None = 1,
        credentials: Mapping[str, str] | None = None,
        pitwall: str | os.PathLike | None = None,
        server_args: Sequence[str] = (),
        agent_args: Sequence[str] = (),
        ready_timeout_s: float = READY_WITHIN_S,
    ) -> None:
        self._procs: list[subprocess.Popen] = []
        self._threads: list[threading.Thread] = []
        self._files: list = []
        self._closed = False
        self._finalizer = weakref.finalize(self, _terminate, self._procs, self._threads, self._files)
        self.server: subprocess.Popen | None = None
        self.agents: list[tuple[tuple[str, ...], subprocess.Popen]] = []

        # Everything checked before anything starts.
        self.exe = _check_binary(str(pitwall), "pitwall") if pitwall is not None else find_pitwall()
        self.scenario = load_scenario(scenario)
        external = list(external_cars)
        for car in external:
            self.scenario.car(car)  # raises on a car the scenario does not have
        self.external_cars = tuple(external)
        self.race_id = race_id if race_id is not None else _default_race_id(self.scenario.name)
        if not _ID.match(self.race_id):
            raise LaunchError(
                f"race id {self.race_id!r}: only letters, digits, '_' and '-', 1-64 bytes"
            )
        self.endpoint = endpoint if endpoint is not None else free_endpoint()
        self.out = Path(out).resolve()
        if self.out.exists() and (not self.out.is_dir() or any(self.out.iterdir())):
            raise LaunchError(f"run folder {self.out}: exists and is not empty; give a new one")
        if seed is not None and (not isinstance(seed, int) or seed < 0):
            raise LaunchError(f"seed = {seed!r}: give a non-negative integer")
        self.seed = seed
        creds = {c.id: c.credential for c in self.scenario.cars if c.credential is not None}
        creds.update(credentials or {})
        self.credentials = creds
        common = ["--no-multicast-scouting", "--lease-ms", str(LEASE_MS)]

        # The server, then its ready line.
        cmd = [self.exe, "server", str(self.scenario.path), "--listen", self.endpoint,
               "--out", str(self.out), "--race-id", self.race_id, *common,
               "--join-timeout-s", repr(float(join_timeout_s))]
        if seed is not None:
            cmd += ["--seed", str(seed)]
        cmd += list(server_args)
        self.server_cmd = cmd
        env = dict(os.environ)
        env.pop(CREDENTIALS_ENV, None)
        try:
            self.server = subprocess.Popen(
                cmd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                env=env, close_fds=True,
            )
        except OSError as e:
            self.close()
            raise LaunchError(f"starting the race server ({self.exe}): {e}") from None
        self._procs.append(self.server)
        self._server_log = _ServerLog(self.server.stdout, self.out, self.race_id)
        self._threads.append(self._server_log)
        self._files.append(self.server.stdout)
        self._server_log.start()
        deadline = time.monotonic() + ready_timeout_s
        while not self._server_log.ready.wait(0.05):
            if self._server_log.ended.is_set() or self.server.poll() is not None:
                self._server_log.ended.wait(2.0)
                code = self.server.wait()
                self.close()
                raise LaunchError(
                    f"the race server exited with status {code} before it was ready"
                    f"{self._explain_log('server')}"
                )
            if time.monotonic() > deadline:
                self.close()
                raise LaunchError(
                    f"the race server did not report ready within {ready_timeout_s} s"
                    f"{self._explain_log('server')}"
                )

        # The agents of the other cars.
        others = [c for c in self.scenario.cars if c.id not in self.external_cars]
        for n, group in enumerate(agent_groups(len(others), agent_processes), start=1):
            cars = [others[i] for i in group]
            acmd = [self.exe, "agent", "--race", self.race_id, "--connect", self.endpoint, *common]
            for c in cars:
                acmd += ["--car", c.id, "--profile", str(c.profile)]
            acmd += list(agent_args)
            aenv = dict(os.environ)
            lines = [f"{c.id}={creds[c.id]}" for c in cars if c.id in creds]
            if lines:
                aenv[CREDENTIALS_ENV] = "\n".join(lines)
            else:
                aenv.pop(CREDENTIALS_ENV, None)
            log = open(self.out / f"agent-{n}.log", "wb")
            self._files.append(log)
            try:
                p = subprocess.Popen(acmd, stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT,
                                     env=aenv, close_fds=True)
            except OSError as e:
                self.close()
                raise LaunchError(f"starting the agent of {', '.join(c.id for c in cars)}: {e}") from None
            self._procs.append(p)
            self.agents.append((tuple(c.id for c in cars), p))

    # --- the context manager and cleanup ---

    def __enter__(self) -> "RaceProcesses":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        """Ends every process this object started (SIGTERM, up to 5 s, then SIGKILL) and
        reaps them. Idempotent."""
        self._closed = True
        self._finalizer()

    @property
    def closed(self) -> bool:
        return self._closed

    @property
    def pids(self) -> list[int]:
        """The pid of every process started (server first), running or not."""
        return ([self.server.pid] if self.server is not None else []) + [p.pid for _, p in self.agents]

    # --- state ---

    def log_path(self, which: str) -> Path:
        """``"server"`` or ``"agent-<n>"``: that process's log file."""
        return self.out / f"{which}.log"

    def log_tail(self, which: str, lines: int = TAIL_LINES) -> list[str]:
        """The last ``lines`` lines of a process's log (``"server"``, ``"agent-1"``...)."""
        if which == "server" and getattr(self, "_server_log", None) is not None:
            if not self._server_log.ended.is_set() or not self.log_path("server").exists():
                return list(self._server_log.tail)[-lines:]
        try:
            with open(self.log_path(which), "rb") as f:
                text = f.read()[-64 * 1024:].decode(errors="replace")
        except OSError:
            return []
        return text.splitlines()[-lines:]

    def _explain_log(self, which: str) -> str:
        tail = self.log_tail(which)
        where = self.log_path(which)
        if not tail:
            return f" (its log {where} is empty)"
        return f"; the last lines of {where}:\n" + "\n".join("    " + line for line in tail)

    def check(self) -> None:
        """Raises :class:`LaunchError` if a process has exited before the race is over: the
        server at all, or an agent with a non-zero status (an agent exits 0 when its cars are
        out or the race is over). The error quotes the process's last log lines."""
        if self.server is not None and self.server.poll() is not None:
            self._server_log.ended.wait(2.0)
            raise LaunchError(
                f"the race server exited with status {self.server.returncode}"
                f"{self._explain_log('server')}"
            )
        for n, (cars, p) in enumerate(self.agents, start=1):
            code = p.poll()
            if code not in (None, 0):
                raise LaunchError(
                    f"the agent of {', '.join(cars)} exited with status {code}"
                    f"{self._explain_log(f'agent-{n}')}"
                )

    def wait(self, timeout_s: float | None = None) -> int:
        """Waits for the server to exit and returns its exit status (0: the race ran to its
        end). Raises :class:`TimeoutError` if it is still running after ``timeout_s``."""
        if self.server is None:
            raise LaunchError("no server was started")
        try:
            code = self.server.wait(timeout_s)
        except subprocess.TimeoutExpired:
            raise TimeoutError(f"the race server is still running after {timeout_s} s") from None
        self._server_log.ended.wait(2.0)
        return code

    def _read_json(self, name: str) -> dict:
        path = self.out / name
        try:
            with open(path, encoding="utf-8") as f:
                return json.load(f)
        except FileNotFoundError:
            state = "running" if self.server is not None and self.server.poll() is None else "done"
            raise LaunchError(
                f"{path}: not written (the server writes it at the end of the race; server {state})"
                f"{self._explain_log('server')}"
            ) from None

    def results(self) -> dict:
        """``out/results.json``, written by the server at the end of the race."""
        return self._read_json("results.json")

    def wire(self) -> dict:
        """``out/wire.json``: the per-car command counters (docs/protocol.md §4.8)."""
        return self._read_json("wire.json")

    def __repr__(self) -> str:
        return (f"RaceProcesses(race_id={self.race_id!r}, endpoint={self.endpoint!r}, "
                f"pids={self.pids}, closed={self._closed})")
