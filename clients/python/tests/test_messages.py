"""Encoding and decoding against the examples of protocol.md §7, the strictness of §1.3/§1.4,
the CommandError texts (§4.2, §8.2), the Zenoh configuration (§1.1) and the exit codes (§8.5)."""

from __future__ import annotations

import json
import math

import pytest

import pitwall_client as pc
from pitwall_client import messages as m
from pitwall_client.client import Car
from pitwall_client.session import make_config

from conftest import TRACKS

CSV = (TRACKS / "paper-track1.csv").read_text()

RACE_INFO = {  # §7.1, with the whole CSV
    "v": 3, "race": "paper-track1-obstacles-1",
    "track": {"name": "paper-track1", "csv": CSV},
    "obstacles": [{"x": 31.0, "y": -4.0, "radius": 1.0}, {"x": 26.65, "y": -6.65, "radius": 1.0}],
    "laps": 2, "ts": 0.033, "time_limit_s": 180.0, "clock": "lockstep",
    "cars": [{"id": "paper", "profile": "nmpc-paper", "taken": False},
             {"id": "strict", "profile": "nmpc-strict", "taken": True},
             {"id": "pure-pursuit", "profile": "pure-pursuit", "taken": False}],
    "plans": False,
}

TICK = """{"v": 3, "tick": 7, "t": 0.231, "sent_ns": 1700000000123456789, "cars": [
 {"id": "paper", "state": [1.0, 2.0, 0.5, 3.0, -0.1, 0.2], "status": {"kind": "running"}, "laps": 1},
 {"id": "strict", "state": [0.0, 0.0, 0.0, 0.0, 0.0, 0.0], "status": {"kind": "retired", "reason": "agent_lost"}, "laps": 0},
 {"id": "pure-pursuit", "state": [14.2, -3.1, 6.9, 0.0, 0.0, 0.0], "status": {"kind": "finished"}, "laps": 2}]}"""

EVENTS = [  # §7.7
    '{ "v": 3, "kind": "lap_completed", "t": 21.187, "data": { "car": "paper", "lap": 1, "lap_time_s": 21.187, "sectors_s": [7.01, 7.42, 6.757] } }',
    '{ "v": 3, "kind": "incident_started", "t": 33.402, "data": { "incident": 4, "kind": "car_car", "cars": ["strict", "paper"], "x": 12.31, "y": -0.42, "fault": { "kind": "rear_end", "behind": "strict", "at_fault": "strict", "penalty_s": 5.0 } } }',
    '{ "v": 3, "kind": "retired", "t": 12.5, "data": { "car": "pure-pursuit", "reason": "agent_lost" } }',
    '{ "v": 3, "kind": "race_over", "t": 17.358, "data": { "reason": "aborted", "why": "the server was shut down" } }',
]


def test_race_info_of_section_7_1():
    info = m.decode_race_info(m.dumps(RACE_INFO))
    assert info.race == "paper-track1-obstacles-1" and info.track_name == "paper-track1"
    assert info.track_csv == CSV
    assert info.obstacles == [pc.Obstacle(31.0, -4.0, 1.0), pc.Obstacle(26.65, -6.65, 1.0)]
    assert (info.laps, info.ts, info.time_limit_s, info.clock) == (2, 0.033, 180.0, "lockstep")
    assert [c.id for c in info.cars] == ["paper", "strict", "pure-pursuit"] and info.cars[1].taken
    no_plans = {k: v for k, v in RACE_INFO.items() if k != "plans"}
    assert m.decode_race_info(json.dumps(no_plans)).plans is False  # optional, §1.3


