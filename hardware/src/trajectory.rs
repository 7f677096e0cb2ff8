//! Time parameterization of joint paths within velocity and acceleration
//! limits, and Cartesian waypoints (what the primitives command) turned into
//! joint paths by IK along interpolated lines with a continuous redundancy.
//!
//! * [`TrapezoidMove`]: a point-to-point move, one trapezoidal velocity
//!   profile shared by all joints (synchronized: every joint starts, stops
//!   and switches phase at the same times, so the path is a straight line in
//!   joint space).
//! * [`JointTrajectory`]: a piecewise-linear joint path timed by a forward /
//!   backward pass over its knots (constant path acceleration per segment),
//!   with caps from the joint velocity and acceleration limits, the path
//!   curvature at the knots, and an optional Cartesian speed cap.

use crate::error::{HwError, HwResult};
use crate::kinematics::{pose_error, ArmConfig, IiwaModel, JointLimits, Joints, Pose, NUM_JOINTS};
use nalgebra::Vector3;

fn all_finite(q: &Joints) -> bool {
    q.iter().all(|v| v.is_finite())
}

fn check_limits(l: &JointLimits) -> HwResult<()> {
    for i in 0..NUM_JOINTS {
        let (v, a) = (l.velocity_radps[i], l.acceleration_radps2[i]);
        if !(v.is_finite() && v > 0.0) {
            return Err(HwError::config(format!("velocity_radps[{i}]"), v, "> 0"));
        }
        if !(a.is_finite() && a > 0.0) {
            return Err(HwError::config(
                format!("acceleration_radps2[{i}]"),
                a,
                "> 0",
            ));
        }
    }
    Ok(())
}

/// A synchronized trapezoidal point-to-point move.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrapezoidMove {
    /// Start joints.
    pub start: Joints,
    /// Joint displacement.
    pub delta: Joints,
    /// Duration (s).
    pub duration_s: f64,
    /// Duration of the acceleration (and of the deceleration) phase (s).
    pub accel_s: f64,
}

impl TrapezoidMove {
    /// The time-optimal synchronized trapezoid from `start` to `goal`.
    ///
    /// With `Dv = max |d_i| / v_i` and `Da = max |d_i| / a_i`, every joint
    /// needs `T - ta >= Dv` and `ta (T - ta) >= Da`; the minimum `T` is
    /// `2 sqrt(Da)` (triangle, when `Dv <= sqrt(Da)`) or `Dv + Da / Dv`.
    pub fn plan(start: &Joints, goal: &Joints, limits: &JointLimits) -> HwResult<Self> {
        if !all_finite(start) || !all_finite(goal) {
            return Err(HwError::Command("non-finite joints".into()));
        }
        check_limits(limits)?;
        let mut delta = [0.0; NUM_JOINTS];
        let (mut dv, mut da) = (0.0f64, 0.0f64);
        for i in 0..NUM_JOINTS {
            delta[i] = goal[i] - start[i];
            dv = dv.max(delta[i].abs() / limits.velocity_radps[i]);
            da = da.max(delta[i].abs() / limits.acceleration_radps2[i]);
        }
        let (duration_s, accel_s) = if da <= 0.0 {
            (0.0, 0.0)
        } else if dv <= da.sqrt() {
            (2.0 * da.sqrt(), da.sqrt())
        } else {
            (dv + da / dv, da / dv)
        };
        Ok(TrapezoidMove {
            start: *start,
            delta,
            duration_s,
            accel_s,
        })
    }

    /// Fraction of the path done at time `t_s` and its rate `(s, ds/dt)`.
    fn progress(&self, t_s: f64) -> (f64, f64) {
        let (t_tot, ta) = (self.duration_s, self.accel_s);
        if t_tot <= 0.0 || t_s >= t_tot {
            return (1.0, 0.0);
        }
        let t = t_s.max(0.0);
        let v = 1.0 / (t_tot - ta); // peak rate of s
        let a = v / ta;
        if t < ta {
            (0.5 * a * t * t, a * t)
        } else if t <= t_tot - ta {
            (0.5 * a * ta * ta + v * (t - ta), v)
        } else {
            let r = t_tot - t;
            (1.0 - 0.5 * a * r * r, a * r)
        }
    }

