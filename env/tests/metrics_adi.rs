//! The symmetry-aware pose distance of Eq. 1 (Sec. III) and the classic ADI:
//! symmetry invariance, golden values, pseudo-metric properties.

use nalgebra::{Translation3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::f64::consts::{FRAC_PI_2, PI};
use tightpack_env::metrics::{adi_closest_point_m, adi_m, box_symmetries, model_points};
use tightpack_env::Pose;

fn soap() -> Vector3<f64> {
    Vector3::new(0.095, 0.068, 0.036)
}

fn random_pose(rng: &mut ChaCha8Rng) -> Pose {
    let axis = Vector3::new(
        rng.random_range(-1.0..1.0),
        rng.random_range(-1.0..1.0),
        rng.random_range(-1.0..1.0),
    );
    let axis = nalgebra::Unit::new_normalize(axis + Vector3::new(1e-3, 0.0, 0.0));
    Pose::from_parts(
        Translation3::new(
            rng.random_range(-0.3..0.3),
            rng.random_range(-0.3..0.3),
            rng.random_range(0.0..0.2),
        ),
        UnitQuaternion::from_axis_angle(&axis, rng.random_range(-PI..PI)),
    )
}

/// `p` turned by `angle` about its own box axis `axis`.
fn turned(p: &Pose, axis: Vector3<f64>, angle: f64) -> Pose {
    p * UnitQuaternion::from_axis_angle(&nalgebra::Unit::new_normalize(axis), angle)
}

#[test]
fn symmetry_groups_have_the_right_order() {
    assert_eq!(box_symmetries(&soap()).len(), 4);
    assert_eq!(box_symmetries(&Vector3::new(0.05, 0.05, 0.02)).len(), 8);
    assert_eq!(box_symmetries(&Vector3::new(0.05, 0.02, 0.05)).len(), 8);
    assert_eq!(box_symmetries(&Vector3::new(0.04, 0.04, 0.04)).len(), 24);
    for s in box_symmetries(&Vector3::new(0.04, 0.04, 0.04)) {
        assert!((s.matrix().determinant() - 1.0).abs() < 1e-12);
    }
}

#[test]
fn half_turns_about_each_box_axis_are_zero() {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    for _ in 0..50 {
        let p = random_pose(&mut rng);
        for axis in [Vector3::x(), Vector3::y(), Vector3::z()] {
            let q = turned(&p, axis, PI);
            assert!(adi_m(&soap(), &p, &q) < 1e-12, "{axis:?}");
            assert!(adi_closest_point_m(&soap(), &p, &q) < 1e-12);
            // A quarter turn is not a symmetry when the dims differ.
            let q = turned(&p, axis, FRAC_PI_2);
            assert!(adi_m(&soap(), &p, &q) > 5e-3, "{axis:?}");
        }
    }
    // With a square cross-section the quarter turn about z is a symmetry.
    let sq = Vector3::new(0.05, 0.05, 0.02);
    let p = random_pose(&mut rng);
    assert!(adi_m(&sq, &p, &turned(&p, Vector3::z(), FRAC_PI_2)) < 1e-12);
    assert!(adi_m(&sq, &p, &turned(&p, Vector3::x(), FRAC_PI_2)) > 5e-3);
}

#[test]
fn pure_translation_is_its_length() {
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    for _ in 0..50 {
        let p = random_pose(&mut rng);
        let t = Vector3::new(
            rng.random_range(-0.05..0.05),
            rng.random_range(-0.05..0.05),
            rng.random_range(-0.05..0.05),
        );
        let q = Pose::from_parts(Translation3::from(p.translation.vector + t), p.rotation);
        let d = adi_m(&soap(), &p, &q);
        assert!((d - t.norm()).abs() < 1e-12, "{d} vs {}", t.norm());
        // The classic closest-point ADI never exceeds it.
        assert!(adi_closest_point_m(&soap(), &p, &q) <= d + 1e-12);
    }
    // Hand value: 3-4-12 mm offset is 13 mm.
    let p = Pose::identity();
    let q = Pose::translation(0.003, 0.004, 0.012);
    assert!((adi_m(&soap(), &p, &q) - 0.013).abs() < 1e-15);
}

#[test]
fn small_rotation_about_the_vertical_axis_golden() {
    // For a small turn theta about the box's z axis the identity symmetry is
    // the best one and each model point moves by 2 sin(theta/2) r, r its
    // distance from the axis: D = 2 sin(theta/2) mean(r).
    let pts = model_points(&soap());
    let mean_r = pts.iter().map(|p| p.x.hypot(p.y)).sum::<f64>() / pts.len() as f64;
    for theta in [0.01, 0.05, 0.2] {
        let q = turned(&Pose::identity(), Vector3::z(), theta);
        let want = 2.0 * (theta / 2.0).sin() * mean_r;
        let got = adi_m(&soap(), &Pose::identity(), &q);
        assert!((got - want).abs() < 1e-12, "theta {theta}: {got} vs {want}");
    }
    // mean(r) of the soap sample is about 36 mm (sanity of the sample).
    assert!((0.030..0.045).contains(&mean_r), "{mean_r}");
}

#[test]
fn pseudo_metric_properties_on_random_poses() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let sizes = [
        soap(),
        Vector3::new(0.05, 0.05, 0.02),
        Vector3::new(0.19, 0.045, 0.035),
    ];
    for _ in 0..100 {
        let s = sizes[rng.random_range(0..3)];
        let (a, b, c) = (
            random_pose(&mut rng),
            random_pose(&mut rng),
            random_pose(&mut rng),
        );
        let ab = adi_m(&s, &a, &b);
        let ba = adi_m(&s, &b, &a);
        let bc = adi_m(&s, &b, &c);
        let ac = adi_m(&s, &a, &c);
        assert!(ab >= 0.0 && ab.is_finite());
        assert!((ab - ba).abs() < 1e-12, "symmetry {ab} {ba}");
        assert!(ac <= ab + bc + 1e-12, "triangle {ac} > {ab} + {bc}");
        assert!(adi_m(&s, &a, &a) < 1e-15);
        // Invariance: moving both poses by the same rigid motion.
        let g = random_pose(&mut rng);
        assert!((adi_m(&s, &(g * a), &(g * b)) - ab).abs() < 1e-12);
        // Classic ADI lower-bounds the correspondence distance.
        assert!(adi_closest_point_m(&s, &a, &b) <= ab + 1e-12);
    }
}

