//! Pose recall, transfer success (Eq. 1) and the `EpisodeMetrics` bundle on
//! hand-built final states.

use nalgebra::{Point3, Translation3, UnitQuaternion, Vector3};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::f64::consts::PI;
use tightpack_env::arrangement::{plan_grid, plan_mixed, StableFace, TargetArrangement};
use tightpack_env::config::{BinConfig, CellConfig, ObjectConfig};
use tightpack_env::metrics::{
    adi_m, assign_slots, pose_recall, transfer_success, EpisodeMetrics, MetricsParams, PlacedObject,
};
use tightpack_env::{PointCloud, Pose};

fn soap() -> ObjectConfig {
    CellConfig::default().object("soap").unwrap().clone()
}

fn goal() -> BinConfig {
    CellConfig::default().goal_bin
}

fn target9() -> TargetArrangement {
    plan_grid(&goal(), &soap(), StableFace::Wide, 9).unwrap()
}

/// Objects exactly in the slots, in a shuffled order and each turned by a
/// random box symmetry (half turns): an unlabeled, perfect result.
fn perfect(t: &TargetArrangement, rng: &mut ChaCha8Rng) -> Vec<PlacedObject> {
    let mut objs: Vec<PlacedObject> = t
        .slots
        .iter()
        .map(|s| {
            let axis =
                [Vector3::x_axis(), Vector3::y_axis(), Vector3::z_axis()][rng.random_range(0..3)];
            let turn = if rng.random_bool(0.5) { PI } else { 0.0 };
            PlacedObject {
                catalog: s.object.clone(),
                size_m: s.size_m,
                pose: s.pose * UnitQuaternion::from_axis_angle(&axis, turn),
            }
        })
        .collect();
    objs.shuffle(rng);
    objs
}

/// Top faces of the objects as the goal camera sees them (axis-aligned in
/// the bin frame), 1 mm spacing.
fn top_faces(t: &TargetArrangement, objs: &[PlacedObject]) -> PointCloud {
    let inv = t.bin_pose.inverse();
    let mut c = PointCloud::default();
    for o in objs {
        let p = inv * o.pose;
        let e = p.rotation.to_rotation_matrix().matrix().abs() * o.size_m;
        let n = [(e.x / 0.001) as usize, (e.y / 0.001) as usize];
        for i in 0..=n[0] {
            for j in 0..=n[1] {
                let q = p.translation.vector
                    + Vector3::new(
                        e.x * (i as f64 / n[0] as f64 - 0.5),
                        e.y * (j as f64 / n[1] as f64 - 0.5),
                        0.5 * e.z,
                    );
                c.points_m.push(t.bin_pose * Point3::from(q));
                c.mask.push(1);
            }
        }
    }
    c
}

fn shifted(o: &PlacedObject, d: Vector3<f64>) -> PlacedObject {
    PlacedObject {
        pose: Translation3::from(d) * o.pose,
        ..o.clone()
    }
}

#[test]
fn perfect_unlabeled_result() {
    let t = target9();
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let objs = perfect(&t, &mut rng);
    let m = EpisodeMetrics::compute(&top_faces(&t, &objs), &t, &objs, &MetricsParams::default())
        .unwrap();
    assert!(m.volumetric_error_pct < 1.0, "{}", m.volumetric_error_pct);
    assert!(m.adi_mm_mean.unwrap() < 1e-9);
    for k in ["5", "10", "20"] {
        assert_eq!(m.pose_recall[k], 1.0);
    }
    assert_eq!((m.slots_filled, m.num_slots), (9, 9));
    assert_eq!((m.objects_transferred, m.num_objects), (9, 9));
    assert!(m.success);
    // Each slot got the object that sits in it.
    for (i, a) in assign_slots(&t, &objs).iter().enumerate() {
        let a = a.unwrap();
        let d = objs[a.object].pose.translation.vector - t.slots[i].pose.translation.vector;
        assert!(d.norm() < 1e-12);
    }
}

#[test]
fn recall_thresholds_and_eq1() {
    let t = target9();
    let mut rng = ChaCha8Rng::seed_from_u64(6);
    let mut objs = perfect(&t, &mut rng);
    // One object off by 7 mm (pure translation: D = 7 mm exactly), one by 15 mm.
    objs[0] = shifted(&objs[0], Vector3::new(0.0, 0.0, 0.007));
    objs[1] = shifted(&objs[1], Vector3::new(0.009, 0.012, 0.0));
    let r = pose_recall(&t, &objs, &[0.005, 0.010, 0.020]).unwrap();
    assert_eq!(r, vec![7.0 / 9.0, 8.0 / 9.0, 1.0]);
    let ts = transfer_success(&t, &objs, 0.01).unwrap();
    assert_eq!(ts.per_slot.iter().filter(|&&b| b).count(), 8);
    assert!(!ts.all_slots());
    assert!(ts.per_object.iter().all(|&b| b));
    let m = EpisodeMetrics::compute(&PointCloud::default(), &t, &objs, &MetricsParams::default())
        .unwrap();
    assert!((m.adi_mm_mean.unwrap() - (7.0 + 15.0) / 9.0).abs() < 1e-9);
    assert_eq!(m.volumetric_error_pct, 100.0);
    assert_eq!(m.slots_filled, 8);
    assert!(!m.success);
    assert!(pose_recall(&t, &objs, &[f64::NAN]).is_err());
    assert!(transfer_success(&t, &objs, -1.0).is_err());
}

