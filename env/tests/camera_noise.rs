//! The noise model (axial sigma(z), grazing and edge dropouts), quantization,
//! determinism, no-NaN under random inputs, and the point cloud round trip.

mod camera_util;

use camera_util::*;
use nalgebra::{Isometry3, Point3, Vector3};
use proptest::prelude::*;
use rand::RngCore;
use rand_chacha::rand_core::SeedableRng;
use rand_chacha::ChaCha8Rng;
use tightpack_env::camera::{DepthCamera, RenderOptions};
use tightpack_env::config::CameraConfig;
use tightpack_env::geom::{BoxKind, SceneBox, MASK_NONE};

const NOISE: RenderOptions = RenderOptions {
    noise: true,
    quantize: false,
};

fn std_of(xs: impl Iterator<Item = f64>) -> (f64, usize) {
    let v: Vec<f64> = xs.collect();
    let n = v.len() as f64;
    let mean = v.iter().sum::<f64>() / n;
    (
        (v.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / (n - 1.0)).sqrt(),
        v.len(),
    )
}

#[test]
fn axial_std_matches_the_model_at_half_and_one_metre() {
    for &(floor_sigma, a1) in &[(0.0, 0.0015), (0.0002, 0.001)] {
        for &z in &[0.5f64, 1.0] {
            // The floor seen straight from above: depth exactly z everywhere,
            // incidence < 30 degrees, no depth edges.
            let mut cfg = top_down_cfg(z, 320, 240);
            cfg.noise.axial_sigma_floor_m = floor_sigma;
            cfg.noise.axial_sigma_m_at_1m = a1;
            let cam = DepthCamera::new(&cfg).unwrap();
            let mut rng = ChaCha8Rng::seed_from_u64(11);
            let f = cam.render(&[], &NOISE, &mut rng, 0.0);
            let (s, n) = std_of(
                f.depth_m
                    .iter()
                    .filter(|&&d| d > 0.0)
                    .map(|&d| d as f64 - z),
            );
            let model = floor_sigma + a1 * z * z;
            println!("z = {z} m: measured std {s:.3e} m over {n} px, model {model:.3e} m");
            assert_eq!(
                n,
                320 * 240,
                "no dropouts on a flat plane facing the camera"
            );
            assert!((s / model - 1.0).abs() < 0.10, "{s} vs {model}");
        }
    }
}

#[test]
fn grazing_pixels_drop_out_exactly_beyond_the_limit() {
    // Pitched 55 degrees from straight down, 60 degree vertical FOV: the
    // incidence on the floor ranges from 25 to 85 degrees.
    let hgt = 0.5f64;
    let th = 55f64.to_radians();
    let mut cfg = camera_cfg(
        [0.0, 0.0, hgt],
        [0.0, hgt * th.tan(), 0.0],
        [0.0, 1.0, 0.0],
        64,
        96,
        60.0,
    );
    cfg.max_range_m = 20.0;
    cfg.noise.edge_dropout_prob = 0.0;
    let cam = DepthCamera::new(&cfg).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let f = cam.render(&[], &NOISE, &mut rng, 0.0);
    let intr = *cam.intrinsics();
    let limit = cfg.noise.grazing_dropout_rad;
    let (mut dropped, mut kept) = (0, 0);
    for v in 0..intr.height {
        for u in 0..intr.width {
            let dir = cam.deproject(u as f64, v as f64, 1.0) - Point3::new(0.0, 0.0, hgt);
            let inc = (-dir.z / dir.norm()).acos();
            let d = f.depth_m[v * intr.width + u];
            if (inc - limit).abs() < 1e-6 {
                continue;
            }
            if inc > limit {
                assert_eq!(d, 0.0, "({u},{v}) at {} deg must drop", inc.to_degrees());
                dropped += 1;
            } else {
                assert!(d > 0.0, "({u},{v}) at {} deg must return", inc.to_degrees());
                kept += 1;
            }
        }
    }
    assert!(dropped > 100 && kept > 1000, "{dropped} {kept}");
}

fn box_on_floor_scene() -> (DepthCamera, Vec<SceneBox>) {
    let cam = DepthCamera::new(&top_down_cfg(0.6, 160, 120)).unwrap();
    (
        cam,
        vec![obj(
            1,
            [0.0, 0.0, 0.04],
            [0.0, 0.0, 0.4],
            [0.08, 0.05, 0.04],
        )],
    )
}

