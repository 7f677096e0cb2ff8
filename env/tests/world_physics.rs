//! Physics acceptance of issue 2 (resting grid, compliant walls, suction).

use nalgebra::Vector3;
use tightpack_env::config::{CellConfig, SealLoad};
use tightpack_env::geom::{pose_xyz_rpy, Pose};
use tightpack_env::world::{BinId, ContactClass, PickRefusal, SimEvent, SimWorld};

/// A 3×3 grid of soap bars (wide face down, 5 mm gaps) on the goal bin floor.
fn grid_world(cfg: &CellConfig) -> SimWorld {
    let mut w = SimWorld::new(cfg).unwrap();
    let c = cfg.goal_bin.pose.xyz_m;
    let s = &cfg.objects[0].size_m;
    for i in 0..3 {
        for j in 0..3 {
            let x = c[0] + (i as f64 - 1.0) * (s[0] + 0.005);
            let y = c[1] + (j as f64 - 1.0) * (s[1] + 0.005);
            w.add_object("soap", pose_xyz_rpy([x, y, s[2] / 2.0], [0.0; 3]))
                .unwrap();
        }
    }
    w
}

#[test]
fn resting_grid_drifts_less_than_a_tenth_of_a_millimetre_in_10_s() {
    let cfg = CellConfig::default();
    let mut w = grid_world(&cfg);
    // Let the contacts form (the bars start exactly on the floor).
    w.step_n(24);
    let start = w.object_poses();
    let n = (10.0 / w.dt_s()).round() as u64;
    w.step_n(n);
    let mut max_drift: f64 = 0.0;
    for (a, b) in start.iter().zip(w.object_poses()) {
        max_drift = max_drift.max((a.translation.vector - b.translation.vector).norm());
    }
    eprintln!("max drift {max_drift:e}");
    assert!(max_drift < 1e-4, "drift {max_drift} m");
}

#[test]
fn cup_load_of_a_hanging_bar_is_its_weight() {
    let cfg = CellConfig::default();
    let mut w = SimWorld::new(&cfg).unwrap();
    let c = cfg.init_bin.pose.xyz_m;
    let s = cfg.objects[0].size_m;
    w.add_object("soap", pose_xyz_rpy([c[0], c[1], s[2] / 2.0], [0.0; 3]))
        .unwrap();
    w.step_n(20);
    let top = pose_xyz_rpy([c[0], c[1], s[2] + 0.001], [0.0; 3]);
    w.set_tool_target(top).unwrap();
    w.step_n(720);
    assert!(w.tool_at_target());
    assert_eq!(w.is_pick_feasible(0, &w.tool_pose()), Ok(()));
    assert!(w.suction_on());
    let up = pose_xyz_rpy([c[0], c[1], 0.2], [0.0; 3]);
    w.set_tool_target(up).unwrap();
    w.step_n(600);
    let load = w.cup_load_n().unwrap();
    let (dl, da) = w.cup_deflection().unwrap();
    eprintln!("load {load} defl {dl} {da}");
    let weight = cfg.objects[0].mass_kg * 9.81;
    assert!(
        (load - weight).abs() < 0.05 * weight,
        "load {load} vs {weight}"
    );
    // Static sag = m g / k.
    let sag = weight / cfg.tool.cup_linear_stiffness_npm;
    assert!((dl - sag).abs() < 0.1 * sag, "sag {dl} vs {sag}");
}

