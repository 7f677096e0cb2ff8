//! Estimate of how long the real cell would take for what a policy did: a
//! [`TimedCell`] wraps any [`Cell`] and accumulates motion, suction and sensing
//! time with the real robot's characteristics, so that simulated bins can be
//! compared with the paper's wall-clock figures (Sec. VI-C: 945 s per bin for
//! V1, 323 s for V5 on the iiwa).
//!
//! The motion model is a trapezoidal Cartesian profile per waypoint segment
//! (the paper moves mostly with Cartesian control, Sec. VI-A-c), capped by the
//! commanded speed and by a Cartesian limit derived from the iiwa 14's joint
//! velocity limits, plus a fixed per-motion overhead (planning / controller
//! hand-shake) and a yaw term from the wrist's velocity limit.

use crate::cell::{CameraId, Capture, Cell, CellError, MotionOutcome, Waypoint};
use crate::geometry::yaw_of;
use serde::{Deserialize, Serialize};
use tightpack_env::geom::Pose;

/// Timing characteristics of the real cell. Defaults are documented per field.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RobotTimeParams {
    /// Cartesian speed cap of the arm (m/s). Default 0.25: at the 40-70 cm
    /// reach of Sec. VI-A the iiwa 14's slowest main-axis limit (75 °/s on A4,
    /// about 1.3 rad/s) times a 0.2-0.3 m lever gives roughly 0.3 m/s; 0.25
    /// keeps a margin as Cartesian control does.
    pub max_speed_mps: f64,
    /// Cartesian acceleration (m/s²). Default 0.5 (a gentle profile for
    /// carrying a suction-held object).
    pub accel_mps2: f64,
    /// Wrist yaw rate (rad/s). Default 2.0 (A7 limit 135 °/s = 2.36 rad/s,
    /// with margin).
    pub yaw_rate_radps: f64,
    /// Fixed overhead per motion command (s): planning, trajectory upload,
    /// settling at the goal. Default 1.5 (MoveIt Cartesian planning, Sec. VI-A-c).
    pub motion_overhead_s: f64,
    /// Time to switch the vacuum and get the sensor reading (s). Default 0.5.
    pub suction_s: f64,
    /// Time per capture including segmentation and pose estimation (s).
    /// Default 2.0 (SR300 frame + Mask R-CNN + registration, Sec. IV-A).
    pub capture_s: f64,
}

impl Default for RobotTimeParams {
    fn default() -> Self {
        Self {
            max_speed_mps: 0.25,
            accel_mps2: 0.5,
            yaw_rate_radps: 2.0,
            motion_overhead_s: 1.5,
            suction_s: 0.5,
            capture_s: 2.0,
        }
    }
}

/// Accumulated estimate of real-robot time, split by kind.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct RobotTime {
    /// Arm motion (s).
    pub motion_s: f64,
    /// Suction switching (s).
    pub suction_s: f64,
    /// Sensing and perception (s).
    pub sensing_s: f64,
    /// Explicit holds (s).
    pub hold_s: f64,
    /// Number of motion commands.
    pub motions: u64,
    /// Number of captures.
    pub captures: u64,
}

impl RobotTime {
    /// Total estimated time (s).
    pub fn total_s(&self) -> f64 {
        self.motion_s + self.suction_s + self.sensing_s + self.hold_s
    }
}

/// Time (s) of a straight segment of `length_m` under a trapezoidal profile
/// with cruise speed `v` and acceleration `a` starting and ending at rest.
pub fn trapezoid_time_s(length_m: f64, v: f64, a: f64) -> f64 {
    if !(length_m.is_finite() && length_m > 0.0 && v > 0.0 && a > 0.0) {
        return 0.0;
    }
    let d_acc = v * v / a; // distance to accelerate to v and decelerate back
    if length_m >= d_acc {
        length_m / v + v / a
    } else {
        2.0 * (length_m / a).sqrt()
    }
}

/// Wrap an angle to [-pi, pi] by the truncated remainder. Not
/// [`crate::geometry::wrap_pi`]: that one wraps into (-pi, pi] through
/// `rem_euclid`, which rounds small negative angles through 2 pi (-0.1 comes
/// back as -0.09999999999999964); this one keeps them exact. Kept apart so
/// that the time estimates stay bit-identical.
fn wrap_pi_truncated(a: f64) -> f64 {
    let mut x = a % (2.0 * std::f64::consts::PI);
    if x > std::f64::consts::PI {
        x -= 2.0 * std::f64::consts::PI;
    } else if x < -std::f64::consts::PI {
        x += 2.0 * std::f64::consts::PI;
    }
    x
}

/// Estimated duration (s) of moving from `start` through `waypoints`.
pub fn motion_time_s(params: &RobotTimeParams, start: &Pose, waypoints: &[Waypoint]) -> f64 {
    let mut t = params.motion_overhead_s;
    let mut prev = *start;
    for w in waypoints {
        let len = (w.pose.translation.vector - prev.translation.vector).norm();
        let v = w.speed_mps.min(params.max_speed_mps);
        let lin = trapezoid_time_s(len, v, params.accel_mps2);
        let yaw = wrap_pi_truncated(yaw_of(&w.pose) - yaw_of(&prev)).abs() / params.yaw_rate_radps;
        t += lin.max(yaw);
        prev = w.pose;
    }
    t
}

