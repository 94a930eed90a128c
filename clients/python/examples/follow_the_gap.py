#!/usr/bin/env python3
"""Follow the gap with a disparity extender, on the car's lidar scan and its own speed only.

    python follow_the_gap.py --race ID --car CAR --connect tcp/127.0.0.1:7447 \
        [--credential CAR=SECRET] [--zenoh-config agent-CAR.json5]

The car must carry a lidar (the scenario's ``[sensors.lidar]``): it reads no track and no
other car's state, only ``me.scan`` (protocol.md §10) and ``me.vx``. Each tick:

1. Disparities: where two neighbouring beams differ by more than ``disparity_m``, the nearer
   range is extended over the beams on the far side that the car's half-width (plus a margin)
   covers at that distance, so that no gap narrower than the car is aimed at and no corner is
   cut.
2. The target: the farthest range left within ``window_rad`` of the heading (ties to the one
   nearest straight ahead), steered at by pure pursuit of a point at most ``lookahead_m`` along
   that bearing, and never towards a side with something closer than ``side_m`` beside the car.
3. Speed: a target from the free distance straight ahead, lowered with the steering angle;
   duty: the steady-state duty for it plus a proportional correction.

Exits with the run loop's status (0 done, 3 server gone, 1 error).
"""

from __future__ import annotations

import math
import sys

import numpy as np

import pitwall_client as pc
from pitwall_client import cli

# The paper's vehicle (what the controller believes): wheelbase (m), drivetrain.
WHEELBASE = 0.178 + 0.147
CM1, CM2, CM3, CM4 = 20.0, 6.9281e-7, 3.9901, 0.66633
STEER_MAX = math.pi / 6
HALF_WIDTH = 0.125
"""Half the car's 0.25 m body (m)."""


class FollowTheGap:
    def __init__(self, disparity_m: float = 0.4, margin_m: float = 0.25,
                 window_rad: float = math.radians(90), lookahead_m: float = 2.0,
                 side_m: float = 0.3, v_min: float = 1.5, v_max: float = 5.0,
                 free_gain: float = 0.7, steer_slow: float = 1.2, speed_gain: float = 0.5) -> None:
        self.disparity, self.margin, self.window = disparity_m, margin_m, window_rad
        self.lookahead, self.side = lookahead_m, side_m
        self.v_min, self.v_max, self.free_gain, self.steer_slow = v_min, v_max, free_gain, steer_slow
        self.gain = speed_gain

    @staticmethod
    def steady_duty(v: float) -> float:
        return (CM3 + CM4 * v * v) / (CM1 - CM2 * v)

    def extend(self, r: np.ndarray, step: float) -> np.ndarray:
        """The ranges with every disparity's nearer side extended over the car's width."""
        out = r.copy()
        n = len(r)
        jumps = np.flatnonzero(np.abs(np.diff(r)) > self.disparity)
        for i in jumps:
            near = min(r[i], r[i + 1])
            width = math.atan2(HALF_WIDTH + self.margin, max(near, 1e-3))
            k = int(math.ceil(width / step))
            if r[i + 1] > r[i]:  # the far side is to the left (higher beams)
                lo, hi = i + 1, min(n, i + 1 + k)
            else:
                lo, hi = max(0, i - k + 1), i + 1
            np.minimum(out[lo:hi], near, out=out[lo:hi])
        return out

    def steer(self, scan: pc.Scan) -> tuple[float, float]:
        """(delta, the free distance straight ahead) from one scan."""
        r = np.asarray(scan.ranges, dtype=np.float64)
        a = scan.angles
        ext = self.extend(r, scan.angle_step_rad)
        ahead = np.abs(a) <= self.window
        cand = np.where(ahead, ext, -1.0)
        best = cand.max()
        ties = np.flatnonzero(cand >= best - 1e-3)
        i = int(ties[np.argmin(np.abs(a[ties]))])
        bearing = float(a[i])
        dist = min(float(ext[i]), self.lookahead)
        # The target point from the centre of gravity (the lidar sits mount_m ahead of it),
        # then pure pursuit: the arc through it from the car's heading.
        x, y = scan.mount_m + dist * math.cos(bearing), dist * math.sin(bearing)
        delta = math.atan2(2.0 * WHEELBASE * y, x * x + y * y)
        # Never turn into something right beside the car.
        left = (a > math.radians(60)) & (a < math.radians(120))
        right = (a < -math.radians(60)) & (a > -math.radians(120))
        if delta > 0 and left.any() and r[left].min() < self.side:
            delta = 0.0
        if delta < 0 and right.any() and r[right].min() < self.side:
            delta = 0.0
        front = np.abs(a) <= math.radians(5)
        free = float(r[front].min()) if front.any() else float(r.min())
        return min(max(delta, -STEER_MAX), STEER_MAX), free

    def __call__(self, tick: pc.Tick, me: pc.CarState, others: dict) -> tuple[float, float]:
        scan = me.scan
        if scan is None:
            raise pc.PitwallError(f"car {me.id} has no lidar scan: give the scenario a [sensors.lidar]")
        delta, free = self.steer(scan)
        v_ref = min(self.v_max, max(self.v_min, self.free_gain * free))
        v_ref = max(self.v_min, v_ref / (1.0 + self.steer_slow * abs(delta)))
        vx = max(me.vx, 0.0)
        d = self.steady_duty(v_ref) + self.gain * (v_ref - vx)
        return min(max(d, 0.0), 1.0), delta


def main() -> int:
    return cli.main(lambda args: FollowTheGap(), __doc__.splitlines()[0])


if __name__ == "__main__":
    sys.exit(main())
