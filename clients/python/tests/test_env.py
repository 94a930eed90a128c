"""RaceEnv and SingleCarEnv on real races (a pitwall server and agents as processes): the
PettingZoo and Gymnasium API checks, episodes that leave no process behind, rewards that add
up to the distance driven, terminations, clipping.

Needs a pitwall binary ($PITWALL_BIN or `pitwall` on PATH); skipped without one.
"""

from __future__ import annotations

import json
import math
import os
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("pettingzoo")
pytest.importorskip("gymnasium")

from pettingzoo.test import parallel_api_test  # noqa: E402
from gymnasium.utils.env_checker import check_env  # noqa: E402

import pitwall_client as pc  # noqa: E402
from pitwall_client.env import OBS_FIELDS, STEERING_STOP, RaceEnv, SingleCarEnv, obs_size  # noqa: E402
from pitwall_client.errors import LaunchError  # noqa: E402
from pitwall_client.launch import find_pitwall  # noqa: E402

HERE = Path(__file__).resolve().parent
SCENARIOS = HERE / "scenarios"

try:
    find_pitwall()
except LaunchError:
    pytest.skip("no pitwall binary (set PITWALL_BIN)", allow_module_level=True)

I = {name: i for i, name in enumerate(OBS_FIELDS)}


def follow(obs: np.ndarray, d: float = 0.25) -> list[float]:
    """A centre-line follower on the observation alone: steer against the offset and the
    heading error."""
    delta = -0.8 * float(obs[I["offset"]]) - 1.2 * float(obs[I["heading_error"]])
    return [d, max(-STEERING_STOP, min(STEERING_STOP, delta))]


def pitwall_pids() -> set[int]:
    """The pids of every live pitwall server or agent on the machine (the process table)."""
    out = set()
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/cmdline", "rb") as f:
                argv = f.read().split(b"\0")
            with open(f"/proc/{entry}/stat") as f:
                if f.read().rsplit(")", 1)[1].split()[0] == "Z":
                    continue
        except OSError:
            continue
        if len(argv) > 1 and argv[0].endswith(b"pitwall") and argv[1] in (b"server", b"agent"):
            out.add(int(entry))
    return out


def test_parallel_api_one_python_car_against_an_agent(tmp_path):
    env = RaceEnv(SCENARIOS / "env-duel.toml", agents=["py"], out=tmp_path, max_steps=120)
    try:
        parallel_api_test(env, num_cycles=200)
    finally:
        env.close()


def test_parallel_api_two_python_cars(tmp_path):
    env = RaceEnv(SCENARIOS / "env-duel.toml", agents=["py", "pp"], out=tmp_path, max_steps=80)
    try:
        parallel_api_test(env, num_cycles=100)
        assert env.observation_space("py").shape == (obs_size(3),)
    finally:
        env.close()


def test_episodes_leave_no_process_behind(tmp_path):
    """Several resets, each mid-race: every episode's server and agent are gone once the next
    episode starts, and all of them once the env is closed (checked in the process table)."""
    before = pitwall_pids()
    env = RaceEnv(SCENARIOS / "env-four.toml", agents=["py"], out=tmp_path, agent_processes=2)
    seen: list[list[int]] = []
    try:
        for episode in range(4):
            obs, _ = env.reset()
            pids = env.pids
            assert len(pids) == 3  # the server and two agent processes for the three nmpc cars
            assert set(pids) <= pitwall_pids()
            for old in seen:
                assert not (set(old) & pitwall_pids()), f"episode {episode}: {old} still running"
            seen.append(pids)
            for _ in range(10 + 5 * episode):
                obs, *_ = env.step({"py": follow(obs["py"])})
    finally:
        env.close()
    started = {p for pids in seen for p in pids}
    assert not (started & pitwall_pids())
    assert not (pitwall_pids() - before) & started


def test_episode_ends_by_itself_and_closes_the_race(tmp_path):
    """max_steps truncates; the last agent out closes the processes at once."""
    env = RaceEnv(SCENARIOS / "env-duel.toml", agents=["py"], out=tmp_path, max_steps=25)
    try:
        obs, _ = env.reset()
        pids = env.pids
        n = 0
        while env.agents:
            obs, rew, term, trunc, info = env.step({"py": follow(obs["py"])})
            n += 1
        assert n == 25 and trunc == {"py": True} and term == {"py": False}
        assert env.pids == [] and not (set(pids) & pitwall_pids())
    finally:
        env.close()


