"""Tests of `segment.py`'s augmentation (dev only: python -m unittest models.train.test_segment)."""

import unittest

import numpy as np
import torch

from .segment import rand_conv


class RandConvTest(unittest.TestCase):
    def test_it_changes_the_content_and_keeps_the_letterbox_bars(self):
        rng = np.random.default_rng(0)
        x = torch.randn(3, 3, 96, 96)
        x[:, :, :12] = 0
        x[:, :, 84:] = 0
        y = rand_conv(x, 1.0, rng)
        self.assertTrue(torch.equal(y[:, :, :12], x[:, :, :12]))
        self.assertTrue(torch.equal(y[:, :, 84:], x[:, :, 84:]))
        self.assertGreater(float((y - x)[:, :, 12:84].abs().mean()), 0.01)
        self.assertTrue(torch.equal(rand_conv(x, 0.0, rng), x))



if __name__ == "__main__":
    unittest.main()
