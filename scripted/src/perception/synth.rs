//! Test-only: a tiny exact ray caster of oriented boxes over the floor plane
//! z = 0, producing a [`Capture`] like a noise-free depth camera looking
//! straight down. Used to unit-test perception without the simulator.

use crate::cell::{CameraId, CameraIntrinsics, Capture};
use nalgebra::{Point3, Vector3};
use tightpack_env::geom::{pose_xyz_rpy, DepthFrame, PointCloud, Pose};

/// A box to draw: pose, full size, mask id.
pub struct SynthBox {
    pub pose: Pose,
    pub size_m: Vector3<f64>,
    pub id: u16,
}

fn ray_box(o: &Point3<f64>, d: &Vector3<f64>, b: &SynthBox) -> Option<f64> {
    let inv = b.pose.inverse();
    let ol = inv * o;
    let dl = inv * d;
    let h = b.size_m / 2.0;
    let (mut t0, mut t1) = (f64::NEG_INFINITY, f64::INFINITY);
    for k in 0..3 {
        if dl[k].abs() < 1e-15 {
            if ol[k].abs() > h[k] {
                return None;
            }
            continue;
        }
        let a = (-h[k] - ol[k]) / dl[k];
        let c = (h[k] - ol[k]) / dl[k];
        t0 = t0.max(a.min(c));
        t1 = t1.min(a.max(c));
    }
    (t0 <= t1 && t0 > 0.0).then_some(t0)
}

/// Render a top-down capture from `eye_m` (camera looking along -z, image
/// up = +y) of `w x h` pixels with focal `f`.
pub fn render(boxes: &[SynthBox], eye_m: [f64; 3], w: usize, h: usize, f: f64) -> Capture {
    let world_from_camera = pose_xyz_rpy(eye_m, [std::f64::consts::PI, 0.0, 0.0]);
    let k = CameraIntrinsics {
        width: w,
        height: h,
        fx: f,
        fy: f,
        cx: (w as f64 - 1.0) / 2.0,
        cy: (h as f64 - 1.0) / 2.0,
    };
    let eye = Point3::from(world_from_camera.translation.vector);
    let mut depth = vec![0f32; w * h];
    let mut mask = vec![0u16; w * h];
    let mut cloud = PointCloud::default();
    for v in 0..h {
        for u in 0..w {
            let dc = Vector3::new((u as f64 - k.cx) / f, (v as f64 - k.cy) / f, 1.0);
            let dw = world_from_camera.rotation * dc; // unit optical depth
            let mut best = f64::INFINITY;
            let mut id = 0u16;
            if dw.z < 0.0 {
                best = -eye.z / dw.z;
            }
            for b in boxes {
                if let Some(t) = ray_box(&eye, &dw, b) {
                    if t < best {
                        best = t;
                        id = b.id;
                    }
                }
            }
            if best.is_finite() {
                depth[v * w + u] = best as f32;
                mask[v * w + u] = id;
                cloud.points_m.push(eye + dw * best);
                cloud.mask.push(id);
            }
        }
    }
    Capture::new(
        CameraId::Init,
        DepthFrame {
            width: w,
            height: h,
            depth_m: depth,
            mask,
            stamp_s: 0.0,
        },
        cloud,
        true,
        k,
        world_from_camera,
    )
}
