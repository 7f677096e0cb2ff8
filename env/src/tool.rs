//! The suction tool: its deterministic motion profile (a trapezoidal
//! speed/acceleration-limited follower of commanded poses, and a velocity
//! mode) and the geometric pick-feasibility test of Sec. III (the cup axis
//! aligned with a face normal, the cup disk lying fully on one planar face).
//!
//! Everything here is plain f64 arithmetic on nalgebra types, evaluated once
//! per tick: no wall-clock time, no randomness, so the tool's trajectory is
//! bit-identical for identical command sequences. The rapier side (the
//! kinematic tool body, the compliant cup joint) lives in [`crate::world`].

use crate::geom::Pose;
use nalgebra::{Translation3, Unit, UnitQuaternion, Vector3};

/// Why a pick is refused (Sec. III: "the suction cup must be aligned with a
/// face normal and lie fully on one planar face").
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PickRefusal {
    /// The cup centre is not above any face of the object (or there is no
    /// object at all under the cup).
    NoObjectUnderCup,
    /// The angle between the cup axis and the best-aligned face normal
    /// exceeds `tool.align_tolerance_rad`.
    Misaligned {
        /// The angle between the cup axis and the face normal (rad).
        angle_rad: f64,
    },
    /// The cup disk is centred on a face but overhangs one of its edges.
    Overhang,
    /// The cup is farther from the face than `tool.contact_tolerance_m`
    /// (or pressed into it by more than that).
    TooFar {
        /// Signed distance from the cup tip to the face plane along the face
        /// normal (m); positive = above the face.
        gap_m: f64,
    },
    /// The vacuum is off: a cell that checks feasibility at the moment of
    /// attachment reports this when suction was not requested.
    SuctionOff,
}

impl std::fmt::Display for PickRefusal {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            PickRefusal::NoObjectUnderCup => write!(f, "no object face under the cup"),
            PickRefusal::Misaligned { angle_rad } => {
                write!(
                    f,
                    "cup misaligned with the face normal by {angle_rad:.3} rad"
                )
            }
            PickRefusal::Overhang => write!(f, "cup disk overhangs a face edge"),
            PickRefusal::TooFar { gap_m } => write!(f, "cup {gap_m:.4} m from the face"),
            PickRefusal::SuctionOff => write!(f, "suction is off"),
        }
    }
}

/// The face of a box a feasible pick grasps.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PickFace {
    /// Box axis (0 = x, 1 = y, 2 = z) the face is normal to.
    pub axis: usize,
    /// +1.0 for the face at `+half[axis]`, -1.0 for the opposite one.
    pub sign: f64,
    /// The cup tip projected onto the face plane, in the box frame (m).
    pub contact_local_m: Vector3<f64>,
    /// Signed tip-to-face distance along the outward normal (m).
    pub gap_m: f64,
    /// Angle between the cup axis and the outward face normal (rad).
    pub angle_rad: f64,
}

/// Tolerances of the pick test, from [`crate::config::ToolConfig`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PickTolerances {
    /// Cup radius (m).
    pub cup_radius_m: f64,
    /// Maximum cup-axis / face-normal angle (rad).
    pub align_tolerance_rad: f64,
    /// Maximum |gap| between the cup tip and the face plane (m).
    pub contact_tolerance_m: f64,
}

