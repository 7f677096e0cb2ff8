//! Exact geometry (noise and quantization off) against closed-form depths,
//! at every pixel to 1e-5 m (issue 2 acceptance), plus the camera model's
//! conventions.

mod camera_util;

use camera_util::*;
use nalgebra::{Point3, Vector3};
use rand_chacha::rand_core::SeedableRng;
use rand_chacha::ChaCha8Rng;
use tightpack_env::camera::{DepthCamera, RenderOptions};
use tightpack_env::geom::{DepthFrame, MASK_NONE};
use tightpack_env::TpError;

const TOL_M: f64 = 1e-5;

fn render_exact(cam: &DepthCamera, boxes: &[tightpack_env::SceneBox]) -> DepthFrame {
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    cam.render(boxes, &RenderOptions::exact(), &mut rng, 0.0)
}

#[test]
fn floor_from_straight_above_is_flat() {
    for &z in &[0.25, 0.6, 1.2] {
        let cam = DepthCamera::new(&top_down_cfg(z, 64, 48)).unwrap();
        let f = render_exact(&cam, &[]);
        assert_eq!((f.width, f.height), (64, 48));
        for (i, (&d, &m)) in f.depth_m.iter().zip(&f.mask).enumerate() {
            assert!((d as f64 - z).abs() < TOL_M, "pixel {i}: {d} vs {z}");
            assert_eq!(m, MASK_NONE);
        }
    }
}

#[test]
fn axis_aligned_box_from_above_matches_analytic() {
    // Top face at z = 0.1 (depth 0.5 from 0.6); the eye is outside the
    // box's x extent, so its -x side face is visible too.
    let b = obj(7, [0.12, -0.02, 0.05], [0.0, 0.0, 0.0], [0.05, 0.03, 0.05]);
    let cam = DepthCamera::new(&top_down_cfg(0.6, 160, 120)).unwrap();
    let f = render_exact(&cam, &[b]);
    let intr = *cam.intrinsics();
    let (mut top, mut side, mut floor) = (0, 0, 0);
    for v in 0..intr.height {
        for u in 0..intr.width {
            // Top-down camera, image up = +y: x right = world +x, y down =
            // world -y, forward = world -z.
            let x = (u as f64 - intr.cx) / intr.fx;
            let y = (v as f64 - intr.cy) / intr.fy;
            let dir = Vector3::new(x, -y, -1.0);
            let eye = Point3::new(0.0, 0.0, 0.6);
            // Closed form for the top face and the floor, slab for the sides.
            let p_top = eye + dir * 0.5;
            let (want, want_mask) =
                if (p_top.x - 0.12).abs() <= 0.05 && (p_top.y + 0.02).abs() <= 0.03 {
                    top += 1;
                    (0.5, 7)
                } else if let Some(t) = slab_hit(&eye, &dir, &b) {
                    side += 1;
                    (t, 7)
                } else {
                    floor += 1;
                    (0.6, MASK_NONE)
                };
            let i = v * intr.width + u;
            assert!(
                (f.depth_m[i] as f64 - want).abs() < TOL_M,
                "({u},{v}): {} vs {want}",
                f.depth_m[i]
            );
            assert_eq!(f.mask[i], want_mask, "({u},{v})");
        }
    }
    assert!(
        top > 200 && side > 20 && floor > 5000,
        "{top} {side} {floor}"
    );
}

