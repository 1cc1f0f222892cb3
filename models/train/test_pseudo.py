"""Checks (dev only: `python -m unittest models.train.test_pseudo`) that stereo pseudo-labels
enter the segmenter's loss as intended: unknown (128) pixels carry no weight, known pixels give
the floor share of the known part of each output cell."""

from __future__ import annotations

import unittest

import numpy as np

from .segment import make_batch


def pseudo_mask(label: np.ndarray) -> np.ndarray:
    return np.stack([np.where(label == 255, 255, 0), np.where(label == 128, 0, 255)], -1).astype(np.uint8)


class PseudoBatch(unittest.TestCase):
    def test_unknown_pixels_are_ignored_and_known_ones_are_targets(self):
        h, w, side = 240, 320, 96
        label = np.full((h, w), 128, np.uint8)
        label[180:, :] = 255  # near floor known
        label[:60, :] = 0  # top known not floor
        rgb = np.zeros((1, h, w, 3), np.uint8)
        m = pseudo_mask(label)[None]
        grid = 24
        _, y, v = make_batch(rgb, m, [((rgb, m), 0)], side, grid, np.random.default_rng(0), False)
        y, v = y[0, 0].numpy(), v[0, 0].numpy()
        # The letterbox puts the 320x240 frame in rows 12..84 of 96: grid rows 3..20.
        self.assertTrue(np.all(v[:3] == 0) and np.all(v[21:] == 0))
        # The unknown middle band has no weight; known bands have full weight.
        self.assertTrue(np.all(v[9:14] == 0))
        self.assertTrue(np.all(v[17:21] > 0.99) and np.all(v[3:6] > 0.99))
        self.assertTrue(np.allclose(y[17:21], 1.0) and np.allclose(y[3:6], 0.0))

    def test_simulator_masks_keep_full_weight(self):
        h, w = 240, 320
        rgb = np.zeros((1, h, w, 3), np.uint8)
        mask = np.zeros((1, h, w), np.uint8)
        mask[0, 120:] = 255
        _, y, v = make_batch(rgb, mask, [0], 96, 24, np.random.default_rng(0), False)
        y, v = y[0, 0].numpy(), v[0, 0].numpy()
        self.assertTrue(np.all(v[3:21] > 0.99))
        self.assertAlmostEqual(float(y[20].mean()), 1.0)


if __name__ == "__main__":
    unittest.main()
