//! The fast box renderer against generic parry ray casting on random scenes
//! (issue 2 acceptance: "the renderer agrees with parry ray casting").

mod camera_util;

use camera_util::*;
use rand::Rng;
use rand_chacha::rand_core::SeedableRng;
use rand_chacha::ChaCha8Rng;
use tightpack_env::camera::{DepthCamera, RenderOptions};
use tightpack_env::geom::SceneBox;

/// Per-scene comparison of the fast renderer with parry (f32) and with an
/// independent f64 slab-method ray caster: (pixels, pixels where parry
/// differs in hit/mask, max depth error vs parry where both hit the same
/// surface, pixels where the f64 caster differs, max depth error vs f64).
fn compare(cam: &DepthCamera, boxes: &[SceneBox]) -> (usize, usize, f64, usize, f64) {
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let fast = cam.render(boxes, &RenderOptions::exact(), &mut rng, 0.0);
    let refr = cam.render_reference_parry(boxes);
    let (mut differ, mut max_err, mut differ64, mut max_err64) = (0, 0.0f64, 0, 0.0f64);
    let intr = *cam.intrinsics();
    let eye = cam.world_from_camera().translation.vector;
    let eye = nalgebra::Point3::from(eye);
    let cfg = cam.config();
    for i in 0..fast.depth_m.len() {
        let (a, b) = (fast.depth_m[i], refr.depth_m[i]);
        if fast.mask[i] == refr.mask[i] && (a > 0.0) == (b > 0.0) {
            max_err = max_err.max((a as f64 - b as f64).abs());
        } else {
            differ += 1;
        }
        // f64 reference: the ray's parameter is the depth (camera z = 1).
        let (u, v) = ((i % intr.width) as f64, (i / intr.width) as f64);
        let dir = cam.deproject(u, v, 1.0) - eye;
        let mut best = if dir.z < 0.0 {
            -eye.z / dir.z
        } else {
            f64::INFINITY
        };
        let mut best_mask = 0u16;
        for bx in boxes {
            if let Some(t) = slab_hit(&eye, &dir, bx) {
                if t < best {
                    best = t;
                    best_mask = bx.mask_id;
                }
            }
        }
        if !(best > 0.0 && best >= cfg.min_range_m && best <= cfg.max_range_m) {
            best = 0.0;
            best_mask = 0;
        }
        if fast.mask[i] == best_mask && (a > 0.0) == (best > 0.0) {
            max_err64 = max_err64.max((a as f64 - best).abs());
        } else {
            differ64 += 1;
        }
    }
    (fast.depth_m.len(), differ, max_err, differ64, max_err64)
}

fn random_camera(rng: &mut ChaCha8Rng, w: usize, h: usize) -> DepthCamera {
    let eye = [
        rng.random_range(-0.4..0.4),
        rng.random_range(-0.4..0.4),
        rng.random_range(0.35..1.0),
    ];
    let look = [
        rng.random_range(-0.1..0.1),
        rng.random_range(-0.1..0.1),
        0.0,
    ];
    let up = [
        rng.random_range(-1.0..1.0),
        rng.random_range(-1.0..1.0),
        0.3,
    ];
    let mut cfg = camera_cfg(eye, look, up, w, h, rng.random_range(40.0..70.0));
    cfg.cx += rng.random_range(-3.0..3.0);
    cfg.fy *= rng.random_range(0.95..1.05);
    DepthCamera::new(&cfg).unwrap()
}

#[test]
fn fast_renderer_agrees_with_parry_on_random_scenes() {
    let mut rng = ChaCha8Rng::seed_from_u64(2026);
    let (mut pixels, mut differ, mut max_err) = (0usize, 0usize, 0.0f64);
    let (mut differ64, mut max_err64) = (0usize, 0.0f64);
    for _scene in 0..40 {
        let cam = random_camera(&mut rng, 96, 72);
        let n = rng.random_range(1..16);
        let boxes = random_boxes(&mut rng, n);
        let (p, d, e, d64, e64) = compare(&cam, &boxes);
        pixels += p;
        differ += d;
        max_err = max_err.max(e);
        differ64 += d64;
        max_err64 = max_err64.max(e64);
    }
    let frac = differ as f64 / pixels as f64;
    println!("vs f64 slab caster: {differ64} of {pixels} pixels differ, max depth error {max_err64:.2e} m");
    assert!(max_err64 < 1e-6, "max depth error vs f64 {max_err64}");
    assert!((differ64 as f64) < 0.001 * pixels as f64, "{differ64}");
    println!("random scenes: {differ} of {pixels} pixels differ ({:.4} %), max depth error {max_err:.2e} m", 100.0 * frac);
    assert!(max_err < 1e-5, "max depth error {max_err}");
    assert!(frac < 0.005, "{frac}");
}