#[test]
fn non_finite_input_is_infinite_never_nan() {
    let p = Pose::identity();
    let q = Pose::translation(f64::NAN, 0.0, 0.0);
    assert_eq!(adi_m(&soap(), &p, &q), f64::INFINITY);
    assert_eq!(adi_closest_point_m(&soap(), &q, &p), f64::INFINITY);
    assert_eq!(
        adi_m(&Vector3::new(f64::INFINITY, 0.1, 0.1), &p, &p),
        f64::INFINITY
    );
}

#[test]
fn model_sample_is_symmetric_and_centred() {
    let pts = model_points(&soap());
    let mean = pts.iter().map(|p| p.coords).sum::<Vector3<f64>>() / pts.len() as f64;
    assert!(mean.norm() < 1e-15);
    // Every symmetry maps the sample onto itself.
    for s in box_symmetries(&soap()) {
        for p in &pts {
            let q = s * p;
            assert!(pts.iter().any(|r| (r - q).norm() < 1e-12));
        }
    }
    // On the surface.
    for p in &pts {
        let on = (p.x.abs() - 0.0475).abs() < 1e-12
            || (p.y.abs() - 0.034).abs() < 1e-12
            || (p.z.abs() - 0.018).abs() < 1e-12;
        assert!(on, "{p:?}");
    }
}
