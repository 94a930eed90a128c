"""Real races, real processes: `pitwall server`, Rust `pitwall agent`s and the Python example
agent run as a subprocess, as a user runs them (protocol.md §3, §4, §8.5)."""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path

from pitwall_client.launch import RaceProcesses, free_endpoint

from conftest import SCENARIOS, Agents


def car_row(results: dict, car: str) -> dict:
    return next(r for r in results["leaderboard"] if r["car"] == car)


def race_with_python(tmp: Path, agents: Agents, pitwall: str, name: str) -> tuple[dict, dict]:
    """One lap of nmpc-strict (Rust) against the pure-pursuit example (Python)."""
    out = tmp / name
    with RaceProcesses(SCENARIOS / "py-vs-strict.toml", out=out, race_id="pyrace",
                       endpoint=free_endpoint(), external_cars=["py"], pitwall=pitwall) as procs:
        agent = agents.start("pure_pursuit.py", "--race", "pyrace", "--car", "py",
                             "--connect", procs.endpoint, log=f"{name}-py.log")
        assert agent.wait(180) == 0, Agents.log(agent)
        assert procs.wait(60) == 0, procs.log_tail("server")
        return procs.results(), procs.wire()


def test_lockstep_race_against_a_rust_agent_finishes_and_repeats_its_digest(tmp_path, agents, pitwall_bin):
    first, wire = race_with_python(tmp_path, agents, pitwall_bin, "run1")
    py = car_row(first, "py")
    assert py["status"] == "finished" and py["reason"] is None, py
    assert py["laps"] == 1 and len(py["lap_times_s"]) == 1 and py["lap_times_s"][0] > 10, py
    assert len(py["sector_times_s"]) == 1 and len(py["sector_times_s"][0]) == 3, py
    assert py["total_time_s"] > 0 and py["missed_ticks"] == 0, py
    assert py["solve_ms"]["max"] > 0, "solve_ms must carry the controller's wall time"
    assert car_row(first, "strict")["status"] == "finished", first["leaderboard"]
    w = next(c for c in wire["cars"] if c["car"] == "py")
    assert w["accepted"] > 0 and w["bad_proof"] == w["out_of_range"] == w["malformed"] == 0, w
    second, _ = race_with_python(tmp_path, agents, pitwall_bin, "run2")
    assert first["digest"] == second["digest"]
    assert car_row(second, "py")["lap_times_s"] == py["lap_times_s"]


def test_the_agent_exits_3_when_the_server_is_killed_mid_race(tmp_path, agents, pitwall_bin):
    # Paced at real time, the lap takes about 30 s: the kill lands well before the finish.
    with RaceProcesses(SCENARIOS / "py-alone.toml", out=tmp_path / "run", race_id="pygone",
                       endpoint=free_endpoint(), external_cars=["py"], pitwall=pitwall_bin,
                       server_args=["--pace", "1"]) as procs:
        agent = agents.start("pure_pursuit.py", "--race", "pygone", "--car", "py", "--connect", procs.endpoint)
        time.sleep(3.0)
        assert agent.poll() is None, Agents.log(agent)
        os.kill(procs.server.pid, signal.SIGKILL)
        t0 = time.monotonic()
        assert agent.wait(15) == 3, Agents.log(agent)
        assert time.monotonic() - t0 < 5.0
        assert "server went away" in Agents.log(agent)


def test_events_and_standings_reach_the_callbacks(tmp_path, pitwall_bin):
    import importlib.util

    import pitwall_client as pc
    from conftest import EXAMPLES

    spec = importlib.util.spec_from_file_location("pure_pursuit", EXAMPLES / "pure_pursuit.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    seen: list[pc.Event] = []
    boards: list[dict] = []
    with RaceProcesses(SCENARIOS / "py-alone.toml", out=tmp_path / "run", race_id="pyev",
                       endpoint=free_endpoint(), external_cars=["py"], pitwall=pitwall_bin) as procs:
        with pc.connect("pyev", endpoint=procs.endpoint, timeout_s=20) as race:
            race.on_event(seen.append)
            race.on_standings(boards.append)
            assert race.info.race == "pyev" and race.info.laps == 1 and race.info.clock == "lockstep"
            assert [c.id for c in race.info.cars] == ["py"] and not race.info.cars[0].taken
            pp = mod.PurePursuit()
            pp.setup(race)
            car = race.claim("py")
            race.start()
            assert pc.drive(race, car, pp) == 0
            assert car.out == "finished"
            st = race.standings()
            assert st is not None and st["data"]["leaderboard"][0]["car"] == "py"
            deadline = time.monotonic() + 5
            while race.over is None and time.monotonic() < deadline:
                time.sleep(0.05)
            assert race.over == "no_car_running"
            polled = race.events()
        assert procs.wait(30) == 0
    kinds = [e.kind for e in seen]
    assert "lap_completed" in kinds and "finished" in kinds and kinds[-1] == "race_over", kinds
    lap = next(e for e in seen if e.kind == "lap_completed")
    assert lap.data["car"] == "py" and lap.data["lap"] == 1 and len(lap.data["sectors_s"]) == 3
    assert [e.kind for e in polled] == kinds
    assert boards and boards[-1]["data"]["over"] == "no_car_running"
