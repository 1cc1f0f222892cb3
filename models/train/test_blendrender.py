"""Checks (dev only: `python -m unittest models.train.test_blendrender`) that the third renderer
(`blendrender.py`, Blender's Cycles) follows the product's conventions: its labels are the
corridor rule's, its poses keep the robot's clearance, and (where `blender` is installed; else
skipped) the floor it renders ends on the row where navcam's rig sees a wall's foot, with a rug
counted as floor, and its right view is the rig's right camera: a post 1 m ahead moves by the
disparity navcam's rig gives it, and rows stay rows."""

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


def walled_room(accent, frames, parts=(), rugs=()) -> dict:
    """A 6 x 6 m room of plain grey walls on a blue floor, lit by one ceiling light, with `parts`
    and `rugs` of material 2 (the colour `accent`), seen from `frames`."""
    walls = [br._box(3.0, -0.05, 3.1, 0.05, 0.0, 0.0, 2.6, 1), br._box(3.0, 6.05, 3.1, 0.05, 0.0, 0.0, 2.6, 1),
             br._box(-0.05, 3.0, 0.05, 3.1, 0.0, 0.0, 2.6, 1), br._box(6.05, 3.0, 0.05, 3.1, 0.0, 0.0, 2.6, 1)]
    return {"rw": 6.0, "rd": 6.0, "ceiling": 2.6, "floor": 0, "ceiling_mat": 1,
            "materials": [dict(PLAIN, c1=[0.3, 0.3, 0.8]), PLAIN, dict(PLAIN, c1=accent)],
            "parts": walls + list(parts), "rugs": list(rugs),
            "lights": [{"p": [3.0, 3.0, 2.55], "size": 1.0, "power": 300.0, "colour": [1, 1, 1]}],
            "world": 0.02, "look": "None", "frames": frames}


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
        dists = (1.2, 1.8, 2.5)
        room = walled_room([0.8, 0.2, 0.2], [{"id": i, "pose": [6.0 - d, 3.0, 0.0]} for i, d in enumerate(dists)],
                           rugs=[{"c": [4.6, 3.0], "h": [0.2, 0.4], "yaw": 0.0, "m": 2}])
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

    @unittest.skipIf(br.blender_exe() is None, "no blender on PATH")
    def test_the_right_view_is_the_rigs_right_camera(self):
        x0, face = 2.0, 1.0  # the post's front face 1 m ahead of the left camera
        post = br._box(x0 + face + 0.05, 3.0, 0.05, 0.08, 0.0, 0.0, 2.6, 2)
        room = walled_room([0.8, 0.1, 0.1], [{"id": 0, "pose": [x0, 3.0, 0.0]}], parts=[post])
        with tempfile.TemporaryDirectory() as tmp:
            raw = Path(tmp)
            br.render_job({"rooms": [room]}, raw, threads=0, samples=4, stereo=True)
            views = [np.asarray(Image.open(raw / f"00000{s}.png").convert("RGB"), dtype=np.float64)
                     for s in ("", ".right")]

            # Depth along the optical axis of the post's face seen on row v: face / (cos p - t sin p),
            # t = (v - cy) / fy; averaged over the centre rows, the disparity navcam's rig gives it.
            rows = np.arange(br.H // 2 - 6, br.H // 2 + 6)
            p, t = math.radians(br.PITCH_DEG), (rows - (br.H - 1) / 2) / br.FX
            want = float(np.mean(br.FX * br.BASELINE * (math.cos(p) - t * math.sin(p)) / face))
            centres = []
            for im in views:
                redness = (im[rows, :, 0] - im[rows, :, 2]).mean(axis=0)
                cols = np.nonzero(redness > redness.max() / 2)[0]
                self.assertGreater(len(cols), 20, "the post is in view")
                centres.append(cols.mean())
            self.assertAlmostEqual(centres[0] - centres[1], want, delta=0.75, msg="x_right = x_left - d")
            # Rectified: the floor meets the far wall on the same row in both views.
            col = br.W // 2 + 60
            ends = [int(np.argmax(im[:, col, 2] > 1.6 * im[:, col, 0])) for im in views]
            self.assertLessEqual(abs(ends[0] - ends[1]), 1, f"floor ends on rows {ends}")


if __name__ == "__main__":
    unittest.main()
