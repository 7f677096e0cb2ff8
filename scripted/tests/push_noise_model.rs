//! Noise injection (Sec. VI-E): bounds, distribution, determinism, stream
//! independence.

use nalgebra::{UnitQuaternion, Vector3};
use tightpack_env::geom::pose_xyz_rpy;
use tightpack_scripted::noise::{NoiseLevel, NoiseModel, PlanarOffset};

#[test]
fn levels_match_the_paper() {
    assert_eq!(NoiseLevel::None.max_translation_m(), 0.0);
    assert_eq!(NoiseLevel::Low.max_translation_m(), 0.01);
    assert_eq!(NoiseLevel::High.max_translation_m(), 0.02);
    assert!((NoiseLevel::Low.max_rotation_rad() - 5f64.to_radians()).abs() < 1e-15);
    assert!((NoiseLevel::High.max_rotation_rad() - 15f64.to_radians()).abs() < 1e-15);
    for l in NoiseLevel::ALL {
        assert_eq!(l.name().parse::<NoiseLevel>().unwrap(), l);
        assert_eq!(
            serde_json::to_string(&l).unwrap(),
            format!("\"{}\"", l.name())
        );
    }
    assert!("medium".parse::<NoiseLevel>().is_err());
    assert_eq!(" HIGH ".parse::<NoiseLevel>().unwrap(), NoiseLevel::High);
}

#[test]
fn samples_respect_bounds_and_are_uniform() {
    for level in [NoiseLevel::Low, NoiseLevel::High] {
        let mut m = NoiseModel::new(level, 11);
        let (mt, mr) = (level.max_translation_m(), level.max_rotation_rad());
        let n = 20_000;
        let (mut sum_t, mut max_t, mut max_r, mut sum_r) = (0.0, 0.0f64, 0.0f64, 0.0);
        let (mut sx, mut sy) = (0.0, 0.0);
        for _ in 0..n {
            let o = m.sample_perception();
            let t = o.translation_norm_m();
            assert!(t <= mt + 1e-15 && o.dyaw_rad.abs() <= mr + 1e-15, "{o:?}");
            sum_t += t;
            sum_r += o.dyaw_rad;
            sx += o.dx_m;
            sy += o.dy_m;
            max_t = max_t.max(t);
            max_r = max_r.max(o.dyaw_rad.abs());
        }
        let nf = n as f64;
        // Magnitude uniform in [0, max]: mean max/2 (std of the mean ~ 0.2 %).
        assert!(
            (sum_t / nf / mt - 0.5).abs() < 0.01,
            "{level}: mean |t| {}",
            sum_t / nf
        );
        // Direction uniform, yaw symmetric: means near zero.
        assert!((sx / nf).abs() < 0.01 * mt && (sy / nf).abs() < 0.01 * mt);
        assert!((sum_r / nf).abs() < 0.01 * mr);
        assert!(max_t > 0.99 * mt && max_r > 0.99 * mr);
        // Execution noise: one fifth of the bounds by default.
        let (et, er) = m.execution_bounds();
        assert!((et - mt / 5.0).abs() < 1e-15 && (er - mr / 5.0).abs() < 1e-15);
        for _ in 0..2000 {
            let o = m.sample_execution();
            assert!(o.translation_norm_m() <= et + 1e-15 && o.dyaw_rad.abs() <= er + 1e-15);
        }
    }
}

#[test]
fn none_is_identity() {
    let mut m = NoiseModel::new(NoiseLevel::None, 3);
    let p = pose_xyz_rpy([0.4, -0.2, 0.018], [0.1, 0.0, 1.0]);
    assert_eq!(m.perturb_pose(&p), p);
    assert_eq!(m.perturb_command(&p), p);
    assert_eq!(m.sample_perception(), PlanarOffset::ZERO);
}

#[test]
fn perturbation_is_planar_about_the_origin() {
    let mut m = NoiseModel::new(NoiseLevel::High, 5);
    let p = pose_xyz_rpy([0.4, -0.2, 0.018], [0.2, -0.1, 1.0]);
    for _ in 0..100 {
        let q = m.perturb_pose(&p);
        let d = q.translation.vector - p.translation.vector;
        assert_eq!(d.z, 0.0);
        assert!(d.xy().norm() <= 0.02 + 1e-15);
        // q.rotation = Rz(dyaw) * p.rotation.
        let delta: UnitQuaternion<f64> = q.rotation * p.rotation.inverse();
        let axis = delta.axis().map(|a| a.into_inner()).unwrap_or(Vector3::z());
        assert!(
            delta.angle() < 1e-12 || (axis.z.abs() - 1.0).abs() < 1e-9,
            "{axis:?}"
        );
        assert!(delta.angle() <= 15f64.to_radians() + 1e-12);
    }
}

#[test]
fn seeded_and_deterministic_with_independent_streams() {
    let p = pose_xyz_rpy([0.5, 0.0, 0.018], [0.0, 0.0, 0.3]);
    let seq = |seed: u64, interleave: bool| {
        let mut m = NoiseModel::new(NoiseLevel::Low, seed);
        (0..50)
            .map(|_| {
                if interleave {
                    m.perturb_command(&p);
                }
                m.perturb_pose(&p)
            })
            .collect::<Vec<_>>()
    };
    assert_eq!(seq(42, false), seq(42, false));
    assert_ne!(seq(42, false), seq(43, false));
    // Drawing execution noise does not shift the perception stream.
    assert_eq!(seq(42, false), seq(42, true));
    let mut a = NoiseModel::new(NoiseLevel::High, 9);
    let mut b = NoiseModel::new(NoiseLevel::High, 9);
    for _ in 0..10 {
        assert_eq!(a.perturb_command(&p), b.perturb_command(&p));
    }
}

#[test]
fn execution_bounds_are_validated() {
    let m = NoiseModel::new(NoiseLevel::Low, 1);
    assert!(m.clone().with_execution_bounds(-0.001, 0.0).is_err());
    assert!(m.clone().with_execution_bounds(0.001, f64::NAN).is_err());
    let mut m = m.with_execution_bounds(0.0, 0.0).unwrap();
    assert_eq!(m.sample_execution(), PlanarOffset::ZERO);
}
