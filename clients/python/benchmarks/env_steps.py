"""RaceEnv steps per second: one Python car against three nmpc-paper cars (env-four.toml,
their agents in 1 or 2 processes), and the Python car alone (env-solo.toml), the same run.

A step is ``RaceEnv.step``: send the command, wait for the next lockstep tick, decode it,
project the car on the track, build the observation and the reward. The policy is a
centre-line follower on the observation (negligible). Steps are timed from the first step
after ``reset`` to the last (``--steps``, default 600: 20 s of race); the reset is not
counted. Baseline, same run: the same four cars all driven by pitwall agents (one process;
car py by pure pursuit),
in ticks per wall second, the most the opponents allow. Ratios are to the Python car alone.

    python benchmarks/env_steps.py [--steps 600] [--repeat 2] [--profile]

``--profile`` also runs cProfile on the Python side of one episode against the three NMPC
cars and prints its top functions by cumulative time.
"""

from __future__ import annotations

import argparse
import cProfile
import io
import pstats
import tempfile
import time
from pathlib import Path

from _common import SCENARIOS, STEER, machine, table

from pitwall_client.env import OBS_FIELDS, RaceEnv
from pitwall_client.launch import RaceProcesses

OFF, HEAD = OBS_FIELDS.index("offset"), OBS_FIELDS.index("heading_error")


def policy(obs):
    delta = -0.8 * float(obs[OFF]) - 1.2 * float(obs[HEAD])
    return [0.3, max(-STEER, min(STEER, delta))]


def episode(scenario: Path, out: Path, steps: int, agent_processes: int, profile: bool = False):
    env = RaceEnv(scenario, agents=["py"], out=out, max_steps=steps, agent_processes=agent_processes)
    try:
        obs, _ = env.reset()
        prof = cProfile.Profile() if profile else None
        n = 0
        t0 = time.perf_counter()
        if prof:
            prof.enable()
        while env.agents:
            obs, *_ = env.step({"py": policy(obs["py"])})
            n += 1
        wall = time.perf_counter() - t0
        if prof:
            prof.disable()
    finally:
        env.close()
    return n, wall, prof


def all_rust(out: Path) -> float:
    t0 = time.perf_counter()
    with RaceProcesses(SCENARIOS / "env-four.toml", out=out, agent_processes=1) as procs:
        procs.wait(300)
        wall = time.perf_counter() - t0
        return procs.results()["ticks"] / wall


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=600)
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--profile", action="store_true")
    args = ap.parse_args()
    print(f"RaceEnv steps per second, {args.steps} steps an episode, best of {args.repeat}; {machine()}")
    cases = [("py alone (env-solo)", SCENARIOS / "env-solo.toml", 1),
             ("py vs 3 nmpc-paper, 1 agent process", SCENARIOS / "env-four.toml", 1),
             ("py vs 3 nmpc-paper, 2 agent processes", SCENARIOS / "env-four.toml", 2)]
    best: dict[str, float] = {}
    rust = 0.0
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(args.repeat):
            for name, sc, k in cases:
                n, wall, _ = episode(sc, Path(tmp) / f"{i}-{k}-{sc.stem}", args.steps, k)
                best[name] = max(best.get(name, 0.0), n / wall)
            rust = max(rust, all_rust(Path(tmp) / f"rust-{i}"))
        alone = best[cases[0][0]]
        rows = [[name, sps, 1e3 / sps, sps / alone] for name, sps in best.items()]
        rows.append(["baseline: 3 nmpc-paper + pure pursuit, all pitwall (ticks/s)", rust, 1e3 / rust, rust / alone])
        print(table(["case", "steps / s", "ms / step", "ratio to alone"], rows))
        if args.profile:
            n, wall, prof = episode(SCENARIOS / "env-four.toml", Path(tmp) / "profile", args.steps, 1, profile=True)
            s = io.StringIO()
            pstats.Stats(prof, stream=s).sort_stats("cumulative").print_stats(18)
            print(f"\ncProfile of {n} steps against three nmpc-paper ({n / wall:.0f} steps/s under the profiler):")
            print("\n".join(s.getvalue().splitlines()[:45]))


if __name__ == "__main__":
    main()
