//! FINECORRECTION (Alg. 4) on synthetic point clouds of a 3x3 soap grid:
//! a perfect arrangement needs nothing, a tilted bar gets a Tilt push along
//! its projected normal, an offset bar a Pull of the offset towards its slot,
//! a turned bar a Pull with a yaw; pivot ordering; the per-object budget;
//! the raised parts a re-pick takes out (`find_misplaced`) and where a
//! part too tilted to re-pick is pressed.

mod push_support;

use nalgebra::{Point3, Vector3};
use push_support::*;
use tightpack_env::geom::pose_xyz_rpy;
use tightpack_env::{PointCloud, Pose};
use tightpack_scripted::correction::{
    find_misplaced, fine_correction_step_goals, top_face_segments, CorrectionDecision,
    CorrectionKind, CorrectionParams, FineCorrection, Misplaced, PivotCorner, SlotGoal,
    PRESS_INSET_M,
};

/// Slot index of grid cell (i, j): row-major from the (-x, -y) corner.
fn idx(i: usize, j: usize) -> usize {
    j * 3 + i
}

fn goals() -> Vec<SlotGoal> {
    let mut g = Vec::new();
    for j in 0..3 {
        for i in 0..3 {
            g.push(SlotGoal {
                pose: grid_slot(i, j),
                size_m: soap(),
                twist_lag_rad: 0.0,
            });
        }
    }
    g
}

/// The grid with some objects replaced (`None` = slot left empty).
fn arrangement(over: &[((usize, usize), Option<Pose>)]) -> Vec<Pose> {
    let mut out = Vec::new();
    for j in 0..3 {
        for i in 0..3 {
            match over.iter().find(|(k, _)| *k == (i, j)) {
                Some((_, Some(p))) => out.push(*p),
                Some((_, None)) => {}
                None => out.push(grid_slot(i, j)),
            }
        }
    }
    out
}

fn cloud_of(objects: &[Pose], mask_free: bool) -> PointCloud {
    let mut c = scene_cloud(objects, 0.0015);
    add_walls(&mut c, [0.36, 0.28], 0.11, 0.01, 0.002, mask_free);
    if mask_free {
        c.mask.iter_mut().for_each(|m| *m = 0);
    }
    c
}

fn step(
    cloud: &PointCloud,
    params: &CorrectionParams,
) -> Option<tightpack_scripted::correction::CorrectionAction> {
    fine_correction_step_goals(cloud, &goals(), &Pose::identity(), params)
}

/// A bar in slot `(2, 1)` with its -x end raised onto the neighbour in
/// `(1, 1)` by a tilt of `deg` about y, its +x bottom edge on the floor.
fn tilted_bar(deg: f64) -> Pose {
    let t = deg.to_radians();
    let (hx, hz) = (SOAP[0] / 2.0, SOAP[2] / 2.0);
    let z = hx * t.sin() + hz * t.cos();
    pose_xyz_rpy([SOAP[0] + 0.01, 0.0, z], [0.0, t, 0.0])
}

#[test]
fn perfect_arrangement_needs_no_correction() {
    for mask_free in [false, true] {
        let cloud = cloud_of(&arrangement(&[]), mask_free);
        let segs = top_face_segments(
            &cloud,
            &goals(),
            &Pose::identity(),
            &CorrectionParams::default(),
        );
        assert_eq!(segs.len(), 9, "mask_free {mask_free}");
        for s in &segs {
            assert!(s.normal.z > 0.9999, "{:?}", s.normal);
            assert!((s.centre_m.z - SOAP[2]).abs() < 0.001, "{:?}", s.centre_m);
        }
        assert_eq!(
            step(&cloud, &CorrectionParams::default()),
            None,
            "mask_free {mask_free}"
        );
    }
}

#[test]
fn offset_bar_is_pulled_by_its_offset() {
    for (d, mask_free) in [
        (Vector3::new(0.02, 0.0, 0.0), false),
        (Vector3::new(0.012, 0.016, 0.0), false),
    ] {
        // The corner bar (2, 2) pulled out of the grid by 2 cm.
        let s = grid_slot(2, 2).translation.vector + d;
        let cloud = cloud_of(
            &arrangement(&[((2, 2), Some(resting(s.x, s.y, 0.0)))]),
            mask_free,
        );
        let a = step(&cloud, &CorrectionParams::default()).expect("an action");
        assert_eq!(a.kind, CorrectionKind::Pull);
        assert_eq!(a.slot, idx(2, 2));
        assert!(a.suction);
        assert!(
            (a.push_m + d).norm() < 0.002,
            "push {:?} for offset {d:?}",
            a.push_m
        );
        assert_eq!(a.push_m.z, 0.0);
        assert!(a.yaw_rad.abs() < 1f64.to_radians(), "{a:?}");
        // Hausdorff of a translated rectangle = the translation's length.
        assert!((a.error - d.norm()).abs() < 0.0025, "beta {}", a.error);
        // The tool starts on the top face centre.
        let st = a.start.translation.vector;
        assert!((st.xy() - s.xy()).norm() < 0.002 && (st.z - SOAP[2]).abs() < 1e-6);
    }
}

#[test]
fn turned_bar_is_pulled_with_a_yaw() {
    let s = grid_slot(2, 2).translation.vector;
    let cloud = cloud_of(
        &arrangement(&[((2, 2), Some(resting(s.x, s.y, 8f64.to_radians())))]),
        false,
    );
    let a = step(&cloud, &CorrectionParams::default()).expect("an action");
    assert_eq!((a.kind, a.slot), (CorrectionKind::Pull, idx(2, 2)));
    assert!(
        (a.yaw_rad + 8f64.to_radians()).abs() < 1f64.to_radians(),
        "yaw {}",
        a.yaw_rad.to_degrees()
    );
    assert!(a.push_m.norm() < 0.002);
    // 3° is within tau (corner shift under 5 mm): nothing to do.
    let cloud = cloud_of(
        &arrangement(&[((2, 2), Some(resting(s.x, s.y, 3f64.to_radians())))]),
        false,
    );
    assert_eq!(step(&cloud, &CorrectionParams::default()), None);
}