def test_join_request_and_replies_of_sections_7_2_and_7_3():
    assert m.encode_join_request("strict", "s3cret", "pitwall 0.1.0") == \
        b'{"v":3,"car":"strict","credential":"s3cret","agent":"pitwall 0.1.0"}'
    ok = m.decode_join_reply('{"v": 3, "car": "strict", "outcome": {"result": "accepted", "session_key": "9f3c2a7be01d44c58a6e0b1f2d3c4e5a"}}')
    assert ok.accepted and ok.session_key == "9f3c2a7be01d44c58a6e0b1f2d3c4e5a"
    no = m.decode_join_reply('{"v": 3, "car": "strict", "outcome": {"result": "refused", "reason": "car strict is taken: another agent has joined for it"}}')
    assert not no.accepted and "is taken" in no.reason
    with pytest.raises(pc.DecodeError, match="unknown field `reason`"):  # exactly one field per variant
        m.decode_join_reply('{"v":3,"car":"a","outcome":{"result":"accepted","session_key":"k","reason":"x"}}')


def test_tick_of_section_7_4():
    t = m.decode_tick(TICK)
    assert (t.tick, t.t) == (7, 0.231) and list(t.cars) == ["paper", "strict", "pure-pursuit"]
    p = t.cars["paper"]
    assert p.state.tolist() == [1.0, 2.0, 0.5, 3.0, -0.1, 0.2] and p.state.shape == (6,)
    assert (p.px, p.py, p.phi, p.vx, p.vy, p.omega) == (1.0, 2.0, 0.5, 3.0, -0.1, 0.2)
    assert (p.status, p.reason, p.laps) == ("running", None, 1)
    assert (t.cars["strict"].status, t.cars["strict"].reason) == ("retired", "agent_lost")
    assert t.cars["pure-pursuit"].status == "finished"
    for bad in ('{"kind": "running", "reason": "x"}', '{"kind": "retired"}'):
        with pytest.raises(pc.DecodeError):
            m.decode_tick(TICK.replace('{"kind": "running"}', bad))


KEY = "9f3c2a7be01d44c58a6e0b1f2d3c4e5a"
VECTOR = ("paper-track1-obstacles-1", "paper", 42, 0.7, -0.12, "max_iterations", 3.25, 120, 1)
PROOF_42 = "881380c34d0109e804b4b863c5c1da1d7c8ad1d58bbec350e98677e3da9fb3cc"


def test_the_proof_is_the_hmac_of_the_test_vector():
    """protocol.md §3.4: the bytes signed and the MAC, as the Rust side computes them."""
    assert m.proof_input(*VECTOR).hex() == (
        "70697477616c6c2d636f6d6d616e642d76321870617065722d747261636b312d6f62737461636c65732d31"
        "057061706572000000000000002a3fe6666666666666bfbeb851eb851eb80e6d61785f697465726174696f"
        "6e73400a00000000000000000000000000780000000000000001")
    assert m.command_proof(KEY, *VECTOR) == PROOF_42
    race, car, _, *rest = VECTOR
    assert m.command_proof(KEY, race, car, 43, *rest) == \
        "13692512f826fb7352385c3aacb5e906e109e073a174f95f5a93b26138bc5165"
    # Any other field, key or race signs something else.
    others = [(KEY[::-1], *VECTOR), (KEY, "another-race", *VECTOR[1:]),
              (KEY, *VECTOR[:3], 0.7000000000000001, *VECTOR[4:]), (KEY, *VECTOR[:5], "converged", *VECTOR[6:])]
    assert all(m.command_proof(*o) != PROOF_42 for o in others)


def test_a_sent_command_carries_the_mac_never_the_key():
    pub = FakePublisher()
    car = Car(race=None, car="paper", session_key=KEY, cmd=pub, plan=None, race_id=VECTOR[0])
    sent = car.send(42, 0.7, -0.12, solve_ms=3.25, status="max_iterations", inner_iterations=120,
                    outer_iterations=1)
    assert json.loads(sent)["proof"] == PROOF_42 and KEY.encode() not in sent


def test_command_of_section_7_5_is_sent_compact_and_exact():
    raw = m.encode_command("paper", 42, 0.7, -0.12, PROOF_42, solve_ms=3.25,
                           status="max_iterations", inner_iterations=120, outer_iterations=1)
    assert raw == (b'{"v":3,"car":"paper","tick":42,"input":[0.7,-0.12],"stats":{"status":"max_iterations",'
                   b'"solve_ms":3.25,"inner_iterations":120,"outer_iterations":1},'
                   b'"proof":"' + PROOF_42.encode() + b'"}')
    assert m.encode_command("a", 1, 1, 0, "k").startswith(b'{"v":3,"car":"a","tick":1,"input":[1.0,0.0]')


