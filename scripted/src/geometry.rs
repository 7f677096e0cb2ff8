//! Pose and angle helpers shared by the primitives, perception and the
//! fine correction: top-down tool poses (a position and a yaw), the yaw of a
//! pose, angle wrapping, and pose sanity.
//!
//! Conventions: world frame, z up, m and rad. A "top-down" tool pose is a
//! pure rotation about world z: the cup points straight down.

use nalgebra::{Point3, Translation3, UnitQuaternion, Vector3};
use std::f64::consts::PI;
use tightpack_env::geom::Pose;

/// A pure-yaw tool pose at `p` (top-down tool).
pub fn tool_at(p: &Point3<f64>, yaw_rad: f64) -> Pose {
    Pose::from_parts(
        Translation3::new(p.x, p.y, p.z),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw_rad),
    )
}

/// Yaw of a pose's x axis projected on the world xy plane (rad).
pub fn yaw_of(p: &Pose) -> f64 {
    let r = p.rotation.to_rotation_matrix();
    r[(1, 0)].atan2(r[(0, 0)])
}

/// Wrap an angle to (-pi, pi].
pub fn wrap_pi(a: f64) -> f64 {
    let two_pi = 2.0 * PI;
    let mut x = a.rem_euclid(two_pi);
    if x > PI {
        x -= two_pi;
    }
    x
}

/// Wrap an angle into `(-pi/2, pi/2]` (a rectangle's axis is symmetric).
pub fn wrap_half_pi(a: f64) -> f64 {
    let mut a = a % PI;
    if a <= -PI / 2.0 {
        a += PI;
    } else if a > PI / 2.0 {
        a -= PI;
    }
    a
}

/// Wrap an angle into `(-pi/4, pi/4]` (a square's axes are symmetric under
/// a quarter turn).
pub fn wrap_quarter_pi(a: f64) -> f64 {
    let q = PI / 2.0;
    let mut a = a % q;
    if a <= -q / 2.0 {
        a += q;
    } else if a > q / 2.0 {
        a -= q;
    }
    a
}

/// The same pose moved to height `z`.
pub fn at_height(p: &Pose, z: f64) -> Pose {
    let mut q = *p;
    q.translation.vector.z = z;
    q
}

/// Whether every coordinate of the pose (translation and quaternion) is
/// finite.
pub fn pose_is_finite(p: &Pose) -> bool {
    p.translation.vector.iter().all(|v| v.is_finite())
        && p.rotation.coords.iter().all(|v| v.is_finite())
}

#[cfg(test)]
mod tests {
    use super::*;
    use tightpack_env::geom::pose_xyz_rpy;

    #[test]
    fn wrap_pi_range() {
        for a in [
            -10.0,
            -3.2,
            -PI,
            -1.0,
            0.0,
            1.0,
            PI,
            3.2,
            10.0,
            2.0 * PI,
            -2.0 * PI,
        ] {
            let w = wrap_pi(a);
            assert!(w > -PI && w <= PI, "{a} -> {w}");
            let k = (a - w) / (2.0 * PI);
            assert!((k - k.round()).abs() < 1e-9);
        }
        // the half-open end: -pi goes to +pi
        assert_eq!(wrap_pi(-PI), PI);
        assert_eq!(wrap_pi(PI), PI);
        assert_eq!(wrap_pi(0.5), 0.5);
    }

    #[test]
    fn wrap_half_pi_range() {
        for a in [-4.0, -PI / 2.0, -1.0, 0.0, 1.0, PI / 2.0, 2.0, 7.5] {
            let w = wrap_half_pi(a);
            assert!(w > -PI / 2.0 && w <= PI / 2.0, "{a} -> {w}");
            let k = (a - w) / PI;
            assert!((k - k.round()).abs() < 1e-9);
        }
        assert_eq!(wrap_half_pi(-PI / 2.0), PI / 2.0);
    }

    #[test]
    fn yaw_of_tool_at_round_trips() {
        let p = Point3::new(0.4, -0.2, 0.15);
        for yaw in [-3.0, -1.2, 0.0, 0.3, 2.0, PI] {
            let t = tool_at(&p, yaw);
            assert!(wrap_pi(yaw_of(&t) - yaw).abs() < 1e-12, "{yaw}");
            assert_eq!(t.translation.vector, p.coords);
            // top-down: the tool's z axis is world z
            assert!((t.rotation * Vector3::z() - Vector3::z()).norm() < 1e-12);
        }
    }

    #[test]
    fn at_height_keeps_rotation_and_planar_position() {
        let p = pose_xyz_rpy([0.3, 0.1, 0.05], [0.2, -0.4, 1.1]);
        let q = at_height(&p, 0.42);
        assert_eq!(q.rotation, p.rotation);
        assert_eq!(q.translation.vector.xy(), p.translation.vector.xy());
        assert_eq!(q.translation.vector.z, 0.42);
    }

    #[test]
    fn finite_poses() {
        assert!(pose_is_finite(&pose_xyz_rpy(
            [0.1, 0.2, 0.3],
            [0.0, 0.0, 1.0]
        )));
        assert!(!pose_is_finite(&pose_xyz_rpy(
            [f64::NAN, 0.0, 0.0],
            [0.0; 3]
        )));
        assert!(!pose_is_finite(&pose_xyz_rpy(
            [0.0, f64::INFINITY, 0.0],
            [0.0; 3]
        )));
    }
}