/// A camera at height `H` pitched by `theta` from straight down about world x
/// sees the floor at depth `H / (cos(theta) + sin(theta) (v - cy) / fy)`
/// (independent of u), and the top face of a box of height `zt` at
/// `(H - zt) / (...)`.
#[test]
fn tilted_camera_over_plane_matches_closed_form() {
    let hgt = 0.6f64;
    let theta = 50f64.to_radians();
    let cfg = camera_cfg(
        [0.0, 0.0, hgt],
        [0.0, hgt * theta.tan(), 0.0],
        [0.0, 1.0, 0.0],
        128,
        96,
        60.0,
    );
    let cam = DepthCamera::new(&cfg).unwrap();
    let b = obj(3, [0.05, 0.55, 0.04], [0.0, 0.0, 0.0], [0.06, 0.05, 0.04]);
    let f = render_exact(&cam, &[b]);
    let intr = *cam.intrinsics();
    let eye = Point3::new(0.0, 0.0, hgt);
    let (mut on_box, mut beyond) = (0, 0);
    for v in 0..intr.height {
        let y = (v as f64 - intr.cy) / intr.fy;
        let s = theta.cos() + theta.sin() * y;
        for u in 0..intr.width {
            let x = (u as f64 - intr.cx) / intr.fx;
            let dir = Vector3::new(
                x,
                -y * theta.cos() + theta.sin(),
                -y * theta.sin() - theta.cos(),
            );
            let i = v * intr.width + u;
            let (d, m) = match slab_hit(&eye, &dir, &b) {
                Some(t) => {
                    on_box += 1;
                    let top = eye + dir * ((hgt - 0.08) / s);
                    if (top.x - 0.05).abs() <= 0.06 && (top.y - 0.55).abs() <= 0.05 {
                        assert!(((hgt - 0.08) / s - t).abs() < 1e-12);
                    }
                    (t, 3)
                }
                None => (hgt / s, MASK_NONE),
            };
            let (d, m) = if (0.2..=1.5).contains(&d) {
                (d, m)
            } else {
                beyond += 1;
                (0.0, MASK_NONE)
            };
            assert!(
                (f.depth_m[i] as f64 - d).abs() < TOL_M,
                "({u},{v}): {} vs {d}",
                f.depth_m[i]
            );
            assert_eq!(f.mask[i], m, "({u},{v})");
        }
    }
    assert!(on_box > 100, "{on_box}");
    assert!(beyond > 0, "the far rows should be past the 1.5 m range");
}

#[test]
fn principal_ray_reaches_look_at_and_deproject_projects_back() {
    let cfg = camera_cfg(
        [0.3, -0.2, 0.7],
        [0.1, 0.1, 0.0],
        [1.0, 0.3, 0.0],
        64,
        64,
        55.0,
    );
    let cam = DepthCamera::new(&cfg).unwrap();
    let intr = *cam.intrinsics();
    let dist = (Vector3::new(0.3, -0.2, 0.7) - Vector3::new(0.1, 0.1, 0.0)).norm();
    let p = cam.deproject(intr.cx, intr.cy, dist);
    assert!((p - Point3::new(0.1, 0.1, 0.0)).norm() < 1e-12);
    // OpenCV frame: z forward, x right of the image, y down; image up is
    // the config's up (projected).
    let wfc = cam.world_from_camera();
    let z = wfc.rotation * Vector3::z();
    let y = wfc.rotation * Vector3::y();
    assert!(
        (z - (Vector3::new(0.1, 0.1, 0.0) - Vector3::new(0.3, -0.2, 0.7)).normalize()).norm()
            < 1e-12
    );
    assert!(
        y.dot(&Vector3::new(1.0, 0.3, 0.0)) < 0.0,
        "image down must be against up"
    );
    for &(u, v, d) in &[(0.0, 0.0, 0.4), (63.0, 10.0, 0.9), (12.5, 40.25, 1.3)] {
        let p = cam.deproject(u, v, d);
        let (pu, pv, pd) = cam.project(&p).unwrap();
        assert!((pu - u).abs() < 1e-9 && (pv - v).abs() < 1e-9 && (pd - d).abs() < 1e-12);
    }
    assert!(
        cam.project(&Point3::new(0.3, -0.2, 0.8)).is_none(),
        "behind the camera"
    );
}