/// The pick-feasibility test of Sec. III for a box of half extents `half_m`
/// at `box_pose`, and a tool whose frame has its origin at the cup tip and
/// sucks along its own -z (so the grasped face's outward normal must point
/// along the tool's +z).
///
/// Checks, in order: alignment of the best-aligned face (`Misaligned`), the
/// cup centre above that face (`NoObjectUnderCup`), the whole cup disk on the
/// face (`Overhang`; the disk projected onto the face is an ellipse inside
/// the circle of radius `cup_radius_m`, so requiring the circle inside the
/// face is conservative), and the gap (`TooFar`).
pub fn pick_check(
    box_pose: &Pose,
    half_m: &Vector3<f64>,
    tool: &Pose,
    tol: &PickTolerances,
) -> Result<PickFace, PickRefusal> {
    let cup_axis_local = box_pose.rotation.inverse() * (tool.rotation * Vector3::z());
    // Best-aligned outward face normal: the box axis with the largest |component|.
    let (mut axis, mut best) = (0usize, f64::NEG_INFINITY);
    for k in 0..3 {
        if cup_axis_local[k].abs() > best {
            best = cup_axis_local[k].abs();
            axis = k;
        }
    }
    let sign = if cup_axis_local[axis] >= 0.0 {
        1.0
    } else {
        -1.0
    };
    let cos = (sign * cup_axis_local[axis]).clamp(-1.0, 1.0);
    let angle_rad = cos.acos();
    if angle_rad.is_nan() || angle_rad > tol.align_tolerance_rad {
        return Err(PickRefusal::Misaligned { angle_rad });
    }
    let tip_local = box_pose.inverse_transform_point(&tool.translation.vector.into());
    let (i, j) = ((axis + 1) % 3, (axis + 2) % 3);
    if tip_local[i].abs() > half_m[i] || tip_local[j].abs() > half_m[j] {
        return Err(PickRefusal::NoObjectUnderCup);
    }
    let r = tol.cup_radius_m;
    if tip_local[i].abs() + r > half_m[i] || tip_local[j].abs() + r > half_m[j] {
        return Err(PickRefusal::Overhang);
    }
    let gap_m = sign * tip_local[axis] - half_m[axis];
    if gap_m.is_nan() || gap_m.abs() > tol.contact_tolerance_m {
        return Err(PickRefusal::TooFar { gap_m });
    }
    let mut contact = tip_local.coords;
    contact[axis] = sign * half_m[axis];
    Ok(PickFace {
        axis,
        sign,
        contact_local_m: contact,
        gap_m,
        angle_rad,
    })
}

/// Motion limits of the tool.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotionLimits {
    /// Cartesian speed limit (m/s).
    pub max_speed_mps: f64,
    /// Cartesian acceleration limit (m/s²).
    pub max_accel_mps2: f64,
    /// Angular rate limit (rad/s).
    pub max_ang_rate_radps: f64,
    /// Angular acceleration limit (rad/s²).
    pub max_ang_accel_radps2: f64,
}

/// What the tool is following.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ToolCommand {
    /// Move to this pose and stop there.
    Target(Pose),
    /// Hold this linear velocity (m/s, world) and yaw rate (rad/s, about
    /// world z), already clamped to the limits.
    Velocity {
        /// Linear velocity (m/s).
        lin_mps: Vector3<f64>,
        /// Yaw rate (rad/s).
        yaw_rate_radps: f64,
    },
}

/// The tool's kinematic state and command: a deterministic per-tick
/// trapezoidal follower. Translation and rotation are profiled separately:
/// each moves along the straight line (geodesic) to its target, accelerating
/// at most at the acceleration limit up to the speed cap and braking with
/// `v <= sqrt(2 a d)` (discretized) so that it arrives at rest.
/// (The braking law is the discrete-time one, so the arrival snap changes the
/// velocity by at most two ticks of acceleration.)
#[derive(Debug, Clone, PartialEq)]
pub struct ToolMotion {
    /// Current pose (world, cup tip frame).
    pub pose: Pose,
    /// Current linear velocity (m/s, world).
    pub lin_vel_mps: Vector3<f64>,
    /// Current angular velocity (rad/s, world).
    pub ang_vel_radps: Vector3<f64>,
    /// What the tool follows.
    pub command: ToolCommand,
    /// The user's speed cap (m/s), at most the configured limit.
    pub speed_cap_mps: f64,
}

/// Below this distance (m) and angle (rad) the follower snaps onto the target.
const SNAP_M: f64 = 1e-9;
const SNAP_RAD: f64 = 1e-9;

