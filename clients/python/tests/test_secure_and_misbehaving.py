"""A Python agent over TLS with `pitwall secure init`'s files (a password, or a client
certificate: mutual TLS), and a misbehaving Python agent whose bad commands are counted and
change nothing (protocol.md §2.3, §2.4, §3.3, §3.4, §4.3)."""

from __future__ import annotations

import importlib.util
import subprocess
import json
import time
from pathlib import Path

import pytest

import pitwall_client as pc
from pitwall_client.launch import RaceProcesses, free_endpoint
from pitwall_client.messages import encode_command

from conftest import EXAMPLES, SCENARIOS, Agents


def load_example(name: str):
    spec = importlib.util.spec_from_file_location(name, EXAMPLES / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_over_tls_with_secure_init_files(tmp_path, agents, pitwall_bin):
    endpoint = free_endpoint().replace("tcp/", "tls/")
    sec = tmp_path / "secure"
    subprocess.run([pitwall_bin, "secure", "init", str(SCENARIOS / "py-secure.toml"), "--out", str(sec),
                    "--listen", endpoint, "--race", "pysec"], check=True, capture_output=True)
    config = sec / "agent-py.json5"
    with RaceProcesses(SCENARIOS / "py-secure.toml", out=tmp_path / "run", race_id="pysec",
                       endpoint=endpoint, external_cars=["py"], pitwall=pitwall_bin,
                       server_args=["--zenoh-config", str(sec / "server.json5")]) as procs:
        # The account gets us in; the car still needs its credential (§3.3 refusals 6, 7).
        with pc.connect("pysec", zenoh_config=config, timeout_s=20) as race:
            assert race.info.cars[0].id == "py" and race.track.length > 100
            with pytest.raises(pc.JoinRefused, match="car py needs a credential"):
                race.claim("py")
            with pytest.raises(pc.JoinRefused, match="wrong credential for car py") as e:
                race.claim("py", credential="guess")
            assert e.value.car == "py" and e.value.reason == "wrong credential for car py"
        # The example agent, as a user runs it: the endpoint comes from the file.
        bad = agents.start("pure_pursuit.py", "--race", "pysec", "--car", "py", "--zenoh-config", str(config),
                           "--credential", "py=nope", log="bad.log")
        assert bad.wait(60) == 1, Agents.log(bad)
        assert "wrong credential for car py" in Agents.log(bad)
        agent = agents.start("pure_pursuit.py", "--race", "pysec", "--car", "py", "--zenoh-config", str(config),
                             "--credential", "py=py-s3cret")
        assert agent.wait(120) == 0, Agents.log(agent)
        assert procs.wait(60) == 0, procs.log_tail("server")
        row = procs.results()["leaderboard"][0]
        assert row["car"] == "py" and row["status"] == "finished" and row["laps"] == 1, row
        wire = procs.wire()["cars"][0]
        assert wire["join_refused"] == 3 and wire["accepted"] > 0, wire


def test_over_mutual_tls_with_a_client_certificate(tmp_path, agents, pitwall_bin):
    """The same race with `secure init --auth certificate`: eclipse-zenoh reads the agent's
    file as pitwall does, and presents the car's certificate from it; no password anywhere."""
    endpoint = free_endpoint().replace("tcp/", "tls/")
    sec = tmp_path / "secure"
    subprocess.run([pitwall_bin, "secure", "init", str(SCENARIOS / "py-secure.toml"), "--out", str(sec),
                    "--listen", endpoint, "--race", "pymtls", "--auth", "certificate"],
                   check=True, capture_output=True)
    config = sec / "agent-py.json5"
    assert "connect_certificate_base64" in config.read_text() and not (sec / "users.txt").exists()
    with RaceProcesses(SCENARIOS / "py-secure.toml", out=tmp_path / "run", race_id="pymtls",
                       endpoint=endpoint, external_cars=["py"], pitwall=pitwall_bin,
                       server_args=["--zenoh-config", str(sec / "server.json5")]) as procs:
        # The certificate gets us in (the ACL lets car-py ask for car py); the car still
        # needs its credential.
        with pc.connect("pymtls", zenoh_config=config, timeout_s=20) as race:
            assert race.info.cars[0].id == "py"
            with pytest.raises(pc.JoinRefused, match="car py needs a credential"):
                race.claim("py")
        agent = agents.start("pure_pursuit.py", "--race", "pymtls", "--car", "py", "--zenoh-config", str(config),
                             "--credential", "py=py-s3cret")
        assert agent.wait(120) == 0, Agents.log(agent)
        assert procs.wait(60) == 0, procs.log_tail("server")
        row = procs.results()["leaderboard"][0]
        assert row["car"] == "py" and row["status"] == "finished" and row["laps"] == 1, row
        wire = procs.wire()["cars"][0]
        assert wire["join_refused"] == 1 and wire["accepted"] > 0 and wire["bad_proof"] == 0, wire


def clean_digest(tmp: Path, agents: Agents, pitwall: str) -> str:
    with RaceProcesses(SCENARIOS / "py-alone.toml", out=tmp / "clean", race_id="pyclean",
                       endpoint=free_endpoint(), external_cars=["py"], pitwall=pitwall) as procs:
        agent = agents.start("pure_pursuit.py", "--race", "pyclean", "--car", "py", "--connect", procs.endpoint)
        assert agent.wait(120) == 0, Agents.log(agent)
        assert procs.wait(60) == 0
        return procs.results()["digest"]


def test_a_misbehaving_agent_is_counted_and_changes_nothing(tmp_path, agents, pitwall_bin):
    PurePursuit = load_example("pure_pursuit").PurePursuit
    with RaceProcesses(SCENARIOS / "py-alone.toml", out=tmp_path / "bad", race_id="pybad",
                       endpoint=free_endpoint(), external_cars=["py"], pitwall=pitwall_bin) as procs:
        with pc.connect("pybad", endpoint=procs.endpoint, timeout_s=20) as race:
            pp = PurePursuit()
            pp.setup(race)
            car = race.claim("py")
            race.start()
            forged = "0" * len(car.session_key)
            assert forged != car.session_key
            deadline = time.monotonic() + 120
            while race.over is None and car.out is None:
                assert time.monotonic() < deadline, "the race did not end in 120 s"
                tick = race.next_tick(timeout_s=1.0)
                if tick is None:
                    continue  # None also once the race is over
                me = tick.cars["py"]
                if me.status != "running":
                    break
                k = tick.tick
                # Each tick: an out-of-range duty, a forged proof, a stale tick, all raw,
                # then the real command (last, so that it is the one waiting, §4.3).
                # The out-of-range and the stale ones are signed: only the check they break
                # refuses them (§4.3). The last real command's proof, lifted onto another
                # input, is refused like a forged one (§3.4).
                car.send_raw(encode_command("py", k, 1.5, 0.0, proof=car.proof(k, 1.5, 0.0), check=False))
                car.send_raw(encode_command("py", k, 0.5, 0.0, proof=forged))
                if k > 0:
                    car.send_raw(encode_command("py", k - 1, 0.5, 0.0, proof=car.proof(k - 1, 0.5, 0.0)))
                    lifted = json.loads(car._sent[-1])["proof"] if car._sent else forged
                    car.send_raw(encode_command("py", k, 0.9, 0.3, proof=lifted))
                d, delta = pp(tick, me, {})
                car.send(tick, d, delta)
        assert procs.wait(60) == 0, procs.log_tail("server")
        bad = procs.results()
        wire = next(c for c in procs.wire()["cars"] if c["car"] == "py")
        log = procs.log_path("server").read_text()
    assert wire["bad_proof"] > 0 and wire["out_of_range"] > 0 and wire["wrong_tick"] > 0, wire
    # The server's side of the bad input: a warning that names the car and what was wrong
    # (protocol.md §4.3, §8.2). At most one a second per car, naming the first drop since the
    # last; the race's very first drop is the out-of-range duty of tick 0.
    warnings = [line for line in log.splitlines() if "car py: dropping commands" in line]
    assert warnings and "(out_of_range: command of car py for tick 0: d = 1.5 is outside [-1, 1])" \
        in warnings[0], warnings[:3]
    assert wire["malformed"] == 0, wire
    assert bad["leaderboard"][0]["status"] == "finished"
    assert bad["digest"] == clean_digest(tmp_path, agents, pitwall_bin)
