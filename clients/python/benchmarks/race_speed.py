"""Race speed (simulated s per wall s) of 1 Python car and 3 pitwall agents against 4 pitwall
agents: the same scenario (env-four.toml: three nmpc-paper cars and car py, one lap, lockstep), the same
run, alternating, best of ``--repeat``.

The Python car drives with ``pitwall_client.drive`` and a centre-line follower
(``Track.project`` each tick); in the baseline a pitwall agent drives that car with its
pure-pursuit profile. Wall time runs from the start of the processes to the server's exit
(the join and the start included, the same in both); simulated time is results.json's
``time_s``.

    python benchmarks/race_speed.py [--repeat 2] [--agent-processes 1]
"""

from __future__ import annotations

import argparse
import tempfile
import threading
import time
from pathlib import Path

from _common import SCENARIOS, follow_state, machine, table

import pitwall_client as pc
from pitwall_client.launch import RaceProcesses


def race(out: Path, python_car: bool, agent_processes: int):
    t0 = time.perf_counter()
    ext = ["py"] if python_car else []
    with RaceProcesses(SCENARIOS / "env-four.toml", out=out, external_cars=ext,
                       agent_processes=agent_processes) as procs:
        if python_car:
            r = pc.connect(race=procs.race_id, endpoint=procs.endpoint)
            try:
                car = r.claim("py")
                r.start()
                pc.drive(r, car, lambda tick, me, others: follow_state(r.track, me))
            finally:
                r.close()
        procs.wait(300)
        wall = time.perf_counter() - t0
        res = procs.results()
    return res["time_s"], res["ticks"], wall


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--agent-processes", type=int, default=1)
    args = ap.parse_args()
    print(f"race speed: env-four.toml, agent processes {args.agent_processes}; {machine()}")
    best = {}
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(args.repeat):
            for python_car in (False, True):
                sim, ticks, wall = race(Path(tmp) / f"{i}-{python_car}", python_car, args.agent_processes)
                key = "1 Python + 3 pitwall" if python_car else "4 pitwall (baseline)"
                speed = sim / wall
                if key not in best or speed > best[key][2]:
                    best[key] = (sim, ticks, speed, ticks / wall, wall)
    base = best["4 pitwall (baseline)"][2]
    rows = [[k, v[0], v[1], v[4], v[2], v[3], v[2] / base] for k, v in best.items()]
    print(table(["cars", "sim s", "ticks", "wall s", "sim s / wall s", "ticks / wall s", "ratio to baseline"], rows))


if __name__ == "__main__":
    main()