#[test]
fn small_offsets_within_tau_are_left_alone() {
    let s = grid_slot(2, 2).translation.vector;
    let cloud = cloud_of(
        &arrangement(&[((2, 2), Some(resting(s.x + 0.004, s.y, 0.0)))]),
        false,
    );
    assert_eq!(step(&cloud, &CorrectionParams::default()), None);
    let tight = CorrectionParams {
        tau_m: 0.003,
        ..Default::default()
    };
    let a = step(&cloud, &tight).expect("4 mm > 3 mm");
    assert_eq!((a.kind, a.slot), (CorrectionKind::Pull, idx(2, 2)));
    assert!((a.push_m.x + 0.004).abs() < 0.0015, "{a:?}");
}

#[test]
fn tilted_bar_is_pushed_along_its_projected_normal() {
    for (deg, mask_free) in [(15.0, false), (22.0, false), (15.0, true)] {
        let bar = tilted_bar(deg);
        let cloud = cloud_of(&arrangement(&[((2, 1), Some(bar))]), mask_free);
        let p = CorrectionParams::default();
        let a = step(&cloud, &p).expect("an action");
        assert_eq!(a.kind, CorrectionKind::Tilt, "{deg}° mask_free {mask_free}");
        assert_eq!(a.slot, idx(2, 1));
        assert!(!a.suction && a.yaw_rad == 0.0);
        assert!(
            (a.error - deg.to_radians()).abs() < 1f64.to_radians(),
            "tilt {}",
            a.error.to_degrees()
        );
        // Along +x (the face normal leans away from the raised end), by
        // alpha * sin(tilt) plus the approach clearance.
        let dir = a.push_m.normalize();
        assert!(dir.x > 0.999, "direction {dir:?}");
        let want = p.alpha_m * deg.to_radians().sin() + p.push_clearance_m;
        assert!(
            (a.push_m.norm() - want).abs() < 0.001,
            "{} vs {want}",
            a.push_m.norm()
        );
        // Start behind the raised (-x) end, below its top edge, above the
        // neighbour it rests on.
        let hi = bar * Point3::new(-SOAP[0] / 2.0, 0.0, SOAP[2] / 2.0);
        let st = a.start.translation.vector;
        assert!(
            st.x < hi.x - p.cup_radius_m,
            "start {st:?} raised edge {hi:?}"
        );
        assert!(st.x > hi.x - p.cup_radius_m - p.push_clearance_m - 0.004);
        assert!(
            st.z < hi.z && st.z >= SOAP[2] + 0.003 - 1e-9,
            "start z {} edge {}",
            st.z,
            hi.z
        );
    }
}

#[test]
fn pivot_order_decides_which_error_comes_first() {
    let s = grid_slot(0, 0).translation.vector;
    let objs = arrangement(&[
        ((0, 0), Some(resting(s.x - 0.015, s.y, 0.0))),
        ((2, 1), Some(tilted_bar(15.0))),
    ]);
    let cloud = cloud_of(&objs, false);
    let near = CorrectionParams {
        pivot: PivotCorner::MinXMinY,
        ..Default::default()
    };
    assert_eq!(
        step(&cloud, &near).map(|a| (a.kind, a.slot)),
        Some((CorrectionKind::Pull, idx(0, 0)))
    );
    let far = CorrectionParams {
        pivot: PivotCorner::MaxXMaxY,
        ..Default::default()
    };
    assert_eq!(
        step(&cloud, &far).map(|a| (a.kind, a.slot)),
        Some((CorrectionKind::Tilt, idx(2, 1)))
    );
}

#[test]
fn empty_slots_are_not_corrected() {
    // Only the first row placed, exactly: the other slots have no segment.
    let objs = arrangement(&[
        ((0, 1), None),
        ((1, 1), None),
        ((2, 1), None),
        ((0, 2), None),
        ((1, 2), None),
        ((2, 2), None),
    ]);
    assert_eq!(
        step(&cloud_of(&objs, false), &CorrectionParams::default()),
        None
    );
}

#[test]
fn budget_of_four_per_object() {
    let s = grid_slot(2, 2).translation.vector;
    let cloud = cloud_of(
        &arrangement(&[((2, 2), Some(resting(s.x + 0.02, s.y, 0.0)))]),
        false,
    );
    let mut fc = FineCorrection::new(CorrectionParams::default(), 9);
    for k in 0..4 {
        match fc.next_action_goals(&cloud, &goals(), &Pose::identity()) {
            CorrectionDecision::Act(a) => assert_eq!(a.slot, idx(2, 2), "round {k}"),
            other => panic!("round {k}: {other:?}"),
        }
    }
    assert_eq!(fc.counts()[idx(2, 2)], 4);
    assert_eq!(fc.total(), 4);
    assert_eq!(
        fc.next_action_goals(&cloud, &goals(), &Pose::identity()),
        CorrectionDecision::BudgetExhausted
    );
    let perfect = cloud_of(&arrangement(&[]), false);
    assert_eq!(
        fc.next_action_goals(&perfect, &goals(), &Pose::identity()),
        CorrectionDecision::Done
    );
}

#[test]
fn the_no_progress_rule_settles_a_slot_whose_pull_did_not_help_and_reopens_it_when_it_moves() {
    let s = grid_slot(2, 2).translation.vector;
    let at = |dx: f64| {
        cloud_of(
            &arrangement(&[((2, 2), Some(resting(s.x + dx, s.y, 0.0)))]),
            false,
        )
    };
    let params = CorrectionParams {
        min_progress_m: 0.001,
        ..CorrectionParams::default()
    };
    let mut fc = FineCorrection::new(params, 9);
    let beta = |d: CorrectionDecision| match d {
        CorrectionDecision::Act(a) => {
            assert_eq!(a.slot, idx(2, 2));
            a.error
        }
        other => panic!("{other:?}"),
    };
    // the first pull at 20 mm; the object moved to 12 mm: progress, pull again
    let b0 = beta(fc.next_action_goals(&at(0.02), &goals(), &Pose::identity()));
    let b1 = beta(fc.next_action_goals(&at(0.012), &goals(), &Pose::identity()));
    assert!(b1 < b0 - 0.001, "{b0} -> {b1}");
    // the object did not move (12.3 mm): settled, nothing else to do
    assert_eq!(
        fc.next_action_goals(&at(0.0123), &goals(), &Pose::identity()),
        CorrectionDecision::NoProgress
    );
    assert_eq!(fc.settled(), vec![idx(2, 2)]);
    assert_eq!(fc.counts()[idx(2, 2)], 2);
    // a later placement pushed it to 20 mm: corrected again
    beta(fc.next_action_goals(&at(0.02), &goals(), &Pose::identity()));
    assert!(fc.settled().is_empty());
    assert_eq!(fc.counts()[idx(2, 2)], 3);
    // with the rule off (the default) the same sequence pulls every time
    let mut off = FineCorrection::new(CorrectionParams::default(), 9);
    for dx in [0.02, 0.012, 0.0123, 0.0123] {
        beta(off.next_action_goals(&at(dx), &goals(), &Pose::identity()));
    }
    assert_eq!(
        off.next_action_goals(&at(0.0123), &goals(), &Pose::identity()),
        CorrectionDecision::BudgetExhausted
    );
}