#[test]
fn agrees_with_parry_when_boxes_cross_or_lie_behind_the_camera() {
    // A low camera among big, long boxes: corners behind the camera plane,
    // faces crossing it, boxes fully behind.
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let (mut pixels, mut differ, mut max_err) = (0usize, 0usize, 0.0f64);
    let (mut differ64, mut max_err64) = (0usize, 0.0f64);
    for _ in 0..25 {
        let eye = [
            rng.random_range(-0.05..0.05),
            rng.random_range(-0.05..0.05),
            0.25,
        ];
        let look = [rng.random_range(0.3..0.6), rng.random_range(-0.3..0.3), 0.0];
        let cfg = camera_cfg(eye, look, [0.0, 0.0, 1.0], 80, 60, 70.0);
        let cam = DepthCamera::new(&cfg).unwrap();
        let mut boxes = Vec::new();
        for i in 0..8u16 {
            let c = [
                rng.random_range(-0.6..0.6),
                rng.random_range(-0.6..0.6),
                rng.random_range(0.0..0.4),
            ];
            let half = [
                rng.random_range(0.01..0.6),
                rng.random_range(0.01..0.3),
                rng.random_range(0.01..0.2),
            ];
            let rpy = [
                rng.random_range(-0.5..0.5),
                rng.random_range(-0.5..0.5),
                rng.random_range(-3.2..3.2),
            ];
            let b = obj(i + 1, c, rpy, half);
            // Keep the eye outside every box (that case is all-dark, tested elsewhere).
            if slab_hit(&nalgebra::Point3::from(eye), &nalgebra::Vector3::z(), &b) != Some(0.0) {
                boxes.push(b);
            }
        }
        let (p, d, e, d64, e64) = compare(&cam, &boxes);
        pixels += p;
        differ += d;
        max_err = max_err.max(e);
        differ64 += d64;
        max_err64 = max_err64.max(e64);
    }
    let frac = differ as f64 / pixels as f64;
    println!("vs f64 slab caster: {differ64} of {pixels} pixels differ, max depth error {max_err64:.2e} m");
    assert!(max_err64 < 1e-6, "max depth error vs f64 {max_err64}");
    assert!((differ64 as f64) < 0.001 * pixels as f64, "{differ64}");
    println!("near-camera scenes: {differ} of {pixels} pixels differ ({:.4} %), max depth error {max_err:.2e} m", 100.0 * frac);
    assert!(max_err < 1e-5, "max depth error {max_err}");
    assert!(frac < 0.005, "{frac}");
}

#[test]
fn soap_bin_scene_agrees_with_parry() {
    // Touching boxes (tight packing) and walls: shared faces and contact lines.
    let cfg = camera_cfg(
        [0.0, 0.0, 0.6],
        [0.0, 0.0, 0.0],
        [0.0, 1.0, 0.0],
        160,
        120,
        55.0,
    );
    let cam = DepthCamera::new(&cfg).unwrap();
    let mut boxes = Vec::new();
    let mut id = 1;
    for &x in &[-0.095, 0.0, 0.095] {
        for &y in &[-0.065, 0.0, 0.065] {
            boxes.push(obj(id, [x, y, 0.015], [0.0; 3], [0.0475, 0.0325, 0.015]));
            id += 1;
        }
    }
    for (c, h) in [
        ([0.0, 0.11, 0.05], [0.175, 0.005, 0.05]),
        ([0.0, -0.11, 0.05], [0.175, 0.005, 0.05]),
        ([0.17, 0.0, 0.05], [0.005, 0.105, 0.05]),
        ([-0.17, 0.0, 0.05], [0.005, 0.105, 0.05]),
    ] {
        boxes.push(obj(100, c, [0.0; 3], h));
    }
    boxes.push(obj(
        id,
        [0.0, 0.0, 0.095],
        [0.0, 0.0, 0.3],
        [0.0475, 0.0325, 0.015],
    ));
    let (p, d, e, d64, e64) = compare(&cam, &boxes);
    println!(
        "soap-bin: {d} of {p} pixels differ, max depth error {e:.2e} m (f64: {d64}, {e64:.2e} m)"
    );
    assert!(e64 < 1e-6 && (d64 as f64) < 0.001 * p as f64, "{d64} {e64}");
    assert!(e < 1e-5, "{e}");
    assert!((d as f64) < 0.005 * p as f64, "{d}");
}
