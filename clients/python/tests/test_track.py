"""The track built from the CSV as the server builds it (protocol.md §7.1), and the
projection against known points."""

from __future__ import annotations

import math

import numpy as np
import pytest

import pitwall_client as pc

from conftest import TRACKS


def square_csv(side: int = 10, w: float = 2.0) -> str:
    pts = [(x, 0) for x in range(side)] + [(side, y) for y in range(side)] + \
          [(side - x, side) for x in range(side)] + [(0, side - y) for y in range(side)]
    return "# x_m,y_m,w_tr_right_m,w_tr_left_m\n" + "".join(f"{x},{y},{w},{w}\n" for x, y in pts)


# The server's own figures for the paper's tracks (tracks/README.md, "What pitwall measures"):
# length after the seam is closed, samples, minimum radius and where.
@pytest.mark.parametrize("name, length, samples, r_min, s_at", [
    ("paper-track1", 110.43, 1104, 2.56, 107),
    ("paper-track2", 108.51, 1085, 2.52, 53),
    ("paper-track3", 104.56, 1046, 2.51, 64),
])
def test_the_paper_tracks_measure_what_the_server_measures(name, length, samples, r_min, s_at):
    t = pc.Track(name, (TRACKS / f"{name}.csv").read_text())
    assert len(t) == samples and t.centre.shape == (samples, 2)
    assert t.length == pytest.approx(length, abs=0.005)
    assert t.spacing == pytest.approx(t.length / samples)
    assert t.s[1] == pytest.approx(t.spacing) and t.s[-1] == pytest.approx(t.length - t.spacing)
    k = np.abs(t.curvature())
    assert 1 / k.max() == pytest.approx(r_min, abs=0.005)
    assert abs(t.s[int(np.argmax(k))] - s_at) < 1.0
    assert np.all(t.width_left == 2.0) and np.all(t.width_right == 2.0)
    assert tuple(t.centre[0]) == (0.0, 0.0)


def test_projection_of_known_points_on_a_square():
    t = pc.Track("square", square_csv())
    assert t.length == 40.0 and len(t) == 400
    cases = [  # (x, y) -> (s, offset): the loop runs anticlockwise from (0, 0) along +x
        ((5.0, -1.0), (5.0, -1.0)),
        ((5.0, 1.5), (5.0, 1.5)),
        ((2.25, 0.0), (2.25, 0.0)),
        ((10.5, 3.0), (13.0, -0.5)),
        ((9.0, 3.0), (13.0, 1.0)),
        ((4.0, 11.0), (26.0, -1.0)),
        ((0.3, 7.0), (33.0, 0.3)),
    ]
    for (x, y), (s, off) in cases:
        p = t.project(x, y)
        assert p.s == pytest.approx(s, abs=1e-9), (x, y, p)
        assert p.offset == pytest.approx(off, abs=1e-9), (x, y, p)
        assert np.hypot(*(t.centre[p.index] - (x, y))) == pytest.approx(abs(off), abs=0.051)


def test_a_sample_offset_along_its_normal_projects_back_onto_it():
    t = pc.Track("paper-track3", (TRACKS / "paper-track3.csv").read_text())
    for i in (0, 17, 300, 640, 1045):
        h = t.heading[i]
        for off in (-1.2, 0.0, 0.7):
            x, y = t.centre[i] + off * np.array([-math.sin(h), math.cos(h)])
            p = t.project(x, y)
            assert p.index == i
            assert p.s == pytest.approx(t.s[i], abs=1e-9)
            assert p.offset == pytest.approx(off, abs=0.01)


def test_a_bad_csv_names_the_line():
    with pytest.raises(pc.TrackError, match="line 3: expected 4 comma-separated fields"):
        pc.Track("bad", "# x_m,y_m,w_tr_right_m,w_tr_left_m\n0,0,1,1\n1,0,1\n")
    with pytest.raises(pc.TrackError, match="at least 4 distinct points"):
        pc.Track("bad", "0,0,1,1\n1,0,1,1\n")
