"""Shared fixtures: the pitwall binary, the repository's paths, and Python agents run as
subprocesses the way a user runs them. Every process a test starts is ended at its teardown,
pass or fail; run folders go into pytest's tmp_path."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent
CLIENT = HERE.parent
REPO = CLIENT.parent.parent
SCENARIOS = HERE / "scenarios"
EXAMPLES = CLIENT / "examples"
TRACKS = REPO / "tracks"


@pytest.fixture(scope="session")
def pitwall_bin() -> str:
    """The pitwall binary: $PITWALL_BIN, else `pitwall` on PATH; fails (never skips) otherwise."""
    from pitwall_client.launch import find_pitwall
    from pitwall_client.errors import LaunchError

    try:
        return find_pitwall()
    except LaunchError as e:
        pytest.fail(f"these tests run the real pitwall binary: set PITWALL_BIN to it ({e})", pytrace=False)


class Agents:
    """Python agent processes started by a test; all killed at teardown."""

    def __init__(self, tmp: Path) -> None:
        self.tmp = tmp
        self.procs: list[subprocess.Popen] = []

    def start(self, script: str, *args: str, log: str = "py-agent.log", env: dict | None = None) -> subprocess.Popen:
        out = open(self.tmp / log, "wb")
        p = subprocess.Popen([sys.executable, str(EXAMPLES / script), *args], stdout=out,
                             stderr=subprocess.STDOUT, env={**os.environ, **(env or {})})
        p.log_path = self.tmp / log  # type: ignore[attr-defined]
        self.procs.append(p)
        return p

    @staticmethod
    def log(p: subprocess.Popen) -> str:
        return Path(p.log_path).read_text(errors="replace")  # type: ignore[attr-defined]

    def close(self) -> None:
        for p in self.procs:
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        for p in self.procs:
            try:
                p.wait(5)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


@pytest.fixture
def agents(tmp_path: Path):
    a = Agents(tmp_path)
    try:
        yield a
    finally:
        a.close()
