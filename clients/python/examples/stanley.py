#!/usr/bin/env python3
"""A Stanley controller on the centre line with a curvature-aware speed planner, as a pitwall
agent.

    python stanley.py --race ID --car CAR --connect tcp/127.0.0.1:7447 \
        [--credential CAR=SECRET] [--zenoh-config agent-CAR.json5] [--v-max 4.0] [--a-lat 3.0]

Steering (front axle): delta = heading error + atan(k e / (k_soft + v)), e the front axle's
signed offset from the centre line. Speed: a profile planned once over the whole lap, the
lateral limit v <= sqrt(a_lat / |kappa|) then a backward pass that keeps braking within
a_brake (v_i^2 <= v_{i+1}^2 + 2 a_brake ds), so the car is slow before a bend, not in it.
Exits with the run loop's status (0 done, 3 server gone, 1 error).
"""

from __future__ import annotations

import math
import sys

import numpy as np

import pitwall_client as pc
from pitwall_client import cli

LF, LR = 0.178, 0.147
CM1, CM2, CM3, CM4 = 20.0, 6.9281e-7, 3.9901, 0.66633
STEER_MAX = math.pi / 6


def wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


class Stanley:
    def __init__(self, v_max: float = 4.0, a_lat: float = 3.0, a_brake: float = 2.0,
                 k: float = 1.5, k_soft: float = 1.0, speed_gain: float = 0.5) -> None:
        self.v_max, self.a_lat, self.a_brake = v_max, a_lat, a_brake
        self.k, self.k_soft, self.speed_gain = k, k_soft, speed_gain
        self.track: pc.Track | None = None

    def setup(self, race: pc.Race) -> None:
        tr = race.track
        self.track = tr
        kappa = np.abs(tr.curvature())
        v = np.minimum(self.v_max, np.sqrt(self.a_lat / np.maximum(kappa, 1e-9)))
        # Backward passes (twice round the loop, so the wrap at the finish line is covered).
        n = len(tr)
        for _ in range(2):
            for i in range(n - 1, -1, -1):
                v[i] = min(v[i], math.sqrt(v[(i + 1) % n] ** 2 + 2 * self.a_brake * tr.spacing))
        self.v_ref = v

    def __call__(self, tick: pc.Tick, me: pc.CarState, others: dict) -> tuple[float, float]:
        tr = self.track
        assert tr is not None
        fx, fy = me.px + LF * math.cos(me.phi), me.py + LF * math.sin(me.phi)
        p = tr.project(fx, fy)
        vx = max(me.vx, 0.0)
        # The offset is positive to the left: steer right (negative) to come back.
        delta = wrap(p.heading - me.phi) - math.atan2(self.k * p.offset, self.k_soft + vx)
        delta = min(max(delta, -STEER_MAX), STEER_MAX)
        v_ref = float(self.v_ref[p.index])
        d = (CM3 + CM4 * v_ref * v_ref) / (CM1 - CM2 * v_ref) + self.speed_gain * (v_ref - vx)
        return min(max(d, 0.0), 1.0), delta


def main() -> int:
    p = cli.parser(__doc__.splitlines()[0])
    p.add_argument("--v-max", type=float, default=4.0, help="top speed target (m/s)")
    p.add_argument("--a-lat", type=float, default=3.0, help="lateral acceleration allowed (m/s^2)")
    return cli.main(lambda a: Stanley(v_max=a.v_max, a_lat=a.a_lat), "", p)


if __name__ == "__main__":
    sys.exit(main())
