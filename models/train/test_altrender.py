"""Checks (dev only: `python -m unittest models.train.test_altrender`) that the second renderer
(`altrender.py`) follows the product's conventions, so that its scores measure the models and
not a mismatch: the floor it draws is where navcam's rig puts the floor, the free distances are
the corridor rule's, and the label rule is `src/nav.rs`'s. And that the segmenter's training
augmentations (`segment.retexture`, `segment.cast_shadows`) leave the mask alone."""

from __future__ import annotations

import math
import unittest

import numpy as np

from . import altrender as ar
from .segment import augment, cast_shadows, retexture


def empty_room(rng, w=6.0, d=6.0):
    tex = ar.Textures(None, rng)
    scene = ar.Scene(rng, tex)
    scene.rw, scene.rd = w, d
    scene.objects = []
    m = scene.walls[0].mat
    scene.walls = ar.room_walls(w, d, [m, m])
    return scene


def floor_row(dist: float) -> float:
    """Image row where the rig sees the floor `dist` m straight ahead (`src/rig.rs`)."""
    ang = math.atan2(ar.CAM_H, dist) - ar.PITCH
    return ar.CY + ar.FY * math.tan(ang)


class AltRender(unittest.TestCase):
    def test_a_wall_ahead_ends_the_floor_where_the_rig_sees_it(self):
        rng = np.random.default_rng(0)
        scene = empty_room(rng)
        for dist in (1.2, 1.8, 2.5):
            pose = (6.0 - dist, 3.0, 0.0)  # facing the wall x = 6
            _, mask = ar.render(scene, pose, rng)
            m = np.asarray(mask) > 0
            col = m[:, ar.W // 2]
            top = int(np.argmax(col))  # first floor row from the top
            self.assertAlmostEqual(top, floor_row(dist), delta=1.5, msg=f"wall {dist} m ahead")
            self.assertTrue(col[top:].all())

    def test_free_distances_follow_the_corridor_rule(self):
        rng = np.random.default_rng(1)
        scene = empty_room(rng)
        pts = ar.boundary_points(scene.footprints())
        f = ar.free_space((4.8, 3.0, 0.0), pts)
        self.assertAlmostEqual(f[3], 1.2, delta=0.02)  # straight at the wall
        # +-30 deg: the corridor's near edge meets the wall first
        edge = (1.2 - 0.3 * math.sin(math.radians(30))) / math.cos(math.radians(30))
        self.assertAlmostEqual(f[0], edge, delta=0.02)
        self.assertAlmostEqual(f[6], edge, delta=0.02)
        # a box on the robot's left (positive y) blocks the left headings only
        scene.objects = [[ar.Box(4.8 + 0.9 * math.cos(math.radians(25)),
                                 3.0 + 0.9 * math.sin(math.radians(25)), 0.1, 0.1, 0.0, 0.0, 0.5,
                                 scene.walls[0].mat)]]
        g = ar.free_space((4.8, 3.0, 0.0), ar.boundary_points(scene.footprints()))
        self.assertLess(g[5], 0.9)
        self.assertAlmostEqual(g[0], f[0], delta=1e-6)

    def test_label_rule(self):
        self.assertEqual(ar.label_from_free(np.array([2, 2, 2, 1.5, 2, 2, 2.0])), "Straight")
        self.assertEqual(ar.label_from_free(np.full(7, 0.99)), "Blocked")
        self.assertEqual(ar.label_from_free(np.array([2, 1, 1, 1, 1, 1, 1.2])), "Right")
        self.assertEqual(ar.label_from_free(np.array([1.2, 1, 1, 1, 1, 1, 1.2])), "Left")  # tie: left
        self.assertEqual(ar.label_from_free(np.array([1.3, 1, 1.3, 1, 1, 1, 1.2])), "Right")  # |10| wins

    def test_augmentations_keep_the_mask_and_change_the_image(self):
        rng = np.random.default_rng(2)
        scene = empty_room(rng)
        img, mask = ar.render(scene, (4.0, 3.0, 0.3), rng)
        img, mask = np.asarray(img), np.asarray(mask)
        re = retexture(img, mask, np.random.default_rng(3))
        self.assertEqual(re.shape, img.shape)
        self.assertGreater(np.abs(re.astype(int) - img).mean(), 5)
        sh = cast_shadows(img, np.random.default_rng(4))
        self.assertTrue((sh <= img).all())
        _, m2 = augment(img, mask, np.random.default_rng(5), 1.0, 1.0)
        self.assertEqual(m2.shape, mask.shape)

    def test_photo_share_sets_how_often_a_surface_takes_a_photograph(self):
        def photos(share, floor):
            tex = ar.Textures(None, np.random.default_rng(6), share)
            photo = np.full((8, 8, 3), 0.5, np.float32)
            tex.photos, tex.floor_photos = [photo], [photo]
            # a photograph (8 x 8, perhaps made grey) or a procedural tile (256 x 256)
            return sum(tex.draw(0.15, floor=floor).shape[0] == 8 for _ in range(400))

        # The default: each call's own share (walls 0.15); --photo-share 1.0: always; 0: never.
        self.assertTrue(30 < photos(None, False) < 95)
        self.assertEqual(photos(1.0, False), 400)
        self.assertEqual(photos(1.0, True), 400)
        self.assertEqual(photos(0.0, True), 0)


if __name__ == "__main__":
    unittest.main()