    /// Joint positions and velocities at time `t_s` (clamped to the move).
    pub fn sample(&self, t_s: f64) -> (Joints, Joints) {
        let (s, sd) = self.progress(t_s);
        let mut q = [0.0; NUM_JOINTS];
        let mut qd = [0.0; NUM_JOINTS];
        for i in 0..NUM_JOINTS {
            q[i] = self.start[i] + s * self.delta[i];
            qd[i] = sd * self.delta[i];
        }
        (q, qd)
    }
}

/// Limits for timing a joint path.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PathLimits {
    /// Joint velocity and acceleration limits (positions are not used).
    pub joints: JointLimits,
    /// Cap on the tool speed (m/s), used when tool points are given.
    pub cartesian_speed_mps: Option<f64>,
    /// Period at which the trajectory will be sampled (s). A kink of the
    /// path at a knot changes the joint velocity within one sample, so the
    /// path speed at a knot is capped to keep that change within half the
    /// acceleration budget. `None`: the knots are assumed denser than the
    /// samples (only the curvature term applies).
    pub sample_period_s: Option<f64>,
}

/// A timed piecewise-linear joint path.
#[derive(Debug, Clone, PartialEq)]
pub struct JointTrajectory {
    knots: Vec<Joints>,
    times_s: Vec<f64>,
    /// Path speed at each knot (joint-space arc length per second).
    sdot: Vec<f64>,
    /// Arc length of each knot.
    s: Vec<f64>,
}

