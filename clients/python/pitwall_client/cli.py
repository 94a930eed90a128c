"""The command line the example agents share, as close to ``pitwall agent``'s as it makes
sense: ``--race ID --car CAR --connect ENDPOINT [--credential CAR=SECRET] [--zenoh-config FILE]``.
Credentials may also come in ``PITWALL_CREDENTIALS``, one ``CAR=SECRET`` per line."""

from __future__ import annotations

import argparse
import logging
import os
from typing import Callable

from .client import Controller, run


def parser(description: str) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=description)
    p.add_argument("--race", required=True, help="the race id the server runs")
    p.add_argument("--car", required=True, help="the car to drive")
    p.add_argument("--connect", default=None, metavar="ENDPOINT",
                   help="the server's endpoint (default tcp/127.0.0.1:7447, or the config file's)")
    p.add_argument("--credential", action="append", default=[], metavar="CAR=SECRET",
                   help="the car's credential, if the scenario gives it one (repeatable)")
    p.add_argument("--zenoh-config", default=None, metavar="FILE",
                   help="a Zenoh JSON5 file as the base, e.g. agent-CAR.json5 from `pitwall secure init`")
    p.add_argument("--connect-timeout-s", type=float, default=30.0,
                   help="how long to try to reach the server (s)")
    p.add_argument("--lease-ms", type=int, default=1000, help="transport lease (ms)")
    p.add_argument("-v", "--verbose", action="store_true", help="log at info level")
    return p


def credential_for(car: str, given: list[str]) -> str:
    """The secret for ``car`` from ``--credential CAR=SECRET`` flags, else PITWALL_CREDENTIALS."""
    lines = list(given) + os.environ.get("PITWALL_CREDENTIALS", "").splitlines()
    for item in lines:
        name, sep, secret = item.strip().partition("=")
        if sep and name == car:
            return secret
    return ""


def main(make: Callable[[argparse.Namespace], Controller], description: str,
         p: argparse.ArgumentParser | None = None) -> int:
    """Parses the command line, builds the controller with ``make(args)`` and runs it; returns
    the run loop's exit status."""
    p = p or parser(description)
    args = p.parse_args()
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING,
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    return run(make(args), race=args.race, car=args.car, endpoint=args.connect,
               credential=credential_for(args.car, args.credential), zenoh_config=args.zenoh_config,
               timeout_s=args.connect_timeout_s, lease_ms=args.lease_ms)
