"""Checks (dev only: `python -m unittest models.train.test_preprocess`) that the Python
preprocessing reproduces the committed fixture that the Rust tests check navcam against, so
that training and inference feed the network identical inputs."""

from __future__ import annotations

import unittest
from pathlib import Path

import numpy as np

from .preprocess import centre_square, letterbox, load_gray, make_floor_white, mask_to_input_u8, resample_region_gray, vote_floor

FIXTURES = Path(__file__).resolve().parents[2] / "tests" / "data" / "classify" / "preprocess"


class Preprocess(unittest.TestCase):
    def test_fixture(self) -> None:
        for name in ("standin_320x240", "pattern_333x217"):
            got = mask_to_input_u8(load_gray(FIXTURES / f"{name}.png"))
            want = load_gray(FIXTURES / f"{name}.input101.png")
            self.assertEqual(got.shape, (101, 101))
            self.assertTrue(np.array_equal(got, want), name)
            got = mask_to_input_u8(load_gray(FIXTURES / f"{name}.png"), fit="letterbox")
            want = load_gray(FIXTURES / f"{name}.letterbox101.png")
            self.assertTrue(np.array_equal(got, want), f"{name} letterbox")

    def test_floor_black_masks_are_inverted(self) -> None:
        # The corridor of src/classify/polarity.rs's tests: floor in the lower half, a box on it.
        m = np.zeros((30, 40), np.uint8)
        m[15:] = 255
        m[10:22, 25:32] = 0
        got, floor = make_floor_white(255 - m)
        self.assertEqual(floor, "black")
        self.assertTrue(np.array_equal(got, m))
        got, floor = make_floor_white(m)
        self.assertEqual(floor, "white")
        self.assertTrue(np.array_equal(got, m))
        self.assertTrue(np.array_equal(make_floor_white(m, "black")[0], 255 - m))
        # No floor at all reads as no floor in either polarity.
        for wall in (np.zeros((10, 10), np.uint8), np.full((10, 10), 255, np.uint8)):
            self.assertEqual(int(make_floor_white(wall)[0].max()), 0)
        # Floor reaching the top (a steep, wide camera): told by the bottom tenth.
        hall = np.full((30, 40), 255, np.uint8)
        hall[0] = 0
        hall[1, :10] = 0
        self.assertEqual(make_floor_white(hall)[1], "white")
        self.assertEqual(make_floor_white(255 - hall)[1], "black")
        # The committed fixture: its top tenth has no floor, so it is floor white as it is.
        fixture = load_gray(FIXTURES / "standin_320x240.png")
        self.assertEqual(make_floor_white(fixture)[1], "white")
        self.assertEqual(make_floor_white(255 - fixture)[1], "black")

    def test_a_set_is_decided_by_majority(self) -> None:
        import tempfile

        from PIL import Image

        sim = sorted((FIXTURES.parent / "sim").glob("*/*.floor.png"))
        self.assertEqual(vote_floor(sim), "white")
        with tempfile.TemporaryDirectory() as d:
            black = []
            for i, p in enumerate(sim):
                out = Path(d) / f"{i}.png"
                Image.fromarray(255 - load_gray(p)).save(out)
                black.append(out)
            self.assertEqual(vote_floor(black), "black")
            self.assertEqual(vote_floor(black, "white"), "white")
            # One floor-white mask among floor-black ones is read as the set is.
            self.assertEqual(vote_floor(black + sim[:1]), "black")

    def test_letterbox_keeps_the_whole_frame(self) -> None:
        # The cases of src/classify's tests.
        self.assertEqual(letterbox(320, 240), (0, 12, 101, 76))
        self.assertEqual(letterbox(240, 320), (12, 0, 76, 101))
        m = np.zeros((240, 320), np.uint8)
        m[:, :8] = 255  # a floor strip at the left edge, outside the centre crop
        lb = mask_to_input_u8(m, fit="letterbox")
        self.assertTrue((lb[:12] == 0).all() and (lb[88:] == 0).all())
        self.assertTrue((lb[12:88, :2] > 0).all() and (lb[12:88, 3:] == 0).all())
        self.assertEqual(int(mask_to_input_u8(m).max()), 0)

    def test_matches_rust_unit_cases(self) -> None:
        # The cases of src/image.rs's tests.
        self.assertEqual(centre_square(320, 240), (40, 0, 240))
        self.assertEqual(centre_square(240, 320), (0, 40, 240))
        src = np.array([[0, 0, 200, 200], [0, 0, 200, 200]], np.uint8)
        self.assertEqual(resample_region_gray(src, (0, 0, 4, 2), 2, 1).tolist(), [[0, 200]])
        src = np.array([[30, 60, 90]], np.uint8)
        self.assertEqual(resample_region_gray(src, (0, 0, 3, 1), 2, 1).tolist(), [[45, 75]])
        src = np.array([[10, 20]], np.uint8)
        self.assertEqual(resample_region_gray(src, (0, 0, 2, 1), 4, 1).tolist(), [[10, 10, 20, 20]])


if __name__ == "__main__":
    unittest.main()
