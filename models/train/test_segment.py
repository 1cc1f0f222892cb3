"""Tests of `segment.py`'s augmentation (dev only: python -m unittest models.train.test_segment)."""

import json
import math
import tempfile
import unittest
from pathlib import Path

import numpy as np
import torch

from .segment import SegEnsemble, _floor_xy, _is_float_node, data_arg, rand_conv, sample_cameras
from .segnet import FloorSegNet


class DataArgTest(unittest.TestCase):
    def test_a_repeat_follows_the_last_at_sign(self):
        self.assertEqual(data_arg("/work/data/train-p"), (Path("/work/data/train-p"), 1))
        self.assertEqual(data_arg("/work/data/blend-tr/s101@3"), (Path("/work/data/blend-tr/s101"), 3))
        self.assertEqual(data_arg("/tmp/a@b/set"), (Path("/tmp/a@b/set"), 1))
        for bad in ("/d@0", "/d@x", "/d@-2", "/d@"):
            with self.assertRaises(ValueError, msg=bad):
                data_arg(bad)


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


class CameraTest(unittest.TestCase):
    def test_floor_points_follow_the_samples_camera(self):
        # The pixel on the optical axis sees the floor at height / tan(pitch) ahead; one row
        # further down it sees nearer. The rig (None) is 0.95 m at 25 degrees.
        for cam, height, pitch in [(None, 0.95, 25.0), ((1.2, 35.0, 70.0), 1.2, 35.0), ((0.5, 10.0, 61.0), 0.5, 10.0)]:
            xy = _floor_xy(320, 240, cam)
            want = height / math.tan(math.radians(pitch))
            self.assertAlmostEqual(float(xy[119:121, 159:161, 0].mean()), want, delta=0.01 * want)
            self.assertLess(xy[200, 160, 0], xy[120, 160, 0])
        self.assertTrue(np.isnan(_floor_xy(320, 240, (0.5, 10.0, 61.0))[0, 160, 0]))  # sky

    def test_cameras_are_read_from_labels(self):
        with tempfile.TemporaryDirectory() as d:
            root = Path(d)
            cam = {"width": 320, "height": 240, "fx": 160 / math.tan(math.radians(35)),
                   "height_m": 1.2, "pitch_deg": 35.0}
            rig = dict(cam, fx=160 / math.tan(math.radians(30.5)), height_m=0.95, pitch_deg=25.0)
            lines = [{"left": "Left/0000.left.png", "camera": cam},
                     {"left": "Left/0001.left.png", "camera": rig}]
            (root / "labels.jsonl").write_text("\n".join(json.dumps(r) for r in lines) + "\n")
            pairs = [(root / f"Left/000{i}.left.png", root / f"Left/000{i}.floor.png") for i in range(3)]
            self.assertEqual(sample_cameras(root, pairs), [(1.2, 35.0, 70.0), None, None])


class EnsembleTest(unittest.TestCase):
    def test_the_ensemble_is_the_mean_of_its_members_logits(self):
        torch.manual_seed(0)
        a, b = (FloorSegNet(blocks=5, skip=3, width=16, pretrained=False).eval() for _ in range(2))
        x = torch.randn(2, 3, 96, 96)
        with torch.no_grad():
            za, zb = a.logits(x), b.logits(x)
            self.assertGreater(float((za - zb).abs().mean()), 1e-3)  # two different members
            got = SegEnsemble([a, b]).eval()(x)
            torch.testing.assert_close(got, torch.sigmoid((za + zb) / 2))
            torch.testing.assert_close(SegEnsemble([a]).eval()(x), torch.sigmoid(za))

    def test_float_nodes_name_every_members_copy(self):
        wanted = ["/conv_stem/Conv", "/blocks.0/project_conv/Conv"]
        self.assertTrue(_is_float_node("/conv_stem/Conv", wanted))
        self.assertTrue(_is_float_node("/conv_stem_1/Conv", wanted))
        self.assertTrue(_is_float_node("/blocks.0/project_conv_2/Conv", wanted))
        self.assertFalse(_is_float_node("/blocks.0/depthwise_conv_1/Conv", wanted))
        self.assertFalse(_is_float_node("/blocks.1/project_conv/Conv", wanted))


if __name__ == "__main__":
    unittest.main()