#[test]
fn wall_deflects_by_f_over_k_and_springs_back() {
    let cfg = CellConfig::default();
    let mut w = SimWorld::new(&cfg).unwrap();
    let b = &cfg.goal_bin;
    let c = b.pose.xyz_m;
    let s = cfg.objects[0].size_m;
    // Bar against the +x wall, pushed by the tool from the -x side.
    let x_bar = c[0] + b.inner_size_m[0] / 2.0 - s[0] / 2.0 - 0.002;
    w.add_object("soap", pose_xyz_rpy([x_bar, c[1], s[2] / 2.0], [0.0; 3]))
        .unwrap();
    w.step_n(20);
    let r = cfg.tool.body_radius_m;
    let z = 0.005;
    w.set_tool_target(pose_xyz_rpy(
        [x_bar - s[0] / 2.0 - r - 0.01, c[1], z],
        [0.0; 3],
    ))
    .unwrap();
    w.step_n(600);
    w.set_tool_speed_limit(0.01).unwrap();
    // Command a position 3 mm past the wall's rest plane: the tool comes to
    // rest pressing the bar, the wall yields.
    w.set_tool_target(pose_xyz_rpy(
        [x_bar - s[0] / 2.0 - r + 0.006, c[1], z],
        [0.0; 3],
    ))
    .unwrap();
    w.step_n(480);
    let d = w.bin_wall_deflection_m(BinId::Goal);
    let f = w.wall_contact_force_n(BinId::Goal, 0);
    eprintln!("defl {d:?} force {f}");
    let k = b.wall_stiffness_npm;
    assert!(d[0] > 0.5e-3, "{d:?}");
    assert!(
        (f / k - d[0]).abs() < 0.2 * d[0],
        "F/k = {} vs x = {}",
        f / k,
        d[0]
    );
    // Back off: the wall springs back.
    w.set_tool_speed_limit(0.25).unwrap();
    w.set_tool_target(pose_xyz_rpy([x_bar - 0.1, c[1], 0.1], [0.0; 3]))
        .unwrap();
    w.step_n(480);
    let d2 = w.bin_wall_deflection_m(BinId::Goal);
    eprintln!("after {d2:?}");
    // The wall pushes the bar back until floor friction holds it: the
    // residual deflection is at most mu m g / k (+ 10 %).
    let o = &cfg.objects[0];
    let mu = 0.5 * (o.friction + b.friction);
    let residual = mu * o.mass_kg * 9.81 / k;
    assert!(
        d2[0] >= -1e-5 && d2[0] < 1.1 * residual,
        "{d2:?} vs {residual}"
    );
    assert!(d2[0] < 0.15 * d[0]);
    let _ = (
        Vector3::<f64>::zeros(),
        Pose::identity(),
        PickRefusal::Overhang,
    );
    let _ = SimEvent::Released {
        object: 0,
        t_s: 0.0,
    };
}

/// One soap bar lying on its wide face in the init bin, settled, and the tool
/// brought to rest 1 mm above its top face centre.
fn bar_under_tool(cfg: &CellConfig) -> (SimWorld, Pose) {
    let mut w = SimWorld::new(cfg).unwrap();
    let c = cfg.init_bin.pose.xyz_m;
    let s = cfg.objects[0].size_m;
    w.add_object("soap", pose_xyz_rpy([c[0], c[1], s[2] / 2.0], [0.0; 3]))
        .unwrap();
    let top = pose_xyz_rpy([c[0], c[1], s[2] + 0.001], [0.0; 3]);
    w.set_tool_target(top).unwrap();
    w.step_n(720);
    assert!(w.tool_at_target());
    (w, top)
}

#[test]
fn tool_lifts_a_bar_by_its_wide_face_and_carries_it_half_a_metre() {
    let cfg = CellConfig::default();
    let (mut w, top) = bar_under_tool(&cfg);
    assert!(w.suction_on());
    assert!(w.vacuum_ok());
    assert_eq!(w.attached(), Some(0));
    let lift = top * Pose::translation(0.0, 0.0, 0.15);
    let goal = lift * Pose::translation(0.0, -0.5, 0.0);
    let (travel_m, travel_rad) = (
        cfg.tool.cup_linear_travel_m,
        cfg.tool.cup_angular_travel_rad,
    );
    let mut max_lag: (f64, f64) = (0.0, 0.0);
    for target in [lift, goal] {
        w.set_tool_target(target).unwrap();
        for _ in 0..1200 {
            w.step();
            let (l, a) = w.cup_deflection().expect("still held");
            max_lag = (max_lag.0.max(l), max_lag.1.max(a));
            if w.tool_at_target() {
                break;
            }
        }
        assert!(w.tool_at_target());
    }
    w.step_n(240);
    // The bar hangs under the cup, 0.5 m from where it was picked.
    let p = w.object_pose(0);
    let s = cfg.objects[0].size_m;
    let expect = goal.translation.vector - Vector3::new(0.0, 0.0, s[2] / 2.0);
    let err = (p.translation.vector - expect).norm();
    assert!(err < travel_m, "bar {err} m from under the cup");
    assert!(max_lag.0 <= travel_m * 1.02, "lag {max_lag:?}");
    assert!(max_lag.1 <= travel_rad * 1.02, "lag {max_lag:?}");
    let ev = w.drain_events();
    assert!(
        matches!(ev[0], SimEvent::Attached { object: 0, .. }),
        "{ev:?}"
    );
    assert!(!ev.iter().any(|e| matches!(e, SimEvent::Detached { .. })));
    // Release: the bar falls to the floor.
    w.suction_off();
    assert!(!w.vacuum_ok());
    assert!(w.settle(2400));
    assert!((w.object_pose(0).translation.z - s[2] / 2.0).abs() < 1e-3);
    assert!(matches!(
        w.drain_events()[0],
        SimEvent::Released { object: 0, .. }
    ));
}

