"""Opening the Zenoh session as pitwall's agents do (protocol.md §1.1, §3.1 step 1).

Client mode, a 1000 ms transport lease, multicast and gossip scouting off, an explicit
endpoint. A Zenoh JSON5 file (such as ``agent-CAR.json5`` from ``pitwall secure init``) can be
the base: relative file names of certificates, keys and the user/password dictionary in it are
taken from the file's folder, as ``pitwall agent --zenoh-config`` takes them, so the folder works
from any directory.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import zenoh

from .errors import ConnectError

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
"""Where ``pitwall agent`` connects by default (protocol.md §1.1)."""
DEFAULT_LEASE_MS = 1000
"""The transport lease pitwall uses on both sides (protocol.md §1.1)."""

FILE_KEYS = (
    "transport/link/tls/root_ca_certificate",
    "transport/link/tls/listen_private_key",
    "transport/link/tls/listen_certificate",
    "transport/link/tls/connect_private_key",
    "transport/link/tls/connect_certificate",
    "transport/auth/usrpwd/dictionary_file",
    "transport/auth/pubkey/public_key_file",
    "transport/auth/pubkey/private_key_file",
    "transport/auth/pubkey/known_keys_file",
)
"""Configuration keys that name files: a relative name is taken from the config file's folder."""


def _get(config: zenoh.Config, key: str):
    try:
        return json.loads(config.get_json(key))
    except Exception:
        return None


def make_config(
    endpoint: str | None = None,
    zenoh_config: str | os.PathLike | None = None,
    lease_ms: int = DEFAULT_LEASE_MS,
) -> zenoh.Config:
    """The session's configuration: the file (if any) as the base, then client mode, the
    lease, scouting off, and ``endpoint`` as the one connect endpoint. Without ``endpoint`` the
    file's own connect endpoints are kept, or ``tcp/127.0.0.1:7447`` if it has none."""
    if zenoh_config is not None:
        path = Path(zenoh_config)
        try:
            text = path.read_text(encoding="utf-8")
        except OSError as e:
            raise ConnectError(f"--zenoh-config {path}: cannot read it: {e}") from None
        try:
            config = zenoh.Config.from_json5(text)
        except Exception as e:
            raise ConnectError(f"--zenoh-config {path}: not a valid Zenoh configuration: {e}") from None
        folder = path.absolute().parent
        for key in FILE_KEYS:
            name = _get(config, key)
            if isinstance(name, str) and name and not Path(name).is_absolute():
                config.insert_json5(key, json.dumps(str(folder / name)))
    else:
        config = zenoh.Config()
    config.insert_json5("mode", '"client"')
    if endpoint is not None:
        config.insert_json5("connect/endpoints", json.dumps([endpoint]))
    else:
        have = _get(config, "connect/endpoints")
        if isinstance(have, dict):
            have = have.get("client")
        if not have:
            config.insert_json5("connect/endpoints", json.dumps([DEFAULT_ENDPOINT]))
    config.insert_json5("scouting/multicast/enabled", "false")
    config.insert_json5("scouting/gossip/enabled", "false")
    config.insert_json5("transport/link/tx/lease", json.dumps(int(lease_ms)))
    return config


def open_session(config: zenoh.Config, timeout_s: float) -> zenoh.Session:
    """Opens the session, retrying with backoff (20 ms doubling to 500 ms) until ``timeout_s``:
    the router may not be up yet (protocol.md §3.1 step 1)."""
    deadline = time.monotonic() + timeout_s
    delay = 0.02
    while True:
        try:
            return zenoh.open(config)
        except Exception as e:  # zenoh.ZError
            last = e
        if time.monotonic() + delay > deadline:
            endpoints = _get(config, "connect/endpoints")
            raise ConnectError(
                f"cannot open a Zenoh session to {endpoints} within {timeout_s} s (last: {last}); "
                "is `pitwall server` running and listening there?"
            )
        time.sleep(delay)
        delay = min(delay * 2, 0.5)