def test_plan_of_section_7_6():
    assert m.encode_plan("paper", 3, [[1.0, 2.0], [1.5, 2.5], [2.0, 3.0]]) == \
        b'{"v":3,"car":"paper","tick":3,"positions":[[1.0,2.0],[1.5,2.5],[2.0,3.0]]}'
    car, tick, pos = m.decode_plan('{ "v": 3, "car": "paper", "tick": 3, "positions": [[1.0, 2.0], [1.5, 2.5]] }')
    assert (car, tick, pos.shape) == ("paper", 3, (2, 2))
    with pytest.raises(pc.CommandError, match="150"):
        m.encode_plan("paper", 3, [[0.0, 0.0]] * 151)


def test_events_and_standings_of_sections_7_7_and_7_8():
    evs = [m.decode_event(e) for e in EVENTS]
    assert evs[0] == pc.Event("lap_completed", 21.187, {"car": "paper", "lap": 1, "lap_time_s": 21.187, "sectors_s": [7.01, 7.42, 6.757]})
    assert evs[1].data["fault"]["at_fault"] == "strict"
    assert evs[3].kind == "race_over" and evs[3].data["reason"] == "aborted"
    assert m.decode_event('{"v":3,"kind":"a_new_kind","t":1,"data":{"anything":[1,{"x":null}]}}').kind == "a_new_kind"
    st = m.decode_standings('{"v":3,"t":12.507,"data":{"ticks":379,"over":null,"leaderboard":[]}}')
    assert st["data"]["ticks"] == 379


@pytest.mark.parametrize("payload, error", [
    ("", "decoding tick: empty payload"),
    ("  \n", "decoding tick: empty payload"),
    (TICK + "\n", "trailing bytes refused"),
    (TICK + "\x00", "trailing bytes refused"),
    (TICK.replace('"v": 3', '"v": 1'), "protocol version mismatch: the message has v = 1, this build speaks v = 3"),
    # A tick of version 2 had no `sent_ns`: it is refused for its version, not for the field.
    (TICK.replace('"v": 3', '"v": 2').replace('"sent_ns": 1700000000123456789, ', ''),
     "protocol version mismatch: the message has v = 2, this build speaks v = 3"),
    (TICK.replace('"v": 3, ', ''), 'the message has no protocol version field "v" (expected v = 3)'),
    (TICK.replace('"v": 3', '"v": 3.0'), "decoding tick: invalid type for `v`"),
    (TICK.replace('"tick": 7', '"tick": 7.0'), "`tick`"),
    (TICK.replace('"tick": 7', '"tick": -1'), "`tick`"),
    (TICK.replace('"t": 0.231', '"t": 0.231, "extra": 1'), "unknown field `extra`"),
    (TICK.replace('"t": 0.231', '"t": 0.231, "t": 1'), "duplicate field `t`"),
    (TICK.replace('"laps": 1', '"laps": 1, "x": 0'), "cars[0]: unknown field `x`"),
    (TICK.replace("0.231", "NaN"), "NaN is not JSON"),
    (TICK.replace("0.231", "1e999"), "number out of range"),
    (TICK.replace('"paper"', '"pa/per"'), "contains '/'"),
    ("x" * (m.MEDIUM_LIMIT + 1), f"payload is {m.MEDIUM_LIMIT + 1} bytes, more than the {m.MEDIUM_LIMIT} allowed"),
])
def test_decoding_is_as_strict_as_the_server(payload, error):
    with pytest.raises(pc.DecodeError) as e:
        m.decode_tick(payload)
    assert error in str(e.value)
    assert str(e.value).startswith("decoding tick: ")


class FakePublisher:
    def __init__(self):
        self.puts: list[bytes] = []

    def put(self, payload, encoding=None):
        self.puts.append(bytes(payload))


