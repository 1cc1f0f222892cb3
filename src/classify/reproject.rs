//! Floor masks from a camera other than the product's, redrawn as the product's camera would
//! have seen the same floor.
//!
//! The classifier, the geometry and the fusion all read a mask as the product's camera sees the
//! floor (0.95 m up, pitched 25 deg down, 61 deg wide): a row of the mask is a distance ahead.
//! Masks recorded by another camera (another robot, another renderer: `--camera
//! height=M,pitch=DEG,hfov=DEG`) put the same floor on other rows and columns. The floor is a
//! plane, so a floor pixel of one camera maps to a floor pixel of the other exactly
//! ([`FloorWarp`]): for each pixel of the product's view, the floor point its ray meets is
//! projected into the data's camera and its mask value taken there (nearest pixel). Rows above
//! the product's horizon are not floor; floor points outside the data's view take the nearest
//! edge pixel (carried out, as [`super::layout`] does for crops). What stands on the floor is
//! only approximated: a taller camera sees over low obstacles, so the floor behind them, hidden
//! from the product's camera, is drawn as floor.
//!
//! The warp's lookup table is built once per source size and reused; [`FloorWarp::warp`] does
//! not allocate.

use crate::image::Gray;
use crate::rig::{CameraSpec, Rig};

/// Lookup-table entry of a pixel above the product's horizon (not floor).
const ABOVE_HORIZON: u32 = u32::MAX;

/// Redraws masks of the camera `from` as the rig `to` sees the floor.
pub struct FloorWarp {
    /// The data's camera, at any size of its frame (scaled to each source's).
    from: Rig,
    to: Rig,
    /// The source size the table is built for.
    source: (usize, usize),
    /// For each pixel of `to`, the index of the source pixel it takes, or [`ABOVE_HORIZON`].
    table: Vec<u32>,
    out: Gray,
}

impl FloorWarp {
    /// A warp from masks of camera `from` (any size of its 4:3 frame) to `to`'s frame.
    pub fn new(from: CameraSpec, to: &Rig) -> FloorWarp {
        FloorWarp::between(&from.rig(to.width, to.height), to)
    }

    /// A warp from masks of the rig `from` (at any size of its frame: its intrinsics are scaled
    /// to the mask's) to `to`'s frame.
    pub fn between(from: &Rig, to: &Rig) -> FloorWarp {
        let n = to.width as usize * to.height as usize;
        FloorWarp {
            from: from.clone(),
            to: to.clone(),
            source: (0, 0),
            table: vec![ABOVE_HORIZON; n],
            out: Gray::new(to.width as usize, to.height as usize),
        }
    }

    /// `mask` (the camera's whole frame) as the rig's camera would see the floor.
    pub fn warp(&mut self, mask: &Gray) -> &Gray {
        if mask.size() != self.source {
            self.build(mask.size());
        }
        let src = mask.data();
        for (o, &i) in self.out.data_mut().iter_mut().zip(&self.table) {
            *o = if i == ABOVE_HORIZON {
                0
            } else {
                src[i as usize]
            };
        }
        &self.out
    }

    fn build(&mut self, (w, h): (usize, usize)) {
        self.source = (w, h);
        if w == 0 || h == 0 {
            self.table.fill(ABOVE_HORIZON);
            return;
        }
        let from = self.from.scaled_to(w as u32, h as u32);
        let tw = self.to.width as usize;
        for (k, slot) in self.table.iter_mut().enumerate() {
            let (u, v) = ((k % tw) as f64, (k / tw) as f64);
            *slot = self
                .to
                .floor_point(u, v)
                .and_then(|(x, y)| from.project([x, y, 0.0]))
                .map_or(ABOVE_HORIZON, |(us, vs, _)| {
                    let us = us.round().clamp(0.0, (w - 1) as f64) as usize;
                    let vs = vs.round().clamp(0.0, (h - 1) as f64) as usize;
                    (vs * w + us) as u32
                });
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The mask camera `cam` sees of a floor free within `free_m` ahead and `half_width_m` to
    /// each side (a corridor ending in a wall), at 320x240.
    fn corridor(cam: &Rig, free_m: f64, half_width_m: f64) -> Gray {
        let mut m = Gray::new(cam.width as usize, cam.height as usize);
        for v in 0..cam.height as usize {
            for u in 0..cam.width as usize {
                if let Some((x, y)) = cam.floor_point(u as f64, v as f64)
                    && x < free_m
                    && y.abs() < half_width_m
                {
                    m.row_mut(v)[u] = 255;
                }
            }
        }
        m
    }

    fn iou(a: &Gray, b: &Gray) -> f64 {
        let (mut inter, mut union) = (0, 0);
        for (&x, &y) in a.data().iter().zip(b.data()) {
            inter += usize::from(x >= 128 && y >= 128);
            union += usize::from(x >= 128 || y >= 128);
        }
        inter as f64 / union.max(1) as f64
    }

    #[test]
    fn a_taller_wider_cameras_floor_lands_where_the_products_camera_sees_it() {
        let product = Rig::default();
        let other: CameraSpec = "height=1.25,pitch=38,hfov=75".parse().unwrap();
        let mut warp = FloorWarp::new(other, &product);
        for (free, half) in [(2.5, 0.6), (1.2, 1.5), (4.0, 0.4)] {
            let seen = corridor(&other.rig(320, 240), free, half);
            let want = corridor(&product, free, half);
            let warped = iou(warp.warp(&seen), &want);
            let as_is = iou(&seen, &want);
            assert!(warped > 0.97, "{free} m: IoU {warped}");
            assert!(as_is < 0.8, "{free} m: as it is {as_is}");
        }
        // Another source size is the same frame at another scale.
        let seen = corridor(&other.rig(640, 480), 2.5, 0.6);
        let warped = iou(warp.warp(&seen), &corridor(&product, 2.5, 0.6));
        assert!(warped > 0.97, "640x480: IoU {warped}");
    }

    #[test]
    fn the_products_own_camera_maps_to_itself() {
        let product = Rig::default();
        let mut warp = FloorWarp::new(CameraSpec::default(), &product);
        let m = corridor(&product, 2.0, 0.5);
        let out = warp.warp(&m).clone();
        // Every floor pixel stays (rows above the horizon are none here).
        assert_eq!(out, m);
    }

    #[test]
    fn floor_outside_the_datas_view_carries_its_edge_out() {
        // A camera pitched far down sees only the near floor (0.9 m and nearer), all of it
        // free: the product's view, which sees up to 54 m, reads that free floor on to the far
        // distances.
        let product = Rig::default();
        let down: CameraSpec = "pitch=70".parse().unwrap();
        let all = Gray::filled(320, 240, 255);
        let mut warp = FloorWarp::new(down, &product);
        let out = warp.warp(&all);
        assert!(out.data().iter().all(|&v| v == 255));
        // A wall across the data's top rows (beyond ~0.9 m; the product's bottom row sees the
        // floor 0.83 m ahead, the data's row ~14) is carried out as a wall beyond it.
        let mut wall = all.clone();
        for y in 0..5 {
            wall.row_mut(y).fill(0);
        }
        let out = warp.warp(&wall);
        assert!(out.row(0).iter().all(|&v| v == 0));
        assert!(out.row(239).iter().all(|&v| v == 255));
    }
}