#[test]
fn a_slot_moved_after_its_budget_was_spent_gets_one_fresh_budget() {
    let s = grid_slot(2, 2).translation.vector;
    let at = |dx: f64| {
        cloud_of(
            &arrangement(&[((2, 2), Some(resting(s.x + dx, s.y, 0.0)))]),
            false,
        )
    };
    let run = |params: CorrectionParams| {
        let mut fc = FineCorrection::new(params, 9);
        // four pulls that leave the bar 8 mm off: the budget is spent
        for _ in 0..4 {
            assert!(matches!(
                fc.next_action_goals(&at(0.008), &goals(), &Pose::identity()),
                CorrectionDecision::Act(_)
            ));
        }
        let same = fc.next_action_goals(&at(0.008), &goals(), &Pose::identity());
        // a later placement shoves it to 20 mm
        let shoved = fc.next_action_goals(&at(0.02), &goals(), &Pose::identity());
        (fc, same, shoved)
    };
    let (mut fc, same, shoved) = run(CorrectionParams::default());
    assert_eq!(
        same,
        CorrectionDecision::BudgetExhausted,
        "no growth, no refresh"
    );
    match shoved {
        CorrectionDecision::Act(a) => assert_eq!(a.slot, idx(2, 2)),
        other => panic!("not refreshed: {other:?}"),
    }
    assert_eq!(fc.counts()[idx(2, 2)], 1);
    // the fresh budget is the only one: spent again, a second shove is left
    for _ in 0..3 {
        assert!(matches!(
            fc.next_action_goals(&at(0.008), &goals(), &Pose::identity()),
            CorrectionDecision::Act(_)
        ));
    }
    assert_eq!(
        fc.next_action_goals(&at(0.03), &goals(), &Pose::identity()),
        CorrectionDecision::BudgetExhausted
    );
    // with the rule off (Alg. 4 as published) the shove is left as well
    let (_, _, off) = run(CorrectionParams {
        refresh_growth_m: 0.0,
        ..CorrectionParams::default()
    });
    assert_eq!(off, CorrectionDecision::BudgetExhausted);
}

#[test]
fn a_turning_pull_goes_past_by_its_slots_twist_lag_and_a_straight_one_does_not() {
    let s = grid_slot(2, 2).translation.vector;
    let lag = 3.25f64.to_radians();
    let lagged: Vec<SlotGoal> = goals()
        .into_iter()
        .map(|g| SlotGoal {
            twist_lag_rad: lag,
            ..g
        })
        .collect();
    let turned = cloud_of(
        &arrangement(&[((2, 2), Some(resting(s.x, s.y, 8f64.to_radians())))]),
        false,
    );
    let act = |cloud: &PointCloud, goals: &[SlotGoal], fraction: f64| {
        let p = CorrectionParams {
            pull_yaw_overshoot_fraction: fraction,
            ..CorrectionParams::default()
        };
        fine_correction_step_goals(cloud, goals, &Pose::identity(), &p).expect("a pull")
    };
    // the default goes past by the whole lag, in the turn's direction (the
    // turn is negative)
    let a = act(&turned, &lagged, 1.0);
    assert!(a.yaw_rad < -5f64.to_radians());
    assert!((a.yaw_overshoot_rad - lag).abs() < 1e-12, "{a:?}");
    assert_eq!(CorrectionParams::default().pull_yaw_overshoot_fraction, 1.0);
    let a = act(&turned, &lagged, 0.5);
    assert!((a.yaw_overshoot_rad - 0.5 * lag).abs() < 1e-12);
    // the paper's straight turn, and a slot of unknown lag
    assert_eq!(act(&turned, &lagged, 0.0).yaw_overshoot_rad, 0.0);
    assert_eq!(act(&turned, &goals(), 1.0).yaw_overshoot_rad, 0.0);
    // a pull without a turn does not twist the cup
    let shifted = cloud_of(
        &arrangement(&[((2, 2), Some(resting(s.x + 0.02, s.y, 0.0)))]),
        false,
    );
    let a = act(&shifted, &lagged, 1.0);
    assert_eq!(a.yaw_rad, 0.0);
    assert_eq!(a.yaw_overshoot_rad, 0.0);
    // out of range is refused as every other parameter
    let bad = CorrectionParams {
        pull_yaw_overshoot_fraction: f64::NAN,
        ..CorrectionParams::default()
    };
    assert!(fine_correction_step_goals(&turned, &lagged, &Pose::identity(), &bad).is_none());
}

#[test]
fn a_pull_carries_its_overshoot() {
    let s = grid_slot(2, 2).translation.vector;
    let cloud = cloud_of(
        &arrangement(&[((2, 2), Some(resting(s.x + 0.02, s.y, 0.0)))]),
        false,
    );
    let p = CorrectionParams {
        pull_overshoot_m: 0.0025,
        ..CorrectionParams::default()
    };
    let a = step(&cloud, &p).expect("a pull");
    assert_eq!(a.overshoot_m, 0.0025);
    let a = step(&cloud, &CorrectionParams::default()).expect("a pull");
    assert_eq!(a.overshoot_m, 0.0);
}

