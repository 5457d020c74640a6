"""The innovation timing's coarse scan (mocap.fusion._innovation_timing) on block costs of a known shape."""
from __future__ import annotations

import numpy as np
import pytest

from mocap.fusion import coarse_line, coarse_scan


class _BlockCosts:
    """Per-block costs like the capped innovation sums: a parabola about each block's offset
    ``d0 + k tb`` that saturates ``sat`` s from it, beyond that flat with a ripple (the capped
    innovations' noise); one block flat everywhere (a block without strokes). Counts its runs."""

    def __init__(self, d0, k, duration=22.7, blocks=8, sat=1.5e-3, curvature=4e8):
        edges = np.linspace(-duration / 2, duration / 2, blocks + 1)
        self.t_block = 0.5 * (edges[1:] + edges[:-1])
        self.d = d0 + k * self.t_block
        self.sat, self.a = sat, curvature * np.linspace(0.5, 2.0, blocks)
        self.runs = 0

    def __call__(self, d0, k, centre=None):
        self.runs += 1
        e = d0 + k * self.t_block - self.d
        ripple = 40.0 * np.sin(7e3 * (d0 + k * self.t_block) * np.arange(1, len(e) + 1))
        c = 1000.0 + np.where(np.abs(e) < self.sat, self.a * e * e, self.a * self.sat ** 2 + ripple)
        c[2] = 1000.0 + 0.5 * ripple[2]              # no information in this block
        return c


def test_the_coarse_scan_follows_each_block_to_its_own_minimum_a_few_ms_out():
    # the left-forehand session of issue 19 (22.7 s, -200 ppm from its start): offsets 0.3 to 4.3 ms
    cost = _BlockCosts(2.27e-3, 200e-6)
    shifts, costs = coarse_scan(cost, np.zeros(2), 0.5e-3, 2, 6e-3, 0.03)
    assert shifts[0] == pytest.approx(-1e-3) and 4.2e-3 <= shifts[-1] <= 5.5e-3    # extended on the late side only
    x = coarse_line(cost, np.zeros(2), 0.5e-3, 2, 3, 6e-3)
    assert x[0] == pytest.approx(2.27e-3, abs=0.1e-3) and x[1] == pytest.approx(200e-6, abs=15e-6)
    # held to +-1 ms (the coarse rounds before the scan) the saturated blocks leave the slope far off
    narrow = coarse_line(_BlockCosts(2.27e-3, 200e-6), np.zeros(2), 0.5e-3, 2, 3, 1e-3)
    assert abs(narrow[1] - 200e-6) > 50e-6


@pytest.mark.parametrize("d0, k", [(-1.5e-3, -150e-6), (0.4e-3, 60e-6), (0.0, 0.0)])
def test_the_coarse_scan_goes_no_further_than_the_blocks_need(d0, k):
    cost = _BlockCosts(d0, k)
    shifts, _ = coarse_scan(cost, np.zeros(2), 0.5e-3, 2, 6e-3, 0.03)
    reach = np.abs(cost.d).max()
    assert shifts[-1] - shifts[0] <= 2 * 1e-3 + 2 * reach + 2 * 0.5e-3
    x = coarse_line(cost, np.zeros(2), 0.5e-3, 2, 3, 6e-3)
    assert x[0] == pytest.approx(d0, abs=0.1e-3) and x[1] == pytest.approx(k, abs=15e-6)