def test_reward_sums_to_the_distance_driven(tmp_path):
    """Following the centre line to the time limit: the rewards add up to the server's own
    progress of the car (results.json), and to the path length the positions trace."""
    env = RaceEnv(SCENARIOS / "env-solo.toml", agents=["py"], out=tmp_path)
    try:
        obs, _ = env.reset()
        total, path, last = 0.0, 0.0, None
        while env.agents:
            obs, rew, term, trunc, info = env.step({"py": follow(obs["py"], d=0.3)})
            total += rew["py"]
            st = env.state()[:2].astype(float)
            if last is not None:
                path += math.hypot(*(st - last))
            last = st
        assert trunc["py"] and info["py"]["race_over"] == "time_limit"
        run = env.run_dir
    finally:
        env.close()
    results = json.loads((run / "results.json").read_text())
    row = next(r for r in results["leaderboard"] if r["car"] == "py")
    assert total > 20.0, total  # it drove
    assert abs(total - row["progress_m"]) < 0.5, (total, row["progress_m"])
    assert abs(total - path) < 0.05 * path, (total, path)
    assert abs(info["py"]["progress_m"] - total) < 1e-6


def test_the_finish_in_the_races_last_step_counts(tmp_path):
    """Alone in the race, the car's finish ends the race in the same step, and no tick follows:
    the last step still reports the finish, the lap and the progress that completed it."""
    env = RaceEnv(SCENARIOS / "py-alone.toml", agents=["py"], out=tmp_path)
    try:
        obs, _ = env.reset()
        total = 0.0
        while env.agents:
            obs, rew, term, trunc, info = env.step({"py": follow(obs["py"], d=0.4)})
            total += rew["py"]
    finally:
        env.close()
    assert term == {"py": True} and info["py"]["status"] == "finished", info
    assert info["py"]["lap"] == 1, info["py"]
    results = json.loads((env.run_dir / "results.json").read_text())
    row = next(r for r in results["leaderboard"] if r["car"] == "py")
    assert row["status"] == "finished" and total > 100.0, (row, total)
    assert abs(total - row["progress_m"]) < 0.5, (total, row["progress_m"])


def test_a_retired_car_leaves_the_agents_and_the_other_drives_on(tmp_path):
    """Two Python cars: one stands still and is retired as stuck (terminated, reason in the
    info), the other goes on alone."""
    env = RaceEnv(SCENARIOS / "env-duel.toml", agents=["py", "pp"], out=tmp_path, max_steps=400)
    try:
        obs, _ = env.reset()
        retired_at = None
        while env.agents:
            actions = {"pp": follow(obs["pp"])} if "pp" in env.agents else {}
            if "py" in env.agents:
                actions["py"] = [0.0, 0.0]
            obs, rew, term, trunc, info = env.step(actions)
            if retired_at is not None:
                assert "py" not in obs and "py" not in rew  # a dead agent gets nothing more
            elif term["py"]:
                retired_at = info["py"]["t"]
                assert info["py"]["status"] == "retired" and info["py"]["reason"] == "stuck"
                assert "py" not in env.agents and "pp" in env.agents
                obs = {"pp": obs["pp"]}
        assert retired_at is not None and 9.0 < retired_at < 12.0
        assert trunc.get("pp") is True
    finally:
        env.close()


def test_actions_outside_the_box_are_clipped(tmp_path):
    """[5, 3] and [-1, -3] are sent as [1, pi/6] and [0, -pi/6]: no CommandError, no command
    refused by the server (wire.json)."""
    env = RaceEnv(SCENARIOS / "env-duel.toml", agents=["py"], out=tmp_path, max_steps=20)
    try:
        env.reset()
        for i in range(20):
            env.step({"py": [5.0, 3.0] if i % 2 else [-1.0, -3.0]})
        run = env.run_dir
    finally:
        env.close()
    wire = json.loads((run / "wire.json").read_text())
    py = next(c for c in wire["cars"] if c["car"] == "py")
    assert py["out_of_range"] == 0 and py["accepted"] >= 20


def test_realtime_scenario_is_refused():
    with pytest.raises(ValueError, match="needs a lockstep race"):
        RaceEnv(SCENARIOS / "env-realtime.toml", agents=["py"])


def test_unknown_agent_is_named():
    with pytest.raises(LaunchError, match="no car 'nobody'"):
        RaceEnv(SCENARIOS / "env-duel.toml", agents=["nobody"])


def test_credentials_of_the_env_cars_and_the_agents(tmp_path):
    """Both cars have credentials in the scenario: the env claims its car with its own, the
    agent gets the other's (otherwise the first tick never comes: the join is refused)."""
    env = RaceEnv(SCENARIOS / "env-secret.toml", agents=["py"], out=tmp_path, max_steps=10)
    try:
        obs, info = env.reset()
        assert info["py"]["status"] == "running"
        env.step({"py": [0.2, 0.0]})
    finally:
        env.close()


def test_single_car_env_passes_gymnasium_check_env(tmp_path):
    env = SingleCarEnv(SCENARIOS / "env-duel.toml", car="py", out=tmp_path, max_steps=50)
    try:
        check_env(env, skip_render_check=True)
        obs, info = env.reset(seed=3)
        assert env.observation_space.contains(obs)
    finally:
        env.close()


