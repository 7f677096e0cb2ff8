//! A double lift by a wall of B_init (`primitives::set_down_double_lift`,
//! not in the paper): a bar picked 5 cm from the wall lifts a second bar
//! lying across it, whose end reaches to within 2.5 mm of the wall. The
//! pair is carried over the bin's centre and dropped there: both bars end
//! inside B_init, near its centre (ground truth). Away from the walls the
//! pair is set down where it was picked.
//!
//! Why: on seeds 3002 and 3007 of the two-layer scenario at low noise
//! (`config/scenarios/soap-two-layers.toml`), lowering the pair back
//! caught the rider on the rim and tipped it out of the bin. This clean
//! setup does not reproduce that tip (set down in place, its rider stays
//! in the bin too); it pins where each case goes and that the carry loses
//! neither bar.

use nalgebra::{Point3, Vector3};
use std::f64::consts::FRAC_PI_2;
use tightpack_env::config::CellConfig;
use tightpack_env::geom::pose_xyz_rpy;
use tightpack_env::world::SimWorld;
use tightpack_scripted::cell::Cell;
use tightpack_scripted::noise::NoiseLevel;
use tightpack_scripted::pipeline::PipelineParams;
use tightpack_scripted::primitives::{pick, set_down_double_lift, DoubleLiftSetDown, PickOutcome};

mod pile_support;

/// Whether a point lies inside B_init's walls, below the rim.
fn in_init_bin(t: &Vector3<f64>, cfg: &CellConfig) -> bool {
    let b = &cfg.init_bin;
    (t.x - b.pose.xyz_m[0]).abs() < b.inner_size_m[0] / 2.0
        && (t.y - b.pose.xyz_m[1]).abs() < b.inner_size_m[1] / 2.0
        && t.z < b.pose.xyz_m[2] + b.wall_height_m
}

/// A bar lying along y at `x` (the held one) with a second lying along x
/// across its far end, then the pick at the held bar's free end, the
/// post-pick check and the set-down. Returns where it was set down and
/// where the two bars came to rest.
fn lift_pair_at(x: f64) -> (DoubleLiftSetDown, [Vector3<f64>; 2]) {
    let cfg = CellConfig::default();
    let task = pile_support::soap_grid_task(&cfg, 9);
    let (l, w, h) = (task.size_m.x, task.size_m.y, task.size_m.z);
    let y0 = cfg.init_bin.pose.xyz_m[1];
    let mut world = SimWorld::new(&cfg).unwrap();
    world
        .add_object(
            "soap",
            pose_xyz_rpy([x, y0, h / 2.0], [0.0, 0.0, FRAC_PI_2]),
        )
        .unwrap();
    // the rider covers the held bar's +y end, its centre over the held bar
    let rider_y = y0 + l / 2.0 - w / 2.0 + 0.01;
    world
        .add_object("soap", pose_xyz_rpy([x, rider_y, 1.5 * h], [0.0, 0.0, 0.0]))
        .unwrap();
    world.settle(500);
    let at = |w: &SimWorld, i: usize| w.object_pose(i).translation.vector;
    assert!(in_init_bin(&at(&world, 0), &cfg) && in_init_bin(&at(&world, 1), &cfg));
    assert!(at(&world, 1).z > h, "the rider lies on the held bar");
    let mut cell = pile_support::sim_cell(world, 0, NoiseLevel::None);
    let params = PipelineParams::paper(&task, NoiseLevel::None);
    // the held bar's free end (-y), clear of the rider
    let grip = Point3::new(x, y0 - l / 2.0 + 0.02, h);
    let out = pick(&mut cell, &task, &grip, FRAC_PI_2, [0.0; 2], &params.motion).unwrap();
    assert_eq!(out, PickOutcome::Sealed);
    // the pick lifted both (the pipeline's post-pick check calls this a
    // double lift when enough of the rider shows beside the held bar)
    let lifted = [at(cell.world(), 0), at(cell.world(), 1)];
    assert!(cell.vacuum_ok());
    assert!(
        lifted[0].z > cfg.init_bin.wall_height_m && lifted[1].z > lifted[0].z + 0.8 * h,
        "both bars lifted, the rider on top: {lifted:?}"
    );
    let set = set_down_double_lift(&mut cell, &task, h, &params.exec()).unwrap();
    cell.hold(1.0).unwrap();
    (set, [at(cell.world(), 0), at(cell.world(), 1)])
}

#[test]
fn a_double_lift_by_a_wall_is_dropped_at_the_bins_centre_and_stays_in_the_bin() {
    let cfg = CellConfig::default();
    // 5 cm from the -x wall: the rider's end is 2.5 mm from it
    let wall = cfg.init_bin.pose.xyz_m[0] - cfg.init_bin.inner_size_m[0] / 2.0;
    let l = cfg.object("soap").unwrap().size_m[0];
    let (set, rest) = lift_pair_at(wall + l / 2.0 + 0.0025);
    assert_eq!(set, DoubleLiftSetDown::Centre);
    let c = cfg.init_bin.pose.xyz_m;
    for (i, t) in rest.iter().enumerate() {
        assert!(in_init_bin(t, &cfg), "bar {i} left B_init: {t:?}");
        // both came down near the centre, away from the wall they lay by
        assert!((t.x - c[0]).abs() < 0.08, "bar {i} at {t:?}");
    }
}

#[test]
fn a_double_lift_in_the_middle_is_set_down_where_it_was_picked() {
    let cfg = CellConfig::default();
    let x = cfg.init_bin.pose.xyz_m[0];
    let (set, rest) = lift_pair_at(x);
    assert_eq!(set, DoubleLiftSetDown::InPlace);
    let t = rest[0];
    assert!((t.x - x).abs() < 0.01, "the held bar went back: {t:?}");
    assert!(in_init_bin(&rest[0], &cfg) && in_init_bin(&rest[1], &cfg));
}
