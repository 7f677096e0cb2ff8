//! Kinematics contracts: FK golden values, FK(IK(x)) = x, the reachability
//! annulus, and trajectories within their limits.
#![allow(clippy::needless_range_loop)]

use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::f64::consts::FRAC_PI_2;
use tightpack_hardware::kinematics::{
    pose_error, top_down_pose, ArmConfig, IiwaModel, JointLimits, Joints,
};
use tightpack_hardware::reach::{GridSpec, ReachabilityMap};
use tightpack_hardware::trajectory::{
    cartesian_path, CartesianPathOptions, JointTrajectory, PathLimits, TrapezoidMove,
};

fn random_q(rng: &mut ChaCha8Rng, lim: &JointLimits) -> Joints {
    let mut q = [0.0; 7];
    for i in 0..7 {
        q[i] = rng.random_range(-lim.position_rad[i]..lim.position_rad[i]);
    }
    q
}

#[test]
fn fk_golden_values() {
    let m = IiwaModel::iiwa14();
    // Straight up: flange at 0.36 + 0.42 + 0.40 + 0.126 = 1.306 m.
    let f = m.fk_flange(&[0.0; 7]);
    assert!((f.translation.vector - Vector3::new(0.0, 0.0, 1.306)).norm() < 1e-12);
    assert!(f.rotation.angle() < 1e-12);
    // Joint 2 at +90°: the arm lies along +x at shoulder height.
    let f = m.fk_flange(&[0.0, FRAC_PI_2, 0.0, 0.0, 0.0, 0.0, 0.0]);
    assert!((f.translation.vector - Vector3::new(0.946, 0.0, 0.36)).norm() < 1e-12);
    // Elbow at +90°, upper arm vertical: forearm + flange horizontal.
    let (s, e, w) = m.arm_points(&[0.0, 0.0, 0.0, FRAC_PI_2, 0.0, 0.0, 0.0]);
    assert!((s.coords - Vector3::new(0.0, 0.0, 0.36)).norm() < 1e-12);
    assert!((e.coords - Vector3::new(0.0, 0.0, 0.78)).norm() < 1e-12);
    assert!(((w - e).norm() - 0.40).abs() < 1e-12 && (w.z - 0.78).abs() < 1e-12);
    // The tool tip is 0.14 m beyond the flange along the flange z axis, with
    // its z axis pointing back.
    let t = m.fk_tool(&[0.0; 7]);
    assert!((t.translation.vector - Vector3::new(0.0, 0.0, 1.446)).norm() < 1e-12);
    assert!(((t.rotation * Vector3::z()) + Vector3::z()).norm() < 1e-12);
}

#[test]
fn ik_reproduces_the_configuration_for_its_arm_angle_and_signs() {
    let m = IiwaModel::iiwa14();
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let mut compared = 0;
    for _ in 0..10_000 {
        let q = random_q(&mut rng, &m.limits);
        let pose = m.fk_tool(&q);
        let psi = m.arm_angle(&q);
        let sol = m
            .ik_tool(&pose, psi, ArmConfig::of(&q), &q)
            .expect("exact solution");
        let (dp, dr) = pose_error(&m.fk_tool(&sol), &pose);
        assert!(dp < 1e-9 && dr < 1e-9, "{dp} {dr}");
        if [1, 3, 5].iter().all(|&i| q[i].abs() > 1e-3) {
            for i in 0..7 {
                assert!(
                    (sol[i] - q[i]).abs() < 1e-6,
                    "joint {i}: {} vs {}",
                    sol[i],
                    q[i]
                );
            }
            compared += 1;
        }
    }
    assert!(compared > 9_900);
}