impl JointTrajectory {
    /// Time a joint path: starts and ends at rest, never exceeds the joint
    /// velocity limits, and keeps the joint acceleration (path acceleration
    /// plus the curvature term at the knots, half the budget each) within
    /// the acceleration limits. `tool_points_m`, when given (one per knot),
    /// caps the tool speed at `limits.cartesian_speed_mps`.
    pub fn time_path(
        knots: &[Joints],
        tool_points_m: Option<&[Vector3<f64>]>,
        limits: &PathLimits,
    ) -> HwResult<Self> {
        check_limits(&limits.joints)?;
        if knots.is_empty() {
            return Err(HwError::Command("empty joint path".into()));
        }
        if knots.iter().any(|q| !all_finite(q)) {
            return Err(HwError::Command("non-finite joint path".into()));
        }
        if let Some(p) = tool_points_m {
            if p.len() != knots.len() {
                return Err(HwError::config("tool_points_m", p.len(), "one per knot"));
            }
        }
        if let Some(v) = limits.cartesian_speed_mps {
            if !(v.is_finite() && v > 0.0) {
                return Err(HwError::config("cartesian_speed_mps", v, "> 0"));
            }
        }
        if let Some(v) = limits.sample_period_s {
            if !(v.is_finite() && v > 0.0) {
                return Err(HwError::config("sample_period_s", v, "> 0"));
            }
        }
        // Drop repeated knots (zero-length segments).
        let mut ks: Vec<Joints> = vec![knots[0]];
        let mut pts: Vec<Vector3<f64>> = tool_points_m.map(|p| vec![p[0]]).unwrap_or_default();
        for (k, q) in knots.iter().enumerate().skip(1) {
            if dist(q, ks.last().expect("non-empty")) > 1e-12 {
                ks.push(*q);
                if let Some(p) = tool_points_m {
                    pts.push(p[k]);
                }
            }
        }
        if ks.len() == 2 {
            // One segment starting and ending at rest: a midpoint knot gives
            // the profile room to accelerate and brake.
            let mid: Joints = std::array::from_fn(|i| 0.5 * (ks[0][i] + ks[1][i]));
            ks.insert(1, mid);
            if !pts.is_empty() {
                let m = 0.5 * (pts[0] + pts[1]);
                pts.insert(1, m);
            }
        }
        let n = ks.len();
        let mut s = vec![0.0; n];
        for k in 1..n {
            s[k] = s[k - 1] + dist(&ks[k], &ks[k - 1]);
        }
        if n == 1 {
            return Ok(JointTrajectory {
                knots: ks,
                times_s: vec![0.0],
                sdot: vec![0.0],
                s,
            });
        }
        let jl = &limits.joints;
        // Per-segment caps: unit tangent t = dq/ds (constant on a segment).
        let mut seg_v = vec![f64::INFINITY; n - 1];
        let mut seg_a = vec![f64::INFINITY; n - 1];
        let mut tangents = vec![[0.0; NUM_JOINTS]; n - 1];
        for k in 0..n - 1 {
            let ds = s[k + 1] - s[k];
            for i in 0..NUM_JOINTS {
                let t = (ks[k + 1][i] - ks[k][i]) / ds;
                tangents[k][i] = t;
                if t.abs() > 1e-15 {
                    seg_v[k] = seg_v[k].min(jl.velocity_radps[i] / t.abs());
                    seg_a[k] = seg_a[k].min(0.5 * jl.acceleration_radps2[i] / t.abs());
                }
            }
            if let (Some(vc), false) = (limits.cartesian_speed_mps, pts.is_empty()) {
                let dp = (pts[k + 1] - pts[k]).norm();
                if dp > 1e-15 {
                    // The cap holds on the chord between knots; between them
                    // the tool leaves the chord slightly (joint-space
                    // interpolation), hence the 1 % reserve.
                    seg_v[k] = seg_v[k].min(0.99 * vc * ds / dp);
                }
            }
        }
        // Knot caps: adjacent segment speed caps and the curvature term
        // |dt/ds| sdot^2 <= a/2 with dt/ds ~ (t_k - t_{k-1}) / mean segment length.
        let mut cap = vec![0.0; n];
        for k in 1..n - 1 {
            let mut c = seg_v[k - 1].min(seg_v[k]);
            let ds_mean = 0.5 * (s[k + 1] - s[k - 1]);
            for i in 0..NUM_JOINTS {
                let kink = (tangents[k][i] - tangents[k - 1][i]).abs();
                let curv = kink / ds_mean;
                if curv > 1e-12 {
                    c = c.min((0.5 * jl.acceleration_radps2[i] / curv).sqrt());
                    if let Some(dt) = limits.sample_period_s {
                        c = c.min(0.5 * jl.acceleration_radps2[i] * dt / kink);
                    }
                }
            }
            cap[k] = c;
        }
        // Forward and backward passes: sdot_{k+1}^2 <= sdot_k^2 + 2 a ds.
        let mut sd = cap.clone();
        sd[0] = 0.0;
        for k in 0..n - 1 {
            let ds = s[k + 1] - s[k];
            sd[k + 1] = sd[k + 1].min((sd[k] * sd[k] + 2.0 * seg_a[k] * ds).sqrt());
        }
        sd[n - 1] = 0.0;
        for k in (0..n - 1).rev() {
            let ds = s[k + 1] - s[k];
            sd[k] = sd[k].min((sd[k + 1] * sd[k + 1] + 2.0 * seg_a[k] * ds).sqrt());
        }
        let mut times_s = vec![0.0; n];
        for k in 0..n - 1 {
            let ds = s[k + 1] - s[k];
            let v = sd[k] + sd[k + 1];
            if v <= 0.0 {
                return Err(HwError::Command("path cannot be timed".into()));
            }
            times_s[k + 1] = times_s[k] + 2.0 * ds / v;
        }
        Ok(JointTrajectory {
            knots: ks,
            times_s,
            sdot: sd,
            s,
        })
    }

    /// Total duration (s).
    pub fn duration_s(&self) -> f64 {
        *self.times_s.last().unwrap_or(&0.0)
    }

    /// The knots after removing repeats.
    pub fn knots(&self) -> &[Joints] {
        &self.knots
    }

