//! The safety envelope every joint command passes on its way to the socket
//! (the FRI client owns one and consults it for every command it encodes).
//!
//! A proposed command `q` is accepted only when, relative to the last
//! accepted command `q_prev` and its velocity `v_prev` (`dt` = command
//! period):
//!
//! * it has 7 finite values inside the position limits shrunk by a margin;
//! * `|q - q_prev| / dt` is within the velocity limits, and the change of
//!   velocity within the acceleration limits;
//! * the robot can still stop: the point reached by braking from the new
//!   velocity at the acceleration limits is inside the position limits and
//!   the workspace box;
//! * the tool (FK) is inside the workspace box around the bins, and its
//!   speed below the Cartesian speed cap.
//!
//! A rejected command is replaced by a braking step: all joints decelerate
//! proportionally at the acceleration limits (a straight line in joint
//! space) until at rest, then hold. Braking steps are within the position,
//! velocity and acceleration limits by construction.

use crate::error::{HwError, HwResult};
use crate::kinematics::{IiwaModel, JointLimits, Joints, NUM_JOINTS};
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

/// Limits of the envelope.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EnvelopeConfig {
    /// Kinematic model (FK for the workspace checks).
    pub model: IiwaModel,
    /// Joint limits the envelope enforces (already including the margins).
    pub limits: JointLimits,
    /// Lower corner of the tool workspace box in the base frame (m).
    pub workspace_min_m: [f64; 3],
    /// Upper corner of the tool workspace box (m).
    pub workspace_max_m: [f64; 3],
    /// Cap on the tool speed (m/s).
    pub cartesian_speed_mps: f64,
}

/// An axis-aligned bin footprint, for [`EnvelopeConfig::around_bins`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct BinFootprint {
    /// Centre of the bin floor in the robot base frame (m).
    pub center_m: [f64; 3],
    /// Inner size along x and y (m).
    pub inner_size_m: [f64; 2],
}

impl EnvelopeConfig {
    /// A workspace box around the bins: their inner footprints grown by
    /// `clearance_m` in x and y, from `floor_margin_m` above the lowest bin
    /// floor to `top_m`; data-sheet limits with a 3° position margin and
    /// 90 % of the velocity and acceleration limits; the tool speed capped
    /// at `speed_cap_mps`.
    pub fn around_bins(
        bins: &[BinFootprint],
        clearance_m: f64,
        floor_margin_m: f64,
        top_m: f64,
        speed_cap_mps: f64,
    ) -> HwResult<Self> {
        if bins.is_empty() {
            return Err(HwError::config("bins", 0, "at least one bin"));
        }
        let mut lo = [f64::INFINITY; 3];
        let mut hi = [f64::NEG_INFINITY; 3];
        for b in bins {
            for k in 0..2 {
                lo[k] = lo[k].min(b.center_m[k] - 0.5 * b.inner_size_m[k] - clearance_m);
                hi[k] = hi[k].max(b.center_m[k] + 0.5 * b.inner_size_m[k] + clearance_m);
            }
            lo[2] = lo[2].min(b.center_m[2] + floor_margin_m);
        }
        hi[2] = top_m;
        let cfg = EnvelopeConfig {
            model: IiwaModel::iiwa14(),
            limits: JointLimits::iiwa14().with_margins(3f64.to_radians(), 0.9, 0.9)?,
            workspace_min_m: lo,
            workspace_max_m: hi,
            cartesian_speed_mps: speed_cap_mps,
        };
        cfg.validate()?;
        Ok(cfg)
    }

    /// The envelope of the default cell (`config/cell.toml`): the box
    /// [`EnvelopeConfig::around_bins`] of the init bin (centre (0.5, 0.27),
    /// inner 0.30 x 0.45 m) and the goal bin ((0.5, -0.2), 0.30 x 0.22 m)
    /// with 0.1 m of clearance, from 5 mm above the floors to 0.7 m; the tool
    /// speed capped at `tool.max_speed_mps` = 0.25 m/s plus 10 %.
    pub fn default_cell() -> Self {
        EnvelopeConfig::around_bins(
            &[
                BinFootprint {
                    center_m: [0.5, 0.27, 0.0],
                    inner_size_m: [0.3, 0.45],
                },
                BinFootprint {
                    center_m: [0.5, -0.2, 0.0],
                    inner_size_m: [0.3, 0.22],
                },
            ],
            0.1,
            0.005,
            0.7,
            0.275,
        )
        .expect("the default cell's envelope is valid")
    }

