"""pitwall_client.launch against the real binary: the processes it starts, their logs, their
credentials, the errors it gives, and that it always ends what it started.

Needs a pitwall binary ($PITWALL_BIN or `pitwall` on PATH); skipped without one.
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from pitwall_client.errors import LaunchError
from pitwall_client.launch import (
    CREDENTIALS_ENV,
    RaceProcesses,
    agent_groups,
    find_pitwall,
    free_endpoint,
    load_scenario,
)

HERE = Path(__file__).resolve().parent
SCENARIOS = HERE / "scenarios"
REPO = HERE.parents[2]

try:
    PITWALL = find_pitwall()
except LaunchError:
    PITWALL = None
needs_pitwall = pytest.mark.skipif(PITWALL is None, reason="no pitwall binary (set PITWALL_BIN)")


def alive(pid: int) -> bool:
    """Whether a process with this pid exists and is not a zombie."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def gone_within(pids, seconds: float = 10.0) -> bool:
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        if not any(alive(p) for p in pids):
            return True
        time.sleep(0.05)
    return False


# --- no processes ------------------------------------------------------------------------------


def test_agent_groups_split_in_order_and_evenly():
    assert agent_groups(3, None) == [range(0, 1), range(1, 2), range(2, 3)]
    assert agent_groups(3, 1) == [range(0, 3)]
    assert agent_groups(4, 3) == [range(0, 1), range(1, 2), range(2, 4)]
    assert agent_groups(2, 5) == [range(0, 1), range(1, 2)]
    assert agent_groups(0, 2) == []
    for n in range(1, 20):
        for k in range(1, 7):
            groups = agent_groups(n, k)
            assert len(groups) == min(n, k)
            assert [i for g in groups for i in g] == list(range(n))
            sizes = [len(g) for g in groups]
            assert max(sizes) - min(sizes) <= 1
    with pytest.raises(LaunchError, match="at least 1"):
        agent_groups(3, 0)


def test_free_endpoint_is_a_loopback_tcp_endpoint():
    ep = free_endpoint()
    assert ep.startswith("tcp/127.0.0.1:")
    assert 0 < int(ep.rsplit(":", 1)[1]) < 65536


def test_scenario_profiles_resolve_relative_to_the_file():
    sc = load_scenario(REPO / "scenarios" / "four-cars.toml")
    assert [c.id for c in sc.cars] == ["paper", "strict", "pure-pursuit", "strict-n30"]
    assert sc.cars[0].profile == (REPO / "agents" / "nmpc-paper.toml").resolve()
    assert sc.clock == "lockstep" and sc.laps == 3 and sc.ts == 0.033
    sec = load_scenario(SCENARIOS / "env-secret.toml")
    assert sec.car("pp").credential == "pp-secret-2"


def test_the_scenarios_lidar_with_the_servers_defaults(tmp_path):
    from pitwall_client.messages import LidarInfo

    sc = load_scenario(SCENARIOS / "py-lidar.toml")  # only `beams` given: the rest defaulted
    assert sc.car("py").lidar == LidarInfo(1080, 4.7, 10.0, 0.0, 0.2, 1)
    duo = load_scenario(SCENARIOS / "env-lidar.toml")
    assert duo.car("py").lidar == LidarInfo(360, 4.7, 8.0, 0.01, 0.2, 2)
    assert duo.car("pp").lidar is None  # lidar = false
    assert load_scenario(SCENARIOS / "env-duel.toml").car("py").lidar is None  # no [sensors.lidar]
    base = (SCENARIOS / "env-lidar.toml").read_text().replace("../../../../", str(REPO) + "/")
    for text, why in [
        (base.replace("every = 2", "every = 2\nrays = 3"), "sensors.lidar: unknown key 'rays'"),
        (base.replace("lidar = false", 'lidar = "no"'), "car pp: lidar = 'no'; give true or false"),
        (base.split("[sensors.lidar]")[0] + base.split("every = 2")[1].replace("lidar = false", "lidar = true"),
         "car pp asks for a lidar but the scenario has no"),
    ]:
        bad = tmp_path / "bad.toml"
        bad.write_text(text)
        with pytest.raises(LaunchError, match=why):
            load_scenario(bad)