#[test]
fn bad_input_gives_no_action() {
    let cloud = cloud_of(&arrangement(&[]), false);
    let bad = CorrectionParams {
        voxel_m: 0.0,
        ..Default::default()
    };
    assert_eq!(step(&cloud, &bad), None);
    let mut g = goals();
    g[0].pose = pose_xyz_rpy([f64::NAN, 0.0, 0.0], [0.0; 3]);
    // A slot with a non-finite pose is skipped (its bar matches no slot).
    assert_eq!(
        fine_correction_step_goals(&cloud, &g, &Pose::identity(), &CorrectionParams::default()),
        None
    );
    let bad_bin = pose_xyz_rpy([0.0, f64::INFINITY, 0.0], [0.0; 3]);
    assert_eq!(
        fine_correction_step_goals(&cloud, &goals(), &bad_bin, &CorrectionParams::default()),
        None
    );
    assert_eq!(
        step(&PointCloud::default(), &CorrectionParams::default()),
        None
    );
}

#[test]
fn deterministic() {
    let s = grid_slot(1, 2).translation.vector;
    let cloud = cloud_of(
        &arrangement(&[((1, 2), Some(resting(s.x, s.y + 0.01, 0.1)))]),
        true,
    );
    let a = step(&cloud, &CorrectionParams::default());
    assert!(a.is_some());
    assert_eq!(a, step(&cloud, &CorrectionParams::default()));
}

/// Add depth-like noise: each point moves along z by the sum of three
/// uniforms (about Gaussian, sigma `sigma_m`) and drops out with probability
/// `dropout`.
fn noisy(cloud: &PointCloud, seed: u64, sigma_m: f64, dropout: f64) -> PointCloud {
    use rand::Rng;
    let mut r = rng(seed);
    let a = sigma_m; // sum of three U(-a, a) has sigma a
    let mut out = PointCloud::default();
    for (p, m) in cloud.points_m.iter().zip(&cloud.mask) {
        if r.random_bool(dropout) {
            continue;
        }
        let dz: f64 = (0..3).map(|_| r.random_range(-a..=a)).sum();
        out.points_m.push(Point3::new(p.x, p.y, p.z + dz));
        out.mask.push(*m);
    }
    out
}

#[test]
fn robust_to_depth_noise_and_dropouts() {
    // SR300 at 0.6 m: axial sigma about 0.55 mm; 5 % dropouts.
    let perfect = cloud_of(&arrangement(&[]), false);
    let s = grid_slot(2, 2).translation.vector;
    let offset = cloud_of(
        &arrangement(&[((2, 2), Some(resting(s.x + 0.02, s.y, 0.0)))]),
        false,
    );
    let tilted = cloud_of(&arrangement(&[((2, 1), Some(tilted_bar(15.0)))]), false);
    for seed in 0..10 {
        let p = CorrectionParams::default();
        assert_eq!(
            step(&noisy(&perfect, seed, 0.00055, 0.05), &p),
            None,
            "seed {seed}"
        );
        let a = step(&noisy(&offset, seed, 0.00055, 0.05), &p).expect("offset");
        assert_eq!((a.kind, a.slot), (CorrectionKind::Pull, idx(2, 2)));
        assert!(
            (a.push_m.x + 0.02).abs() < 0.002 && a.push_m.y.abs() < 0.002,
            "{a:?}"
        );
        let t = step(&noisy(&tilted, seed, 0.00055, 0.05), &p).expect("tilt");
        assert_eq!((t.kind, t.slot), (CorrectionKind::Tilt, idx(2, 1)));
    }
}

/// Slot `(i, j)` of a 3x3 soap grid with `gap_m` between neighbouring bars
/// (the default goal bin leaves about 7 mm), centred at the origin.
fn gap_slot(i: usize, j: usize, gap_m: f64) -> Pose {
    resting(
        (i as f64 - 1.0) * (SOAP[0] + gap_m),
        (j as f64 - 1.0) * (SOAP[1] + gap_m),
        0.0,
    )
}

fn gap_goals(gap_m: f64) -> Vec<SlotGoal> {
    let mut g = Vec::new();
    for j in 0..3 {
        for i in 0..3 {
            g.push(SlotGoal {
                pose: gap_slot(i, j, gap_m),
                size_m: soap(),
                twist_lag_rad: 0.0,
            });
        }
    }
    g
}

fn mask_free_cloud(objects: &[Pose]) -> PointCloud {
    let mut cloud = scene_cloud(objects, 0.0015);
    cloud.mask.iter_mut().for_each(|m| *m = 0);
    cloud
}

/// The mask-free segments' centres, by the slot nearest each (m).
fn mask_free_centres(objects: &[Pose], goals: &[SlotGoal]) -> Vec<(usize, Point3<f64>)> {
    let segs = top_face_segments(
        &mask_free_cloud(objects),
        goals,
        &Pose::identity(),
        &CorrectionParams::default(),
    );
    segs.iter()
        .map(|s| {
            let d =
                |k: usize| (goals[k].pose.translation.vector.xy() - s.centre_m.coords.xy()).norm();
            let k = (0..goals.len())
                .min_by(|&a, &b| d(a).total_cmp(&d(b)))
                .unwrap();
            (k, s.centre_m)
        })
        .collect()
}

#[test]
fn without_masks_a_bar_touching_its_neighbour_keeps_its_offset() {
    // Column i = 0: the bar of (0, 1) 9 mm towards (0, 0), which is 2 mm off
    // the other way, so the two touch across the 7 mm gap; (0, 2) moved with
    // (0, 1). The slots' cells would cut (0, 1) at the middle of the gap and
    // give the cut-off sliver to (0, 0): both read 4 mm wrong. The anchored
    // rectangles read every bar within 2 mm (a bar alone reads 0.7-1.2 mm off
    // in this synthetic cloud: the voxels of its edges).
    let gap = 0.007;
    let goals = gap_goals(gap);
    let mut objects = Vec::new();
    let mut truth = Vec::new();
    for j in 0..3 {
        for i in 0..3 {
            let s = gap_slot(i, j, gap).translation.vector;
            let dy = match (i, j) {
                (0, 0) => -0.002,
                (0, _) => -0.009,
                _ => 0.0,
            };
            objects.push(resting(s.x, s.y + dy, 0.0));
            truth.push(Point3::new(s.x, s.y + dy, SOAP[2]));
        }
    }
    let segs = mask_free_centres(&objects, &goals);
    assert_eq!(segs.len(), 9, "{segs:?}");
    let errs: Vec<(usize, f64)> = segs
        .iter()
        .map(|(k, c)| (*k, (c.xy() - truth[*k].xy()).norm() * 1e3))
        .collect();
    assert!(errs.iter().all(|(_, e)| *e < 2.0), "{errs:.2?}");
    // so fine correction pulls (0, 1) by its offset
    let a = fine_correction_step_goals(
        &mask_free_cloud(&objects),
        &goals,
        &Pose::identity(),
        &CorrectionParams::default(),
    )
    .expect("a pull");
    assert_eq!((a.kind, a.slot), (CorrectionKind::Pull, idx(0, 1)));
    assert!(
        (a.push_m.y - 0.009).abs() < 0.002 && a.push_m.x.abs() < 0.002,
        "{a:?}"
    );
}

