//! ADAPTIVEPUSH (Alg. 2) on synthetic point clouds of soap bars at known
//! poses: collision-free pre-push poses, push vectors, the local-minimum
//! check, typed failures, determinism.

mod push_support;

use nalgebra::{Point3, Vector3};
use push_support::*;
use tightpack_env::geom::{pose_xyz_rpy, MASK_TOOL};
use tightpack_env::{PointCloud, Pose};
use tightpack_scripted::push::{adaptive_push, footprint, PushFailure, PushParams};

/// Points of `cloud` that collide with the box of `size` at `pose` expanded
/// by `eps` under the column rule (higher than the box bottom).
fn colliding(cloud: &PointCloud, pose: &Pose, size: &Vector3<f64>, eps: f64) -> usize {
    let bottom = pose.translation.vector.z - size.z / 2.0;
    cloud
        .points_m
        .iter()
        .zip(&cloud.mask)
        .filter(|(p, m)| {
            let l = pose.inverse_transform_point(&Point3::new(p.x, p.y, pose.translation.vector.z));
            **m != MASK_TOOL
                && p.z > bottom + 1e-9
                && l.x.abs() < size.x / 2.0 + eps
                && l.y.abs() < size.y / 2.0 + eps
        })
        .count()
}

fn params() -> PushParams {
    PushParams::paper(SOAP[2], 0.01)
}

#[test]
fn paper_defaults() {
    let p = PushParams::default();
    assert!((p.expansion_m - 0.0125).abs() < 1e-12, "eps = 1.25 x 1 cm");
    assert!((p.raise_m - 0.009).abs() < 1e-12, "h = 0.25 x 36 mm");
    assert!((p.step_m - 0.005).abs() < 1e-12, "5 mm steps");
    let q = PushParams::paper(0.04, 0.02);
    assert!((q.expansion_m - 0.025).abs() < 1e-12 && (q.raise_m - 0.01).abs() < 1e-12);
}

#[test]
fn free_target_needs_no_push() {
    // Only the floor, and the top of a layer below the target: never collide.
    let mut cloud = PointCloud::default();
    add_floor(&mut cloud, [-0.2, 0.2], [-0.15, 0.15], 0.004, &[]);
    let below = pose_xyz_rpy([0.0, 0.0, SOAP[2] / 2.0], [0.0; 3]);
    add_box(&mut cloud, &below, &soap(), 0.003, 1, false);
    let target = pose_xyz_rpy([0.0, 0.0, 1.5 * SOAP[2]], [0.0, 0.0, 0.3]);
    let plan = adaptive_push(&cloud, &target, &soap(), &params()).unwrap();
    assert_eq!(plan.iterations, 1);
    assert_eq!(plan.push_m, Vector3::zeros());
    let want = target.translation.vector + Vector3::new(0.0, 0.0, params().raise_m);
    assert!((plan.pre_push.translation.vector - want).norm() < 1e-12);
    assert_eq!(plan.pre_push.rotation, target.rotation);
    assert_eq!(plan.end, plan.pre_push);
    assert_eq!(plan.expansion_m, params().expansion_m);
}

#[test]
fn single_intruder_pushes_directly_away() {
    // A neighbour on +x intruding 8 mm into the slot.
    let nb = resting(SOAP[0] - 0.008, 0.0, 0.0);
    let cloud = scene_cloud(&[nb], 0.002);
    let target = resting(0.0, 0.0, 0.0);
    let p = params();
    let plan = adaptive_push(&cloud, &target, &soap(), &p).unwrap();
    // Needs 8 mm + eps = 20.5 mm clearance: four 5 mm steps along -x and a
    // last one of the remaining 0.5 mm + 0.1 mm (the corner points of the
    // neighbour add a sub-millimetre sideways wobble).
    assert!(
        (plan.push_m.x - 0.0206).abs() < 1e-4,
        "push {:?}",
        plan.push_m
    );
    assert!(plan.push_m.y.abs() < 1e-3 && plan.push_m.z == 0.0);
    let d = plan.end.translation.vector - plan.pre_push.translation.vector;
    assert!(
        (d - plan.push_m).norm() < 1e-12,
        "d = RAISE(target, h) - p_pre"
    );
    assert_eq!(
        colliding(&cloud, &plan.pre_push, &soap(), plan.expansion_m),
        0
    );
}

