"""Tick-to-command latency of a Python car in a lockstep race against a pitwall agent.

Measured inside the client: from the moment the tick's sample reaches the client's Zenoh
subscriber callback (a wall-clock stamp taken first thing in ``Race._on_tick``, wrapped here
for the measurement) to the moment ``Car.send``'s ``put`` has returned. That covers the
hand-off from Zenoh's thread to the caller, decoding the tick, the controller and encoding
and putting the command. Two Python controllers: ``constant`` (d = 0.3, delta = 0: the
client's own overhead) and ``follow`` (a centre-line follower calling ``Track.project``).

Baseline, same run: the pitwall agent's own control step, the ``solve_ms`` it reports
(standings p50 and p99: its controller only, not its decoding) and the race's wall time per
tick. Ratios are Python latency / the baseline.

    python benchmarks/latency.py [--ticks 600]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from _common import SCENARIOS, follow_state, machine, percentile, table

import pitwall_client as pc
from pitwall_client import client as _client
from pitwall_client.launch import RaceProcesses

_orig_on_tick = _client.Race._on_tick


def _stamped_on_tick(self, sample):
    self._bench_arrival = time.perf_counter()
    _orig_on_tick(self, sample)


_client.Race._on_tick = _stamped_on_tick


def one_race(controller: str, out: Path, max_ticks: int):
    with RaceProcesses(SCENARIOS / "env-duel.toml", out=out, external_cars=["py"]) as procs:
        race = pc.connect(race=procs.race_id, endpoint=procs.endpoint)
        try:
            car = race.claim("py")
            race.start()
            lat, t_first, n = [], None, 0
            while n < max_ticks:
                tick = race.next_tick(timeout_s=5.0)
                if tick is None:
                    break
                arrival = race._bench_arrival
                me = tick.cars["py"]
                if me.status != "running":
                    break
                if controller == "constant":
                    d, delta = 0.3, 0.0
                else:
                    d, delta = follow_state(race.track, me)
                car.send(tick, d, delta)
                lat.append((time.perf_counter() - arrival) * 1e3)
                if t_first is None:
                    t_first = time.perf_counter()
                n += 1
            wall = time.perf_counter() - t_first
            st = race.standings() or {}
        finally:
            race.close()
    rows = {r["car"]: r for r in st.get("data", {}).get("leaderboard", [])}
    return lat, wall / max(1, n - 1), rows.get("pp", {}).get("solve_ms", {})


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ticks", type=int, default=600, help="ticks measured per race (default 600)")
    args = ap.parse_args()
    print(f"latency: a Python car (py) against a pure-pursuit pitwall agent (pp), env-duel.toml, lockstep; {machine()}")
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for i, controller in enumerate(("constant", "follow")):
            lat, per_tick, rust = one_race(controller, Path(tmp) / f"r{i}", args.ticks)
            p50, p99 = percentile(lat, 50), percentile(lat, 99)
            r50, r99 = float(rust.get("p50", float("nan"))), float(rust.get("p99", float("nan")))
            rows.append([controller, len(lat), p50, p99, r50, r99, p50 / r50 if r50 else float("nan"),
                         per_tick * 1e3, p50 / (per_tick * 1e3)])
    print(table(["python controller", "ticks", "py p50 ms", "py p99 ms", "rust solve p50 ms",
                 "rust solve p99 ms", "py p50 / rust p50", "wall ms per tick", "py p50 / tick"], rows))


if __name__ == "__main__":
    main()
