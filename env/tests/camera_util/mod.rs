//! Shared helpers of the camera tests: camera configurations, scene builders
//! and an independent f64 ray-box (slab) intersection used as the analytic
//! computation.
#![allow(dead_code)]

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use tightpack_env::config::CameraConfig;
use tightpack_env::geom::{BoxKind, SceneBox};

/// A camera at `eye` looking at `look_at`, square pixels, vertical field of
/// view `vfov_deg`, principal point at the image centre.
pub fn camera_cfg(
    eye: [f64; 3],
    look_at: [f64; 3],
    up: [f64; 3],
    w: usize,
    h: usize,
    vfov_deg: f64,
) -> CameraConfig {
    let f = (h as f64 / 2.0) / (vfov_deg.to_radians() / 2.0).tan();
    CameraConfig {
        eye_m: eye,
        look_at_m: look_at,
        up,
        width: w,
        height: h,
        fx: f,
        fy: f,
        cx: (w as f64 - 1.0) / 2.0,
        cy: (h as f64 - 1.0) / 2.0,
        min_range_m: 0.2,
        max_range_m: 1.5,
        depth_unit_m: 0.000125,
        ..CameraConfig::default()
    }
}

/// Straight down from height `z`, image up = +y.
pub fn top_down_cfg(z: f64, w: usize, h: usize) -> CameraConfig {
    camera_cfg([0.0, 0.0, z], [0.0, 0.0, 0.0], [0.0, 1.0, 0.0], w, h, 55.0)
}

/// An object box with mask id `id`.
pub fn obj(id: u16, centre: [f64; 3], rpy: [f64; 3], half: [f64; 3]) -> SceneBox {
    SceneBox {
        pose: Isometry3::from_parts(
            Translation3::new(centre[0], centre[1], centre[2]),
            UnitQuaternion::from_euler_angles(rpy[0], rpy[1], rpy[2]),
        ),
        half_extents_m: Vector3::from(half),
        mask_id: id,
        kind: BoxKind::Object,
    }
}

/// A random scene of `n` boxes with distinct mask ids `1..=n`, random
/// orientations, sizes 1-12 cm, centres in a 0.5 m cube above the floor.
pub fn random_boxes(rng: &mut ChaCha8Rng, n: usize) -> Vec<SceneBox> {
    (0..n)
        .map(|i| {
            let c = [
                rng.random_range(-0.25..0.25),
                rng.random_range(-0.25..0.25),
                rng.random_range(0.0..0.3),
            ];
            let rpy = [
                rng.random_range(-3.2..3.2),
                rng.random_range(-1.6..1.6),
                rng.random_range(-3.2..3.2),
            ];
            let h = [
                rng.random_range(0.005..0.06),
                rng.random_range(0.005..0.06),
                rng.random_range(0.005..0.06),
            ];
            obj(i as u16 + 1, c, rpy, h)
        })
        .collect()
}

/// Ray parameter of the first hit of `o + t d` (t >= 0) with the box, by the
/// slab method in f64 (`None` if missed, `Some(0)` if `o` is inside).
pub fn slab_hit(o: &Point3<f64>, d: &Vector3<f64>, b: &SceneBox) -> Option<f64> {
    let inv = b.pose.inverse();
    let ol = inv * o;
    let dl = inv * d;
    let h = b.half_extents_m;
    let (mut t0, mut t1) = (0.0f64, f64::INFINITY);
    for k in 0..3 {
        if dl[k] == 0.0 {
            if ol[k].abs() > h[k] {
                return None;
            }
        } else {
            let a = (-h[k] - ol[k]) / dl[k];
            let c = (h[k] - ol[k]) / dl[k];
            t0 = t0.max(a.min(c));
            t1 = t1.min(a.max(c));
        }
    }
    (t0 <= t1).then_some(t0)
}

/// Distance of a point to the surface of a box.
pub fn dist_to_box_surface(p: &Point3<f64>, b: &SceneBox) -> f64 {
    let pl = b.pose.inverse() * p;
    let h = b.half_extents_m;
    let q = Vector3::new(pl.x.abs() - h.x, pl.y.abs() - h.y, pl.z.abs() - h.z);
    let outside = Vector3::new(q.x.max(0.0), q.y.max(0.0), q.z.max(0.0)).norm();
    let inside = q.x.max(q.y).max(q.z).min(0.0);
    (outside + inside).abs()
}
