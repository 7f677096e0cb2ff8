//! Volumetric error (Sec. VI-B) against analytic point clouds: what a
//! top-down camera sees of boxes on a floor (their top faces, the floor
//! between them, the tops of the bin walls), sampled densely.

use nalgebra::{Point3, Vector3};
use tightpack_env::arrangement::{grid_footprint_m, plan_grid, StableFace, TargetArrangement};
use tightpack_env::config::{BinConfig, CellConfig, ObjectConfig, PoseConfig};
use tightpack_env::metrics::volumetric_error_pct;
use tightpack_env::{PointCloud, Pose};

fn soap() -> ObjectConfig {
    CellConfig::default().object("soap").unwrap().clone()
}

fn bin(x: f64, y: f64) -> BinConfig {
    BinConfig {
        inner_size_m: [x, y],
        wall_height_m: 0.11,
        pose: PoseConfig {
            xyz_m: [0.5, -0.2, 0.0],
            rpy_rad: [0.0, 0.0, 0.4],
        },
        ..BinConfig::default()
    }
}

/// Points on a bin-frame rectangle [x0, x1] x [y0, y1] at height z, spacing
/// `step`, mapped to the world.
fn rect(out: &mut PointCloud, bin_pose: &Pose, x: (f64, f64), y: (f64, f64), z: f64, step: f64) {
    let nx = ((x.1 - x.0) / step).round() as usize;
    let ny = ((y.1 - y.0) / step).round() as usize;
    for i in 0..=nx {
        for j in 0..=ny {
            let p = Point3::new(
                x.0 + (x.1 - x.0) * i as f64 / nx.max(1) as f64,
                y.0 + (y.1 - y.0) * j as f64 / ny.max(1) as f64,
                z,
            );
            out.points_m.push(bin_pose * p);
            out.mask.push(0);
        }
    }
}

/// The sensed cloud of `boxes` (bin-frame axis-aligned: centre, full size)
/// standing in bin `b`: top faces, the visible floor of the bin, wall tops.
fn scene_cloud(b: &BinConfig, boxes: &[(Vector3<f64>, Vector3<f64>)]) -> PointCloud {
    let pose = b.pose.pose();
    let mut c = PointCloud::default();
    let (hx, hy) = (0.5 * b.inner_size_m[0], 0.5 * b.inner_size_m[1]);
    let step = 0.001;
    // Floor points not under a box.
    let nx = (2.0 * hx / step) as usize;
    let ny = (2.0 * hy / step) as usize;
    for i in 0..=nx {
        for j in 0..=ny {
            let p = Point3::new(-hx + i as f64 * step, -hy + j as f64 * step, 0.0);
            let covered = boxes
                .iter()
                .any(|(c, s)| (p.x - c.x).abs() < 0.5 * s.x && (p.y - c.y).abs() < 0.5 * s.y);
            if !covered {
                c.points_m.push(pose * p);
                c.mask.push(0);
            }
        }
    }
    for (ctr, s) in boxes {
        rect(
            &mut c,
            &pose,
            (ctr.x - 0.5 * s.x, ctr.x + 0.5 * s.x),
            (ctr.y - 0.5 * s.y, ctr.y + 0.5 * s.y),
            ctr.z + 0.5 * s.z,
            step,
        );
    }
    // Wall tops (0.01 thick) right outside the inner footprint.
    let (t, h) = (b.wall_thickness_m, b.wall_height_m);
    rect(&mut c, &pose, (-hx - t, hx + t), (hy, hy + t), h, step);
    rect(&mut c, &pose, (-hx - t, hx + t), (-hy - t, -hy), h, step);
    rect(&mut c, &pose, (hx, hx + t), (-hy, hy), h, step);
    rect(&mut c, &pose, (-hx - t, -hx), (-hy, hy), h, step);
    c
}

/// Bin-frame (centre, full size) of each slot of an axis-aligned plan.
fn slot_boxes(t: &TargetArrangement) -> Vec<(Vector3<f64>, Vector3<f64>)> {
    t.slot_poses_in_bin()
        .iter()
        .zip(&t.slots)
        .map(|(p, s)| {
            let r = p.rotation.to_rotation_matrix();
            (p.translation.vector, r.matrix().abs() * s.size_m)
        })
        .collect()
}

fn exact_fit_bin() -> BinConfig {
    let fp = grid_footprint_m(&soap(), StableFace::Wide, [3, 3]);
    bin(fp[0], fp[1])
}

#[test]
fn exact_arrangement_is_under_one_percent() {
    for b in [exact_fit_bin(), bin(0.30, 0.22)] {
        let t = plan_grid(&b, &soap(), StableFace::Wide, 9).unwrap();
        let cloud = scene_cloud(&b, &slot_boxes(&t));
        for voxel in [0.0025, 0.005, 0.01] {
            let e = volumetric_error_pct(&cloud, &t, voxel).unwrap();
            assert!(e < 1.0, "voxel {voxel}: {e} %");
        }
    }
}