#[test]
fn fk_of_ik_within_1e6_over_10000_random_reachable_poses() {
    // Poses come from random joints (so they are reachable); the IK only
    // gets the pose and a fixed seed, and searches all eight sign
    // configurations and the arm angle on its own.
    let m = IiwaModel::iiwa14();
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let seed = [0.0, 0.5, 0.0, -1.5, 0.0, 1.0, 0.0];
    let (mut worst_p, mut worst_r) = (0.0f64, 0.0f64);
    let t0 = std::time::Instant::now();
    for _ in 0..10_000 {
        let q = random_q(&mut rng, &m.limits);
        let pose = m.fk_tool(&q);
        let sol = m
            .ik_nearest(&pose, &seed, 0.0, 0.0)
            .unwrap_or_else(|e| panic!("reachable pose refused: {e}"));
        assert!(m.limits.contains(&sol.q, 0.0));
        let (dp, dr) = pose_error(&m.fk_tool(&sol.q), &pose);
        worst_p = worst_p.max(dp);
        worst_r = worst_r.max(dr);
    }
    eprintln!(
        "FK(IK(x)) over 10,000 poses: worst {worst_p:.2e} m, {worst_r:.2e} rad, {:.1} s",
        t0.elapsed().as_secs_f64()
    );
    assert!(
        worst_p < 1e-6 && worst_r < 1e-6,
        "worst {worst_p} m, {worst_r} rad"
    );
}

#[test]
fn top_down_poses_in_the_annulus_solve_with_all_configurations() {
    let m = IiwaModel::iiwa14();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let seed = [0.0, 0.6, 0.0, -1.4, 0.0, 1.1, 0.0];
    for _ in 0..300 {
        let r = rng.random_range(0.47..0.78);
        let a = rng.random_range(-2.8..2.8);
        let z = rng.random_range(0.03..0.2);
        let pose = top_down_pose(
            Vector3::new(r * f64::cos(a), r * f64::sin(a), z),
            rng.random_range(-3.0..3.0),
        );
        let sol = m
            .ik_nearest(&pose, &seed, 0.0, 0.0)
            .expect("annulus pose reachable");
        let (dp, dr) = pose_error(&m.fk_tool(&sol.q), &pose);
        assert!(dp < 1e-9 && dr < 1e-9);
    }
}

#[test]
fn reachability_map_shows_an_annulus_and_explains_the_paper() {
    // Sec. VI-A: top-down picks reachable in a 40-70 cm annulus. Our model
    // (0.14 m tool, bins on the base plane, cup 5 cm above it, 5° joint
    // margin) gives 45-80 cm: the inner radius is the elbow limit (|q4| <=
    // 120° keeps the wrist >= 0.41 m from the shoulder), the outer the
    // stretched arm (0.82 m). The paper's 70 cm is a conservative working
    // bound (away from the stretched, singular arm); both contain the band
    // 0.47-0.70 m where the bins of the default cell mostly lie.
    let m = IiwaModel::iiwa14();
    let map = ReachabilityMap::compute(&m, GridSpec::square(0.9, 0.05, 0.05), 4, 5f64.to_radians())
        .expect("map");
    let (r_in, r_out) = map
        .annulus(0.025, 0.99)
        .unwrap()
        .expect("an annulus exists");
    assert!((0.40..=0.475).contains(&r_in), "inner {r_in}");
    assert!((0.70..=0.85).contains(&r_out), "outer {r_out}");
    // Nothing is reachable near the base or beyond the stretched arm.
    let prof = map.radial_profile(0.025).unwrap();
    for b in &prof {
        if b.r_hi_m <= 0.40 || b.r_lo_m >= 0.85 {
            assert_eq!(b.any_yaw_fraction, 0.0, "ring {}-{}", b.r_lo_m, b.r_hi_m);
        }
    }
    assert!(map.ascii().contains('#'));
}