#[test]
fn object_left_outside_the_goal_bin() {
    let t = target9();
    let mut rng = ChaCha8Rng::seed_from_u64(8);
    let mut objs = perfect(&t, &mut rng);
    // Still in the init bin, far away; and one held 5 cm above the walls.
    objs[3].pose = CellConfig::default().init_bin.pose.pose() * Pose::translation(0.0, 0.0, 0.018);
    let above = t.bin_pose * Pose::translation(0.0, 0.0, 0.11 + 0.05);
    objs[5].pose = above;
    let ts = transfer_success(&t, &objs, 0.01).unwrap();
    assert!(!ts.per_object[3] && !ts.per_object[5]);
    assert_eq!(ts.per_object.iter().filter(|&&b| b).count(), 7);
    assert_eq!(ts.per_slot.iter().filter(|&&b| b).count(), 7);
    let m = EpisodeMetrics::compute(&PointCloud::default(), &t, &objs, &MetricsParams::default())
        .unwrap();
    assert_eq!(m.objects_transferred, 7);
    assert_eq!(m.pose_recall["20"], 7.0 / 9.0);
    // The mean ADI is over the 7 placements (all exact), not over the two
    // objects that never arrived; those still appear per slot.
    assert!(m.adi_mm_mean.unwrap() < 1e-9);
    let far: Vec<f64> = m
        .adi_mm_per_slot
        .iter()
        .flatten()
        .copied()
        .filter(|&d| d > 1.0)
        .collect();
    assert_eq!(far.len(), 2);
    // Fewer objects than slots: the missing slots have no match.
    let few = &objs[..4];
    let a = assign_slots(&t, few);
    assert_eq!(a.iter().filter(|x| x.is_some()).count(), 4);
    assert!(pose_recall(&t, few, &[0.02]).unwrap()[0] <= 4.0 / 9.0);
}

#[test]
fn assignment_is_optimal_against_brute_force() {
    let t = plan_grid(&goal(), &soap(), StableFace::Wide, 5).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    for round in 0..30 {
        // 5 slots, 4..=6 objects jittered around random slots.
        let n_obj = 4 + round % 3;
        let objs: Vec<PlacedObject> = (0..n_obj)
            .map(|_| {
                let s = &t.slots[rng.random_range(0..5)];
                let d = Vector3::new(
                    rng.random_range(-0.06..0.06),
                    rng.random_range(-0.06..0.06),
                    rng.random_range(0.0..0.02),
                );
                let yaw = UnitQuaternion::from_axis_angle(
                    &Vector3::z_axis(),
                    rng.random_range(-0.5..0.5),
                );
                PlacedObject {
                    catalog: "soap".into(),
                    size_m: s.size_m,
                    pose: Translation3::from(d) * s.pose * yaw,
                }
            })
            .collect();
        let cost = |i: usize, j: usize| adi_m(&t.slots[i].size_m, &t.slots[i].pose, &objs[j].pose);
        let got: f64 = assign_slots(&t, &objs)
            .iter()
            .flatten()
            .map(|m| m.adi_m)
            .sum();
        // Brute force over all injections between the smaller and the larger set.
        let mut best = f64::INFINITY;
        if n_obj >= 5 {
            let mut p: Vec<usize> = (0..n_obj).collect();
            permute(&mut p, 0, &mut |p| {
                best = best.min((0..5).map(|i| cost(i, p[i])).sum());
            });
        } else {
            let mut p: Vec<usize> = (0..5).collect();
            permute(&mut p, 0, &mut |p| {
                best = best.min((0..n_obj).map(|j| cost(p[j], j)).sum());
            });
        }
        assert!((got - best).abs() < 1e-9, "round {round}: {got} vs {best}");
    }
}

fn permute(v: &mut Vec<usize>, k: usize, f: &mut dyn FnMut(&[usize])) {
    if k == v.len() {
        f(v);
        return;
    }
    for i in k..v.len() {
        v.swap(k, i);
        permute(v, k + 1, f);
        v.swap(k, i);
    }
}

#[test]
fn catalog_types_are_respected() {
    let cell = CellConfig::default();
    let tp = cell.object("toothpaste").unwrap().clone();
    let t = plan_mixed(
        &goal(),
        &[
            (soap(), StableFace::Wide, 2),
            (tp.clone(), StableFace::Wide, 1),
        ],
    )
    .unwrap();
    // A soap bar sitting exactly in the toothpaste slot does not fill it.
    let objs = vec![
        PlacedObject {
            catalog: "soap".into(),
            size_m: t.slots[0].size_m,
            pose: t.slots[0].pose,
        },
        PlacedObject {
            catalog: "soap".into(),
            size_m: t.slots[0].size_m,
            pose: t.slots[2].pose,
        },
    ];
    let a = assign_slots(&t, &objs);
    assert!(a[2].is_none());
    assert_eq!(a[0].unwrap().object, 0);
    let ts = transfer_success(&t, &objs, 0.01).unwrap();
    assert_eq!(ts.per_slot, vec![true, false, false]);
}

#[test]
fn metrics_serialize_with_the_agreed_keys() {
    let t = target9();
    let mut rng = ChaCha8Rng::seed_from_u64(10);
    let objs = perfect(&t, &mut rng);
    let m = EpisodeMetrics::compute(&top_faces(&t, &objs), &t, &objs, &MetricsParams::default())
        .unwrap();
    let js = serde_json::to_value(&m).unwrap();
    for k in [
        "volumetric_error_pct",
        "adi_mm_mean",
        "pose_recall",
        "slots_filled",
        "objects_transferred",
        "slot_success",
        "object_success",
    ] {
        assert!(js.get(k).is_some(), "missing {k}");
    }
    assert!(js["pose_recall"].get("10").is_some());
    let back: EpisodeMetrics = serde_json::from_value(js).unwrap();
    assert_eq!(back, m);
    // Deterministic: the same inputs give bit-identical metrics.
    let again =
        EpisodeMetrics::compute(&top_faces(&t, &objs), &t, &objs, &MetricsParams::default())
            .unwrap();
    assert_eq!(again, m);
}
