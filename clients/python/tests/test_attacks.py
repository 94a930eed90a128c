"""Attacks on a default race (plain TCP, no access control) that the Python client must
notice or wait out, as the Rust agent does (protocol.md §2.4, §3.3): a rogue queryable that
answers ``info`` beside the server, and a guesser who has spent the car's budget of wrong
credentials just before the car's own agent joins."""

from __future__ import annotations

import pytest
import zenoh

import pitwall_client as pc
from pitwall_client.launch import RaceProcesses, free_endpoint
from pitwall_client.session import make_config

from conftest import SCENARIOS
from test_secure_and_misbehaving import load_example


def test_a_rogue_info_queryable_beside_the_server_is_refused(tmp_path, pitwall_bin):
    with RaceProcesses(SCENARIOS / "py-alone.toml", out=tmp_path / "run", race_id="pyrogue",
                       endpoint=free_endpoint(), external_cars=["py"], pitwall=pitwall_bin,
                       join_timeout_s=2) as procs:
        rogue = zenoh.open(make_config(procs.endpoint))
        try:
            answer = b'{"v":3,"race":"pyrogue","rogue":true}'
            q = rogue.declare_queryable("pitwall/pyrogue/info",
                                        lambda query: query.reply(query.key_expr, answer))
            with pytest.raises(pc.ProtocolError, match=r"two different answers.*protocol.md §2.4") as e:
                with pc.connect("pyrogue", endpoint=procs.endpoint, timeout_s=20):
                    pass
            assert "rogue" in str(e.value), e.value
            q.undeclare()
        finally:
            rogue.close()
        assert procs.wait(60) == 0, procs.log_tail("server")


def test_a_spent_budget_of_wrong_credentials_is_waited_out(tmp_path, pitwall_bin):
    PurePursuit = load_example("pure_pursuit").PurePursuit
    with RaceProcesses(SCENARIOS / "py-secure.toml", out=tmp_path / "run", race_id="pyguess",
                       endpoint=free_endpoint(), external_cars=["py"], pitwall=pitwall_bin) as procs:
        with pc.connect("pyguess", endpoint=procs.endpoint, timeout_s=20) as race:
            for k in range(5):
                with pytest.raises(pc.JoinRefused) as e:
                    race.claim("py", credential=f"guess-{k}")
                assert e.value.reason == "wrong credential for car py", e.value
            # The budget is spent: the right credential is refused unread at first, and asked
            # again until the budget has one more (a fifth of a second).
            car = race.claim("py", credential="py-s3cret")
            pp = PurePursuit()
            pp.setup(race)
            race.start()
            assert pc.drive(race, car, pp) == 0
        assert procs.wait(60) == 0, procs.log_tail("server")
        wire = procs.wire()["cars"][0]
        assert wire["join_refused"] == 5 and wire["join_rate_limited"] >= 1, wire
        assert procs.results()["leaderboard"][0]["status"] == "finished"