/// Pixels with a 4-neighbour whose exact depth differs by more than 1 cm.
fn edge_pixels(cam: &DepthCamera, boxes: &[SceneBox]) -> Vec<bool> {
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let f = cam.render(boxes, &RenderOptions::exact(), &mut rng, 0.0);
    let (w, h) = (f.width, f.height);
    let mut e = vec![false; w * h];
    for v in 0..h {
        for u in 0..w {
            let z = f.depth_m[v * w + u];
            let mut nb = vec![];
            if u > 0 {
                nb.push(v * w + u - 1);
            }
            if u + 1 < w {
                nb.push(v * w + u + 1);
            }
            if v > 0 {
                nb.push((v - 1) * w + u);
            }
            if v + 1 < h {
                nb.push((v + 1) * w + u);
            }
            e[v * w + u] = nb.iter().any(|&j| (f.depth_m[j] - z).abs() > 0.01);
        }
    }
    e
}

#[test]
fn depth_edges_drop_out_with_the_configured_probability() {
    let (cam0, boxes) = box_on_floor_scene();
    let edges = edge_pixels(&cam0, &boxes);
    let n_edges = edges.iter().filter(|&&e| e).count();
    assert!(n_edges > 150, "{n_edges}");
    for &p in &[0.0, 0.3, 1.0] {
        let mut cfg = cam0.config().clone();
        cfg.noise.edge_dropout_prob = p;
        let cam = DepthCamera::new(&cfg).unwrap();
        let (mut dropped_edges, mut dropped_other) = (0, 0);
        let frames = 20;
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        for _ in 0..frames {
            let f = cam.render(&boxes, &NOISE, &mut rng, 0.0);
            for (i, &d) in f.depth_m.iter().enumerate() {
                if d == 0.0 {
                    assert_eq!(f.mask[i], MASK_NONE);
                    if edges[i] {
                        dropped_edges += 1
                    } else {
                        dropped_other += 1
                    }
                }
            }
        }
        let frac = dropped_edges as f64 / (frames * n_edges) as f64;
        println!("edge_dropout_prob {p}: dropped fraction {frac:.4}");
        assert_eq!(
            dropped_other, 0,
            "only edge pixels drop (no grazing faces here)"
        );
        assert!((frac - p).abs() < 0.02, "{frac} vs {p}");
    }
}

#[test]
fn quantization_step_is_exactly_the_depth_unit() {
    // A tilted view of the floor, finely sampled (4096 rows over about
    // 2000 depth units): continuous depths.
    let cfg = camera_cfg(
        [0.0, 0.0, 0.5],
        [0.0, 0.4, 0.0],
        [0.0, 1.0, 0.0],
        4,
        4096,
        40.0,
    );
    let cam = DepthCamera::new(&cfg).unwrap();
    let unit = cfg.depth_unit_m;
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let q = RenderOptions {
        noise: false,
        quantize: true,
    };
    let fq = cam.render(&[], &q, &mut rng, 0.0);
    let fe = cam.render(&[], &RenderOptions::exact(), &mut rng, 0.0);
    let mut ks: Vec<i64> = Vec::new();
    for (&dq, &de) in fq.depth_m.iter().zip(&fe.depth_m) {
        assert!(dq > 0.0);
        let k = dq as f64 / unit;
        assert!(
            (k - k.round()).abs() < 1e-3,
            "{dq} is not a multiple of {unit}"
        );
        assert!(
            (dq as f64 - de as f64).abs() <= unit / 2.0 + 1e-7,
            "rounds to nearest"
        );
        ks.push(k.round() as i64);
    }
    ks.sort_unstable();
    ks.dedup();
    assert!(ks.len() > 100);
    assert_eq!(
        ks.windows(2).map(|w| w[1] - w[0]).min(),
        Some(1),
        "smallest step = 1 unit"
    );
    // Noise on + quantization: still on the grid.
    let f = cam.render(&[], &RenderOptions::from_config(&cfg), &mut rng, 0.0);
    for &d in f.depth_m.iter().filter(|&&d| d > 0.0) {
        let k = d as f64 / unit;
        assert!((k - k.round()).abs() < 1e-3);
    }
}

#[test]
fn same_seed_same_frame_different_seed_differs() {
    let (cam, boxes) = box_on_floor_scene();
    let opts = RenderOptions::from_config(cam.config());
    let render = |seed: u64| {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        cam.render(&boxes, &opts, &mut rng, 1.5)
    };
    let (a, b, c) = (render(42), render(42), render(43));
    let bits =
        |f: &tightpack_env::DepthFrame| f.depth_m.iter().map(|d| d.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(&a), bits(&b));
    assert_eq!(a.mask, b.mask);
    assert_ne!(bits(&a), bits(&c));
    // Exact rendering does not touch the rng.
    let mut r1 = ChaCha8Rng::seed_from_u64(9);
    let mut r2 = r1.clone();
    let _ = cam.render(
        &boxes,
        &RenderOptions {
            noise: false,
            quantize: true,
        },
        &mut r1,
        0.0,
    );
    assert_eq!(r1.next_u64(), r2.next_u64());
}