def test_reset_is_reproducible(tmp_path):
    """Lockstep: the same actions give the same observations, episode after episode."""
    env = RaceEnv(SCENARIOS / "env-duel.toml", agents=["py"], out=tmp_path, max_steps=60)
    runs = []
    try:
        for _ in range(2):
            obs, _ = env.reset()
            trace = [obs["py"]]
            while env.agents:
                obs, *_ = env.step({"py": follow(obs["py"])})
                trace.append(obs["py"])
            runs.append(np.stack(trace))
    finally:
        env.close()
    assert np.array_equal(runs[0], runs[1])


# --- lidar (protocol.md §10) ------------------------------------------------------------------

def test_parallel_api_with_a_lidar_car_and_one_without(tmp_path):
    env = RaceEnv(SCENARIOS / "env-lidar.toml", agents=["py", "pp"], out=tmp_path, max_steps=60)
    try:
        space = env.observation_space("py")
        assert set(space.spaces) == {"vector", "scan"}
        assert space["vector"].shape == (obs_size(3),)
        assert space["scan"].shape == (360,) and space["scan"].dtype == np.float32
        assert float(space["scan"].low.min()) == 0.0 and float(space["scan"].high.max()) == 8.0
        assert env.observation_space("pp").shape == (obs_size(3),)  # lidar = false: the plain vector
        assert env.lidar == {"py": pc.LidarInfo(360, 4.7, 8.0, 0.01, 0.2, 2)}
        parallel_api_test(env, num_cycles=60)
    finally:
        env.close()


def test_lidar_observations_are_the_scans_the_server_sent(tmp_path):
    """Scans every second tick: an even tick is observed with its own scan, an odd one with the
    scan before; each is the server's, as a bystander on the scan key reads it."""
    import zenoh

    from pitwall_client import messages as m
    from pitwall_client.session import make_config

    env = RaceEnv(SCENARIOS / "env-lidar.toml", agents=["py"], out=tmp_path, max_steps=40)
    sent: dict[int, bytes] = {}
    try:
        obs, info = env.reset()
        watch = zenoh.open(make_config(env.procs.endpoint, None, 1000))
        sub = watch.declare_subscriber(f"pitwall/{env.procs.race_id}/car/py/scan",
                                       lambda s: sent.setdefault(m.decode_scan(s.payload.to_bytes()).tick,
                                                                 s.payload.to_bytes()))
        seen = []
        while env.agents:
            assert env.observation_space("py").contains(obs["py"])
            k, scan_tick = info["py"]["tick"], info["py"]["scan_tick"]
            assert scan_tick == k - k % 2, (k, scan_tick)
            seen.append((scan_tick, obs["py"]["scan"]))
            obs, rew, term, trunc, info = env.step({"py": follow(obs["py"]["vector"])})
        sub.undeclare()
        watch.close()
    finally:
        env.close()
    checked = 0
    for scan_tick, ranges in seen:
        if scan_tick in sent:
            assert ranges.tobytes() == m.decode_scan(sent[scan_tick]).ranges.tobytes(), scan_tick
            checked += 1
    assert checked > 30
    assert not np.array_equal(seen[-1][1], seen[-3][1])  # the scans move (and are noisy)


def test_the_default_lidar_is_the_servers(tmp_path):
    """py-lidar.toml gives only `beams`: the spaces made from the client's defaults must be
    the lidar the server announces (reset checks it against the race info)."""
    env = RaceEnv(SCENARIOS / "py-lidar.toml", agents=["py"], out=tmp_path, max_steps=3)
    try:
        obs, info = env.reset()
        assert env.race.info.car("py").lidar == env.lidar["py"] == pc.LidarInfo(1080, 4.7, 10.0, 0.0, 0.2, 1)
        assert obs["py"]["scan"].shape == (1080,) and info["py"]["scan_tick"] == info["py"]["tick"]
    finally:
        env.close()


def test_lidar_obs_false_keeps_the_vector(tmp_path):
    env = RaceEnv(SCENARIOS / "env-lidar.toml", agents=["py"], out=tmp_path, max_steps=5, lidar_obs=False)
    try:
        assert env.observation_space("py").shape == (obs_size(3),)
        obs, info = env.reset()
        assert obs["py"].shape == (obs_size(3),) and info["py"]["scan_tick"] == 0
    finally:
        env.close()


def test_single_car_env_with_a_lidar_passes_gymnasium_check_env(tmp_path):
    env = SingleCarEnv(SCENARIOS / "env-lidar.toml", car="py", out=tmp_path, max_steps=30)
    try:
        check_env(env, skip_render_check=True)
        obs, info = env.reset(seed=3)
        assert env.observation_space.contains(obs) and obs["scan"].shape == (360,)
    finally:
        env.close()
