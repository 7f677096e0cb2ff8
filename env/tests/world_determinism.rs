//! Determinism, snapshot/restore and bad-input contracts of the world.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use tightpack_env::config::CellConfig;
use tightpack_env::geom::{pose_xyz_rpy, Pose};
use tightpack_env::world::SimWorld;
use tightpack_env::TpError;

/// A small busy scene: bars dropped in a stack with tilts, the tool
/// descending into them.
fn busy_world() -> SimWorld {
    let cfg = CellConfig::default();
    let mut w = SimWorld::new(&cfg).unwrap();
    let c = cfg.init_bin.pose.xyz_m;
    for k in 0..5 {
        let f = k as f64;
        w.add_object(
            "soap",
            pose_xyz_rpy(
                [c[0] + 0.01 * f, c[1] - 0.02 * f, 0.03 + 0.05 * f],
                [0.3 * f, 0.2, 0.5 * f],
            ),
        )
        .unwrap();
    }
    w.set_tool_target(pose_xyz_rpy([c[0], c[1], 0.06], [0.0, 0.0, 0.4]))
        .unwrap();
    w
}

#[test]
fn same_inputs_give_bit_identical_states() {
    let mut a = busy_world();
    let mut b = busy_world();
    for _ in 0..300 {
        a.step();
        b.step();
        assert_eq!(a.state_hash(), b.state_hash());
    }
    assert_eq!(a.object_poses(), b.object_poses());
}

#[test]
fn snapshot_restore_continues_bit_identically() {
    let mut a = busy_world();
    a.step_n(150);
    let snap = a.snapshot();
    let mut b = busy_world();
    b.restore(&snap);
    assert_eq!(a.state_hash(), b.state_hash());
    for _ in 0..200 {
        a.step();
        b.step();
        assert_eq!(a.state_hash(), b.state_hash(), "tick {}", a.ticks());
    }
    // Restoring into the same world rewinds it.
    let h = {
        let mut c = busy_world();
        c.restore(&snap);
        c.step_n(200);
        c.state_hash()
    };
    a.restore(&snap);
    assert_eq!(a.ticks(), 150);
    a.step_n(200);
    assert_eq!(a.state_hash(), h);
}

#[test]
fn different_scenes_differ() {
    let mut a = busy_world();
    let mut b = busy_world();
    b.set_tool_target(pose_xyz_rpy([0.45, 0.2, 0.06], [0.0; 3]))
        .unwrap();
    a.step_n(200);
    b.step_n(200);
    assert_ne!(a.state_hash(), b.state_hash());
}

#[test]
fn non_finite_commands_are_rejected_and_change_nothing() {
    let mut w = busy_world();
    w.step_n(10);
    let h = w.state_hash();
    let nan_pose = Isometry3::from_parts(
        Translation3::new(f64::NAN, 0.0, 0.3),
        UnitQuaternion::identity(),
    );
    assert!(matches!(
        w.set_tool_target(nan_pose),
        Err(TpError::Command(_))
    ));
    let inf_pose = Pose::translation(0.5, f64::INFINITY, 0.3);
    assert!(matches!(
        w.set_tool_target(inf_pose),
        Err(TpError::Command(_))
    ));
    assert!(matches!(
        w.set_tool_velocity(Vector3::new(0.0, f64::NAN, 0.0), 0.0),
        Err(TpError::Command(_))
    ));
    assert!(matches!(
        w.set_tool_velocity(Vector3::zeros(), f64::INFINITY),
        Err(TpError::Command(_))
    ));
    assert!(matches!(
        w.set_tool_speed_limit(f64::NAN),
        Err(TpError::Command(_))
    ));
    assert!(matches!(
        w.set_tool_speed_limit(-1.0),
        Err(TpError::Command(_))
    ));
    assert!(matches!(
        w.add_object("soap", nan_pose),
        Err(TpError::Command(_))
    ));
    assert!(matches!(
        w.add_object("no-such-thing", Pose::identity()),
        Err(TpError::NotFound(_))
    ));
    assert_eq!(w.state_hash(), h);
    // Reference: the same world never given the bad commands.
    let mut r = busy_world();
    r.step_n(10);
    w.step_n(100);
    r.step_n(100);
    assert_eq!(w.state_hash(), r.state_hash());
    for p in w.object_poses() {
        assert!(p.translation.vector.iter().all(|x| x.is_finite()));
    }
}

#[test]
fn velocity_mode_is_clamped_and_stops() {
    let cfg = CellConfig::default();
    let mut w = SimWorld::new(&cfg).unwrap();
    let p0 = w.tool_pose();
    w.set_tool_velocity(Vector3::new(10.0, 0.0, 0.0), 100.0)
        .unwrap();
    w.step_n(480);
    let (v, om) = w.tool_velocity();
    assert!((v.norm() - cfg.tool.max_speed_mps).abs() < 1e-9, "{v:?}");
    assert!((om.z - cfg.tool.max_yaw_rate_radps).abs() < 1e-9, "{om:?}");
    assert!(!w.tool_at_target());
    w.set_tool_velocity(Vector3::zeros(), 0.0).unwrap();
    w.step_n(240);
    let (v, om) = w.tool_velocity();
    assert_eq!((v.norm(), om.norm()), (0.0, 0.0));
    // Moved along +x only, accelerating at the limit.
    let d = w.tool_pose().translation.vector - p0.translation.vector;
    assert!(d.y.abs() < 1e-12 && d.z.abs() < 1e-12 && d.x > 0.4, "{d:?}");
}
