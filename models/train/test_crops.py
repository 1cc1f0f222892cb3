"""Tests of `crops.py` (dev only: python -m unittest models.train.test_crops)."""

import unittest

from .crops import crop_boxes


class CropBoxesTest(unittest.TestCase):
    def test_boxes_are_4_3_inside_the_photo_and_distinct(self):
        for w, h, n in [(741, 500, 21), (640, 480, 19), (500, 741, 21)]:
            boxes = crop_boxes(w, h)
            self.assertEqual(len(boxes), n, (w, h))
            self.assertEqual(len(set(boxes)), n)
            for x0, y0, cw, ch in boxes:
                self.assertLessEqual(abs(cw / ch - 4 / 3), 0.01)
                self.assertTrue(0 <= x0 and x0 + cw <= w and 0 <= y0 and y0 + ch <= h)


if __name__ == "__main__":
    unittest.main()