#[test]
fn point_cloud_lies_on_the_rendered_surfaces() {
    let mut rng = ChaCha8Rng::seed_from_u64(77);
    for _ in 0..10 {
        let cam = DepthCamera::new(&camera_cfg(
            [0.2, -0.3, 0.8],
            [0.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            120,
            90,
            55.0,
        ))
        .unwrap();
        let boxes = random_boxes(&mut rng, 12);
        let f = cam.render(&boxes, &RenderOptions::exact(), &mut rng, 0.0);
        let pc = cam.point_cloud(&f);
        let valid = f.depth_m.iter().filter(|&&d| d > 0.0).count();
        assert_eq!(pc.points_m.len(), valid);
        assert_eq!(pc.mask.len(), valid);
        for (p, &m) in pc.points_m.iter().zip(&pc.mask) {
            let dist = if m == MASK_NONE {
                p.z.abs()
            } else {
                dist_to_box_surface(p, &boxes[m as usize - 1])
            };
            assert!(
                dist < 1e-5,
                "point {p} (mask {m}) is {dist} m off its surface"
            );
        }
    }
    // A frame from another camera size: an error, and an empty cloud.
    let cam = DepthCamera::new(&top_down_cfg(0.6, 32, 32)).unwrap();
    let other = cam.with_resolution(16, 16).unwrap();
    let f = other.render(&[], &RenderOptions::exact(), &mut rng, 0.0);
    assert!(cam.try_point_cloud(&f).is_err());
    assert!(cam.point_cloud(&f).points_m.is_empty());
}

fn wild_f64() -> impl Strategy<Value = f64> {
    prop_oneof![
        8 => -1.0f64..1.0,
        1 => Just(f64::NAN),
        1 => Just(f64::INFINITY),
        1 => Just(-1e300),
        1 => Just(0.0),
        1 => -1e4f64..1e4,
    ]
}

fn wild_box() -> impl Strategy<Value = SceneBox> {
    (
        prop::array::uniform3(wild_f64()),
        prop::array::uniform4(wild_f64()),
        prop::array::uniform3(wild_f64()),
        any::<u16>(),
    )
        .prop_map(|(t, q, h, id)| {
            let quat = nalgebra::Quaternion::new(q[0], q[1], q[2], q[3]);
            // Also feed non-unit / NaN quaternions through the unchecked door.
            let rot = nalgebra::UnitQuaternion::new_unchecked(quat);
            SceneBox {
                pose: Isometry3::from_parts(
                    nalgebra::Translation3::new(t[0], t[1], t[2] * 0.5 + 0.2),
                    rot,
                ),
                half_extents_m: Vector3::new(h[0] * 0.1, h[1] * 0.1, h[2] * 0.1),
                mask_id: id,
                kind: BoxKind::Object,
            }
        })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, failure_persistence: None, ..ProptestConfig::default() })]
    #[test]
    fn never_nan_and_always_in_range(
        boxes in prop::collection::vec(wild_box(), 0..12),
        eye in prop::array::uniform3(-1.0f64..1.0),
        look in prop::array::uniform3(-0.3f64..0.3),
        seed in any::<u64>(),
        noise in any::<bool>(),
    ) {
        let cfg = CameraConfig {
            eye_m: [eye[0], eye[1], eye[2] + 0.6],
            look_at_m: look,
            up: [0.3, 1.0, 0.2],
            ..top_down_cfg(0.6, 40, 30)
        };
        prop_assume!(DepthCamera::new(&cfg).is_ok());
        let cam = DepthCamera::new(&cfg).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let opts = RenderOptions { noise, quantize: true };
        let f = cam.render(&boxes, &opts, &mut rng, 0.0);
        for (&d, &m) in f.depth_m.iter().zip(&f.mask) {
            prop_assert!(d.is_finite());
            prop_assert!(d == 0.0 || (d as f64 >= cfg.min_range_m - 1e-6 && d as f64 <= cfg.max_range_m + 1e-6));
            if d == 0.0 { prop_assert_eq!(m, MASK_NONE); }
        }
        let r = cam.render_reference_parry(&boxes);
        prop_assert!(r.depth_m.iter().all(|d| d.is_finite()));
        for p in cam.point_cloud(&f).points_m {
            prop_assert!(p.coords.iter().all(|x| x.is_finite()));
        }
    }
}