/// One axis of the trapezoidal profile: the new velocity vector along `dir`
/// (unit), given the distance left, the current velocity, the caps and dt.
fn profile_step(
    err: Vector3<f64>,
    vel: Vector3<f64>,
    vmax: f64,
    amax: f64,
    dt: f64,
) -> Vector3<f64> {
    let dist = err.norm();
    // Discrete-time braking speed: stopping from v = n a dt at a per tick
    // covers a dt² n (n + 1) / 2, so n = sqrt(1/4 + 2 d / (a dt²)) - 1/2
    // (the continuous sqrt(2 a d) would overshoot the braking by a tick).
    let v_des = if dist > 0.0 {
        let v_brake = amax * dt * ((0.25 + 2.0 * dist / (amax * dt * dt)).sqrt() - 0.5);
        err * (vmax.min(v_brake) / dist)
    } else {
        Vector3::zeros()
    };
    let dv = v_des - vel;
    let dvn = dv.norm();
    let max_dv = amax * dt;
    if dvn > max_dv {
        vel + dv * (max_dv / dvn)
    } else {
        v_des
    }
}

impl ToolMotion {
    /// A tool at rest at `pose`, holding it.
    pub fn at_rest(pose: Pose, speed_cap_mps: f64) -> Self {
        Self {
            pose,
            lin_vel_mps: Vector3::zeros(),
            ang_vel_radps: Vector3::zeros(),
            command: ToolCommand::Target(pose),
            speed_cap_mps,
        }
    }

    /// True when following a target pose and resting exactly on it.
    pub fn at_target(&self) -> bool {
        match self.command {
            ToolCommand::Target(t) => {
                t == self.pose
                    && self.lin_vel_mps == Vector3::zeros()
                    && self.ang_vel_radps == Vector3::zeros()
            }
            ToolCommand::Velocity { .. } => false,
        }
    }