#[test]
fn top_down_image_axes_follow_up_vector() {
    // Image up = +y, right = +x (soap-bin camera).
    let cam = DepthCamera::new(&top_down_cfg(0.6, 64, 64)).unwrap();
    let b = obj(1, [0.1, 0.0, 0.02], [0.0; 3], [0.02, 0.02, 0.02]);
    let f = render_exact(&cam, &[b]);
    let c = |u: usize, v: usize| f.mask[v * 64 + u];
    let (u, v, _) = cam.project(&Point3::new(0.1, 0.0, 0.04)).unwrap();
    assert!(
        u > 40.0 && (v - 31.5).abs() < 1e-9,
        "+x is to the right: {u} {v}"
    );
    assert_eq!(c(u.round() as usize, 32), 1);
    let (_, v_up, _) = cam.project(&Point3::new(0.0, 0.1, 0.0)).unwrap();
    assert!(v_up < 31.5, "+y is up in the image");
}

#[test]
fn out_of_range_and_enclosed_cameras_give_no_return() {
    // Too far: floor at 2 m > 1.5 m max range.
    let cam = DepthCamera::new(&top_down_cfg(2.0, 32, 24)).unwrap();
    let f = render_exact(&cam, &[]);
    assert!(f.depth_m.iter().all(|&d| d == 0.0) && f.mask.iter().all(|&m| m == MASK_NONE));
    // Too close: a box top 0.1 m under the camera occludes the floor and
    // reads 0 (below the 0.2 m minimum range) -- not the floor behind it.
    let cam = DepthCamera::new(&top_down_cfg(0.6, 32, 24)).unwrap();
    let b = obj(2, [0.0, 0.0, 0.25], [0.0; 3], [0.3, 0.3, 0.25]);
    let f = render_exact(&cam, &[b]);
    assert!(f.depth_m.iter().all(|&d| d == 0.0));
    assert_eq!(f, cam.render_reference_parry(&[b]));
    // Eye inside a box, and eye below the floor: nothing.
    let b = obj(2, [0.0, 0.0, 0.6], [0.0; 3], [0.05, 0.05, 0.05]);
    let f = render_exact(&cam, &[b]);
    assert!(f.depth_m.iter().all(|&d| d == 0.0) && f.mask.iter().all(|&m| m == MASK_NONE));
    assert_eq!(f, cam.render_reference_parry(&[b]));
    let below = camera_cfg(
        [0.0, 0.0, -0.3],
        [0.0, 0.0, 1.0],
        [0.0, 1.0, 0.0],
        16,
        16,
        50.0,
    );
    let cam = DepthCamera::new(&below).unwrap();
    let b = obj(2, [0.0, 0.0, -0.8], [0.0; 3], [0.1, 0.1, 0.1]);
    assert!(render_exact(&cam, &[b]).depth_m.iter().all(|&d| d == 0.0));
}

#[test]
fn with_resolution_keeps_the_field_of_view() {
    let cfg = tightpack_env::config::CameraConfig::default();
    let cam = DepthCamera::new(&cfg).unwrap();
    let (fx0, fy0) = (cam.intrinsics().fov_x_rad(), cam.intrinsics().fov_y_rad());
    // 640x480 with fx = 615.96: about 54.9 x 42.6 degrees.
    assert!((fx0.to_degrees() - 2.0 * (320.0f64 / 615.96).atan().to_degrees()).abs() < 1e-9);
    for &(w, h) in &[(64, 64), (320, 240), (128, 96), (1, 1), (4096, 7)] {
        let small = cam.with_resolution(w, h).unwrap();
        let i = small.intrinsics();
        assert_eq!((i.width, i.height), (w, h));
        assert!((i.fov_x_rad() - fx0).abs() < 1e-12, "{w}x{h}");
        assert!((i.fov_y_rad() - fy0).abs() < 1e-12, "{w}x{h}");
        // Image corners (pixel edges) look along the same rays.
        let big = cam.deproject(-0.5, -0.5, 1.0);
        let sm = small.deproject(-0.5, -0.5, 1.0);
        assert!((big - sm).norm() < 1e-12);
        let big = cam.deproject(639.5, 479.5, 1.0);
        let sm = small.deproject(w as f64 - 0.5, h as f64 - 0.5, 1.0);
        assert!((big - sm).norm() < 1e-12);
        assert_eq!(small.world_from_camera(), cam.world_from_camera());
    }
    assert!(matches!(
        cam.with_resolution(0, 64),
        Err(TpError::Config { .. })
    ));
    assert!(matches!(
        cam.with_resolution(64, 5000),
        Err(TpError::Config { .. })
    ));
}

