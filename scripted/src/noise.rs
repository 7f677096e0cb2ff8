//! Noise injection of the paper's simulated ablations (Sec. VI-E).
//!
//! "The lower noise level uniformly samples up to a 1 cm planar translation
//! offset and up to a 5° deviation to the object's orientation given the
//! ground truth. The higher noise level applies up to a 2 cm translation, and
//! 15° orientation. [...] the simulator changes the ground-truth values given
//! the noise level for perception purposes, while executing the manipulation
//! operations over the unperturbed poses."
//!
//! Our reading, stated once here:
//! * the translation offset is planar (world x, y): a direction uniform on the
//!   circle and a magnitude uniform in `[0, max]` ("uniformly samples up to");
//! * the orientation deviation is a yaw about the world vertical through the
//!   object's centre, uniform in `[-max, max]` (a resting cuboid seen from
//!   above can only be mis-estimated in yaw without contradicting its
//!   support);
//! * [`NoiseModel::perturb_pose`] is what perception reports;
//!   [`NoiseModel::perturb_command`] is execution noise added to commanded
//!   tool poses. The paper lumps every source into the one perception level;
//!   the execution bounds are our choice (one fifth of the perception bounds
//!   by default) and can be set with [`NoiseModel::with_execution_bounds`].
//!
//! Both streams are seeded ChaCha8 streams (stream 0 for perception, stream 1
//! for execution) so that drawing from one never shifts the other, and the
//! same seed gives bit-identical samples on every platform.

use nalgebra::{Translation3, UnitQuaternion, Vector3};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;
use std::str::FromStr;
use tightpack_env::seeds::{self, Stream};
use tightpack_env::{Pose, TpError, TpResult};

/// The paper's noise levels (Sec. VI-E).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum NoiseLevel {
    /// No perturbation.
    #[default]
    None,
    /// Up to 1 cm planar translation and 5° orientation.
    Low,
    /// Up to 2 cm planar translation and 15° orientation.
    High,
}

impl NoiseLevel {
    /// All levels, in increasing order.
    pub const ALL: [NoiseLevel; 3] = [NoiseLevel::None, NoiseLevel::Low, NoiseLevel::High];

    /// Largest planar translation offset (m).
    pub fn max_translation_m(self) -> f64 {
        match self {
            NoiseLevel::None => 0.0,
            NoiseLevel::Low => 0.01,
            NoiseLevel::High => 0.02,
        }
    }

    /// Largest orientation deviation (rad).
    pub fn max_rotation_rad(self) -> f64 {
        match self {
            NoiseLevel::None => 0.0,
            NoiseLevel::Low => 5.0_f64.to_radians(),
            NoiseLevel::High => 15.0_f64.to_radians(),
        }
    }

    /// The lower-case name used on the command line and in JSON.
    pub fn name(self) -> &'static str {
        match self {
            NoiseLevel::None => "none",
            NoiseLevel::Low => "low",
            NoiseLevel::High => "high",
        }
    }
}

impl std::fmt::Display for NoiseLevel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for NoiseLevel {
    type Err = TpError;
    fn from_str(s: &str) -> TpResult<Self> {
        match s.trim().to_ascii_lowercase().as_str() {
            "none" => Ok(NoiseLevel::None),
            "low" => Ok(NoiseLevel::Low),
            "high" => Ok(NoiseLevel::High),
            other => Err(TpError::config("noise", other, "none | low | high")),
        }
    }
}

/// One planar perturbation: a translation in the world x-y plane and a yaw
/// about the world vertical through the perturbed pose's origin.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlanarOffset {
    /// Offset along world x (m).
    pub dx_m: f64,
    /// Offset along world y (m).
    pub dy_m: f64,
    /// Yaw deviation (rad).
    pub dyaw_rad: f64,
}

impl PlanarOffset {
    /// The identity offset.
    pub const ZERO: PlanarOffset = PlanarOffset {
        dx_m: 0.0,
        dy_m: 0.0,
        dyaw_rad: 0.0,
    };

    /// Length of the planar translation (m).
    pub fn translation_norm_m(&self) -> f64 {
        self.dx_m.hypot(self.dy_m)
    }

