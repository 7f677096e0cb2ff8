//! Kinematics of the KUKA LBR iiwa 14 R820 with the suction tool: forward
//! kinematics from the Denavit-Hartenberg parameters, an analytic inverse for
//! the 7-DoF S-R-S arm with the arm angle `psi` as redundancy parameter, the
//! joint limits, and the top-down reachability map of the cell (the paper
//! reports top-down picks reachable in a 40-70 cm annulus, Sec. VI-A).
//!
//! DH convention (standard, `T_i = Rz(q_i) Tz(d_i) Tx(a_i) Rx(alpha_i)`, all
//! `a_i = 0`): `d = [0.36, 0, 0.42, 0, 0.40, 0, 0.126]`,
//! `alpha = [-pi/2, pi/2, pi/2, -pi/2, -pi/2, pi/2, 0]`. At `q = 0` the arm
//! stands straight up and the flange frame equals the base frame shifted up
//! by 1.306 m. Shoulder `S` (axes 1-3 intersect) sits at `(0, 0, 0.36)`, the
//! elbow `E` on axis 4, the wrist `W` (axes 5-7 intersect) 0.126 m behind the
//! flange.
//!
//! The inverse kinematics is closed-form: for a flange pose the wrist point
//! is fixed; the elbow lies on a circle around the shoulder-wrist line, and
//! the arm angle `psi` picks the point on it (`psi = 0`: elbow in the vertical
//! plane through `S` and `W`, on the upper side). Three sign choices
//! ([`ArmConfig`], KUKA's "status" bits of axes 2, 4, 6) then give the joints
//! exactly, so FK(IK(x)) reproduces `x` to rounding error.

use crate::error::{HwError, HwResult};
use nalgebra::{Isometry3, Matrix3, Point3, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};
use std::f64::consts::{FRAC_PI_2, PI};

/// Number of joints of the LBR iiwa.
pub const NUM_JOINTS: usize = 7;

/// A joint vector (rad), joint 1 (base) first.
pub type Joints = [f64; NUM_JOINTS];

/// A rigid transform, base from frame (m, rad).
pub type Pose = Isometry3<f64>;

const DH_ALPHA: [f64; NUM_JOINTS] = [
    -FRAC_PI_2, FRAC_PI_2, FRAC_PI_2, -FRAC_PI_2, -FRAC_PI_2, FRAC_PI_2, 0.0,
];

/// Below this `|sin q|` a joint is treated as singular: its neighbour keeps
/// the seed's value and the other one absorbs the rotation.
const SINGULAR_EPS: f64 = 1e-9;

/// Joint limits of the arm.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct JointLimits {
    /// Symmetric position limits `|q_i| <= position_rad[i]`.
    pub position_rad: Joints,
    /// Velocity limits (rad/s).
    pub velocity_radps: Joints,
    /// Acceleration limits (rad/s²).
    pub acceleration_radps2: Joints,
}

impl JointLimits {
    /// The iiwa 14 R820 data sheet: position ±170, 120, 170, 120, 170, 120,
    /// 175°, velocity 85, 85, 100, 75, 130, 135, 135 °/s. KUKA publishes no
    /// acceleration limits; we use the velocity limit reached in 0.5 s
    /// (`a = 2 v` per second), a conservative value for position control.
    pub fn iiwa14() -> Self {
        let deg = |v: [f64; 7]| v.map(f64::to_radians);
        let vel = deg([85.0, 85.0, 100.0, 75.0, 130.0, 135.0, 135.0]);
        JointLimits {
            position_rad: deg([170.0, 120.0, 170.0, 120.0, 170.0, 120.0, 175.0]),
            velocity_radps: vel,
            acceleration_radps2: vel.map(|v| 2.0 * v),
        }
    }

    /// The limits scaled: positions shrunk by `position_margin_rad` on each
    /// side, velocities and accelerations multiplied by the factors.
    pub fn with_margins(
        &self,
        position_margin_rad: f64,
        velocity_factor: f64,
        acceleration_factor: f64,
    ) -> HwResult<Self> {
        check_finite_range("position_margin_rad", position_margin_rad, 0.0, 0.5)?;
        check_finite_range("velocity_factor", velocity_factor, 1e-3, 1.0)?;
        check_finite_range("acceleration_factor", acceleration_factor, 1e-3, 1.0)?;
        Ok(JointLimits {
            position_rad: self.position_rad.map(|p| p - position_margin_rad),
            velocity_radps: self.velocity_radps.map(|v| v * velocity_factor),
            acceleration_radps2: self.acceleration_radps2.map(|a| a * acceleration_factor),
        })
    }

