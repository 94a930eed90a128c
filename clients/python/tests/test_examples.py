"""Both example agents finish laps on each of the paper's three tracks, run as a user runs
them (a subprocess against `pitwall server`), and exit 0."""

from __future__ import annotations

import pytest

from pitwall_client.launch import RaceProcesses, free_endpoint

from conftest import REPO, SCENARIOS, Agents


@pytest.mark.parametrize("example", ["pure_pursuit.py", "stanley.py"])
@pytest.mark.parametrize("track", [1, 2, 3])
def test_the_example_finishes_two_laps(tmp_path, agents, pitwall_bin, example, track):
    text = (SCENARIOS / "py-alone.toml").read_text()
    text = text.replace("../../../../tracks/paper-track1.csv", str(REPO / "tracks" / f"paper-track{track}.csv"))
    text = text.replace("../../../../agents/", str(REPO / "agents") + "/").replace("laps = 1", "laps = 2")
    scenario = tmp_path / "scenario.toml"
    scenario.write_text(text)
    with RaceProcesses(scenario, out=tmp_path / "run", race_id="pyex", endpoint=free_endpoint(),
                       external_cars=["py"], pitwall=pitwall_bin) as procs:
        agent = agents.start(example, "--race", "pyex", "--car", "py", "--connect", procs.endpoint)
        assert agent.wait(120) == 0, Agents.log(agent)
        assert procs.wait(60) == 0
        row = procs.results()["leaderboard"][0]
    assert row["status"] == "finished" and row["laps"] == 2, row
    assert row["incidents"] == 0 and max(row["lap_times_s"]) < 40, row