    /// Joint positions at time `t_s` (clamped to `[0, duration]`).
    pub fn sample(&self, t_s: f64) -> Joints {
        let n = self.knots.len();
        if n == 1 || t_s <= 0.0 || t_s.is_nan() {
            return self.knots[0];
        }
        if t_s >= self.duration_s() {
            return self.knots[n - 1];
        }
        let k = match self
            .times_s
            .binary_search_by(|t| t.partial_cmp(&t_s).expect("finite times"))
        {
            Ok(k) => return self.knots[k],
            Err(k) => k - 1,
        };
        let dt = t_s - self.times_s[k];
        let seg_t = self.times_s[k + 1] - self.times_s[k];
        let acc = (self.sdot[k + 1] - self.sdot[k]) / seg_t;
        let ds = self.sdot[k] * dt + 0.5 * acc * dt * dt;
        let seg_len = self.s[k + 1] - self.s[k];
        let f = (ds / seg_len).clamp(0.0, 1.0);
        let mut q = [0.0; NUM_JOINTS];
        for (i, qi) in q.iter_mut().enumerate() {
            *qi = self.knots[k][i] + f * (self.knots[k + 1][i] - self.knots[k][i]);
        }
        q
    }

    /// Positions sampled every `dt_s` from 0 to the end (the end included).
    pub fn resample(&self, dt_s: f64) -> HwResult<Vec<Joints>> {
        if !(dt_s.is_finite() && dt_s > 0.0) {
            return Err(HwError::config("dt_s", dt_s, "> 0"));
        }
        let steps = (self.duration_s() / dt_s).ceil() as usize;
        if steps > 10_000_000 {
            return Err(HwError::config("dt_s", dt_s, "at most 1e7 samples"));
        }
        Ok((0..=steps).map(|k| self.sample(k as f64 * dt_s)).collect())
    }
}

fn dist(a: &Joints, b: &Joints) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y) * (x - y))
        .sum::<f64>()
        .sqrt()
}

/// Options for [`cartesian_path`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CartesianPathOptions {
    /// Largest translation between two IK knots (m).
    pub step_m: f64,
    /// Largest rotation between two IK knots (rad).
    pub step_rad: f64,
    /// Largest joint change allowed between two knots (rad): a larger one
    /// means a branch switch or a singularity and fails the path.
    pub max_joint_step_rad: f64,
    /// Margin kept inside the position limits (rad).
    pub margin_rad: f64,
    /// Arm-angle window searched around the previous knot's arm angle when
    /// keeping it fixed leaves the limits (rad).
    pub psi_window_rad: f64,
}

impl Default for CartesianPathOptions {
    fn default() -> Self {
        CartesianPathOptions {
            step_m: 0.002,
            step_rad: 0.01,
            max_joint_step_rad: 0.1,
            margin_rad: 0.02,
            psi_window_rad: 0.5,
        }
    }
}

/// A joint path through Cartesian tool waypoints.
#[derive(Debug, Clone, PartialEq)]
pub struct CartesianPath {
    /// IK knots, the start configuration first.
    pub joints: Vec<Joints>,
    /// Tool position of every knot (m).
    pub tool_points_m: Vec<Vector3<f64>>,
    /// Arm angle of every knot (rad).
    pub psi_rad: Vec<f64>,
}

/// Largest joint change between two joint vectors (rad). Joints do not
/// wrap (every limit is below half a turn), so this is the plain difference.
fn max_joint_change(a: &Joints, b: &Joints) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

/// Levels of halving a Cartesian step whose joint change is too large (a
/// step near a wrist or elbow singularity, where the joints turn fast for a
/// small tool motion, becomes up to 16 finer knots).
const MAX_STEP_HALVINGS: u32 = 4;

/// One IK knot of a Cartesian path continuing from `q` (arm angle `psi`):
/// the previous knot's sign configuration and arm angle first; when that
/// leaves the limits or changes a joint by more than `max_joint_step_rad`
/// (near a singularity a fixed arm angle makes the wrist spin), the solution
/// nearest to `q` over every sign configuration (a joint crossing zero
/// changes the configuration continuously) and the arm angles within
/// `psi_window_rad`, i.e. the redundancy moves the elbow to keep the wrist
/// away from the singularity. `Err` with the reason when neither is within
/// the step.
fn path_knot(
    model: &IiwaModel,
    pose: &Pose,
    q: &Joints,
    psi: f64,
    opts: &CartesianPathOptions,
) -> Result<Joints, String> {
    let fixed = model
        .ik_tool(pose, psi, ArmConfig::of(q), q)
        .ok()
        .filter(|qn| model.limits.contains(qn, opts.margin_rad));
    if let Some(qn) = fixed {
        if max_joint_change(&qn, q) <= opts.max_joint_step_rad {
            return Ok(qn);
        }
    }
    match model.ik_search(
        pose,
        q,
        psi,
        opts.margin_rad,
        &ArmConfig::all(),
        opts.psi_window_rad,
    ) {
        Ok(sol) => {
            let jump = max_joint_change(&sol.q, q);
            if jump <= opts.max_joint_step_rad {
                Ok(sol.q)
            } else {
                Err(format!("joint jump {jump:.3} rad (singularity)"))
            }
        }
        Err(e) => Err(e.to_string()),
    }
}