    /// Whether every joint is finite and inside its position limit shrunk by
    /// `margin_rad`.
    pub fn contains(&self, q: &Joints, margin_rad: f64) -> bool {
        q.iter()
            .zip(self.position_rad.iter())
            .all(|(qi, lim)| qi.is_finite() && qi.abs() <= lim - margin_rad)
    }
}

fn check_finite_range(field: &str, v: f64, lo: f64, hi: f64) -> HwResult<()> {
    if v.is_finite() && v >= lo && v <= hi {
        Ok(())
    } else {
        Err(HwError::config(field, v, format!("[{lo}, {hi}]")))
    }
}

/// The three sign choices of the S-R-S arm: the signs of joints 2, 4 and 6
/// (KUKA's "status" bits). Each flip maps `(q_{i-1}, q_i, q_{i+1})` to
/// `(q_{i-1} + pi, -q_i, q_{i+1} + pi)` with the same elbow and wrist points.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct ArmConfig {
    /// `q2 >= 0`.
    pub shoulder_positive: bool,
    /// `q4 >= 0`.
    pub elbow_positive: bool,
    /// `q6 >= 0`.
    pub wrist_positive: bool,
}

impl ArmConfig {
    /// All eight configurations.
    pub fn all() -> [ArmConfig; 8] {
        let mut out = [ArmConfig::from_bits(0); 8];
        for (i, c) in out.iter_mut().enumerate() {
            *c = ArmConfig::from_bits(i as u8);
        }
        out
    }

    /// The configuration of bits 0 (shoulder), 1 (elbow), 2 (wrist); a set
    /// bit means negative.
    pub fn from_bits(bits: u8) -> Self {
        ArmConfig {
            shoulder_positive: bits & 1 == 0,
            elbow_positive: bits & 2 == 0,
            wrist_positive: bits & 4 == 0,
        }
    }

    /// The configuration a joint vector is in.
    pub fn of(q: &Joints) -> Self {
        ArmConfig {
            shoulder_positive: q[1] >= 0.0,
            elbow_positive: q[3] >= 0.0,
            wrist_positive: q[5] >= 0.0,
        }
    }
}

fn sign(b: bool) -> f64 {
    if b {
        1.0
    } else {
        -1.0
    }
}

/// The suction tool: the cup tip sits `length_m` along the flange z axis. The
/// tool frame (cup tip) has its z axis pointing back towards the flange, so
/// that a top-down tool has its z axis pointing up (the cup sucks along -z),
/// as the simulator's tool frame. The tool frame is the flange frame turned
/// half a turn about its y axis, so a top-down tool with yaw 0 over the +x
/// axis has joint 7 near 0 (tool x = -flange x).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SuctionTool {
    /// Distance from the flange to the cup tip along the flange z axis (m).
    pub length_m: f64,
}

impl Default for SuctionTool {
    /// 0.14 m: the cell's tool body (`tool.body_length_m = 0.12`) plus a
    /// 20 mm bellows cup.
    fn default() -> Self {
        SuctionTool { length_m: 0.14 }
    }
}

impl SuctionTool {
    /// The tool (cup tip) frame in flange coordinates.
    pub fn flange_from_tool(&self) -> Pose {
        Isometry3::from_parts(
            Translation3::new(0.0, 0.0, self.length_m),
            UnitQuaternion::from_axis_angle(&Vector3::y_axis(), PI),
        )
    }
}

/// A top-down tool pose: the cup tip at `xyz_m`, the tool z axis up, rotated
/// by `yaw_rad` about the world z axis.
pub fn top_down_pose(xyz_m: Vector3<f64>, yaw_rad: f64) -> Pose {
    Isometry3::from_parts(
        Translation3::from(xyz_m),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw_rad),
    )
}

/// One inverse-kinematics solution.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IkSolution {
    /// The joints (rad), inside the limits.
    pub q: Joints,
    /// Arm angle of the solution (rad).
    pub psi_rad: f64,
    /// Sign configuration of the solution.
    pub config: ArmConfig,
}

/// The kinematic model: link lengths, tool and joint limits.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct IiwaModel {
    /// Base to shoulder (m), `d1`.
    pub base_shoulder_m: f64,
    /// Shoulder to elbow (m), `d3`.
    pub shoulder_elbow_m: f64,
    /// Elbow to wrist (m), `d5`.
    pub elbow_wrist_m: f64,
    /// Wrist to flange (m), `d7`.
    pub wrist_flange_m: f64,
    /// The suction tool on the flange.
    pub tool: SuctionTool,
    /// Joint limits.
    pub limits: JointLimits,
}

