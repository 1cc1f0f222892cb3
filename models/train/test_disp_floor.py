"""Tests of `disp_floor` (dev only: python -m unittest models.train.test_disp_floor)."""

import unittest

import numpy as np

from .disp_floor import fit_floor


class DispFloorTest(unittest.TestCase):
    def test_the_floor_plane_is_found_and_an_object_on_it_is_not_floor(self):
        h, w = 120, 160
        yy, xx = np.mgrid[0:h, 0:w].astype(np.float64)
        d = 0.002 * xx + 0.3 * yy - 10.0  # a floor plane, nearer (larger d) lower down
        d[d < 1] = 0  # above the horizon: unknown
        box = (yy > 60) & (yy < 100) & (xx > 40) & (xx < 90)
        d[box] = 15.0  # a box face standing on the floor: constant disparity
        d[5:10, 5:10] = 0
        floor, plane = fit_floor(d, band=0.15, tol=1.5)
        self.assertAlmostEqual(plane[1], 0.3, places=3)
        self.assertFalse(floor[box & (np.abs(0.3 * yy - 25.0) > 2)].any())
        self.assertTrue(floor[(yy > 100) & ~box].all())
        self.assertFalse(floor[d == 0].any())


if __name__ == "__main__":
    unittest.main()
