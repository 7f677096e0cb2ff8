//! Generic parry ray casting: the reference image for the fast renderer.
//! One ray per pixel from the eye, cast against every box as a parry
//! `Cuboid` and against the floor as a `HalfSpace` (solid: a ray starting
//! inside a shape hits it at time 0, i.e. no return). parry 0.31 math is f32.

use super::{box_frame, DepthCamera};
use crate::geom::{DepthFrame, SceneBox, MASK_NONE};
use rapier3d::parry::math::{Pose, Vector};
use rapier3d::parry::query::{Ray, RayCast};
use rapier3d::parry::shape::{Cuboid, HalfSpace};

pub(super) fn render(cam: &DepthCamera, boxes: &[SceneBox]) -> DepthFrame {
    let intr = *cam.intrinsics();
    let cfg = cam.config();
    // Boxes as parry cuboids; each ray is moved into the box's frame in f64
    // before parry's f32 cast, so that f32 rounding enters once, not via an
    // f32 pose as well.
    let shapes: Vec<(Cuboid, nalgebra::Matrix3<f64>, nalgebra::Vector3<f64>, u16)> = boxes
        .iter()
        .filter_map(|b| {
            let (r, t, h) = box_frame(b)?;
            let cub = Cuboid::new(Vector::new(h.x as f32, h.y as f32, h.z as f32));
            Some((cub, r.transpose(), t, b.mask_id))
        })
        .collect();
    let floor = HalfSpace::new(Vector::Z);
    let eye = cam.eye();
    let origin = Vector::new(eye.x as f32, eye.y as f32, eye.z as f32);
    let n = intr.width * intr.height;
    let mut depth_m = vec![0.0f32; n];
    let mut mask = vec![MASK_NONE; n];
    for v in 0..intr.height {
        for u in 0..intr.width {
            let dc = nalgebra::Vector3::new(
                (u as f64 - intr.cx) / intr.fx,
                (v as f64 - intr.cy) / intr.fy,
                1.0,
            );
            let dw = cam.rot() * dc;
            let ray = Ray::new(origin, Vector::new(dw.x as f32, dw.y as f32, dw.z as f32));
            let mut best = f32::MAX;
            let mut best_mask = MASK_NONE;
            if let Some(t) = floor.cast_ray(&Pose::IDENTITY, &ray, f32::MAX, true) {
                best = t;
            }
            for (shape, rt, t, m) in &shapes {
                let o = rt * (eye - t);
                let d = rt * dw;
                let local = Ray::new(
                    Vector::new(o.x as f32, o.y as f32, o.z as f32),
                    Vector::new(d.x as f32, d.y as f32, d.z as f32),
                );
                if let Some(t) = shape.cast_local_ray(&local, best, true) {
                    if t < best {
                        best = t;
                        best_mask = *m;
                    }
                }
            }
            let d = best as f64;
            let i = v * intr.width + u;
            if best < f32::MAX && d > 0.0 && d >= cfg.min_range_m && d <= cfg.max_range_m {
                depth_m[i] = best;
                mask[i] = best_mask;
            }
        }
    }
    DepthFrame {
        width: intr.width,
        height: intr.height,
        depth_m,
        mask,
        stamp_s: 0.0,
    }
}