impl Default for IiwaModel {
    fn default() -> Self {
        IiwaModel::iiwa14()
    }
}

fn dh(q: f64, d: f64, alpha: f64) -> Pose {
    Isometry3::from_parts(
        Translation3::new(0.0, 0.0, d),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), q)
            * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), alpha),
    )
}

fn rot_dh(q: f64, alpha: f64) -> Matrix3<f64> {
    let (sq, cq) = q.sin_cos();
    let (sa, ca) = alpha.sin_cos();
    // Rz(q) * Rx(alpha)
    Matrix3::new(cq, -sq * ca, sq * sa, sq, cq * ca, -cq * sa, 0.0, sa, ca)
}

impl IiwaModel {
    /// The LBR iiwa 14 R820 with the default suction tool and data-sheet limits.
    pub fn iiwa14() -> Self {
        IiwaModel {
            base_shoulder_m: 0.36,
            shoulder_elbow_m: 0.42,
            elbow_wrist_m: 0.40,
            wrist_flange_m: 0.126,
            tool: SuctionTool::default(),
            limits: JointLimits::iiwa14(),
        }
    }

    fn dh_d(&self) -> [f64; NUM_JOINTS] {
        [
            self.base_shoulder_m,
            0.0,
            self.shoulder_elbow_m,
            0.0,
            self.elbow_wrist_m,
            0.0,
            self.wrist_flange_m,
        ]
    }

    /// The frames of the chain: `out[0]` is the base, `out[i]` the DH frame
    /// after joint `i`, `out[7]` the flange.
    pub fn frames(&self, q: &Joints) -> [Pose; NUM_JOINTS + 1] {
        let d = self.dh_d();
        let mut out = [Pose::identity(); NUM_JOINTS + 1];
        for i in 0..NUM_JOINTS {
            out[i + 1] = out[i] * dh(q[i], d[i], DH_ALPHA[i]);
        }
        out
    }

    /// Flange pose in the base frame.
    pub fn fk_flange(&self, q: &Joints) -> Pose {
        self.frames(q)[NUM_JOINTS]
    }

    /// Tool (cup tip) pose in the base frame.
    pub fn fk_tool(&self, q: &Joints) -> Pose {
        self.fk_flange(q) * self.tool.flange_from_tool()
    }

    /// Shoulder, elbow and wrist points of a joint vector.
    pub fn arm_points(&self, q: &Joints) -> (Point3<f64>, Point3<f64>, Point3<f64>) {
        let f = self.frames(q);
        (
            Point3::from(f[1].translation.vector),
            Point3::from(f[3].translation.vector),
            Point3::from(f[5].translation.vector),
        )
    }

    fn shoulder(&self) -> Point3<f64> {
        Point3::new(0.0, 0.0, self.base_shoulder_m)
    }

    /// The unit reference directions `(u, v0, w0)` of the elbow circle:
    /// `u` along shoulder -> wrist, `v0` the world z axis projected normal to
    /// `u` (the x axis when `u` is vertical), `w0 = u x v0`.
    fn circle_frame(u: &Vector3<f64>) -> (Vector3<f64>, Vector3<f64>) {
        let z = Vector3::z();
        let mut v = z - u * u.dot(&z);
        if v.norm() < 1e-9 {
            let x = Vector3::x();
            v = x - u * u.dot(&x);
        }
        let v0 = v.normalize();
        (v0, u.cross(&v0))
    }

    /// Arm angle of a joint vector: the angle of the elbow about the
    /// shoulder-wrist line, measured from the upper vertical plane (rad).
    pub fn arm_angle(&self, q: &Joints) -> f64 {
        let (s, e, w) = self.arm_points(q);
        let sw = w - s;
        let l = sw.norm();
        if l < 1e-12 {
            return 0.0;
        }
        let u = sw / l;
        let (v0, w0) = Self::circle_frame(&u);
        let se = e - s;
        let radial = se - u * u.dot(&se);
        radial.dot(&w0).atan2(radial.dot(&v0))
    }

    /// Inverse kinematics of the tool pose for one arm angle and one sign
    /// configuration. `seed` supplies the joint values at singularities
    /// (`q1` when the upper arm is vertical, `q3` when the arm is straight,
    /// `q5` when the wrist is straight). Fails when the pose is out of reach
    /// or a joint leaves its limits.
    pub fn ik_tool(
        &self,
        tool_pose: &Pose,
        psi_rad: f64,
        config: ArmConfig,
        seed: &Joints,
    ) -> HwResult<Joints> {
        let flange = tool_pose * self.tool.flange_from_tool().inverse();
        self.ik_flange(&flange, psi_rad, config, seed)
    }