def test_bad_scenario_path_is_named(tmp_path):
    missing = tmp_path / "nope.toml"
    with pytest.raises(LaunchError, match=r"scenario .*nope\.toml: no such file"):
        RaceProcesses(missing, out=tmp_path / "run", pitwall=sys.executable)
    assert not (tmp_path / "run").exists()


def test_missing_profile_is_named_before_anything_starts(tmp_path):
    text = (SCENARIOS / "env-duel.toml").read_text()
    text = text.replace('id = "pp"\nprofile = "../../../../agents/pure-pursuit.toml"',
                        'id = "pp"\nprofile = "no-such-profile.toml"')
    sc = tmp_path / "scenarios" / "bad.toml"
    sc.parent.mkdir()
    sc.write_text(text.replace("../../../../", str(REPO) + "/"))
    with pytest.raises(LaunchError, match=r"car pp: profile no-such-profile\.toml not found"):
        RaceProcesses(sc, out=tmp_path / "run", pitwall=sys.executable)
    assert not (tmp_path / "run").exists()


def test_unknown_external_car_is_named(tmp_path):
    with pytest.raises(LaunchError, match=r"no car 'ghost'; its cars are py, pp"):
        RaceProcesses(SCENARIOS / "env-duel.toml", out=tmp_path / "run",
                      external_cars=["ghost"], pitwall=sys.executable)


def test_missing_binary_says_how_to_get_one(tmp_path, monkeypatch):
    with pytest.raises(LaunchError, match=r"no-pitwall-here: no such file"):
        RaceProcesses(SCENARIOS / "env-solo.toml", out=tmp_path / "run",
                      pitwall=tmp_path / "no-pitwall-here")
    monkeypatch.setenv("PITWALL_BIN", str(tmp_path / "not-there"))
    with pytest.raises(LaunchError, match=r"PITWALL_BIN = .*not-there: no such file"):
        find_pitwall()
    monkeypatch.delenv("PITWALL_BIN")
    monkeypatch.setenv("PATH", str(tmp_path))
    with pytest.raises(LaunchError, match=r"set PITWALL_BIN"):
        find_pitwall()


