"""Checks (dev only: `python -m unittest models.train.test_blendrender`) that the third renderer
(`blendrender.py`, Blender's Cycles) follows the product's conventions: its labels are the
corridor rule's, its poses keep the robot's clearance, and (where `blender` is installed; else
skipped) the floor it renders ends on the row where navcam's rig sees a wall's foot, with a rug
counted as floor."""

from __future__ import annotations

import math
import tempfile
import unittest
from pathlib import Path

import numpy as np
from PIL import Image

from . import altrender as ar
from . import blendrender as br


def floor_row(dist: float) -> float:
    """Image row (pixel centres at integers) where the rig sees the floor `dist` m ahead."""
    ang = math.atan2(br.CAM_H, dist) - math.radians(br.PITCH_DEG)
    return (br.H - 1) / 2 + br.FX * math.tan(ang)


PLAIN = {"kind": "plain", "c1": [0.7, 0.7, 0.7], "c2": [0, 0, 0], "scale": 1.0, "angle": 0.0,
         "rough": 0.8, "bump": 0.0, "detail": 0.0}


class BlendRender(unittest.TestCase):
    def test_labels_follow_the_rule_and_poses_keep_clearance(self):
        job, records = br.plan(24, seed=3, per_room=4)
        self.assertEqual([sum(r["label"] == c for r in records) for c in br.LABELS], [6, 6, 6, 6])
        ids = [f["id"] for room in job["rooms"] for f in room["frames"]]
        self.assertEqual(sorted(ids), list(range(24)))
        for r in records:
            self.assertEqual(r["label"], ar.label_from_free(np.array(r["f"])))
        for room in job["rooms"]:
            self.assertTrue(room["parts"])
            for f in room["frames"]:
                x, y, _ = f["pose"]
                self.assertTrue(0.3 < x < room["rw"] - 0.3 and 0.3 < y < room["rd"] - 0.3)

    @unittest.skipIf(br.blender_exe() is None, "no blender on PATH")
    def test_a_wall_ahead_ends_the_floor_where_the_rig_sees_it(self):
        walls = [br._box(3.0, -0.05, 3.1, 0.05, 0.0, 0.0, 2.6, 1), br._box(3.0, 6.05, 3.1, 0.05, 0.0, 0.0, 2.6, 1),
                 br._box(-0.05, 3.0, 0.05, 3.1, 0.0, 0.0, 2.6, 1), br._box(6.05, 3.0, 0.05, 3.1, 0.0, 0.0, 2.6, 1)]
        dists = (1.2, 1.8, 2.5)
        room = {"rw": 6.0, "rd": 6.0, "ceiling": 2.6, "floor": 0, "ceiling_mat": 1,
                "materials": [dict(PLAIN, c1=[0.3, 0.3, 0.8]), PLAIN, dict(PLAIN, c1=[0.8, 0.2, 0.2])],
                "parts": walls, "rugs": [{"c": [4.6, 3.0], "h": [0.2, 0.4], "yaw": 0.0, "m": 2}],
                "lights": [{"p": [3.0, 3.0, 2.55], "size": 1.0, "power": 300.0, "colour": [1, 1, 1]}],
                "world": 0.02, "look": "None",
                "frames": [{"id": i, "pose": [6.0 - d, 3.0, 0.0]} for i, d in enumerate(dists)]}
        with tempfile.TemporaryDirectory() as tmp:
            raw = Path(tmp)
            br.render_job({"rooms": [room]}, raw, threads=0, samples=4)
            for i, d in enumerate(dists):
                img = np.asarray(Image.open(raw / f"{i:05d}.png").convert("RGB"), dtype=np.float64)
                m = np.asarray(Image.open(raw / f"{i:05d}.mask.png").convert("L")) > 127
                col = m[:, br.W // 2]
                top = int(np.argmax(col))
                self.assertAlmostEqual(top, floor_row(d), delta=1.5, msg=f"wall {d} m ahead")
                self.assertTrue(col[top:].all(), "the rug ahead is floor")
                self.assertFalse(m[: top - 2].any(), "the wall is not floor")
                # the frame is lit and shows the wall above the floor's end
                self.assertGreater(img.std(), 5.0)
                self.assertGreater(img[top:].mean(), 10.0)


if __name__ == "__main__":
    unittest.main()