/// A [`Cell`] wrapper that forwards every call and accumulates the estimated
/// real-robot time of what was done.
#[derive(Debug)]
pub struct TimedCell<C: Cell> {
    inner: C,
    params: RobotTimeParams,
    time: RobotTime,
}

impl<C: Cell> TimedCell<C> {
    /// Wrap a cell.
    pub fn new(inner: C, params: RobotTimeParams) -> Self {
        Self {
            inner,
            params,
            time: RobotTime::default(),
        }
    }
    /// The accumulated estimate.
    pub fn robot_time(&self) -> RobotTime {
        self.time
    }
    /// The wrapped cell.
    pub fn inner(&self) -> &C {
        &self.inner
    }
    /// The wrapped cell, mutably.
    pub fn inner_mut(&mut self) -> &mut C {
        &mut self.inner
    }
    /// Unwrap.
    pub fn into_inner(self) -> C {
        self.inner
    }
}

impl<C: Cell> Cell for TimedCell<C> {
    fn move_through(&mut self, waypoints: &[Waypoint]) -> Result<MotionOutcome, CellError> {
        let start = self.inner.tool_pose();
        let r = self.inner.move_through(waypoints);
        if r.is_ok() || matches!(r, Err(CellError::MotionTimeout { .. })) {
            self.time.motion_s += motion_time_s(&self.params, &start, waypoints);
            self.time.motions += 1;
        }
        r
    }
    fn suction(&mut self, on: bool) -> Result<bool, CellError> {
        self.time.suction_s += self.params.suction_s;
        self.inner.suction(on)
    }
    fn vacuum_ok(&self) -> bool {
        self.inner.vacuum_ok()
    }
    fn capture(&mut self, camera: CameraId) -> Result<Capture, CellError> {
        self.time.sensing_s += self.params.capture_s;
        self.time.captures += 1;
        self.inner.capture(camera)
    }
    fn hold(&mut self, duration_s: f64) -> Result<(), CellError> {
        let r = self.inner.hold(duration_s);
        if r.is_ok() {
            self.time.hold_s += duration_s;
        }
        r
    }
    fn stop(&mut self) {
        self.inner.stop()
    }
    fn tool_pose(&self) -> Pose {
        self.inner.tool_pose()
    }
    fn elapsed_ticks(&self) -> u64 {
        self.inner.elapsed_ticks()
    }
    fn tick_s(&self) -> f64 {
        self.inner.tick_s()
    }
    fn can_reach(&self, poses: &[Pose]) -> bool {
        self.inner.can_reach(poses)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tightpack_env::geom::pose_xyz_rpy;

    #[test]
    fn trapezoid_golden_values() {
        // long segment: cruise. 1 m at 0.25 m/s, a = 0.5: 4 s + 0.5 s.
        assert!((trapezoid_time_s(1.0, 0.25, 0.5) - 4.5).abs() < 1e-12);
        // short segment: triangle. 0.01 m, a = 0.5: 2 sqrt(0.02) s.
        assert!((trapezoid_time_s(0.01, 0.25, 0.5) - 2.0 * 0.02f64.sqrt()).abs() < 1e-12);
        // continuity at the switch length v²/a = 0.125 m: 0.5 + 0.5 = 1.0 s.
        assert!((trapezoid_time_s(0.125, 0.25, 0.5) - 1.0).abs() < 1e-12);
        assert_eq!(trapezoid_time_s(0.0, 0.25, 0.5), 0.0);
        assert_eq!(trapezoid_time_s(f64::NAN, 0.25, 0.5), 0.0);
    }

    /// Why the time model keeps its own wrap: the shared one rounds small
    /// negative angles through 2 pi. Should the two ever agree, the time
    /// model can use the shared one.
    #[test]
    fn the_time_model_wrap_keeps_small_negative_angles_exact() {
        assert_eq!(wrap_pi_truncated(-0.1), -0.1);
        assert_ne!(crate::geometry::wrap_pi(-0.1), -0.1);
        assert_eq!(
            wrap_pi_truncated(-std::f64::consts::PI),
            -std::f64::consts::PI
        );
        assert_eq!(wrap_pi_truncated(4.0), 4.0 - 2.0 * std::f64::consts::PI);
    }

    #[test]
    fn motion_time_uses_slowest_of_speed_and_yaw() {
        let p = RobotTimeParams::default();
        let a = pose_xyz_rpy([0.5, 0.0, 0.3], [0.0; 3]);
        let b = pose_xyz_rpy([0.5, 0.0, 0.3], [0.0, 0.0, 1.0]);
        let t = motion_time_s(&p, &a, &[Waypoint::new(b, 0.1)]);
        assert!((t - (p.motion_overhead_s + 1.0 / p.yaw_rate_radps)).abs() < 1e-12);
        let c = pose_xyz_rpy([1.5, 0.0, 0.3], [0.0; 3]);
        // commanded 1 m/s is capped at the arm's 0.25 m/s.
        let t = motion_time_s(&p, &a, &[Waypoint::new(c, 1.0)]);
        assert!((t - (p.motion_overhead_s + 4.5)).abs() < 1e-12);
    }
}