    /// As [`IiwaModel::ik_tool`], for a flange pose.
    pub fn ik_flange(
        &self,
        flange: &Pose,
        psi_rad: f64,
        config: ArmConfig,
        seed: &Joints,
    ) -> HwResult<Joints> {
        let q = self.ik_flange_unchecked(flange, psi_rad, config, seed)?;
        if !self.limits.contains(&q, 0.0) {
            return Err(HwError::Unreachable(format!(
                "joint limits violated at psi {psi_rad:.4} rad ({config:?})"
            )));
        }
        Ok(q)
    }

    /// Whether the wrist point of a flange pose lies within the reach of the
    /// shoulder (the necessary distance condition of the IK).
    pub fn wrist_in_reach(&self, flange: &Pose) -> bool {
        let z7 = flange.rotation * Vector3::z();
        let w = Point3::from(flange.translation.vector - z7 * self.wrist_flange_m);
        let l = (w - self.shoulder()).norm();
        let (d3, d5) = (self.shoulder_elbow_m, self.elbow_wrist_m);
        l.is_finite() && l <= d3 + d5 && l >= (d3 - d5).abs().max(1e-9)
    }

    /// The closed-form solution without the limit check (finite inputs only).
    fn ik_flange_unchecked(
        &self,
        flange: &Pose,
        psi_rad: f64,
        config: ArmConfig,
        seed: &Joints,
    ) -> HwResult<Joints> {
        let t = flange.translation.vector;
        let rq = flange.rotation.quaternion();
        if !(t.iter().all(|v| v.is_finite())
            && rq.coords.iter().all(|v| v.is_finite())
            && psi_rad.is_finite()
            && seed.iter().all(|v| v.is_finite()))
        {
            return Err(HwError::Command("non-finite IK input".into()));
        }
        let r07 = flange.rotation.to_rotation_matrix().into_inner();
        let z7 = r07.column(2).into_owned();
        let (d3, d5, d7) = (
            self.shoulder_elbow_m,
            self.elbow_wrist_m,
            self.wrist_flange_m,
        );
        let s = self.shoulder();
        let w = Point3::from(t - z7 * d7);
        let sw = w - s;
        let l = sw.norm();
        if l > d3 + d5 || l < (d3 - d5).abs() || l < 1e-9 {
            return Err(HwError::Unreachable(format!(
                "shoulder-wrist distance {l:.4} m outside [{:.3}, {:.3}]",
                (d3 - d5).abs(),
                d3 + d5
            )));
        }
        let u = sw / l;
        let a = (d3 * d3 - d5 * d5 + l * l) / (2.0 * l);
        let rho = (d3 * d3 - a * a).max(0.0).sqrt();
        let (v0, w0) = Self::circle_frame(&u);
        let (sp, cp) = psi_rad.sin_cos();
        let e = s + u * a + (v0 * cp + w0 * sp) * rho;

        // Joints 1, 2: upper arm direction = (c1 s2, s1 s2, c2).
        let ua = (e - s) / d3;
        let s2 = sign(config.shoulder_positive);
        let q2 = s2 * ua.z.clamp(-1.0, 1.0).acos();
        let q1 = if q2.sin().abs() > SINGULAR_EPS {
            (s2 * ua.y).atan2(s2 * ua.x)
        } else {
            seed[0]
        };
        let r02 = rot_dh(q1, DH_ALPHA[0]) * rot_dh(q2, DH_ALPHA[1]);
        // Joints 3, 4: forearm direction in frame 2 = (-c3 s4, -s3 s4, c4).
        let f2 = r02.transpose() * ((w - e) / d5);
        let s4 = sign(config.elbow_positive);
        let q4 = s4 * f2.z.clamp(-1.0, 1.0).acos();
        let q3 = if q4.sin().abs() > SINGULAR_EPS {
            (-s4 * f2.y).atan2(-s4 * f2.x)
        } else {
            seed[2]
        };
        let r04 = r02 * rot_dh(q3, DH_ALPHA[2]) * rot_dh(q4, DH_ALPHA[3]);
        // Joints 5, 6: flange z axis in frame 4 = (c5 s6, s5 s6, c6).
        let z4 = r04.transpose() * z7;
        let s6 = sign(config.wrist_positive);
        let q6 = s6 * z4.z.clamp(-1.0, 1.0).acos();
        let q5 = if q6.sin().abs() > SINGULAR_EPS {
            (s6 * z4.y).atan2(s6 * z4.x)
        } else {
            seed[4]
        };
        let r06 = r04 * rot_dh(q5, DH_ALPHA[4]) * rot_dh(q6, DH_ALPHA[5]);
        // Joint 7: the remaining rotation about z6.
        let r67 = r06.transpose() * r07;
        let q7 = r67[(1, 0)].atan2(r67[(0, 0)]);
        Ok([q1, q2, q3, q4, q5, q6, q7])
    }