#[test]
fn surrounded_target_gets_collision_free_pre_push() {
    let size = soap();
    let target = grid_slot(1, 1);
    for seed in 0..60u64 {
        let mut r = rng(seed);
        let nbs = offset_neighbours(&mut r, &PLACED_BEFORE_CENTRE, 0.006, 4f64.to_radians());
        let cloud = scene_cloud(&nbs, 0.002);
        let p = params();
        let plan = adaptive_push(&cloud, &target, &size, &p)
            .unwrap_or_else(|e| panic!("seed {seed}: {e}"));
        // No cloud point in the expanded box at the pre-push pose.
        assert_eq!(
            colliding(&cloud, &plan.pre_push, &size, plan.expansion_m),
            0,
            "seed {seed}"
        );
        // Against the true neighbour boxes: separated by the expansion, up to
        // the 2 mm sampling of the cloud.
        let expanded = size + Vector3::new(2.0, 2.0, 0.0) * (plan.expansion_m - 0.0021).max(0.0);
        let me = corners(&plan.pre_push, &expanded);
        for nb in &nbs {
            let depth = overlap_depth(&me, &corners(nb, &size));
            assert!(depth == 0.0, "seed {seed}: overlap {depth}");
        }
        // The push is planar, at most the offset bound, and ends at the target
        // raised by h.
        assert_eq!(plan.push_m.z, 0.0);
        assert!(plan.push_m.norm() <= p.max_offset_m + 1e-12);
        let end = target.translation.vector + Vector3::new(0.0, 0.0, p.raise_m);
        assert!((plan.end.translation.vector - end).norm() < 1e-12);
        // The placed row lies at -y: the pre-push leans away from it (+y) and
        // the push goes back towards it.
        assert!(plan.push_m.y < 0.0, "seed {seed}: push {:?}", plan.push_m);
    }
}

#[test]
fn local_minimum_shrinks_the_expansion() {
    // Neighbours on both sides leave 4 mm of clearance each: eps = 12.5 mm is
    // blocked symmetrically (no push direction); halving twice (3.125 mm) fits.
    let gap = 0.004;
    let nbs = [
        resting(SOAP[0] + gap, 0.0, 0.0),
        resting(-SOAP[0] - gap, 0.0, 0.0),
    ];
    let cloud = scene_cloud(&nbs, 0.002);
    let target = resting(0.0, 0.0, 0.0);
    let p = params();
    let plan = adaptive_push(&cloud, &target, &soap(), &p).unwrap();
    assert!(
        (plan.expansion_m - p.expansion_m / 4.0).abs() < 1e-12,
        "eps {}",
        plan.expansion_m
    );
    assert!(plan.push_m.norm() < 1e-12);
    assert!(plan.iterations > 2);
}

#[test]
fn no_room_is_a_typed_local_minimum() {
    // Both neighbours intrude 3 mm: even eps = 0 collides, no direction helps.
    let nbs = [
        resting(SOAP[0] - 0.003, 0.0, 0.0),
        resting(-SOAP[0] + 0.003, 0.0, 0.0),
    ];
    let cloud = scene_cloud(&nbs, 0.002);
    let err = adaptive_push(&cloud, &resting(0.0, 0.0, 0.0), &soap(), &params()).unwrap_err();
    match err {
        PushFailure::LocalMinimum {
            colliding_points, ..
        } => assert!(colliding_points > 0),
        other => panic!("expected LocalMinimum, got {other:?}"),
    }
    assert_eq!(err.reason(), "push_local_minimum");
}

#[test]
fn max_iters_is_typed() {
    let nb = resting(SOAP[0] - 0.02, 0.0, 0.0);
    let cloud = scene_cloud(&[nb], 0.002);
    let p = PushParams {
        max_iters: 3,
        ..params()
    };
    let err = adaptive_push(&cloud, &resting(0.0, 0.0, 0.0), &soap(), &p).unwrap_err();
    match err {
        PushFailure::MaxIters {
            iterations,
            colliding_points,
            expansion_m,
        } => {
            assert_eq!(iterations, 3);
            assert!(colliding_points > 0);
            assert_eq!(expansion_m, p.expansion_m);
        }
        other => panic!("expected MaxIters, got {other:?}"),
    }
    // The same scene with the default budget succeeds (32.5 mm: six 5 mm
    // steps and one of 2.6 mm).
    let plan = adaptive_push(&cloud, &resting(0.0, 0.0, 0.0), &soap(), &params()).unwrap();
    assert!((plan.push_m.x - 0.0326).abs() < 1e-4, "{:?}", plan.push_m);
    assert_eq!(plan.iterations, 8);
}