/// Turn tool waypoints into a joint path starting at `start`: each segment is
/// interpolated (position linearly, orientation by slerp) with knots at most
/// `step_m` / `step_rad` apart; each knot keeps the previous knot's sign
/// configuration and arm angle (a continuous redundancy) where that stays
/// inside the limits and within `max_joint_step_rad` of the previous knot,
/// and otherwise takes the nearest solution over all configurations and the
/// arm angles within `psi_window_rad` (see the options). A step whose joint
/// change is still too large is halved, up to 4 times, before the path
/// fails: near a singularity the knots get denser and the timing slows the
/// tool down instead of the joints jumping.
pub fn cartesian_path(
    model: &IiwaModel,
    start: &Joints,
    waypoints: &[Pose],
    opts: &CartesianPathOptions,
) -> HwResult<CartesianPath> {
    if !all_finite(start) || !model.limits.contains(start, 0.0) {
        return Err(HwError::Command("start joints outside the limits".into()));
    }
    for (f, v) in [
        ("step_m", opts.step_m),
        ("step_rad", opts.step_rad),
        ("max_joint_step_rad", opts.max_joint_step_rad),
    ] {
        if !(v.is_finite() && v > 0.0) {
            return Err(HwError::config(f, v, "> 0"));
        }
    }
    let mut q = *start;
    let mut prev_pose = model.fk_tool(start);
    let mut psi = model.arm_angle(start);
    let mut out = CartesianPath {
        joints: vec![q],
        tool_points_m: vec![prev_pose.translation.vector],
        psi_rad: vec![psi],
    };
    for (w, target) in waypoints.iter().enumerate() {
        let t = target.translation.vector;
        if !t.iter().all(|v| v.is_finite()) || !target.rotation.coords.iter().all(|v| v.is_finite())
        {
            return Err(HwError::Command(format!("waypoint {w} is not finite")));
        }
        let (dp, dr) = pose_error(&prev_pose, target);
        let n = ((dp / opts.step_m).max(dr / opts.step_rad).ceil() as usize).max(1);
        if n > 1_000_000 {
            return Err(HwError::Command(format!("waypoint {w} too far")));
        }
        let at = |f: f64| {
            let p = prev_pose.translation.vector.lerp(&t, f);
            let r = prev_pose
                .rotation
                .try_slerp(&target.rotation, f, 1e-12)
                .unwrap_or(target.rotation);
            Pose::from_parts(p.into(), r)
        };
        for k in 1..=n {
            // the step from (k-1)/n to k/n, in 2^level sub-steps
            let mut level = 0u32;
            let mut done = 0u32; // sub-steps of the current level done
            let f0 = (k - 1) as f64 / n as f64;
            let df = 1.0 / n as f64;
            loop {
                let parts = 1u32 << level;
                if done == parts {
                    break;
                }
                let f = f0 + df * f64::from(done + 1) / f64::from(parts);
                let pose = at(f);
                match path_knot(model, &pose, &q, psi, opts) {
                    Ok(sol) => {
                        q = sol;
                        psi = model.arm_angle(&q);
                        out.joints.push(q);
                        out.tool_points_m.push(pose.translation.vector);
                        out.psi_rad.push(psi);
                        done += 1;
                    }
                    Err(e) if level >= MAX_STEP_HALVINGS => {
                        return Err(HwError::Unreachable(format!(
                            "waypoint {w}, step {k}/{n}: {e}"
                        )));
                    }
                    Err(_) => {
                        level += 1;
                        done *= 2;
                    }
                }
            }
        }
        prev_pose = *target;
    }
    Ok(out)
}