    fn validate(&self) -> HwResult<()> {
        for i in 0..3 {
            let (lo, hi) = (self.workspace_min_m[i], self.workspace_max_m[i]);
            if !(lo.is_finite() && hi.is_finite() && lo < hi) {
                return Err(HwError::config(
                    format!("workspace[{i}]"),
                    format!("[{lo}, {hi}]"),
                    "finite, min < max",
                ));
            }
        }
        if !(self.cartesian_speed_mps.is_finite() && self.cartesian_speed_mps > 0.0) {
            return Err(HwError::config(
                "cartesian_speed_mps",
                self.cartesian_speed_mps,
                "> 0",
            ));
        }
        for i in 0..NUM_JOINTS {
            let l = &self.limits;
            for (name, v) in [
                ("position_rad", l.position_rad[i]),
                ("velocity_radps", l.velocity_radps[i]),
                ("acceleration_radps2", l.acceleration_radps2[i]),
            ] {
                if !(v.is_finite() && v > 0.0) {
                    return Err(HwError::config(format!("limits.{name}[{i}]"), v, "> 0"));
                }
            }
        }
        Ok(())
    }
}

/// Why a command was refused.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub enum Violation {
    /// Not exactly 7 values.
    JointCount(usize),
    /// A NaN or infinite value.
    NonFinite {
        /// Joint index.
        joint: usize,
    },
    /// Outside the position limits (with margin).
    Position {
        /// Joint index.
        joint: usize,
        /// Proposed value (rad).
        value_rad: f64,
    },
    /// Joint velocity over its limit.
    Velocity {
        /// Joint index.
        joint: usize,
        /// Implied velocity (rad/s).
        value_radps: f64,
    },
    /// Joint acceleration over its limit.
    Acceleration {
        /// Joint index.
        joint: usize,
        /// Implied acceleration (rad/s²).
        value_radps2: f64,
    },
    /// The braking point leaves the position limits.
    StoppingDistance {
        /// Joint index.
        joint: usize,
    },
    /// The tool (or its braking point) outside the workspace box.
    Workspace {
        /// Tool position (m).
        xyz_m: [f64; 3],
    },
    /// Tool speed over the cap.
    CartesianSpeed {
        /// Implied speed (m/s).
        speed_mps: f64,
    },
    /// The command period is not positive and finite.
    Period,
    /// No reference position yet (the envelope was never reset).
    NoReference,
}

impl std::fmt::Display for Violation {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Violation::JointCount(n) => write!(f, "{n} joint values instead of 7"),
            Violation::NonFinite { joint } => write!(f, "joint {} not finite", joint + 1),
            Violation::Position { joint, value_rad } => {
                write!(
                    f,
                    "joint {} position {value_rad:.4} rad beyond limit",
                    joint + 1
                )
            }
            Violation::Velocity { joint, value_radps } => {
                write!(
                    f,
                    "joint {} velocity {value_radps:.3} rad/s beyond limit",
                    joint + 1
                )
            }
            Violation::Acceleration {
                joint,
                value_radps2,
            } => write!(
                f,
                "joint {} acceleration {value_radps2:.2} rad/s² beyond limit",
                joint + 1
            ),
            Violation::StoppingDistance { joint } => {
                write!(f, "joint {} cannot stop inside its limit", joint + 1)
            }
            Violation::Workspace { xyz_m } => write!(
                f,
                "tool at ({:.3}, {:.3}, {:.3}) m outside the workspace box",
                xyz_m[0], xyz_m[1], xyz_m[2]
            ),
            Violation::CartesianSpeed { speed_mps } => {
                write!(f, "tool speed {speed_mps:.3} m/s over the cap")
            }
            Violation::Period => write!(f, "invalid command period"),
            Violation::NoReference => write!(f, "no reference position"),
        }
    }
}

/// The envelope with its memory of the last accepted command.
#[derive(Debug, Clone, PartialEq)]
pub struct SafetyEnvelope {
    cfg: EnvelopeConfig,
    last_q: Option<Joints>,
    last_v: Joints,
}

impl SafetyEnvelope {
    /// An envelope with no accepted command yet (every command is refused
    /// until [`SafetyEnvelope::reset`] gives the rest position).
    pub fn new(cfg: EnvelopeConfig) -> HwResult<Self> {
        cfg.validate()?;
        Ok(SafetyEnvelope {
            cfg,
            last_q: None,
            last_v: [0.0; NUM_JOINTS],
        })
    }

    /// The limits.
    pub fn config(&self) -> &EnvelopeConfig {
        &self.cfg
    }

    /// Start from rest at `q` (the robot's commanded position). A
    /// non-finite `q` leaves the envelope without a reference (everything
    /// refused).
    pub fn reset(&mut self, q: &Joints) {
        self.last_q = q.iter().all(|v| v.is_finite()).then_some(*q);
        self.last_v = [0.0; NUM_JOINTS];
    }

    /// The last accepted (or braking) command.
    pub fn last_command(&self) -> Option<Joints> {
        self.last_q
    }

    /// Velocity of the last command (rad/s).
    pub fn last_velocity(&self) -> Joints {
        self.last_v
    }