#[test]
fn tool_points_and_points_above_the_cap_are_ignored() {
    let mut cloud = PointCloud::default();
    add_box(
        &mut cloud,
        &resting(0.01, 0.0, 0.0),
        &soap(),
        0.003,
        MASK_TOOL,
        false,
    );
    let plan = adaptive_push(&cloud, &resting(0.0, 0.0, 0.0), &soap(), &params()).unwrap();
    assert_eq!(plan.push_m, Vector3::zeros());
    // A held object far above the box, overlapping its +x end, counts only
    // with an unbounded cap.
    let mut held = PointCloud::default();
    add_box(
        &mut held,
        &pose_xyz_rpy([0.09, 0.0, 0.2], [0.0; 3]),
        &soap(),
        0.003,
        7,
        false,
    );
    assert!(
        adaptive_push(&held, &resting(0.0, 0.0, 0.0), &soap(), &params())
            .unwrap()
            .push_m
            .norm()
            > 0.0
    );
    let capped = PushParams {
        max_height_above_box_m: 0.05,
        ..params()
    };
    assert_eq!(
        adaptive_push(&held, &resting(0.0, 0.0, 0.0), &soap(), &capped)
            .unwrap()
            .push_m,
        Vector3::zeros()
    );
}

#[test]
fn bad_input_is_rejected_not_panicking() {
    let cloud = scene_cloud(&[resting(0.1, 0.0, 0.0)], 0.004);
    let t = resting(0.0, 0.0, 0.0);
    let nan = pose_xyz_rpy([f64::NAN, 0.0, 0.0], [0.0; 3]);
    assert!(matches!(
        adaptive_push(&cloud, &nan, &soap(), &params()),
        Err(PushFailure::InvalidInput(_))
    ));
    let tilted = pose_xyz_rpy([0.0, 0.0, 0.02], [0.5, 0.0, 0.0]);
    assert!(matches!(
        adaptive_push(&cloud, &tilted, &soap(), &params()),
        Err(PushFailure::InvalidInput(_))
    ));
    assert!(matches!(
        adaptive_push(&cloud, &t, &Vector3::new(0.1, -0.1, 0.03), &params()),
        Err(PushFailure::InvalidInput(_))
    ));
    for bad in [
        PushParams {
            step_m: 0.0,
            ..params()
        },
        PushParams {
            expansion_m: -0.01,
            ..params()
        },
        PushParams {
            raise_m: f64::NAN,
            ..params()
        },
        PushParams {
            shrink_factor: 1.0,
            ..params()
        },
        PushParams {
            max_iters: 0,
            ..params()
        },
    ] {
        assert!(
            matches!(
                adaptive_push(&cloud, &t, &soap(), &bad),
                Err(PushFailure::InvalidInput(_))
            ),
            "{bad:?}"
        );
    }
    // NaN points in the cloud are skipped.
    let mut c2 = cloud.clone();
    c2.points_m.push(Point3::new(f64::NAN, 0.0, 0.01));
    c2.mask.push(3);
    assert_eq!(
        adaptive_push(&c2, &t, &soap(), &params()),
        adaptive_push(&cloud, &t, &soap(), &params())
    );
}

#[test]
fn footprint_picks_the_vertical_axis() {
    // A bar standing on its end: x vertical.
    let p = pose_xyz_rpy([0.0, 0.0, 0.05], [0.0, std::f64::consts::FRAC_PI_2, 0.2]);
    let f = footprint(&p, &soap()).unwrap();
    assert!((f.height_m - SOAP[0]).abs() < 1e-12);
    let mut h = f.half_m;
    h.sort_by(f64::total_cmp);
    assert!((h[0] - SOAP[2] / 2.0).abs() < 1e-12 && (h[1] - SOAP[1] / 2.0).abs() < 1e-12);
}

#[test]
fn deterministic() {
    let mut r = rng(7);
    let nbs = offset_neighbours(&mut r, &PLACED_BEFORE_CENTRE, 0.006, 0.07);
    let cloud = scene_cloud(&nbs, 0.002);
    let a = adaptive_push(&cloud, &grid_slot(1, 1), &soap(), &params());
    let b = adaptive_push(&cloud, &grid_slot(1, 1), &soap(), &params());
    assert_eq!(a, b);
}