#[test]
fn without_masks_one_bar_across_two_slots_is_one_segment() {
    // The first bar placed 30 mm off slot (0, 0) towards (0, 1): its face
    // reaches well into the next slot's cell but holds one face's points.
    let gap = 0.007;
    let goals = gap_goals(gap);
    let s = gap_slot(0, 0, gap).translation.vector;
    let segs = mask_free_centres(&[resting(s.x, s.y + 0.03, 0.0)], &goals);
    assert_eq!(segs.len(), 1, "{segs:?}");
    let c = segs[0].1;
    assert!(
        (c.x - s.x).abs() < 0.002 && (c.y - s.y - 0.03).abs() < 0.002,
        "{c:?}"
    );
}

#[test]
fn without_masks_a_face_spread_over_two_voxel_layers_is_not_cut_in_two() {
    // A tight grid (1 mm gaps) with its top faces exactly at a voxel layer's
    // boundary (z = 15 voxels) and the face points alternately 0.3 mm above
    // and below it, as depth noise spreads a face over two voxel layers:
    // each face has about twice as many voxels as planar cells. Row j = 0
    // and (0, 1) are placed; the bar of (1, 1) sits 16 mm off towards the
    // empty (1, 2), touching (0, 1), so all five faces grow into one region.
    // Its sliver in (1, 2)'s rectangle spans 15 of 68 mm (0.22 of a face):
    // counted in voxels it passed for a face (0.44 > 0.35), the bar was cut
    // in two and each half pulled by half its offset (cube pile 3009 at
    // noise high without masks: a cube pulled into the next slot).
    let gap = 0.001;
    let voxel = CorrectionParams::default().voxel_m;
    let top = 15.0 * voxel;
    let lift = top - SOAP[2];
    let at = |x: f64, y: f64| pose_xyz_rpy([x, y, SOAP[2] / 2.0 + lift], [0.0; 3]);
    let slot = |i: usize, j: usize| {
        let s = gap_slot(i, j, gap).translation.vector;
        at(s.x, s.y)
    };
    let goals: Vec<SlotGoal> = (0..9)
        .map(|k| SlotGoal {
            pose: slot(k % 3, k / 3),
            size_m: soap(),
            twist_lag_rad: 0.0,
        })
        .collect();
    let s11 = slot(1, 1).translation.vector;
    let objects = vec![
        slot(0, 0),
        slot(1, 0),
        slot(2, 0),
        slot(0, 1),
        at(s11.x, s11.y + 0.016),
    ];
    let mut cloud = mask_free_cloud(&objects);
    let mut k = 0;
    for p in cloud.points_m.iter_mut() {
        if (p.z - top).abs() < 1e-9 {
            p.z = top + if k % 2 == 0 { 0.0003 } else { -0.0003 };
            k += 1;
        }
    }
    let params = CorrectionParams::default();
    let segs = top_face_segments(&cloud, &goals, &Pose::identity(), &params);
    assert_eq!(
        segs.len(),
        5,
        "one segment per bar: {:?}",
        segs.iter().map(|s| s.centre_m).collect::<Vec<_>>()
    );
    let near = |x: f64, y: f64| {
        segs.iter()
            .map(|s| (s.centre_m.coords.xy() - nalgebra::Vector2::new(x, y)).norm())
            .fold(f64::INFINITY, f64::min)
    };
    assert!(near(s11.x, s11.y + 0.016) < 0.002, "{segs:?}");
    // so fine correction pulls (1, 1) back by its whole offset
    let a = fine_correction_step_goals(&cloud, &goals, &Pose::identity(), &params).expect("a pull");
    assert_eq!((a.kind, a.slot), (CorrectionKind::Pull, idx(1, 1)));
    assert!(
        (a.push_m.y + 0.016).abs() < 0.002 && a.push_m.x.abs() < 0.002,
        "{a:?}"
    );
}

/// The mask-free segments of `cloud`: exactly one per pose in `at`, each
/// pose with a segment centre within `tol_m` of it (planar); `what` names
/// the faces in the failure message.
fn assert_one_segment_each(
    cloud: &PointCloud,
    goals: &[SlotGoal],
    at: &[Pose],
    tol_m: f64,
    what: &str,
) {
    let segs = top_face_segments(
        cloud,
        goals,
        &Pose::identity(),
        &CorrectionParams::default(),
    );
    let centres: Vec<Point3<f64>> = segs.iter().map(|s| s.centre_m).collect();
    assert_eq!(segs.len(), at.len(), "one segment per {what}: {centres:?}");
    for pose in at {
        let t = pose.translation.vector;
        let d = centres
            .iter()
            .map(|c| (c.coords.xy() - t.xy()).norm())
            .fold(f64::INFINITY, f64::min);
        assert!(d < tol_m, "no segment at {t:?}: {centres:?}");
    }
}

