#!/usr/bin/env python3
"""Pure pursuit of the centre line with a curvature speed profile, as a pitwall agent.

    python pure_pursuit.py --race ID --car CAR --connect tcp/127.0.0.1:7447 \
        [--credential CAR=SECRET] [--zenoh-config agent-CAR.json5]

Steering: the arc from the rear axle through the centre-line point a lookahead ahead,
delta = atan(2 L sin(alpha) / l). Speed: v_ref = min(v_max, sqrt(a_lat / max|kappa|)) over a
preview window ahead; duty: the steady-state duty for v_ref plus a proportional correction.
Exits with the run loop's status (0 done, 3 server gone, 1 error).
"""

from __future__ import annotations

import math
import sys

import numpy as np

import pitwall_client as pc
from pitwall_client import cli

# The paper's vehicle (what the controller believes): axle distances (m), drivetrain.
LF, LR = 0.178, 0.147
CM1, CM2, CM3, CM4 = 20.0, 6.9281e-7, 3.9901, 0.66633
STEER_MAX = math.pi / 6


class PurePursuit:
    def __init__(self, lookahead_min_m: float = 1.0, lookahead_gain_s: float = 0.15,
                 lookahead_max_m: float = 2.5, v_max: float = 4.5, a_lat_max: float = 3.5,
                 preview_m: float = 4.0, speed_gain: float = 0.5) -> None:
        self.lmin, self.lgain, self.lmax = lookahead_min_m, lookahead_gain_s, lookahead_max_m
        self.v_max, self.a_lat, self.preview, self.gain = v_max, a_lat_max, preview_m, speed_gain
        self.track: pc.Track | None = None

    def setup(self, race: pc.Race) -> None:
        """Called by pc.run once connected: the track is known, precompute the speed profile."""
        tr = race.track
        self.track = tr
        kappa = np.abs(tr.curvature())
        v_bend = np.minimum(self.v_max, np.sqrt(self.a_lat / np.maximum(kappa, 1e-9)))
        # The slowest bend within the preview window ahead of each sample.
        n = max(1, int(round(self.preview / tr.spacing)))
        idx = (np.arange(len(tr))[:, None] + np.arange(n + 1)[None, :]) % len(tr)
        self.v_ref = v_bend[idx].min(axis=1)

    @staticmethod
    def steady_duty(v: float) -> float:
        return (CM3 + CM4 * v * v) / (CM1 - CM2 * v)

    def __call__(self, tick: pc.Tick, me: pc.CarState, others: dict) -> tuple[float, float]:
        tr = self.track
        assert tr is not None
        c, s = math.cos(me.phi), math.sin(me.phi)
        rx, ry = me.px - LR * c, me.py - LR * s
        proj = tr.project(rx, ry)
        vx = max(me.vx, 0.0)
        look = min(max(self.lmin + self.lgain * vx, self.lmin), self.lmax)
        tx, ty = tr.point_at(proj.s + look)
        dx, dy = tx - rx, ty - ry
        dist = math.hypot(dx, dy)
        alpha = math.atan2(dy, dx) - me.phi
        delta = math.atan2(2.0 * (LF + LR) * math.sin(alpha), max(dist, 1e-6))
        delta = min(max(delta, -STEER_MAX), STEER_MAX)
        v_ref = float(self.v_ref[proj.index])
        d = self.steady_duty(v_ref) + self.gain * (v_ref - vx)
        return min(max(d, 0.0), 1.0), delta


def main() -> int:
    return cli.main(lambda args: PurePursuit(), __doc__.splitlines()[0])


if __name__ == "__main__":
    sys.exit(main())
