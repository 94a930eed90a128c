"""The messages of a second implementation against the published JSON Schemas (docs/schema/,
protocol.md §1.7): what this client encodes, and every message a live server sends it."""

from __future__ import annotations

import json
import threading

import pytest
import zenoh
from jsonschema import Draft202012Validator

import pitwall_client as pc
from pitwall_client import messages as m
from pitwall_client.launch import RaceProcesses, free_endpoint
from pitwall_client.session import make_config

from conftest import REPO, SCENARIOS

SCHEMAS = REPO / "docs" / "schema"


def validator(name: str) -> Draft202012Validator:
    schema = json.loads((SCHEMAS / f"{name}.schema.json").read_text())
    Draft202012Validator.check_schema(schema)
    return Draft202012Validator(schema)


def errors(name: str, payload: bytes) -> list[str]:
    return [e.message for e in validator(name).iter_errors(json.loads(payload))]


def test_what_the_client_encodes_validates():
    proof = m.command_proof("9f3c2a7be01d44c58a6e0b1f2d3c4e5a", "r", "py", 7, 0.5, -0.2,
                            "max_iterations", 1.25, 3, 1)
    cmd = m.encode_command("py", 7, 0.5, -0.2, proof, 1.25, "max_iterations", 3, 1)
    assert errors("command", cmd) == []
    assert errors("join-request", m.encode_join_request("py", "s3cret")) == []
    assert errors("plan", m.encode_plan("py", 7, [[1.0, 2.0], [1.5, 2.5]])) == []
    # The schema refuses what the server refuses (an input out of range), so the check above
    # could fail.
    bad = m.encode_command("py", 7, 1.5, 0.0, proof, 0.0, "converged", 0, 0, check=False)
    assert errors("command", bad) != []


def test_every_message_of_a_live_race_validates(tmp_path, pitwall_bin):
    got: dict[str, list[bytes]] = {"tick": [], "event": [], "standings": []}
    lock = threading.Lock()

    def keep(kind: str):
        def cb(sample: zenoh.Sample) -> None:
            with lock:
                got[kind].append(sample.payload.to_bytes())
        return cb

    with RaceProcesses(SCENARIOS / "py-vs-strict.toml", out=tmp_path / "run", race_id="schemas",
                       endpoint=free_endpoint(), external_cars=["py"], pitwall=pitwall_bin) as procs:
        # A bystander session records the raw bytes the server sends (protocol.md §2.1).
        watch = zenoh.open(make_config(procs.endpoint, None, 1000))
        subs = [watch.declare_subscriber("pitwall/schemas/tick", keep("tick")),
                watch.declare_subscriber("pitwall/schemas/events", keep("event")),
                watch.declare_subscriber("pitwall/schemas/standings", keep("standings"))]
        try:
            with pc.connect(race="schemas", endpoint=procs.endpoint) as race:
                info = next(iter(watch.get("pitwall/schemas/info", timeout=2.0))).ok.payload.to_bytes()
                car = race.claim("py")
                race.start()
                code = pc.drive(race, car, lambda tick, me, others: (0.35, _steer(race.track, me)))
                assert code == 0
            assert procs.wait(60) == 0, procs.log_tail("server")
        finally:
            for s in subs:
                s.undeclare()
            watch.close()
    assert errors("race-info", info) == []
    kinds = set()
    with lock:
        assert got["tick"] and got["event"] and got["standings"], {k: len(v) for k, v in got.items()}
        for kind, payloads in got.items():
            for p in payloads:
                assert errors(kind, p) == [], (kind, p[:300])
                if kind == "event":
                    kinds.add(json.loads(p)["kind"])
    assert {"lap_completed", "finished", "race_over"} <= kinds, kinds


def test_a_join_reply_validates(tmp_path, pitwall_bin):
    with RaceProcesses(SCENARIOS / "py-alone.toml", out=tmp_path / "run", race_id="joins",
                       endpoint=free_endpoint(), external_cars=["py"], pitwall=pitwall_bin) as procs:
        with zenoh.open(make_config(procs.endpoint, None, 1000)) as s:
            for car in ("py", "py"):  # accepted, then refused as taken
                reply = next(iter(s.get(f"pitwall/joins/join/{car}",
                                        payload=m.encode_join_request(car), timeout=2.0)))
                payload = reply.ok.payload.to_bytes()
                assert errors("join-reply", payload) == [], payload
            assert json.loads(payload)["outcome"]["result"] == "refused"


def _steer(track: pc.Track, me: pc.CarState) -> float:
    import math
    p = track.project(me.px, me.py)
    tx, ty = track.point_at(p.s + 1.5)
    alpha = math.atan2(ty - me.py, tx - me.px) - me.phi
    return max(-0.5, min(0.5, math.atan2(2 * 0.325 * math.sin(alpha), 1.5)))