#[test]
fn without_masks_a_mixed_block_keeps_one_segment_per_product_face() {
    // Two small boxes (5 x 5 cm faces) in a column beside two toothpaste
    // boxes (4.5 x 19 cm), as mixed-three's goal arrangement lays its
    // blocks, all 1 mm apart and as high: one region of four faces of two
    // sizes. Counted against one median face size (the toothpaste's), the
    // region held three faces and two boxes became one segment between them
    // (mixed-three pile 3019 without masks: soap bars beside toothpaste).
    const PASTE: [f64; 3] = [0.045, 0.19, 0.035];
    const SMALL: [f64; 3] = [0.05, 0.05, 0.035];
    let (paste, small) = (Vector3::from(PASTE), Vector3::from(SMALL));
    let gap = 0.001;
    // raised half a voxel, so that no top face lies on a voxel layer's
    // boundary (each face one layer thick: voxels and cells agree)
    let z = PASTE[2] / 2.0 + 0.5 * CorrectionParams::default().voxel_m;
    let at = |x: f64, y: f64| pose_xyz_rpy([x, y, z], [0.0; 3]);
    let bx = -(SMALL[0] + gap) / 2.0;
    let poses = [
        (at(bx, -(SMALL[1] + gap) / 2.0), small),
        (at(bx, (SMALL[1] + gap) / 2.0), small),
        (at((PASTE[0] + gap) / 2.0, 0.0), paste),
        (at(1.5 * (PASTE[0] + gap), 0.0), paste),
    ];
    let goals: Vec<SlotGoal> = poses
        .iter()
        .map(|(pose, size_m)| SlotGoal {
            pose: *pose,
            size_m: *size_m,
            twist_lag_rad: 0.0,
        })
        .collect();
    let mut cloud = PointCloud::default();
    for (k, (pose, size)) in poses.iter().enumerate() {
        add_box(&mut cloud, pose, size, 0.0015, (k + 1) as u16, true);
    }
    add_floor(&mut cloud, [-0.2, 0.2], [-0.15, 0.15], 0.003, &poses);
    cloud.mask.iter_mut().for_each(|m| *m = 0);
    let at: Vec<Pose> = poses.iter().map(|(p, _)| *p).collect();
    assert_one_segment_each(&cloud, &goals, &at, 0.003, "face");
}

#[test]
fn without_masks_a_region_of_eight_partly_visible_faces_keeps_eight_segments() {
    // Eight bars of a tight grid (1 mm gaps; slot (2, 2) empty) whose top
    // faces miss one 2.5 mm cell in eight (depth dropouts, in a fixed
    // pattern; a capture also loses the edges' cells to their blended
    // normals): one region of faces under 0.9 visible. Its cells are
    // fewer than 7.5 whole faces', so counted against whole faces it held
    // seven faces and two bars became one segment (soap-no-clearance
    // without masks: twice the corrections).
    let gap = 0.001;
    let goals = gap_goals(gap);
    let objects: Vec<Pose> = (0..8).map(|k| gap_slot(k % 3, k / 3, gap)).collect();
    let full = mask_free_cloud(&objects);
    let v = CorrectionParams::default().voxel_m;
    let mut cloud = PointCloud::default();
    for (p, m) in full.points_m.iter().zip(&full.mask) {
        let (i, j) = ((p.x / v).floor() as i64, (p.y / v).floor() as i64);
        if (p.z - SOAP[2]).abs() < 1e-9 && (7 * i + 3 * j).rem_euclid(8) == 0 {
            continue;
        }
        cloud.points_m.push(*p);
        cloud.mask.push(*m);
    }
    assert_one_segment_each(&cloud, &goals, &objects, 0.002, "bar");
}

/// Every slot of the grid placed, in slot order.
const ALL_PLACED: [Option<usize>; 9] = [
    Some(0),
    Some(1),
    Some(2),
    Some(3),
    Some(4),
    Some(5),
    Some(6),
    Some(7),
    Some(8),
];

/// A bar standing on its narrow face (object +y up) at planar `(x, y)`.
fn on_narrow_face(x: f64, y: f64) -> Pose {
    pose_xyz_rpy(
        [x, y, SOAP[1] / 2.0],
        [std::f64::consts::FRAC_PI_2, 0.0, 0.0],
    )
}

#[test]
fn a_bar_on_its_narrow_face_is_found_raised_by_the_difference_of_its_sides() {
    let p = grid_slot(2, 2).translation.vector;
    let objects = arrangement(&[((2, 2), Some(on_narrow_face(p.x, p.y)))]);
    for mask_free in [false, true] {
        let cloud = cloud_of(&objects, mask_free);
        let params = CorrectionParams::default();
        let segs = top_face_segments(&cloud, &goals(), &Pose::identity(), &params);
        let found = find_misplaced(&segs, &goals(), &ALL_PLACED, &params);
        assert_eq!(found.len(), 1, "mask_free {mask_free}: {found:?}");
        let m = found[0];
        assert_eq!(m.slot, Some(idx(2, 2)), "mask_free {mask_free}");
        // its top face (the 0.095 x 0.036 narrow face) at 0.068 m, the
        // slots' tops at 0.036 m
        assert!(
            (m.rise_m - (SOAP[1] - SOAP[2])).abs() < 0.003,
            "mask_free {mask_free}: rise {}",
            m.rise_m
        );
        assert!(
            (m.pick_m.coords.xy() - p.xy()).norm() < 0.005,
            "{:?}",
            m.pick_m
        );
        assert!(m.tilt_rad < 3f64.to_radians(), "tilt {}", m.tilt_rad);
        // the slot's own bar fills it flat: nothing to take out
        let flat = cloud_of(&arrangement(&[]), mask_free);
        let segs = top_face_segments(&flat, &goals(), &Pose::identity(), &params);
        assert!(find_misplaced(&segs, &goals(), &ALL_PLACED, &params).is_empty());
        // off, the paper's Alg. 4
        let off = CorrectionParams {
            repick_rise_fraction: 0.0,
            ..CorrectionParams::default()
        };
        let segs = top_face_segments(&cloud, &goals(), &Pose::identity(), &off);
        assert!(find_misplaced(&segs, &goals(), &ALL_PLACED, &off).is_empty());
    }
}