def test_non_empty_run_folder_is_refused(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    (out / "something").write_text("x")
    with pytest.raises(LaunchError, match="exists and is not empty"):
        RaceProcesses(SCENARIOS / "env-solo.toml", out=out, pitwall=sys.executable)


# --- real processes ----------------------------------------------------------------------------


@needs_pitwall
def test_a_whole_race_with_credentials_in_the_environment(tmp_path):
    """Both cars have credentials: each agent joins only if the launcher gave it its secret,
    and the secret must not be on any command line."""
    with RaceProcesses(SCENARIOS / "env-secret.toml", out=tmp_path / "run", race_id="lt-secret",
                       agent_processes=None) as procs:
        assert [cars for cars, _ in procs.agents] == [("py",), ("pp",)]
        for _, p in procs.agents:
            assert not any("-secret-" in a for a in p.args), p.args
        assert not any("-secret-" in a for a in procs.server.args)
        assert procs.wait(60) == 0
        results = procs.results()
        wire = procs.wire()
    rows = {r["car"]: r for r in results["leaderboard"]}
    assert set(rows) == {"py", "pp"}
    assert all(r["reason"] != "agent_lost" for r in rows.values()), rows
    assert all(c["join_refused"] == 0 and c["accepted"] > 0 for c in wire["cars"]), wire
    assert (tmp_path / "run" / "server.log").read_text().count("ready on") == 1
    assert (tmp_path / "run" / "agent-1.log").exists() and (tmp_path / "run" / "agent-2.log").exists()


@needs_pitwall
def test_a_wrong_credential_is_refused_and_explained(tmp_path):
    """credentials= overrides the scenario's: a wrong one gets the agent refused, and check()
    explains it with the agent's last log lines."""
    with RaceProcesses(SCENARIOS / "env-secret.toml", out=tmp_path / "run", external_cars=["py"],
                       credentials={"pp": "wrong"}, join_timeout_s=5) as procs:
        deadline = time.monotonic() + 20
        with pytest.raises(LaunchError) as err:
            while time.monotonic() < deadline:
                procs.check()
                time.sleep(0.05)
        assert "the agent of pp exited with status 1" in str(err.value)
        assert "wrong credential for car pp" in str(err.value)
        assert "agent-1.log" in str(err.value)


@needs_pitwall
def test_split_over_agent_processes_and_close_ends_them_all(tmp_path):
    procs = RaceProcesses(SCENARIOS / "env-four.toml", out=tmp_path / "run", external_cars=["py"],
                          agent_processes=2)
    try:
        assert [cars for cars, _ in procs.agents] == [("paper-1",), ("paper-2", "paper-3")]
        pids = procs.pids
        assert len(pids) == 3 and all(alive(p) for p in pids)
    finally:
        t0 = time.monotonic()
        procs.close()
        took = time.monotonic() - t0
    assert not any(alive(p) for p in pids)
    assert took < 8.0
    procs.close()  # idempotent
    assert procs.closed


@needs_pitwall
def test_processes_are_ended_at_interpreter_exit(tmp_path):
    """A script that starts a race and exits without closing it leaves nothing behind."""
    script = textwrap.dedent(f"""
        import sys
        from pitwall_client.launch import RaceProcesses
        procs = RaceProcesses({str(SCENARIOS / 'env-duel.toml')!r}, out={str(tmp_path / 'run')!r},
                              external_cars=["py"])
        print(" ".join(map(str, procs.pids)), flush=True)
        # no close(): the finalizer must do it
    """)
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60,
                         env=dict(os.environ, PITWALL_BIN=PITWALL))
    assert out.returncode == 0, out.stderr
    pids = [int(p) for p in out.stdout.split()]
    assert len(pids) == 2
    assert gone_within(pids, 2.0), [p for p in pids if alive(p)]


@needs_pitwall
def test_a_server_that_exits_early_is_explained_with_its_log(tmp_path):
    """The server refuses a scenario it cannot load: the error quotes its log."""
    text = (SCENARIOS / "env-solo.toml").read_text().replace("laps = 1", "laps = 1\nbogus_key = 3")
    sc = tmp_path / "bad.toml"
    sc.write_text(text.replace("../../../../", str(REPO) + "/"))
    with pytest.raises(LaunchError) as err:
        RaceProcesses(sc, out=tmp_path / "run")
    msg = str(err.value)
    assert "the race server exited with status" in msg and "before it was ready" in msg
    assert "bogus_key" in msg, msg
    assert "server.log" in msg
    assert (tmp_path / "run" / "server.log").exists()


@needs_pitwall
def test_agent_that_fails_to_start_is_explained(tmp_path):
    with RaceProcesses(SCENARIOS / "env-duel.toml", out=tmp_path / "run", external_cars=["py"],
                       agent_args=["--no-such-flag"]) as procs:
        procs.agents[0][1].wait(10)
        with pytest.raises(LaunchError, match=r"(?s)the agent of pp exited with status 2.*no-such-flag"):
            procs.check()


def _server_has_seed() -> bool:
    if PITWALL is None:
        return False
    help_text = subprocess.run([PITWALL, "server", "--help"], capture_output=True, text=True).stdout
    return "--seed" in help_text


@needs_pitwall
def test_seed_is_passed_only_when_given(tmp_path):
    with RaceProcesses(SCENARIOS / "env-solo.toml", out=tmp_path / "a", external_cars=["py"]) as p:
        assert "--seed" not in p.server_cmd
    if not _server_has_seed():
        pytest.skip("this pitwall server has no --seed yet")
    with RaceProcesses(SCENARIOS / "env-secret.toml", out=tmp_path / "b", seed=7) as p:
        assert p.server_cmd[p.server_cmd.index("--seed") + 1] == "7"
        assert p.wait(60) == 0
        assert p.results()["seed"] == 7


def test_credentials_env_name_matches_the_agent():
    assert CREDENTIALS_ENV == "PITWALL_CREDENTIALS"