#[test]
fn trapezoid_is_synchronized_and_within_limits() {
    let lim = JointLimits::iiwa14().with_margins(0.0, 0.5, 0.5).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let full = JointLimits::iiwa14();
    for _ in 0..200 {
        let a = random_q(&mut rng, &full);
        let b = random_q(&mut rng, &full);
        let mv = TrapezoidMove::plan(&a, &b, &lim).unwrap();
        let dt = 0.001;
        let n = (mv.duration_s / dt).ceil() as usize;
        let mut prev_v = [0.0; 7];
        let mut bound_hit = false;
        for k in 0..=n {
            let (q, v) = mv.sample(k as f64 * dt);
            for i in 0..7 {
                assert!(v[i].abs() <= lim.velocity_radps[i] * (1.0 + 1e-9));
                let acc = (v[i] - prev_v[i]) / dt;
                assert!(acc.abs() <= lim.acceleration_radps2[i] * (1.0 + 1e-6) + 1e-9);
                // Synchronized: every joint is at the same fraction of its way.
                if (b[i] - a[i]).abs() > 1e-6 {
                    let f = (q[i] - a[i]) / (b[i] - a[i]);
                    let f0 = (q[0] - a[0]) / (b[0] - a[0]);
                    assert!((f - f0).abs() < 1e-9);
                }
                if (v[i].abs() - lim.velocity_radps[i]).abs() < 1e-6
                    || (acc.abs() - lim.acceleration_radps2[i]).abs() < 1e-3
                {
                    bound_hit = true;
                }
            }
            prev_v = v;
        }
        let (q_end, v_end) = mv.sample(mv.duration_s);
        for i in 0..7 {
            assert!((q_end[i] - b[i]).abs() < 1e-12 && v_end[i] == 0.0);
        }
        assert!(bound_hit, "time-optimal: some joint must reach a limit");
    }
}

#[test]
fn cartesian_line_is_straight_continuous_and_timed_within_limits() {
    let m = IiwaModel::iiwa14();
    let seed = [0.0, 0.6, 0.0, -1.4, 0.0, 1.1, 0.0];
    let a = top_down_pose(Vector3::new(0.5, 0.25, 0.15), 0.3);
    let b = top_down_pose(Vector3::new(0.55, -0.2, 0.08), -0.4);
    let q0 = m.ik_nearest(&a, &seed, 0.0, 0.05).unwrap().q;
    let path = cartesian_path(&m, &q0, &[b], &CartesianPathOptions::default()).unwrap();
    assert!(path.joints.len() > 100);
    let (dp, dr) = pose_error(&m.fk_tool(path.joints.last().unwrap()), &b);
    assert!(dp < 1e-9 && dr < 1e-9);
    // Every knot lies on the segment a-b, and the arm angle stays continuous.
    let (pa, pb) = (a.translation.vector, b.translation.vector);
    for (k, q) in path.joints.iter().enumerate() {
        let p = m.fk_tool(q).translation.vector;
        let t = (p - pa).dot(&(pb - pa)) / (pb - pa).norm_squared();
        assert!(
            (p - (pa + (pb - pa) * t)).norm() < 1e-9,
            "knot {k} off the line"
        );
        if k > 0 {
            assert!((path.psi_rad[k] - path.psi_rad[k - 1]).abs() < 0.05);
        }
    }
    let lim = JointLimits::iiwa14().with_margins(0.0, 0.5, 0.5).unwrap();
    let traj = JointTrajectory::time_path(
        &path.joints,
        Some(&path.tool_points_m),
        &PathLimits {
            joints: lim,
            cartesian_speed_mps: Some(0.2),
            sample_period_s: Some(0.005),
        },
    )
    .unwrap();
    let dt = 0.005;
    let s = traj.resample(dt).unwrap();
    let mut prev_v = [0.0; 7];
    for w in s.windows(2) {
        let pa = m.fk_tool(&w[0]).translation.vector;
        let pb = m.fk_tool(&w[1]).translation.vector;
        let sp = (pb - pa).norm() / dt;
        assert!(sp <= 0.2 * (1.0 + 1e-6), "tool speed {sp}");
        for i in 0..7 {
            let v = (w[1][i] - w[0][i]) / dt;
            assert!(v.abs() <= lim.velocity_radps[i] * (1.0 + 1e-6));
            // Finite-difference acceleration at the 5 ms sampling: the path
            // speed changes between knots, so allow 5 % over the bound.
            assert!(((v - prev_v[i]) / dt).abs() <= lim.acceleration_radps2[i] * 1.05);
            prev_v[i] = v;
        }
    }
    // Speed-limited: the 0.46 m line at 0.2 m/s takes at least 2.3 s.
    let len = (pb - pa).norm();
    assert!(traj.duration_s() >= len / 0.2);
    assert!(traj.duration_s() < 3.0 * len / 0.2 + 1.0);
}