#[test]
fn bad_camera_configs_name_the_field() {
    let base = top_down_cfg(0.6, 64, 64);
    type Edit = Box<dyn Fn(&mut tightpack_env::config::CameraConfig)>;
    let cases: Vec<(&str, Edit)> = vec![
        ("camera.up", Box::new(|c| c.up = [0.0, 0.0, 1.0])),
        ("camera.look_at_m", Box::new(|c| c.look_at_m = c.eye_m)),
        ("camera.fx", Box::new(|c| c.fx = f64::NAN)),
        ("camera.fy", Box::new(|c| c.fy = -1.0)),
        ("camera.eye_m[2]", Box::new(|c| c.eye_m[2] = f64::INFINITY)),
        ("camera.width", Box::new(|c| c.width = 0)),
        ("camera.max_range_m", Box::new(|c| c.max_range_m = 0.1)),
        (
            "camera.noise.edge_dropout_prob",
            Box::new(|c| c.noise.edge_dropout_prob = 1.5),
        ),
    ];
    for (field, f) in cases {
        let mut c = base.clone();
        f(&mut c);
        match DepthCamera::new(&c) {
            Err(TpError::Config { field: got, .. }) => assert_eq!(got, field),
            other => panic!("{field}: expected a config error, got {other:?}"),
        }
    }
}

#[test]
fn render_into_reuses_buffers() {
    let cam = DepthCamera::new(&top_down_cfg(0.6, 64, 48)).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let boxes = random_boxes(&mut rng, 10);
    let opts = RenderOptions::from_config(cam.config());
    let mut f = cam.render(&boxes, &opts, &mut rng, 0.0);
    let (pd, pm) = (f.depth_m.as_ptr(), f.mask.as_ptr());
    for k in 0..5 {
        cam.render_into(&boxes, &opts, &mut rng, k as f64, &mut f);
        assert_eq!((f.depth_m.as_ptr(), f.mask.as_ptr()), (pd, pm));
        assert_eq!(f.stamp_s, k as f64);
    }
    // A frame of another size is resized to the camera's image.
    let mut other = cam
        .with_resolution(8, 8)
        .unwrap()
        .render(&boxes, &opts, &mut rng, 0.0);
    cam.render_into(&boxes, &opts, &mut rng, 0.0, &mut other);
    assert_eq!(
        (other.width, other.height, other.depth_m.len()),
        (64, 48, 64 * 48)
    );
}

/// The cloud of a frame holds `deproject` of every valid pixel, bit for bit,
/// in pixel order (the per-column ray table of `point_cloud_into` may not
/// change a point).
#[test]
fn the_point_cloud_is_deproject_of_every_valid_pixel_bit_for_bit() {
    use tightpack_env::config::CellConfig;
    let cfg = CellConfig::default();
    let cam = DepthCamera::new(&cfg.goal_camera).unwrap();
    let boxes = vec![];
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let frame = cam.render(
        &boxes,
        &RenderOptions::from_config(cam.config()),
        &mut rng,
        0.0,
    );
    let cloud = cam.point_cloud(&frame);
    let w = frame.width;
    let mut next = cloud.points_m.iter();
    let mut n = 0;
    for (i, &z) in frame.depth_m.iter().enumerate() {
        if z > 0.0 && z.is_finite() {
            let p = next.next().expect("a point per valid pixel");
            let q = cam.deproject((i % w) as f64, (i / w) as f64, z as f64);
            assert_eq!(
                p.coords.map(f64::to_bits),
                q.coords.map(f64::to_bits),
                "pixel {i}"
            );
            n += 1;
        }
    }
    assert!(next.next().is_none());
    assert!(n > frame.depth_m.len() / 2, "{n} valid pixels");
}