/// The toothpaste-long scenario's row: six 19 x 4.5 x 3.5 cm boxes side by
/// side along x, wide face down, long side along y, in slots of their size;
/// `narrow`: the box in slot 2 lies on its narrow face instead (its top
/// 10 mm higher, 10 mm narrower). The cloud's tops, sides and floor, with
/// instance ids unless `mask_free`.
fn toothpaste_row(narrow: bool, mask_free: bool) -> (Vec<SlotGoal>, PointCloud) {
    const PASTE: [f64; 3] = [0.045, 0.19, 0.035];
    let size = Vector3::from(PASTE);
    let x = |i: usize| (i as f64 - 2.5) * PASTE[0];
    let goals: Vec<SlotGoal> = (0..6)
        .map(|i| SlotGoal {
            pose: pose_xyz_rpy([x(i), 0.0, PASTE[2] / 2.0], [0.0, 0.0, 0.0]),
            size_m: size,
            twist_lag_rad: 0.0,
        })
        .collect();
    let mut cloud = PointCloud::default();
    let mut boxes = Vec::new();
    for (i, g) in goals.iter().enumerate() {
        let (pose, s) = if narrow && i == 2 {
            // turned a quarter about its long axis: 3.5 cm across, 4.5 high
            (
                pose_xyz_rpy(
                    [x(i), 0.0, PASTE[0] / 2.0],
                    [0.0, std::f64::consts::FRAC_PI_2, 0.0],
                ),
                size,
            )
        } else {
            (g.pose, size)
        };
        add_box(&mut cloud, &pose, &s, 0.0015, (i + 1) as u16, true);
        boxes.push((pose, s));
    }
    add_floor(&mut cloud, [-0.2, 0.2], [-0.15, 0.15], 0.003, &boxes);
    if mask_free {
        cloud.mask.iter_mut().for_each(|m| *m = 0);
    }
    (goals, cloud)
}

#[test]
fn a_box_on_a_face_only_a_centimetre_higher_is_found_raised() {
    // 10 mm of rise is 0.29 of the box's smallest side, below the 0.4 of
    // the fraction alone; it is past half the 10 mm gap between its slot's
    // height (3.5 cm) and its nearest other height (4.5 cm)
    let placed: Vec<Option<usize>> = (0..6).map(Some).collect();
    let params = CorrectionParams::default();
    for mask_free in [false, true] {
        let (goals, cloud) = toothpaste_row(true, mask_free);
        let segs = top_face_segments(&cloud, &goals, &Pose::identity(), &params);
        let found = find_misplaced(&segs, &goals, &placed, &params);
        assert_eq!(found.len(), 1, "mask_free {mask_free}: {found:?}");
        assert!(
            (found[0].rise_m - 0.010).abs() < 0.003,
            "mask_free {mask_free}: rise {}",
            found[0].rise_m
        );
        assert!(
            (found[0].pick_m.x - (-0.5 * 0.045)).abs() < 0.005,
            "{:?}",
            found[0].pick_m
        );
        // the row as it should be: nothing raised
        let (goals, flat) = toothpaste_row(false, mask_free);
        let segs = top_face_segments(&flat, &goals, &Pose::identity(), &params);
        assert!(
            find_misplaced(&segs, &goals, &placed, &params).is_empty(),
            "mask_free {mask_free}"
        );
    }
}

#[test]
fn a_bar_tilted_onto_its_neighbour_is_pressed_inside_its_raised_edge_one_on_its_side_too_and_one_on_its_end_is_not(
) {
    // slot (2, 1)'s bar knocked off its cup: its -x end on the neighbour's
    // top edge, its top face tilted 24 deg, beyond what the cup seals on
    let t = 24f64.to_radians();
    let bar = tilted_bar(24.0);
    let c = bar.translation.vector;
    let (hx, hz) = (SOAP[0] / 2.0, SOAP[2] / 2.0);
    // the top face's raised edge (x, z) and its centre's x
    let edge_x = c.x - hx * t.cos() + hz * t.sin();
    let edge_z = c.z + hx * t.sin() + hz * t.cos();
    let face_x = c.x + hz * t.sin();
    let objects = arrangement(&[((2, 1), Some(bar))]);
    for mask_free in [false, true] {
        let m = tilted_misplaced(&objects, mask_free);
        assert!(
            (m.tilt_rad - t).abs() < 2f64.to_radians(),
            "mask_free {mask_free}: tilt {}",
            m.tilt_rad.to_degrees()
        );
        // PRESS_INSET_M inside the raised edge, towards the face's centre,
        // on the face's line across y = 0
        let want_x = edge_x + PRESS_INSET_M;
        assert!(
            (m.press_m.x - want_x).abs() < 0.004 && m.press_m.x < face_x,
            "mask_free {mask_free}: press x {} (want {want_x}, face centre {face_x})",
            m.press_m.x
        );
        assert!(
            m.press_m.y.abs() <= hx && (m.press_m.z - edge_z).abs() < 0.004,
            "mask_free {mask_free}: press {:?}, edge z {edge_z}",
            m.press_m
        );
        // flat, its top would be level with the slots'
        assert!(
            (m.flat_top_z_m - SOAP[2]).abs() < 0.002,
            "mask_free {mask_free}: flat top {}",
            m.flat_top_z_m
        );
        // its top face is the slot's: pressing it lays it flat
        assert!(m.face_fits_slot, "mask_free {mask_free}: {m:?}");
    }
    // a bar standing on its narrow side, leaning 20 deg about x: its top
    // face (95 x 36 mm) runs the slot's length, and a press tips it onto
    // its wide face, the one the slot wants
    let a = 70f64.to_radians();
    let z = SOAP[1] / 2.0 * a.sin() + SOAP[2] / 2.0 * a.cos();
    let on_side = pose_xyz_rpy([SOAP[0], 0.0, z], [a, 0.0, 0.0]);
    let objects = arrangement(&[((2, 1), Some(on_side))]);
    for mask_free in [false, true] {
        let m = tilted_misplaced(&objects, mask_free);
        assert!(
            (m.tilt_rad - 20f64.to_radians()).abs() < 2f64.to_radians(),
            "mask_free {mask_free}: tilt {}",
            m.tilt_rad.to_degrees()
        );
        assert!(m.face_fits_slot, "mask_free {mask_free}: {m:?}");
    }
    // a bar standing on its end, leaning 30 deg: its top face (the 68 x 36
    // mm end) spans less than 3/4 of the slot's 95 mm, and a press would
    // tip it over onto its neighbours
    let (t, hx) = (60f64.to_radians(), SOAP[0] / 2.0);
    let z = hx * t.sin() + SOAP[2] / 2.0 * t.cos();
    let on_end = pose_xyz_rpy([SOAP[0], 0.0, z], [0.0, t, 0.0]);
    let objects = arrangement(&[((2, 1), Some(on_end))]);
    for mask_free in [false, true] {
        let m = tilted_misplaced(&objects, mask_free);
        assert!(!m.face_fits_slot, "mask_free {mask_free}: {m:?}");
    }
}