#[test]
fn ik_rejects_bad_input_without_panicking() {
    let m = IiwaModel::iiwa14();
    let far = top_down_pose(Vector3::new(2.0, 0.0, 0.1), 0.0);
    assert!(m.ik_nearest(&far, &[0.0; 7], 0.0, 0.0).is_err());
    let nan = top_down_pose(Vector3::new(f64::NAN, 0.0, 0.1), 0.0);
    assert!(m.ik_nearest(&nan, &[0.0; 7], 0.0, 0.0).is_err());
    assert!(m
        .ik_tool(
            &top_down_pose(Vector3::new(0.5, 0.0, 0.1), 0.0),
            f64::INFINITY,
            ArmConfig::from_bits(0),
            &[0.0; 7]
        )
        .is_err());
}

#[test]
fn polyline_corners_stay_within_the_acceleration_limits() {
    // An L-shaped transfer (up, across, down): the joint path has kinks at
    // the corners; sampled at the 5 ms command period the finite-difference
    // joint acceleration stays within the limits (5 % for sampling).
    let m = IiwaModel::iiwa14();
    let seed = [0.0, 0.6, 0.0, -1.4, 0.0, 1.1, 0.0];
    let start = top_down_pose(Vector3::new(0.5, 0.3, 0.05), 0.0);
    let q0 = m.ik_nearest(&start, &seed, 0.0, 0.05).unwrap().q;
    let wps = [
        top_down_pose(Vector3::new(0.5, 0.3, 0.25), 0.0),
        top_down_pose(Vector3::new(0.5, -0.2, 0.25), 0.5),
        top_down_pose(Vector3::new(0.5, -0.2, 0.05), 0.5),
    ];
    let path = cartesian_path(&m, &q0, &wps, &CartesianPathOptions::default()).unwrap();
    let lim = JointLimits::iiwa14().with_margins(0.0, 0.5, 0.5).unwrap();
    let dt = 0.005;
    let traj = JointTrajectory::time_path(
        &path.joints,
        Some(&path.tool_points_m),
        &PathLimits {
            joints: lim,
            cartesian_speed_mps: Some(0.25),
            sample_period_s: Some(dt),
        },
    )
    .unwrap();
    let s = traj.resample(dt).unwrap();
    let mut worst = 0.0f64;
    let mut prev_v = [0.0; 7];
    for w in s.windows(2) {
        for i in 0..7 {
            let v = (w[1][i] - w[0][i]) / dt;
            worst = worst.max(((v - prev_v[i]) / dt).abs() / lim.acceleration_radps2[i]);
            prev_v[i] = v;
        }
    }
    assert!(worst <= 1.05, "worst acceleration / limit {worst}");
    let (dp, _) = pose_error(&m.fk_tool(s.last().unwrap()), &wps[2]);
    assert!(dp < 1e-9);
}

#[test]
fn a_single_short_segment_is_timed_from_rest_to_rest() {
    // One IK step (a 1 mm move): two knots, both at rest. It used to fail
    // with "path cannot be timed"; it now takes the minimum-time bang-bang
    // profile of the slowest joint and stays within the limits.
    let m = IiwaModel::iiwa14();
    let seed = [0.0, 0.6, 0.0, -1.4, 0.0, 1.1, 0.0];
    let start = top_down_pose(Vector3::new(0.5, 0.0, 0.3), 0.0);
    let q0 = m.ik_nearest(&start, &seed, 0.0, 0.05).unwrap().q;
    let goal = top_down_pose(Vector3::new(0.5, 0.0, 0.299), 0.0);
    let path = cartesian_path(&m, &q0, &[goal], &CartesianPathOptions::default()).unwrap();
    assert_eq!(path.joints.len(), 2);
    let lim = JointLimits::iiwa14().with_margins(0.0, 0.5, 0.5).unwrap();
    let dt = 0.005;
    let traj = JointTrajectory::time_path(
        &path.joints,
        Some(&path.tool_points_m),
        &PathLimits {
            joints: lim,
            cartesian_speed_mps: Some(0.25),
            sample_period_s: Some(dt),
        },
    )
    .unwrap();
    assert!(traj.duration_s() > 0.0 && traj.duration_s() < 0.5);
    let s = traj.resample(dt).unwrap();
    let (dp, _) = pose_error(&m.fk_tool(s.last().unwrap()), &goal);
    assert!(dp < 1e-9);
    let mut prev_v = [0.0; 7];
    for w in s.windows(2) {
        for i in 0..7 {
            let v = (w[1][i] - w[0][i]) / dt;
            assert!(v.abs() <= lim.velocity_radps[i] * 1.0001);
            assert!(((v - prev_v[i]) / dt).abs() <= lim.acceleration_radps2[i] * 1.05);
            prev_v[i] = v;
        }
    }
}