#[test]
fn one_of_nine_slots_empty_is_about_eleven_percent() {
    let b = exact_fit_bin();
    let t = plan_grid(&b, &soap(), StableFace::Wide, 9).unwrap();
    for empty in [0, 4, 8] {
        let mut boxes = slot_boxes(&t);
        boxes.remove(empty);
        let cloud = scene_cloud(&b, &boxes);
        for voxel in [0.0025, 0.005] {
            let e = volumetric_error_pct(&cloud, &t, voxel).unwrap();
            assert!(
                (e - 100.0 / 9.0).abs() < 1.0,
                "slot {empty} voxel {voxel}: {e} %"
            );
        }
    }
}

#[test]
fn empty_cloud_and_empty_bin_are_one_hundred_percent() {
    let b = exact_fit_bin();
    let t = plan_grid(&b, &soap(), StableFace::Wide, 9).unwrap();
    let e = volumetric_error_pct(&PointCloud::default(), &t, 0.005).unwrap();
    assert_eq!(e, 100.0);
    let e = volumetric_error_pct(&scene_cloud(&b, &[]), &t, 0.005).unwrap();
    assert_eq!(e, 100.0);
}

#[test]
fn stacked_layers_and_outward_shift() {
    let b = bin(0.30, 0.22);
    // Two layers planned, only the bottom one present: half the volume.
    let t = plan_grid(&b, &soap(), StableFace::Wide, 18).unwrap();
    let bottom: Vec<_> = slot_boxes(&t).into_iter().take(9).collect();
    let e = volumetric_error_pct(&scene_cloud(&b, &bottom), &t, 0.005).unwrap();
    assert!((e - 50.0).abs() < 1.5, "{e}");
    // Seen from above, a full top layer hides what is beneath it: the
    // projection rule of Sec. VI-B counts the columns under the sensed top
    // faces as occupied, so a top-layer-only cloud scores 0 %.
    let top: Vec<_> = slot_boxes(&t).into_iter().skip(9).collect();
    let e = volumetric_error_pct(&scene_cloud(&b, &top), &t, 0.005).unwrap();
    assert!(e < 1.0, "{e}");
    // A corner object shifted 1 cm outwards along -x leaves a 1 cm strip of
    // its slot empty: 0.010 / 0.095 / 9 = 1.17 %.
    let t = plan_grid(&b, &soap(), StableFace::Wide, 9).unwrap();
    let mut boxes = slot_boxes(&t);
    boxes[0].0.x -= 0.01;
    let e = volumetric_error_pct(&scene_cloud(&b, &boxes), &t, 0.0025).unwrap();
    assert!((e - 1.17).abs() < 0.4, "{e}");
    // A bar sunk by half its height (seen at 18 mm instead of 36 mm) leaves
    // half its slot empty: 100 / 18 = 5.6 %.
    let mut boxes = slot_boxes(&t);
    boxes[4].0.z -= 0.009;
    boxes[4].1.z -= 0.018;
    let e = volumetric_error_pct(&scene_cloud(&b, &boxes), &t, 0.002).unwrap();
    assert!((e - 100.0 / 18.0).abs() < 1.0, "{e}");
}

#[test]
fn points_outside_the_target_prism_are_ignored() {
    let b = exact_fit_bin();
    let t = plan_grid(&b, &soap(), StableFace::Wide, 9).unwrap();
    let mut boxes = slot_boxes(&t);
    boxes.remove(4);
    let base = volumetric_error_pct(&scene_cloud(&b, &boxes), &t, 0.005).unwrap();
    // A tall thing right next to the grid (1 mm outside) changes nothing.
    let mut c = scene_cloud(&b, &boxes);
    let pose = b.pose.pose();
    rect(&mut c, &pose, (0.1435, 0.16), (-0.1, 0.1), 0.3, 0.001);
    // Non-finite points and points under the floor are skipped.
    c.points_m.push(Point3::new(f64::NAN, 0.0, 0.1));
    c.points_m.push(pose * Point3::new(0.0, 0.0, -0.05));
    let e = volumetric_error_pct(&c, &t, 0.005).unwrap();
    assert_eq!(e, base);
}

#[test]
fn bad_voxel_sizes_are_errors() {
    let b = exact_fit_bin();
    let t = plan_grid(&b, &soap(), StableFace::Wide, 9).unwrap();
    let c = PointCloud::default();
    for v in [0.0, -0.01, f64::NAN, f64::INFINITY, 1e-6] {
        assert!(volumetric_error_pct(&c, &t, v).is_err(), "{v}");
    }
    let mut empty = t.clone();
    empty.slots.clear();
    assert!(volumetric_error_pct(&c, &empty, 0.005).is_err());
    // Translating the whole bin changes nothing (bin frame voxels).
    let mut moved = b.clone();
    moved.pose.xyz_m = [-0.3, 0.6, 0.0];
    let t2 = plan_grid(&moved, &soap(), StableFace::Wide, 9).unwrap();
    let mut boxes = slot_boxes(&t2);
    boxes.remove(2);
    let e1 = volumetric_error_pct(&scene_cloud(&moved, &boxes), &t2, 0.005).unwrap();
    assert!((e1 - 100.0 / 9.0).abs() < 1.0);
}