#[test]
fn pick_overhanging_an_edge_is_refused() {
    let cfg = CellConfig::default();
    let (mut w, top) = bar_under_tool(&cfg);
    let s = cfg.objects[0].size_m;
    let r = cfg.tool.cup_radius_m;
    // Cup centre on the face, but half the cup beyond the +y edge.
    let over = top * Pose::translation(0.0, s[1] / 2.0 - r / 2.0, 0.0);
    assert_eq!(w.is_pick_feasible(0, &over), Err(PickRefusal::Overhang));
    // Just inside: feasible.
    let inside = top * Pose::translation(0.0, s[1] / 2.0 - r - 1e-4, 0.0);
    assert_eq!(w.is_pick_feasible(0, &inside), Ok(()));
    w.set_tool_target(over).unwrap();
    w.step_n(120);
    assert!(!w.suction_on());
    assert!(!w.vacuum_ok());
    assert!(w.suction_active());
    // Tilted beyond the tolerance: misaligned.
    let tilted = top * nalgebra::UnitQuaternion::from_euler_angles(0.3, 0.0, 0.0);
    assert!(matches!(
        w.is_pick_feasible(0, &tilted),
        Err(PickRefusal::Misaligned { .. })
    ));
    let far = top * Pose::translation(0.0, 0.0, 0.01);
    assert!(matches!(
        w.is_pick_feasible(0, &far),
        Err(PickRefusal::TooFar { .. })
    ));
}

#[test]
fn pressing_a_held_bar_into_the_floor_detaches_it() {
    let cfg = CellConfig::default();
    let (mut w, top) = bar_under_tool(&cfg);
    assert!(w.suction_on());
    w.set_tool_target(top * Pose::translation(0.0, 0.0, 0.05))
        .unwrap();
    w.step_n(240);
    // Slam down 3 cm below the rest height: the cup bottoms out.
    w.set_tool_target(top * Pose::translation(0.0, 0.0, -0.03))
        .unwrap();
    w.step_n(480);
    let ev = w.drain_events();
    let det = ev
        .iter()
        .find_map(|e| match e {
            SimEvent::Detached { object, load_n, .. } => Some((*object, *load_n)),
            _ => None,
        })
        .expect("detached");
    assert_eq!(det.0, 0);
    assert!(det.1 > cfg.tool.holding_force_n);
    assert_eq!(w.attached(), None);
    assert!(w.suction_active() && !w.vacuum_ok());
}

/// `tool.seal_load = "tension_and_shear"`: a held bar pressed onto the
/// floor 7 mm below its rest height (past the cup's 5 mm travel, as a
/// placement that meets an obstacle does) pushes along the cup axis with
/// more than the holding force. The whole-load rule lets go of it; the
/// tension-and-shear rule keeps it, since a push closes a real seal.
#[test]
fn pressing_a_held_bar_past_the_cup_travel_detaches_it_only_under_the_total_rule() {
    for rule in [SealLoad::Total, SealLoad::TensionAndShear] {
        let mut cfg = CellConfig::default();
        cfg.tool.seal_load = rule;
        let (mut w, top) = bar_under_tool(&cfg);
        assert!(w.suction_on());
        w.set_tool_target(top * Pose::translation(0.0, 0.0, 0.02))
            .unwrap();
        w.step_n(240);
        w.drain_events();
        w.set_tool_target(top * Pose::translation(0.0, 0.0, -0.007))
            .unwrap();
        let mut peak_axial: f64 = 0.0;
        for _ in 0..480 {
            w.step_n(1);
            let Some([x, y, z]) = w.cup_load_xyz_n() else {
                break;
            };
            peak_axial = peak_axial.max(z);
            // the seal sees the shear only while the axial load is a push
            let seal = w.seal_load_n().unwrap();
            let want = if z > 0.0 && rule == SealLoad::TensionAndShear {
                x.hypot(y)
            } else {
                w.cup_load_n().unwrap()
            };
            assert!(
                (seal - want).abs() <= 1e-9 * want.max(1.0),
                "{seal} vs {want}"
            );
        }
        let detached = w
            .drain_events()
            .iter()
            .any(|e| matches!(e, SimEvent::Detached { .. }));
        eprintln!("{rule:?}: peak axial {peak_axial:.1} N, detached {detached}");
        match rule {
            SealLoad::Total => assert!(detached && w.attached().is_none()),
            SealLoad::TensionAndShear => {
                assert!(peak_axial > cfg.tool.holding_force_n, "{peak_axial}");
                assert!(!detached);
                assert_eq!(w.attached(), Some(0));
                assert!(w.vacuum_ok());
            }
        }
    }
}