/// A tilted tool next to the wrist singularity (`q6` = -0.07 rad): one
/// 0.04 rad step of a topple's arc (recorded in the emulated deploy of V1,
/// seed 1). Keeping the arm angle fixed there spins joints 5 and 7 by 0.17
/// rad per 0.01 rad of tool turn, which used to fail the path as a
/// "singularity"; the path now takes the arm angle (and, where a joint
/// crosses zero, the sign configuration) nearest to the previous knot, so
/// every knot is on the interpolated pose, inside the limits and within
/// the joint step.
#[test]
fn a_tilted_path_past_the_wrist_singularity_uses_the_arm_angle() {
    use nalgebra::{Quaternion, Translation3, UnitQuaternion};
    use tightpack_hardware::kinematics::Pose;
    let m = IiwaModel::iiwa14();
    let q0 = [
        0.15942782247493417,
        0.7822933896274409,
        0.33838931636151426,
        -1.9739699086208942,
        0.6815294918243813,
        -0.06931388121540887,
        0.47869265273855505,
    ];
    let p0 = m.fk_tool(&q0);
    let arc_end = Pose::from_parts(
        Translation3::new(0.4947967425409818, 0.2723161768996528, 0.0667151948157898),
        UnitQuaternion::from_quaternion(Quaternion::new(
            -0.8755857982161696,
            -0.2726020699350021,
            0.11614990253822048,
            0.3815059915252568,
        )),
    );
    let f = 0.4;
    let goal = Pose::from_parts(
        p0.translation
            .vector
            .lerp(&arc_end.translation.vector, f)
            .into(),
        p0.rotation.slerp(&arc_end.rotation, f),
    );
    // the deploy's options: 5° inside the limits, the whole arm-angle circle
    let opts = CartesianPathOptions {
        margin_rad: 5f64.to_radians(),
        psi_window_rad: std::f64::consts::PI,
        ..CartesianPathOptions::default()
    };
    let path = cartesian_path(&m, &q0, &[goal], &opts).unwrap();
    // knots at most 0.01 rad of tool turn apart, maybe halved near the singularity
    let (_, turn) = pose_error(&p0, &goal);
    assert!(path.joints.len() > (turn / opts.step_rad).ceil() as usize);
    for w in path.joints.windows(2) {
        let jump = (0..7)
            .map(|i| (w[1][i] - w[0][i]).abs())
            .fold(0.0, f64::max);
        assert!(jump <= opts.max_joint_step_rad, "joint step {jump}");
        assert!(m.limits.contains(&w[1], opts.margin_rad));
    }
    for (q, p) in path.joints.iter().zip(&path.tool_points_m) {
        assert!((m.fk_tool(q).translation.vector - p).norm() < 1e-9);
    }
    let (dp, dr) = pose_error(&m.fk_tool(path.joints.last().unwrap()), &goal);
    assert!(dp < 1e-9 && dr < 1e-9, "{dp} {dr}");
    // the arm angle moved the elbow (the fixed-angle solution would not do)
    let dpsi = (path.psi_rad.last().unwrap() - path.psi_rad[0]).abs();
    assert!(dpsi > 0.01, "arm angle change {dpsi}");
}