    /// Apply the offset to a pose: the pose's origin moves by `(dx, dy)` and
    /// its orientation turns by `dyaw` about the world z axis (the origin
    /// stays the rotation centre). Non-finite poses are returned unchanged.
    pub fn apply(&self, pose: &Pose) -> Pose {
        let t = pose.translation.vector + Vector3::new(self.dx_m, self.dy_m, 0.0);
        let r = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), self.dyaw_rad) * pose.rotation;
        let out = Pose::from_parts(Translation3::from(t), r);
        if out.translation.vector.iter().all(|v| v.is_finite())
            && out.rotation.coords.iter().all(|v| v.is_finite())
        {
            out
        } else {
            *pose
        }
    }
}

/// Sample one offset with planar translation magnitude uniform in
/// `[0, max_t]`, direction uniform, and yaw uniform in `[-max_r, max_r]`.
fn sample_offset(rng: &mut ChaCha8Rng, max_t: f64, max_r: f64) -> PlanarOffset {
    if max_t <= 0.0 && max_r <= 0.0 {
        return PlanarOffset::ZERO;
    }
    let mag = if max_t > 0.0 {
        rng.random_range(0.0..=max_t)
    } else {
        0.0
    };
    let dir = rng.random_range(-PI..PI);
    let dyaw = if max_r > 0.0 {
        rng.random_range(-max_r..=max_r)
    } else {
        0.0
    };
    PlanarOffset {
        dx_m: mag * dir.cos(),
        dy_m: mag * dir.sin(),
        dyaw_rad: dyaw,
    }
}

/// Seeded perception and execution noise (Sec. VI-E).
#[derive(Debug, Clone)]
pub struct NoiseModel {
    level: NoiseLevel,
    perception: ChaCha8Rng,
    execution: ChaCha8Rng,
    exec_max_translation_m: f64,
    exec_max_rotation_rad: f64,
}

impl NoiseModel {
    /// A model at `level`, seeded with `seed`. Execution noise defaults to one
    /// fifth of the level's perception bounds (0 for [`NoiseLevel::None`]).
    pub fn new(level: NoiseLevel, seed: u64) -> Self {
        let perception = seeds::rng(seed, Stream::Perception);
        let execution = seeds::rng(seed, Stream::Execution);
        Self {
            level,
            perception,
            execution,
            exec_max_translation_m: level.max_translation_m() / 5.0,
            exec_max_rotation_rad: level.max_rotation_rad() / 5.0,
        }
    }

    /// Replace the execution-noise bounds (m, rad). Both must be finite and
    /// non-negative.
    pub fn with_execution_bounds(
        mut self,
        max_translation_m: f64,
        max_rotation_rad: f64,
    ) -> TpResult<Self> {
        if !(max_translation_m.is_finite() && max_translation_m >= 0.0) {
            return Err(TpError::config(
                "noise.execution_translation_m",
                max_translation_m,
                "finite, >= 0",
            ));
        }
        if !(max_rotation_rad.is_finite() && max_rotation_rad >= 0.0) {
            return Err(TpError::config(
                "noise.execution_rotation_rad",
                max_rotation_rad,
                "finite, >= 0",
            ));
        }
        self.exec_max_translation_m = max_translation_m;
        self.exec_max_rotation_rad = max_rotation_rad;
        Ok(self)
    }

    /// The level of this model.
    pub fn level(&self) -> NoiseLevel {
        self.level
    }

    /// Execution-noise bounds (translation m, rotation rad).
    pub fn execution_bounds(&self) -> (f64, f64) {
        (self.exec_max_translation_m, self.exec_max_rotation_rad)
    }

    /// Draw the next perception offset (bounded by the level).
    pub fn sample_perception(&mut self) -> PlanarOffset {
        sample_offset(
            &mut self.perception,
            self.level.max_translation_m(),
            self.level.max_rotation_rad(),
        )
    }

    /// Draw the next execution offset (bounded by the execution bounds).
    pub fn sample_execution(&mut self) -> PlanarOffset {
        sample_offset(
            &mut self.execution,
            self.exec_max_translation_m,
            self.exec_max_rotation_rad,
        )
    }

    /// What perception reports for an object whose true pose is `truth`.
    pub fn perturb_pose(&mut self, truth: &Pose) -> Pose {
        self.sample_perception().apply(truth)
    }

    /// The tool pose actually reached when `commanded` is commanded.
    pub fn perturb_command(&mut self, commanded: &Pose) -> Pose {
        self.sample_execution().apply(commanded)
    }
}