/// Under either rule a pull breaks the seal: a 2 kg bar (19.6 N, above the
/// 12 N holding force) falls off when lifted, and a hanging soap bar's
/// axial load is its weight as a pull (negative).
#[test]
fn under_either_seal_rule_a_pull_above_the_holding_force_detaches() {
    for rule in [SealLoad::Total, SealLoad::TensionAndShear] {
        let mut cfg = CellConfig::default();
        cfg.tool.seal_load = rule;
        let (mut w, top) = bar_under_tool(&cfg);
        assert!(w.suction_on());
        w.set_tool_target(top * Pose::translation(0.0, 0.0, 0.1))
            .unwrap();
        w.step_n(600);
        let [_, _, z] = w.cup_load_xyz_n().expect("held");
        let weight = cfg.objects[0].mass_kg * 9.81;
        assert!(
            (z + weight).abs() < 0.05 * weight,
            "{rule:?}: axial {z} vs -{weight}"
        );
        assert_eq!(w.seal_load_n(), w.cup_load_n(), "{rule:?}");

        cfg.objects[0].mass_kg = 2.0;
        let (mut w, top) = bar_under_tool(&cfg);
        assert!(w.suction_on());
        assert_eq!(w.attached(), Some(0));
        w.set_tool_target(top * Pose::translation(0.0, 0.0, 0.1))
            .unwrap();
        w.step_n(600);
        let det = w.drain_events().into_iter().find_map(|e| match e {
            SimEvent::Detached { load_n, .. } => Some(load_n),
            _ => None,
        });
        assert!(
            det.is_some_and(|l| l > cfg.tool.holding_force_n),
            "{rule:?}: {det:?}"
        );
        assert_eq!(w.attached(), None, "{rule:?}");
    }
}

#[test]
fn crushing_a_bar_with_the_tool_reports_possible_damage_once() {
    let cfg = CellConfig::default();
    let (mut w, top) = bar_under_tool(&cfg);
    w.drain_events();
    // Gentle contact (resting on the bar): no damage.
    w.set_tool_target(top * Pose::translation(0.0, 0.0, -0.0012))
        .unwrap();
    w.step_n(240);
    assert!(!w
        .drain_events()
        .iter()
        .any(|e| matches!(e, SimEvent::PossibleDamage { .. })),);
    // The kinematic tool drives 1 cm into the bar: the contact force rises
    // far above the damage threshold.
    w.set_tool_target(top * Pose::translation(0.0, 0.0, -0.01))
        .unwrap();
    w.step_n(240);
    let dmg: Vec<_> = w
        .drain_events()
        .into_iter()
        .filter_map(|e| match e {
            SimEvent::PossibleDamage {
                object, force_n, ..
            } => Some((object, force_n)),
            _ => None,
        })
        .collect();
    assert!(!dmg.is_empty());
    assert!(dmg.iter().all(|d| d.1 > cfg.tool.damage_force_n));
    assert!(dmg.iter().any(|d| d.0 == Some(0)), "{dmg:?}");
    // Reported when the force rises above the threshold, not every tick.
    assert!(dmg.len() < 20, "{} events", dmg.len());
}

/// The force probe (the calibration of `tool.damage_force_n`) sees the
/// crush of the test above with its peak, classified, and changes nothing:
/// the dynamics are bit-identical with and without it.
#[test]
fn the_force_probe_records_the_crush_peak_and_changes_nothing() {
    let mut cfg = CellConfig::default();
    cfg.tool.damage_force_n = 5.0;
    let (mut plain, top) = bar_under_tool(&cfg);
    let (mut probed, _) = bar_under_tool(&cfg);
    probed.enable_force_probe();
    for w in [&mut plain, &mut probed] {
        w.set_tool_target(top * Pose::translation(0.0, 0.0, -0.01))
            .unwrap();
        w.step_n(240);
    }
    assert_eq!(plain.state_hash(), probed.state_hash());
    assert!(plain.take_force_peaks(true).is_empty(), "not enabled");
    let reported: f64 = probed
        .drain_events()
        .iter()
        .filter_map(|e| match e {
            SimEvent::PossibleDamage { force_n, .. } => Some(*force_n),
            _ => None,
        })
        .fold(0.0, f64::max);
    let peaks = probed.take_force_peaks(true);
    assert!(!peaks.is_empty());
    for p in &peaks {
        assert!(
            p.peak_n > cfg.tool.damage_force_n && p.end_s >= p.start_s,
            "{p:?}"
        );
    }
    let top_run = peaks
        .iter()
        .max_by(|a, b| a.peak_n.total_cmp(&b.peak_n))
        .unwrap();
    // the squeeze is far above the default threshold, and its peak is at
    // least the force at which it was first reported
    assert!(
        top_run.peak_n > CellConfig::default().tool.damage_force_n,
        "{top_run:?}"
    );
    assert!(top_run.peak_n >= reported);
    assert!(
        matches!(
            top_run.class,
            ContactClass::ToolObject | ContactClass::ObjectGround
        ),
        "{top_run:?}"
    );
    // taken: nothing left
    assert!(probed.take_force_peaks(true).is_empty());
}