@pytest.mark.parametrize("kwargs, field, text", [
    ({"d": math.nan}, "d", "d = nan is not finite"),
    ({"d": math.inf}, "d", "d = inf is not finite"),
    ({"d": 1.0000001}, "d", "d = 1.0000001 is outside [-1, 1]"),
    ({"d": -1.1}, "d", "d = -1.1 is outside [-1, 1]"),
    ({"delta": 1.6}, "delta", "delta = 1.6 is outside [-1.5707963267948966, 1.5707963267948966]"),
    ({"delta": -math.inf}, "delta", "delta = -inf is not finite"),
    ({"delta": "left"}, "delta", "delta = 'left' is not a number"),
    ({"solve_ms": -1.0}, "solve_ms", "solve_ms = -1.0 is not a number in [0, 60000]"),
    ({"status": "done"}, "status", "status = 'done' is not one of converged"),
    ({"inner_iterations": 2.0}, "inner_iterations", "inner_iterations = 2.0 must be a non-negative integer"),
])
def test_a_bad_command_raises_command_error_and_sends_nothing(kwargs, field, text):
    pub = FakePublisher()
    car = Car(race=None, car="py", session_key="k", cmd=pub, plan=None, race_id="r")
    args = {"d": 0.5, "delta": 0.0, **kwargs}
    with pytest.raises(pc.CommandError) as e:
        car.send(3, **args)
    assert e.value.field == field and str(e.value).startswith(text), str(e.value)
    assert pub.puts == []
    car.send(3, 1.0, -math.pi / 2)  # the bounds are included (§4.2)
    car.send_raw(b"not even JSON")
    assert pub.puts[-1] == b"not even JSON" and len(pub.puts) == 2


def test_a_repeated_tick_resends_the_same_bytes():
    pub = FakePublisher()
    car = Car(race=None, car="py", session_key="k", cmd=pub, plan=None, race_id="r")
    sent = car.send(5, 0.25, 0.1, solve_ms=1.5)
    car._resend(5)
    car._resend(4)
    assert pub.puts == [sent, sent]


def test_the_zenoh_config_is_client_lease_1000_scouting_off_and_files_from_their_folder(tmp_path):
    c = make_config("tcp/127.0.0.1:1234")
    get = lambda k: json.loads(c.get_json(k))  # noqa: E731
    assert get("mode") == "client" and get("connect/endpoints") == ["tcp/127.0.0.1:1234"]
    assert get("transport/link/tx/lease") == 1000
    assert get("scouting/multicast/enabled") is False and get("scouting/gossip/enabled") is False
    (tmp_path / "sub").mkdir()
    f = tmp_path / "sub" / "agent.json5"
    f.write_text("{ // JSON5\n connect: { endpoints: ['tls/127.0.0.1:9'] },\n"
                 " transport: { link: { tls: { root_ca_certificate: 'ca.pem' } } } }")
    c = make_config(None, f)
    get = lambda k: json.loads(c.get_json(k))  # noqa: E731
    assert get("connect/endpoints") == ["tls/127.0.0.1:9"]
    assert get("transport/link/tls/root_ca_certificate") == str(tmp_path / "sub" / "ca.pem")
    assert json.loads(make_config("tcp/127.0.0.1:5", f).get_json("connect/endpoints")) == ["tcp/127.0.0.1:5"]


def test_exit_codes_are_those_of_pitwall_agent():
    assert (pc.EXIT_OK, pc.EXIT_ERROR, pc.EXIT_SERVER_GONE) == (0, 1, 3)


def test_no_server_is_a_connect_error_and_run_returns_1():
    with pytest.raises(pc.ConnectError, match="is `pitwall server` running"):
        pc.connect("nobody", endpoint="tcp/127.0.0.1:9", timeout_s=0.3)
    assert pc.run(lambda t, me, o: (0, 0), race="nobody", car="py", endpoint="tcp/127.0.0.1:9", timeout_s=0.3) == 1