/// The raised part [`find_misplaced`] finds among `objects` (every slot
/// placed) whose face is tilted beyond what the cup seals on (15 deg).
fn tilted_misplaced(objects: &[Pose], mask_free: bool) -> Misplaced {
    let cloud = cloud_of(objects, mask_free);
    let params = CorrectionParams::default();
    let segs = top_face_segments(&cloud, &goals(), &Pose::identity(), &params);
    let found = find_misplaced(&segs, &goals(), &ALL_PLACED, &params);
    found
        .iter()
        .find(|m| m.tilt_rad > 15f64.to_radians())
        .copied()
        .unwrap_or_else(|| panic!("mask_free {mask_free}: {found:?}"))
}

#[test]
fn the_rims_of_walls_close_around_the_grid_are_not_raised_parts() {
    // the default goal bin (0.30 x 0.22 m inside, 0.11 m walls): the rims
    // lie within the region of interest and, without masks, in the cloud
    for mask_free in [false, true] {
        let mut c = scene_cloud(&arrangement(&[]), 0.0015);
        add_walls(&mut c, [0.30, 0.22], 0.11, 0.01, 0.002, mask_free);
        if mask_free {
            c.mask.iter_mut().for_each(|m| *m = 0);
        }
        let params = CorrectionParams::default();
        let segs = top_face_segments(&c, &goals(), &Pose::identity(), &params);
        let found = find_misplaced(&segs, &goals(), &ALL_PLACED, &params);
        assert!(found.is_empty(), "mask_free {mask_free}: {found:?}");
    }
}

#[test]
fn a_bar_on_top_of_another_frees_the_filled_slot_that_shows_no_face() {
    // slot (2, 2)'s bar came to rest flat on top of the centre bar
    let c = grid_slot(1, 1).translation.vector;
    let on_top = pose_xyz_rpy([c.x + 0.004, c.y, SOAP[2] * 1.5], [0.0, 0.0, 0.0]);
    let mut objects = arrangement(&[((2, 2), None)]);
    objects.push(on_top);
    let params = CorrectionParams::default();
    let segs = top_face_segments(
        &cloud_of(&objects, false),
        &goals(),
        &Pose::identity(),
        &params,
    );
    let found = find_misplaced(&segs, &goals(), &ALL_PLACED, &params);
    assert_eq!(found.len(), 1, "{found:?}");
    assert_eq!(
        found[0].slot,
        Some(idx(2, 2)),
        "the empty one, not the centre"
    );
    assert!(
        (found[0].rise_m - SOAP[2]).abs() < 0.003,
        "rise {}",
        found[0].rise_m
    );
    // the centre's face is hidden too: of the two, the one placed last
    let mut order = ALL_PLACED;
    order.swap(idx(1, 1), idx(2, 2));
    let found = find_misplaced(&segs, &goals(), &order, &params);
    assert_eq!(found[0].slot, Some(idx(1, 1)));
    // with slot (2, 2) not filled, the centre is the one
    let mut placed = ALL_PLACED;
    placed[idx(2, 2)] = None;
    let found = find_misplaced(&segs, &goals(), &placed, &params);
    assert_eq!(found.len(), 1);
    assert_eq!(found[0].slot, Some(idx(1, 1)));
    // a part beyond the slots filled (each shows its face) frees none
    let mut objects = arrangement(&[]);
    objects.push(on_top);
    let segs = top_face_segments(
        &cloud_of(&objects, false),
        &goals(),
        &Pose::identity(),
        &params,
    );
    let mut placed = ALL_PLACED;
    placed[idx(1, 1)] = None;
    let found = find_misplaced(&segs, &goals(), &placed, &params);
    assert_eq!(found.len(), 1);
    assert_eq!(found[0].slot, None);
    // no slot filled: nothing to free
    assert!(find_misplaced(&segs, &goals(), &[None; 9], &params).is_empty());
}

#[test]
fn a_first_layer_bar_under_an_open_second_layer_slot_is_not_raised() {
    // two layers: the second layer's slots stand on the first's
    let mut two = goals();
    for g in goals() {
        let mut up = g;
        up.pose.translation.vector.z += SOAP[2];
        two.push(up);
    }
    let mut filled = [None; 18];
    filled[..9].copy_from_slice(&ALL_PLACED);
    let params = CorrectionParams::default();
    let cloud = cloud_of(&arrangement(&[]), false);
    let segs = top_face_segments(&cloud, &two, &Pose::identity(), &params);
    assert!(find_misplaced(&segs, &two, &filled, &params).is_empty());
    // a bar on its narrow face in the first layer stands 32 mm above its
    // own slot but below the second layer's top: not raised
    let p = grid_slot(0, 0).translation.vector;
    let objects = arrangement(&[((0, 0), Some(on_narrow_face(p.x, p.y)))]);
    let segs = top_face_segments(&cloud_of(&objects, false), &two, &Pose::identity(), &params);
    assert!(find_misplaced(&segs, &two, &filled, &params).is_empty());
}

#[test]
fn forgetting_a_slot_gives_it_a_fresh_budget() {
    let mut fc = FineCorrection::new(CorrectionParams::default(), 9);
    let off = grid_slot(2, 2) * pose_xyz_rpy([0.012, 0.0, 0.0], [0.0, 0.0, 0.0]);
    let cloud = cloud_of(&arrangement(&[((2, 2), Some(off))]), false);
    for _ in 0..4 {
        assert!(matches!(
            fc.next_action_goals(&cloud, &goals(), &Pose::identity()),
            CorrectionDecision::Act(_)
        ));
    }
    assert_eq!(fc.counts()[idx(2, 2)], 4);
    fc.forget_slot(idx(2, 2));
    assert_eq!(fc.counts()[idx(2, 2)], 0);
    assert!(matches!(
        fc.next_action_goals(&cloud, &goals(), &Pose::identity()),
        CorrectionDecision::Act(a) if a.slot == idx(2, 2)
    ));
}