    /// Advance one tick of `dt_s` under `lim`; returns the new pose.
    pub fn step(&mut self, dt_s: f64, lim: &MotionLimits) -> Pose {
        let vmax = self.speed_cap_mps.min(lim.max_speed_mps);
        match self.command {
            ToolCommand::Target(target) => {
                // Translation.
                let err = target.translation.vector - self.pose.translation.vector;
                let v = profile_step(err, self.lin_vel_mps, vmax, lim.max_accel_mps2, dt_s);
                let stepv = v * dt_s;
                let dist = err.norm();
                if dist <= SNAP_M || (stepv.norm() >= dist && v.dot(&err) > 0.0) {
                    self.pose.translation = target.translation;
                    self.lin_vel_mps = Vector3::zeros();
                } else {
                    self.pose.translation =
                        Translation3::from(self.pose.translation.vector + stepv);
                    self.lin_vel_mps = v;
                }
                // Rotation, along the geodesic (world-frame rotation vector).
                let rot_err = (target.rotation * self.pose.rotation.inverse()).scaled_axis();
                let w = profile_step(
                    rot_err,
                    self.ang_vel_radps,
                    lim.max_ang_rate_radps,
                    lim.max_ang_accel_radps2,
                    dt_s,
                );
                let stepw = w * dt_s;
                let ang = rot_err.norm();
                if ang <= SNAP_RAD || (stepw.norm() >= ang && w.dot(&rot_err) > 0.0) {
                    self.pose.rotation = target.rotation;
                    self.ang_vel_radps = Vector3::zeros();
                } else {
                    self.pose.rotation =
                        UnitQuaternion::from_scaled_axis(stepw) * self.pose.rotation;
                    self.pose.rotation.renormalize();
                    self.ang_vel_radps = w;
                }
            }
            ToolCommand::Velocity {
                lin_mps,
                yaw_rate_radps,
            } => {
                let lin_des = if lin_mps.norm() > vmax {
                    lin_mps * (vmax / lin_mps.norm())
                } else {
                    lin_mps
                };
                let ang_des = Vector3::new(0.0, 0.0, yaw_rate_radps);
                let accel_to = |cur: Vector3<f64>, des: Vector3<f64>, amax: f64| {
                    let dv = des - cur;
                    let n = dv.norm();
                    if n > amax * dt_s {
                        cur + dv * (amax * dt_s / n)
                    } else {
                        des
                    }
                };
                self.lin_vel_mps = accel_to(self.lin_vel_mps, lin_des, lim.max_accel_mps2);
                self.ang_vel_radps =
                    accel_to(self.ang_vel_radps, ang_des, lim.max_ang_accel_radps2);
                self.pose.translation =
                    Translation3::from(self.pose.translation.vector + self.lin_vel_mps * dt_s);
                if let Some(axis) = Unit::try_new(self.ang_vel_radps, 0.0) {
                    let a = self.ang_vel_radps.norm() * dt_s;
                    self.pose.rotation =
                        UnitQuaternion::from_axis_angle(&axis, a) * self.pose.rotation;
                    self.pose.rotation.renormalize();
                }
            }
        }
        self.pose
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geom::pose_xyz_rpy;

    fn lim() -> MotionLimits {
        MotionLimits {
            max_speed_mps: 0.25,
            max_accel_mps2: 1.0,
            max_ang_rate_radps: 1.5,
            max_ang_accel_radps2: 6.0,
        }
    }

    #[test]
    fn trapezoid_respects_limits_and_arrives() {
        let mut m = ToolMotion::at_rest(Pose::identity(), 0.25);
        m.command = ToolCommand::Target(pose_xyz_rpy([0.5, 0.0, 0.0], [0.0, 0.0, 1.0]));
        let dt = 1.0 / 240.0;
        let mut prev_v = Vector3::zeros();
        let mut ticks = 0;
        while !m.at_target() {
            m.step(dt, &lim());
            let v = m.lin_vel_mps;
            assert!(v.norm() <= 0.25 + 1e-12);
            // Acceleration bounded (the arrival snap brakes by at most 2 a dt).
            assert!(
                (v - prev_v).norm() <= 2.0 * dt + 1e-9,
                "tick {ticks} v {v:?} prev {prev_v:?} p {:?}",
                m.pose.translation
            );
            assert!(m.ang_vel_radps.norm() <= 1.5 + 1e-12);
            prev_v = v;
            ticks += 1;
            assert!(ticks < 10_000);
        }
        // Analytic trapezoid time: d/v + v/a = 0.5/0.25 + 0.25 = 2.25 s.
        let t = ticks as f64 * dt;
        assert!((t - 2.25).abs() < 0.05, "{t}");
    }

    #[test]
    fn pick_check_cases() {
        let half = Vector3::new(0.0475, 0.034, 0.018);
        let bx = pose_xyz_rpy([0.0, 0.0, 0.018], [0.0; 3]);
        let tol = PickTolerances {
            cup_radius_m: 0.01,
            align_tolerance_rad: 0.26,
            contact_tolerance_m: 0.004,
        };
        let ok = pick_check(&bx, &half, &pose_xyz_rpy([0.0, 0.0, 0.038], [0.0; 3]), &tol).unwrap();
        assert_eq!((ok.axis, ok.sign), (2, 1.0));
        assert!((ok.gap_m - 0.002).abs() < 1e-12);
        // Cup centre 5 mm from the long edge: overhang with a 10 mm radius.
        let e = pick_check(
            &bx,
            &half,
            &pose_xyz_rpy([0.0, 0.029, 0.036], [0.0; 3]),
            &tol,
        );
        assert_eq!(e, Err(PickRefusal::Overhang));
        let e = pick_check(&bx, &half, &pose_xyz_rpy([0.0, 0.0, 0.05], [0.0; 3]), &tol);
        assert!(matches!(e, Err(PickRefusal::TooFar { .. })));
        let e = pick_check(
            &bx,
            &half,
            &pose_xyz_rpy([0.0, 0.0, 0.036], [0.5, 0.0, 0.0]),
            &tol,
        );
        assert!(matches!(e, Err(PickRefusal::Misaligned { .. })));
        let e = pick_check(&bx, &half, &pose_xyz_rpy([0.2, 0.0, 0.036], [0.0; 3]), &tol);
        assert_eq!(e, Err(PickRefusal::NoObjectUnderCup));
    }
}
