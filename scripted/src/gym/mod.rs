//! Reinforcement-learning environment cores, envpool style: one environment's
//! `reset`/`step` behind [`GymEnv`], a declarative [`EnvSpec`] (observation
//! fields, action bounds, info keys), and a [`GymBatch`](batch::GymBatch)
//! that steps many environments in parallel (rayon, across worlds, never
//! inside one) writing observations straight into caller-owned buffers.
//!
//! Nothing here knows about Python: the pyo3 module wraps [`batch::GymBatch`]
//! and hands it numpy memory. Errors are [`TpError`]s; an invalid action is
//! [`TpError::Command`] naming the component and the problem, and leaves every
//! environment untouched.

pub mod batch;
pub mod decision;
pub mod episode;
pub mod fault;
pub mod motion;
pub mod observe;
pub mod options;
pub mod place;
pub mod primitive;
pub mod record;
pub mod registry;
pub mod render;
pub mod residual;
pub mod reward;
pub mod rollout;
pub mod sim_env;

use tightpack_env::{TpError, TpResult};

/// Element type of an observation field.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Dtype {
    /// `uint8` (images for CNN policies).
    U8,
    /// `float32`.
    F32,
}

impl Dtype {
    /// The numpy name of the type.
    pub fn numpy_name(self) -> &'static str {
        match self {
            Dtype::U8 => "uint8",
            Dtype::F32 => "float32",
        }
    }
}

/// One field of the `Dict` observation.
#[derive(Debug, Clone, PartialEq)]
pub struct FieldSpec {
    /// Key in the observation dict.
    pub name: String,
    /// Shape of one environment's value (channel-first for images).
    pub shape: Vec<usize>,
    /// Element type.
    pub dtype: Dtype,
    /// Lower bound of every element.
    pub low: f32,
    /// Upper bound of every element.
    pub high: f32,
    /// Whether this field is an image (for `normalized_image` / CNN policies).
    pub is_image: bool,
}

impl FieldSpec {
    /// Number of elements of one environment's value.
    pub fn len(&self) -> usize {
        self.shape.iter().product()
    }

    /// True if the field has no elements.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// The static description of an environment id.
#[derive(Debug, Clone, PartialEq)]
pub struct EnvSpec {
    /// Registered id (`tightpack/PackMotion-v0`).
    pub id: String,
    /// Observation fields, in the order buffers are passed.
    pub obs: Vec<FieldSpec>,
    /// Lower bound of each action component.
    pub action_low: Vec<f32>,
    /// Upper bound of each action component.
    pub action_high: Vec<f32>,
    /// Name of each action component (used in error messages).
    pub action_names: Vec<String>,
    /// Keys of the per-step info vector: reward terms first (`reward/…`),
    /// then episode statistics.
    pub info_keys: Vec<String>,
    /// Episodes are truncated after this many steps.
    pub max_episode_steps: u32,
    /// Shape `(height, width, 3)` of [`GymEnv::render_rgb`]'s image.
    pub render_shape: [usize; 3],
    /// Control period of one step in simulated seconds.
    pub step_period_s: f64,
    /// Bounds `[low, high]` of one step's reward: every reward the env
    /// returns lies inside (the weights of each term times the most it can
    /// count in one step, see [`reward::reward_range`]).
    pub reward_range: [f64; 2],
}

impl EnvSpec {
    /// Number of action components.
    pub fn action_dim(&self) -> usize {
        self.action_low.len()
    }

    /// Check an action against the spec: length, finiteness, bounds. The error
    /// names the component and the problem; nothing is changed.
    pub fn validate_action(&self, action: &[f32]) -> TpResult<()> {
        if action.len() != self.action_dim() {
            return Err(TpError::Command(format!(
                "{}: action has {} components, expected {} ({})",
                self.id,
                action.len(),
                self.action_dim(),
                self.action_names.join(", ")
            )));
        }
        for (i, &a) in action.iter().enumerate() {
            let name = &self.action_names[i];
            if !a.is_finite() {
                return Err(TpError::Command(format!(
                    "{}: action component {i} `{name}` is not finite ({a})",
                    self.id
                )));
            }
            // A float32 rounding slack: SB3 clips in float32 already.
            let slack = 1e-5 * (self.action_high[i] - self.action_low[i]).abs().max(1.0);
            if a < self.action_low[i] - slack || a > self.action_high[i] + slack {
                return Err(TpError::Command(format!(
                    "{}: action component {i} `{name}` = {a} is out of range [{}, {}]",
                    self.id, self.action_low[i], self.action_high[i]
                )));
            }
        }
        Ok(())
    }
}

/// A mutable view of one observation field's memory (one environment's slice,
/// or the whole batch's array).
#[derive(Debug)]
pub enum FieldBuf<'a> {
    /// A `uint8` field.
    U8(&'a mut [u8]),
    /// A `float32` field.
    F32(&'a mut [f32]),
}

impl FieldBuf<'_> {
    /// Number of elements.
    pub fn len(&self) -> usize {
        match self {
            FieldBuf::U8(s) => s.len(),
            FieldBuf::F32(s) => s.len(),
        }
    }

    /// True if there are no elements.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The element type.
    pub fn dtype(&self) -> Dtype {
        match self {
            FieldBuf::U8(_) => Dtype::U8,
            FieldBuf::F32(_) => Dtype::F32,
        }
    }

    /// Copy the contents of another buffer of the same type and length.
    pub fn copy_from(&mut self, other: &FieldBuf<'_>) {
        match (self, other) {
            (FieldBuf::U8(a), FieldBuf::U8(b)) => a.copy_from_slice(b),
            (FieldBuf::F32(a), FieldBuf::F32(b)) => a.copy_from_slice(b),
            _ => unreachable!("buffers are checked against the spec before use"),
        }
    }

    /// The `f32` slice; `None` for other types.
    pub fn as_f32_mut(&mut self) -> Option<&mut [f32]> {
        match self {
            FieldBuf::F32(s) => Some(s),
            FieldBuf::U8(_) => None,
        }
    }

    /// The `u8` slice; `None` for other types.
    pub fn as_u8_mut(&mut self) -> Option<&mut [u8]> {
        match self {
            FieldBuf::U8(s) => Some(s),
            FieldBuf::F32(_) => None,
        }
    }
}

/// What one step reports (the reward terms and statistics go to the info
/// vector through [`GymEnv::write_info`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepResult {
    /// Sum of the reward terms.
    pub reward: f64,
    /// The episode ended in a terminal state (success or irrecoverable failure).
    pub terminated: bool,
    /// The environment itself cut the episode (besides the step limit, which
    /// the batch counts).
    pub truncated: bool,
}

