"""Lidar scans in real races (protocol.md §10): the scans a controller is handed are, bit for
bit, the ones the server published for its tick; lockstep races with the same seed repeat their
scans; a lost scan holds the tick back until the server's republish; scans that are not the
car's lidar's are dropped and counted; the follow-the-gap example laps on its scan alone."""

from __future__ import annotations

import hashlib
import importlib.util
import struct
import threading
from pathlib import Path

import numpy as np
import zenoh

import pitwall_client as pc
from pitwall_client import messages as m
from pitwall_client.client import ScanSlot
from pitwall_client.launch import RaceProcesses, free_endpoint
from pitwall_client.session import make_config

from conftest import EXAMPLES, SCENARIOS, Agents


def example(name: str):
    spec = importlib.util.spec_from_file_location(name, EXAMPLES / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


class Enough(Exception):
    pass


class Recorder:
    """Drives with follow-the-gap and keeps, per tick, the scan the controller was handed."""

    def __init__(self, stop_after: int | None = None) -> None:
        self.inner = example("follow_the_gap").FollowTheGap()
        self.seen: list[tuple[int, pc.Scan | None]] = []
        self.stop_after = stop_after

    def __call__(self, tick, me, others):
        self.seen.append((tick.tick, me.scan))
        if self.stop_after is not None and len(self.seen) >= self.stop_after:
            raise Enough  # leave drive()
        return self.inner(tick, me, others)


def scenario(tmp: Path, sigma_m: float = 0.0, every: int = 1, clock: str = "lockstep") -> Path:
    text = (SCENARIOS / "py-lidar.toml").read_text().replace('clock = "lockstep"', f'clock = "{clock}"')
    text = text.replace("../../../../", str(SCENARIOS.parent.parent.parent.parent) + "/")
    text = text.replace("beams = 1080", f"beams = 1080\nsigma_m = {sigma_m}\nevery = {every}")
    path = tmp / f"lidar-{sigma_m}-{every}-{clock}.toml"
    path.write_text(text)
    return path


def lidar_race(tmp: Path, pitwall: str, name: str, seed: int = 1, sigma_m: float = 0.0,
               every: int = 1, controller=None, stop_after: int | None = None, hook=None,
               clock: str = "lockstep"):
    """One race of the Python car on its lidar, driven in-process, with a bystander session
    that records the raw bytes the server publishes on car/py/scan. Returns (recorder, the
    raw scans by tick, results, the car)."""
    rec = controller or Recorder(stop_after)
    raw: dict[int, list[bytes]] = {}
    lock = threading.Lock()

    def keep(sample: zenoh.Sample) -> None:
        b = sample.payload.to_bytes()
        if len(b) < 16:
            return
        with lock:
            raw.setdefault(struct.unpack_from("<Q", b, 8)[0], []).append(b)

    with RaceProcesses(scenario(tmp, sigma_m, every, clock), out=tmp / name, race_id=name, seed=seed,
                       endpoint=free_endpoint(), external_cars=["py"], pitwall=pitwall) as procs:
        watch = zenoh.open(make_config(procs.endpoint, None, 1000))
        sub = watch.declare_subscriber(f"pitwall/{name}/car/py/scan", keep)
        try:
            with pc.connect(name, endpoint=procs.endpoint, timeout_s=20) as race:
                car = race.claim("py")
                assert car.lidar == pc.LidarInfo(1080, 4.7, 10.0, sigma_m, 0.2, every)
                if hook is not None:
                    hook(car)
                race.start()
                try:
                    assert pc.drive(race, car, rec) == 0
                except Enough:
                    pass
            results = procs.results() if rec.stop_after is None and procs.wait(60) == 0 else None
        finally:
            sub.undeclare()
            watch.close()
    return rec, raw, results, car


def digest(seen) -> str:
    h = hashlib.sha256()
    for k, scan in seen:
        h.update(m.encode_scan(scan))
    return h.hexdigest()


def test_the_controller_gets_the_scan_the_server_sent_for_its_tick(tmp_path, pitwall_bin):
    rec, raw, results, car = lidar_race(tmp_path, pitwall_bin, "lidarsent")
    row = results["leaderboard"][0]
    assert row["status"] == "finished", row
    assert len(rec.seen) > 300
    for k, scan in rec.seen:
        assert scan is not None and scan.tick == k, (k, scan)
        sent = raw[k]
        assert all(b == sent[0] for b in sent), f"tick {k}: the server's republished scans differ"
        assert m.encode_scan(scan) == sent[0], f"tick {k}: not the bytes the server sent"
        assert scan == m.decode_scan(sent[0])
    # Every tick the controller was called at had its scan, and no scan came for another tick.
    assert [k for k, _ in rec.seen] == list(range(rec.seen[0][0], rec.seen[-1][0] + 1))
    assert set(raw) >= {k for k, _ in rec.seen}
    assert car.scans_received >= len(rec.seen) and car.scans_dropped <= sum(len(v) - 1 for v in raw.values())
    # The server's encoder (Rust) against the doc's table, field by field, on its own bytes.
    b = raw[rec.seen[10][0]][0]
    magic, version, header, tick, amin, astep, range_m, mount_m, beams, reserved = \
        struct.unpack_from("<4sHHQddddII", b)
    assert (magic, version, header, beams, reserved, len(b)) == (b"PWLS", 1, 56, 1080, 0, 4376)
    assert (tick, range_m, mount_m) == (rec.seen[10][0], 10.0, 0.2)
    assert amin == -4.7 / 2 and abs(astep - 4.7 / 1079) < 1e-15
    ranges = np.frombuffer(b, dtype="<f4", offset=56)
    assert ranges.min() > 0.0 and ranges.max() <= 10.0 and ranges.min() < 3.0  # walls within reach
    assert m.decode_scan(b).ranges.tobytes() == ranges.tobytes()


def test_same_seed_same_scans_and_digest_another_seed_other_scans(tmp_path, pitwall_bin):
    runs = [lidar_race(tmp_path, pitwall_bin, f"lidarseed{i}", seed=seed, sigma_m=0.02)
            for i, seed in enumerate((7, 7, 8))]
    (a, _, ra, _), (b, _, rb, _), (c, _, rc, _) = runs
    assert [k for k, _ in a.seen] == [k for k, _ in b.seen]
    assert digest(a.seen) == digest(b.seen)
    assert ra["digest"] == rb["digest"]
    # The noise is the seed's: another seed, other scans from the very first tick.
    assert digest(c.seen) != digest(a.seen)
    assert m.encode_scan(c.seen[0][1]) != m.encode_scan(a.seen[0][1])
    assert rc["digest"] != ra["digest"]


def test_a_lost_scan_holds_its_tick_until_the_republish(tmp_path, pitwall_bin, monkeypatch):
    """The first copy of the scans of ticks 5 and 9 is lost: the client waits for the server's
    republish of the tick and its scans (every 100 ms), and the controller still gets the scan
    taken at its tick, not the one before."""
    lost: list[int] = []
    offer = ScanSlot.offer

    def lossy(self, payload: bytes):
        k = struct.unpack_from("<Q", payload, 8)[0]
        if k in (5, 9) and k not in lost:
            lost.append(k)
            return "lost (test)"
        return offer(self, payload)

    monkeypatch.setattr(ScanSlot, "offer", lossy)
    rec, raw, _, car = lidar_race(tmp_path, pitwall_bin, "lidarlost", stop_after=15)
    assert lost == [5, 9]
    assert [k for k, _ in rec.seen] == list(range(15))
    for k, scan in rec.seen:
        assert scan.tick == k and m.encode_scan(scan) == raw[k][-1], k
    assert len(raw[5]) >= 2 and len(raw[9]) >= 2  # republished


def test_realtime_ticks_come_with_their_own_scan(tmp_path, pitwall_bin):
    """Realtime does not wait for a lost scan, but a tick whose scan is on its way (this
    client hears the tick and the scan keys on two threads) waits the few milliseconds."""
    rec, raw, _, car = lidar_race(tmp_path, pitwall_bin, "lidarrt", clock="realtime", stop_after=90)
    ticks = [k for k, _ in rec.seen]
    assert ticks == sorted(set(ticks)) and len(ticks) == 90
    own = [k for k, scan in rec.seen if scan is not None and scan.tick == k]
    assert len(own) >= 0.95 * len(ticks), f"{len(ticks) - len(own)} of {len(ticks)} ticks had an older scan"
    assert all(m.encode_scan(scan) == raw[scan.tick][0] for _, scan in rec.seen if scan is not None)


def test_scans_of_another_lidar_or_broken_are_dropped_and_counted(tmp_path, pitwall_bin):
    """A bystander puts bad scans on the car's key (an unsecured race lets it, protocol.md
    §2.4): each is dropped and counted, and the car drives on with the server's."""
    put: dict = {}

    def hook(car):
        put["pub"] = car.race.session.declare_publisher(f"{car.race.prefix}car/py/scan")

    bad = [
        m.encode_scan(pc.Scan(10**6, -1.0, 1.0, 10.0, 0.2, np.ones(3, np.float32))),  # 3 beams
        b"PWLS" + b"\0" * 10,                                                          # short
        m.encode_scan(pc.Scan(10**6, -1.0, 1.0, 10.0, 0.2, np.full(1080, 12.0, np.float32))),  # past range_m
    ]

    class Spoiler(Recorder):
        def __call__(self, tick, me, others):
            if tick.tick == 20:
                for payload in bad + [m.encode_scan(self.seen[3][1])]:  # and a replay of tick 3's
                    put["pub"].put(payload)
            return super().__call__(tick, me, others)

    rec, raw, _, car = lidar_race(tmp_path, pitwall_bin, "lidarspoil", controller=Spoiler(stop_after=60), hook=hook)
    assert car.scans_dropped >= 4, car.scan_drop_reason
    assert [k for k, _ in rec.seen] == list(range(60))
    assert all(scan.tick == k and m.encode_scan(scan) == raw[k][0] for k, scan in rec.seen)


def test_follow_the_gap_laps_track_1_past_the_obstacles_on_its_scan(tmp_path, agents, pitwall_bin):
    with RaceProcesses(scenario(tmp_path), out=tmp_path / "run", race_id="ftg",
                       endpoint=free_endpoint(), external_cars=["py"], pitwall=pitwall_bin) as procs:
        agent = agents.start("follow_the_gap.py", "--race", "ftg", "--car", "py", "--connect", procs.endpoint)
        assert agent.wait(180) == 0, Agents.log(agent)
        assert procs.wait(60) == 0, procs.log_tail("server")
        results = procs.results()
    row = results["leaderboard"][0]
    assert row["status"] == "finished" and row["laps"] == 1, row
    kinds = [i["kind"] for i in results["incidents"]]
    assert "car_obstacle" not in kinds, results["incidents"]
    assert row["incidents"] == 0, results["incidents"]
    print(f"follow_the_gap lap time: {row['lap_times_s'][0]:.3f} s")