    /// The solution nearest to `seed` (weighted joint distance plus a small
    /// pull towards `psi_pref_rad`), searched over all sign configurations
    /// and arm angles (2° grid, then refined by golden section), keeping `margin_rad` inside the
    /// position limits.
    pub fn ik_nearest(
        &self,
        tool_pose: &Pose,
        seed: &Joints,
        psi_pref_rad: f64,
        margin_rad: f64,
    ) -> HwResult<IkSolution> {
        self.ik_search(
            tool_pose,
            seed,
            psi_pref_rad,
            margin_rad,
            &ArmConfig::all(),
            PI,
        )
    }

    /// As [`IiwaModel::ik_nearest`], restricted to the given configurations and
    /// to arm angles within `psi_window_rad` of `psi_pref_rad`.
    pub fn ik_search(
        &self,
        tool_pose: &Pose,
        seed: &Joints,
        psi_pref_rad: f64,
        margin_rad: f64,
        configs: &[ArmConfig],
        psi_window_rad: f64,
    ) -> HwResult<IkSolution> {
        if !psi_pref_rad.is_finite() || !psi_window_rad.is_finite() || psi_window_rad < 0.0 {
            return Err(HwError::Command("non-finite arm angle".into()));
        }
        let flange = tool_pose * self.tool.flange_from_tool().inverse();
        let cost = |q: &Joints, psi: f64| -> f64 {
            let dq: f64 = q.iter().zip(seed).map(|(a, b)| (a - b) * (a - b)).sum();
            dq + 1e-3 * wrap_angle(psi - psi_pref_rad).powi(2)
        };
        let eval = |psi: f64, c: ArmConfig| -> Option<(Joints, f64)> {
            let q = self.ik_flange_unchecked(&flange, psi, c, seed).ok()?;
            self.limits
                .contains(&q, margin_rad)
                .then(|| (q, cost(&q, psi)))
        };
        let steps = ((0.5 * psi_window_rad.to_degrees()).ceil() as usize).clamp(1, 90);
        let dpsi = psi_window_rad / steps as f64;
        let mut best: Option<(IkSolution, f64)> = None;
        for &c in configs {
            for k in 0..=(2 * steps) {
                let psi = wrap_angle(psi_pref_rad + (k as f64 - steps as f64) * dpsi);
                if let Some((q, f)) = eval(psi, c) {
                    if best.as_ref().is_none_or(|(_, bf)| f < *bf) {
                        best = Some((
                            IkSolution {
                                q,
                                psi_rad: psi,
                                config: c,
                            },
                            f,
                        ));
                    }
                }
            }
        }
        let (mut sol, f) = best.ok_or_else(|| {
            HwError::Unreachable(format!(
                "no IK solution within limits for tool at {:?}",
                tool_pose.translation.vector.as_slice()
            ))
        })?;
        // Golden-section refinement of psi around the best grid point.
        let (mut lo, mut hi) = (sol.psi_rad - dpsi, sol.psi_rad + dpsi);
        let g = 0.5 * (5f64.sqrt() - 1.0);
        for _ in 0..30 {
            let m1 = hi - g * (hi - lo);
            let m2 = lo + g * (hi - lo);
            let f1 = eval(m1, sol.config).map_or(f64::INFINITY, |r| r.1);
            let f2 = eval(m2, sol.config).map_or(f64::INFINITY, |r| r.1);
            if f1 < f2 {
                hi = m2;
            } else {
                lo = m1;
            }
        }
        let psi = 0.5 * (lo + hi);
        if let Some((q, fr)) = eval(psi, sol.config) {
            if fr < f {
                sol = IkSolution {
                    q,
                    psi_rad: wrap_angle(psi),
                    config: sol.config,
                };
            }
        }
        Ok(sol)
    }
}

/// Wrap an angle to `(-pi, pi]`.
pub fn wrap_angle(a: f64) -> f64 {
    let mut r = a.rem_euclid(2.0 * PI);
    if r > PI {
        r -= 2.0 * PI;
    }
    r
}

/// Position and rotation distance between two poses `(m, rad)`.
pub fn pose_error(a: &Pose, b: &Pose) -> (f64, f64) {
    let dp = (a.translation.vector - b.translation.vector).norm();
    let dr = a.rotation.angle_to(&b.rotation);
    (dp, dr)
}