/// One environment: the single-world core of an action abstraction.
///
/// Contract: after `reset(seed)`, the sequence of observations, rewards and
/// infos is a pure function of `seed` and the actions (bit-identical on any
/// thread, in any batch).
pub trait GymEnv: Send + Sync {
    /// The static description.
    fn spec(&self) -> &EnvSpec;
    /// Start a new episode from `seed`.
    fn reset(&mut self, seed: u64) -> TpResult<()>;
    /// Apply one (already validated) action.
    fn step(&mut self, action: &[f32]) -> TpResult<StepResult>;
    /// Write the current observation, one buffer per spec field, in order.
    fn write_obs(&self, out: &mut [FieldBuf<'_>]);
    /// Write the info vector (`spec().info_keys`, in order) of the last step
    /// (zeros for the reward terms right after a reset).
    fn write_info(&self, out: &mut [f64]);
    /// Draw a shaded image `render_shape` (row-major RGB) a person can read.
    fn render_rgb(&self, out: &mut [u8]);
    /// The scripted baseline's action for the current state, in the action
    /// space of this id (for `PackPlace-v0`: what ADAPTIVEPUSH decides).
    /// Returns false, leaving `out` untouched, for ids without a scripted
    /// baseline. Must not change what later steps observe.
    fn baseline_action(&mut self, out: &mut [f32]) -> bool {
        let _ = out;
        false
    }
}

pub use tightpack_env::seeds::episode_seed;

/// Where the observation fields every id shares sit in its spec's field
/// list, resolved once by name (writers index `out[layout.proprio]`, never
/// a bare position).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ObsLayout {
    /// `depth`: one channel per camera.
    pub depth: usize,
    /// `proprio`: tool pose, velocity, suction and vacuum.
    pub proprio: usize,
    /// `object_dims`: the object's sorted dimensions.
    pub object_dims: usize,
    /// `target_slot`: the next slot's pose.
    pub target_slot: usize,
    /// `task`: fractions of slots filled and of the step limit used.
    pub task: usize,
}

impl ObsLayout {
    /// The layout of `spec`; an error names a missing field.
    pub fn resolve(spec: &EnvSpec) -> TpResult<Self> {
        let at = |name: &str| {
            spec.obs.iter().position(|f| f.name == name).ok_or_else(|| {
                TpError::NotFound(format!("{}: no observation field `{name}`", spec.id))
            })
        };
        Ok(Self {
            depth: at("depth")?,
            proprio: at("proprio")?,
            object_dims: at("object_dims")?,
            target_slot: at("target_slot")?,
            task: at("task")?,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec() -> EnvSpec {
        EnvSpec {
            id: "test/Spec-v0".into(),
            obs: vec![],
            action_low: vec![-1.0, 0.0],
            action_high: vec![1.0, 2.0],
            action_names: vec!["vx".into(), "height".into()],
            info_keys: vec![],
            max_episode_steps: 10,
            render_shape: [1, 1, 3],
            step_period_s: 0.1,
            reward_range: [-1.0, 1.0],
        }
    }

    #[test]
    fn validate_action_names_the_problem() {
        let s = spec();
        assert!(s.validate_action(&[0.5, 1.0]).is_ok());
        assert!(s.validate_action(&[1.0, 2.0]).is_ok());
        let e = s.validate_action(&[0.5]).unwrap_err().to_string();
        assert!(e.contains("1 components, expected 2"), "{e}");
        let e = s.validate_action(&[f32::NAN, 1.0]).unwrap_err().to_string();
        assert!(e.contains("`vx`") && e.contains("not finite"), "{e}");
        let e = s.validate_action(&[0.0, 2.5]).unwrap_err().to_string();
        assert!(
            e.contains("`height`") && e.contains("out of range [0, 2]"),
            "{e}"
        );
        let e = s
            .validate_action(&[f32::INFINITY, 0.0])
            .unwrap_err()
            .to_string();
        assert!(e.contains("not finite"), "{e}");
    }

    #[test]
    fn episode_seeds_are_distinct_and_stable() {
        assert_eq!(episode_seed(7, 0), 7);
        let s: std::collections::HashSet<u64> = (0..1000).map(|k| episode_seed(7, k)).collect();
        assert_eq!(s.len(), 1000);
        assert_ne!(episode_seed(7, 1), episode_seed(8, 1));
        // A golden value: the function must not change between releases, or
        // recorded seeds would replay different episodes.
        assert_eq!(episode_seed(0, 1), {
            let mut z: u64 = 0x9E37_79B9_7F4A_7C15;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            z ^ (z >> 31)
        });
    }
}
