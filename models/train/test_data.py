"""Dev-only checks of the loaders, the split and the augmentation
(`python -m unittest models.train.test_data`)."""

from __future__ import annotations

import json
import tempfile
import unittest
from pathlib import Path

import numpy as np
import torch
from PIL import Image

from . import augment, datasets
from .classifier import split


def write_mask(p: Path, arr: np.ndarray) -> None:
    p.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(arr.astype(np.uint8), mode="L").save(p)


class Loaders(unittest.TestCase):
    def test_class_folders(self) -> None:
        with tempfile.TemporaryDirectory() as d:
            d = Path(d)
            m = np.zeros((240, 320))
            write_mask(d / "Left" / "0001.floor.png", m)
            write_mask(d / "Left" / "0001.left.png", m)
            write_mask(d / "Left" / "0002.left.png", m)  # no mask: skipped and counted
            write_mask(d / "Blocked" / "0003.floor.png", m)
            write_mask(d / "Right" / "photo.png", m)
            rep = datasets.load_class_folders(d)
            self.assertEqual([(s.mask.name, s.label) for s in rep.samples], [("0001.floor.png", 0), ("0003.floor.png", 3)])
            self.assertEqual(sum(rep.skipped.values()), 1)
            plain = datasets.load_class_folders(d, masks="plain")
            self.assertEqual([s.mask.name for s in plain.samples], ["photo.png"])

    def test_masks_beside_photographs_and_folders_in_any_case(self) -> None:
        with tempfile.TemporaryDirectory() as d:
            d = Path(d)
            m = np.zeros((240, 320))
            write_mask(d / "left" / "a.png", m)
            write_mask(d / "left" / "a_mask.png", m)
            write_mask(d / "STRAIGHT" / "b.left.png", m)
            write_mask(d / "STRAIGHT" / "b.left.mask.png", m)
            write_mask(d / "STRAIGHT" / "c.jpg", m)
            write_mask(d / "STRAIGHT" / "c-mask.png", m)
            self.assertTrue(datasets.is_class_folders(d))
            rep = datasets.load_class_folders(d)
            self.assertEqual(
                [(s.mask.name, s.label) for s in rep.samples],
                [("a_mask.png", 0), ("b.left.mask.png", 1), ("c-mask.png", 1)],
            )
            self.assertEqual(sum(rep.skipped.values()), 0)
            plain = datasets.load_class_folders(d, masks="plain")
            self.assertEqual([s.mask.name for s in plain.samples], ["a.png", "c.jpg"])

    def test_sim_dataset_groups_by_world(self) -> None:
        with tempfile.TemporaryDirectory() as d:
            d = Path(d)
            m = np.zeros((240, 320))
            recs = [("Left", 0, 7), ("Straight", 1, 7), ("Left", 2, 9), ("Blocked", 3, 9)]
            for label, i, _ in recs:
                write_mask(d / label / f"{i:04}.floor.png", m)
            lines = [json.dumps({"id": i, "label": l, "world_seed": w, "floor": f"{l}/{i:04}.floor.png"}) for l, i, w in recs]
            # A torn last line (the generator still writing): sample 3 falls back to its own group.
            (d / "labels.jsonl").write_text("\n".join(lines[:3]) + "\n" + lines[3][:20])
            groups = {s.mask.name: s.group for s in datasets.load_class_folders(d).samples}
            self.assertEqual(groups["0000.floor.png"], groups["0001.floor.png"])
            self.assertNotEqual(groups["0000.floor.png"], groups["0002.floor.png"])
            self.assertEqual(len(set(groups.values())), 3)

    def test_sim_dataset_free_distances(self) -> None:
        with tempfile.TemporaryDirectory() as d:
            d = Path(d)
            m = np.zeros((240, 320))
            f = [0.5, 0.6, 0.7, 0.8, 0.9, 1.0, 2.0]
            write_mask(d / "Left" / "0000.floor.png", m)
            write_mask(d / "Left" / "0001.floor.png", m)
            lines = [
                json.dumps({"id": 0, "label": "Left", "world_seed": 3, "f": f, "floor": "Left/0000.floor.png"}),
                json.dumps({"id": 1, "label": "Left", "world_seed": 3, "f": [1.0], "floor": "Left/0001.floor.png"}),
            ]
            (d / "labels.jsonl").write_text("\n".join(lines) + "\n")
            free = {s.mask.name: s.free for s in datasets.load_class_folders(d).samples}
            self.assertEqual(free["0000.floor.png"], tuple(f))
            self.assertIsNone(free["0001.floor.png"])  # not seven values: no target


    def test_session(self) -> None:
        with tempfile.TemporaryDirectory() as d:
            d = Path(d)
            (d / "session.toml").write_text('source = "sim"\n')
            lines = [
                {"seq": 0, "label": "Left", "left": "left/000000.png", "floor": "truth/000000.floor.png"},
                {"seq": 1, "label": "Discard", "floor": "truth/000001.floor.png"},
                {"seq": 2, "left": "left/000002.png"},
                {"seq": 3, "label": "Straight", "left": "left/000003.png"},
                {"seq": 60, "label": "right", "ground_truth": {"floor": "truth/000060.floor.png"}},
            ]
            text = "\n".join(json.dumps(l) for l in lines) + '\n{"seq": 61, "lab'
            (d / "frames.jsonl").write_text(text)
            rep = datasets.load_session(d)
            self.assertEqual([(s.mask.name, s.label) for s in rep.samples], [("000000.floor.png", 0), ("000060.floor.png", 2)])
            self.assertEqual(rep.skipped, {"frame without a label": 2, "frame without a floor mask": 1, "torn last line": 1})
            self.assertNotEqual(rep.samples[0].group, rep.samples[1].group)

    def test_split_keeps_groups_together(self) -> None:
        samples = [datasets.Sample(Path(f"{i}.png"), i % 2, f"g{i // 10}") for i in range(200)]
        train, val = split(samples, 0.2, seed=3)
        self.assertEqual(len(train) + len(val), 200)
        self.assertFalse({s.group for s in train} & {s.group for s in val})
        self.assertAlmostEqual(len(val) / 200, 0.2, delta=0.06)


class Augmentation(unittest.TestCase):
    def test_flip_swaps_left_and_right(self) -> None:
        x = torch.zeros(64, 1, 8, 8)
        x[:, :, :, :2] = 1.0  # floor on the left
        y = torch.tensor([0, 1, 2, 3] * 16)
        cfg = augment.AugmentConfig(rotation_deg=0, width_shift=0, height_shift=0, shear_deg=0, flip=True)
        xa, ya = augment.augment(x, y, cfg, torch.Generator().manual_seed(1))
        flipped = xa[:, 0, 0, -1] == 1.0
        self.assertTrue(0 < int(flipped.sum()) < 64)
        want = torch.where(flipped, torch.tensor([2, 1, 0, 3] * 16), y)
        self.assertTrue(torch.equal(ya, want))

    def test_shift_moves_content_and_fills_with_edges(self) -> None:
        x = torch.zeros(1, 1, 101, 101)
        x[..., 50, 50] = 1.0
        cfg = augment.AugmentConfig(rotation_deg=0, width_shift=0.2, height_shift=0, shear_deg=0, flip=False)
        xa, _ = augment.augment(x, torch.tensor([1]), cfg, torch.Generator().manual_seed(0))
        col = int(xa[0, 0].sum(0).argmax())
        self.assertLessEqual(abs(col - 50), 21)
        self.assertAlmostEqual(float(xa.sum()), 1.0, delta=0.05)


if __name__ == "__main__":
    unittest.main()