    fn in_box(&self, q: &Joints) -> Result<Vector3<f64>, Violation> {
        let p = self.cfg.model.fk_tool(q).translation.vector;
        for i in 0..3 {
            if !(p[i] >= self.cfg.workspace_min_m[i] && p[i] <= self.cfg.workspace_max_m[i]) {
                return Err(Violation::Workspace {
                    xyz_m: [p[0], p[1], p[2]],
                });
            }
        }
        Ok(p)
    }

    /// Static checks of a configuration: count, finiteness, position limits,
    /// workspace box.
    pub fn check_static(&self, q: &[f64]) -> Result<Joints, Violation> {
        if q.len() != NUM_JOINTS {
            return Err(Violation::JointCount(q.len()));
        }
        let mut out = [0.0; NUM_JOINTS];
        for (i, &v) in q.iter().enumerate() {
            if !v.is_finite() {
                return Err(Violation::NonFinite { joint: i });
            }
            if v.abs() > self.cfg.limits.position_rad[i] {
                return Err(Violation::Position {
                    joint: i,
                    value_rad: v,
                });
            }
            out[i] = v;
        }
        self.in_box(&out)?;
        Ok(out)
    }

    /// Check a command without accepting it.
    pub fn check(&self, proposed: &[f64], dt_s: f64) -> Result<Joints, Violation> {
        if !(dt_s.is_finite() && dt_s > 0.0) {
            return Err(Violation::Period);
        }
        let q = self.check_static(proposed)?;
        let prev = self.last_q.ok_or(Violation::NoReference)?;
        let l = &self.cfg.limits;
        let mut v = [0.0; NUM_JOINTS];
        let mut t_stop = 0.0f64;
        for i in 0..NUM_JOINTS {
            v[i] = (q[i] - prev[i]) / dt_s;
            if v[i].abs() > l.velocity_radps[i] {
                return Err(Violation::Velocity {
                    joint: i,
                    value_radps: v[i],
                });
            }
            let a = (v[i] - self.last_v[i]) / dt_s;
            if a.abs() > l.acceleration_radps2[i] {
                return Err(Violation::Acceleration {
                    joint: i,
                    value_radps2: a,
                });
            }
            t_stop = t_stop.max(v[i].abs() / l.acceleration_radps2[i]);
        }
        // Braking point of the proportional stop (plus one cycle of slack).
        let mut q_stop = q;
        for i in 0..NUM_JOINTS {
            q_stop[i] += 0.5 * v[i] * (t_stop + dt_s);
            if q_stop[i].abs() > l.position_rad[i] {
                return Err(Violation::StoppingDistance { joint: i });
            }
        }
        let p = self.in_box(&q)?;
        self.in_box(&q_stop)?;
        let p_prev = self.cfg.model.fk_tool(&prev).translation.vector;
        let speed = (p - p_prev).norm() / dt_s;
        if speed > self.cfg.cartesian_speed_mps {
            return Err(Violation::CartesianSpeed { speed_mps: speed });
        }
        Ok(q)
    }

    /// The next braking step from the last command: proportional
    /// deceleration at the acceleration limits, then standing still.
    /// `None` when there is no reference position.
    pub fn brake(&mut self, dt_s: f64) -> Option<Joints> {
        let prev = self.last_q?;
        if !(dt_s.is_finite() && dt_s > 0.0) {
            return Some(prev);
        }
        let l = &self.cfg.limits;
        let t_stop = (0..NUM_JOINTS)
            .map(|i| self.last_v[i].abs() / l.acceleration_radps2[i])
            .fold(0.0, f64::max);
        let f = if t_stop <= dt_s {
            0.0
        } else {
            1.0 - dt_s / t_stop
        };
        let mut q = prev;
        for i in 0..NUM_JOINTS {
            self.last_v[i] *= f;
            q[i] = (prev[i] + self.last_v[i] * dt_s).clamp(-l.position_rad[i], l.position_rad[i]);
            self.last_v[i] = (q[i] - prev[i]) / dt_s;
        }
        self.last_q = Some(q);
        Some(q)
    }

    /// Whether the last command is at rest.
    pub fn at_rest(&self) -> bool {
        self.last_v.iter().all(|v| *v == 0.0)
    }

    /// Accept the command if it passes, else brake. Returns what is to be
    /// sent (`None` only without a reference position) and the violation.
    pub fn filter(&mut self, proposed: &[f64], dt_s: f64) -> (Option<Joints>, Option<Violation>) {
        match self.check(proposed, dt_s) {
            Ok(q) => {
                let prev = self.last_q.expect("check needs a reference");
                for i in 0..NUM_JOINTS {
                    self.last_v[i] = (q[i] - prev[i]) / dt_s;
                }
                self.last_q = Some(q);
                (Some(q), None)
            }
            Err(v) => (self.brake(dt_s), Some(v)),
        }
    }
}
