//! The options every environment id shares ([`EnvOptions`], parsed from a
//! JSON object, and [`ImageDtype`], how the depth images are delivered) and
//! the specs of the observation fields they shape ([`image_field`],
//! [`vector_field`]).

use serde::Deserialize;
use tightpack_env::config::CellConfig;
use tightpack_env::scenario::ScenarioConfig;
use tightpack_env::{TpError, TpResult};

use super::{Dtype, FieldSpec};

/// How the depth image is delivered.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum ImageDtype {
    /// `uint8`, nearer = brighter, 0 = no return (CNN policies).
    #[default]
    Uint8,
    /// `float32` depth in metres, 0 = no return (`normalized_image=True`).
    Float32,
}

/// Options shared by every environment id (JSON object; unknown keys are
/// rejected). Defaults in parentheses.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EnvOptions {
    /// Path of a cell TOML (None: the default cell, `config/cell.toml`).
    pub cell: Option<String>,
    /// The scenario (default: 9 soap bars, wide face, auto grid).
    pub scenario: ScenarioConfig,
    /// Side of the square depth images (64).
    pub image_size: usize,
    /// Element type of the depth images (`uint8`).
    pub image_dtype: ImageDtype,
    /// Step limit (None: the id's default).
    pub max_episode_steps: Option<u32>,
    /// Pipeline steps per object an episode of the ids that run the scripted
    /// pipeline may use (`PackPlace-v0`'s budget, `PackResidual-v0`'s
    /// default step limit): `tightpack eval`'s budget, 6 (1..=100).
    pub pipeline_steps_per_object: usize,
    /// Control rate of the motion-level env (10 Hz).
    pub control_hz: f64,
    /// Simulate the SR300 noise model on the observation images (true).
    pub camera_noise: bool,
    /// A slot counts as filled when an object is within this ADI (m) of it
    /// (0.01, the paper's ε of Sec. III).
    pub success_tolerance_m: f64,
    /// Noise level of Sec. VI-E (`"none"`, `"low"`, `"high"`; `"low"`) for
    /// the ids that run the scripted primitives on a `SimCell`
    /// (`PackPlace-v0`, `PackPrimitive-v1`, `PackResidual-v0`): execution
    /// noise on every commanded motion and perception noise on the pose
    /// estimates, as in `tightpack eval --noise`.
    pub noise: crate::noise::NoiseLevel,
    /// A testing knob: panic inside a chosen step of a chosen episode
    /// (`{"seed": S, "panic_at_step": K}`, see [`super::fault`]; None).
    #[serde(deserialize_with = "super::fault::deserialize_option")]
    pub fault_injection: Option<super::fault::FaultInjection>,
}

impl Default for EnvOptions {
    fn default() -> Self {
        Self {
            cell: None,
            scenario: ScenarioConfig::default(),
            image_size: 64,
            image_dtype: ImageDtype::Uint8,
            max_episode_steps: None,
            pipeline_steps_per_object: 6,
            control_hz: 10.0,
            camera_noise: true,
            success_tolerance_m: 0.01,
            noise: crate::noise::NoiseLevel::Low,
            fault_injection: None,
        }
    }
}

impl EnvOptions {
    /// Parse and validate the JSON options.
    pub fn from_json(json: &str) -> TpResult<Self> {
        let o: EnvOptions =
            serde_json::from_str(json).map_err(|e| TpError::Parse(format!("env options: {e}")))?;
        if !(8..=256).contains(&o.image_size) {
            return Err(TpError::config("image_size", o.image_size, "[8, 256]"));
        }
        if !(o.control_hz.is_finite() && o.control_hz >= 1.0 && o.control_hz <= 120.0) {
            return Err(TpError::config("control_hz", o.control_hz, "[1, 120]"));
        }
        if !(o.success_tolerance_m.is_finite()
            && o.success_tolerance_m > 0.0
            && o.success_tolerance_m <= 0.1)
        {
            return Err(TpError::config(
                "success_tolerance_m",
                o.success_tolerance_m,
                "(0, 0.1]",
            ));
        }
        if !(1..=100).contains(&o.pipeline_steps_per_object) {
            return Err(TpError::config(
                "pipeline_steps_per_object",
                o.pipeline_steps_per_object,
                "[1, 100]",
            ));
        }
        if o.max_episode_steps == Some(0) {
            return Err(TpError::config("max_episode_steps", 0, ">= 1"));
        }
        Ok(o)
    }

    /// The cell configuration these options name.
    pub fn cell_config(&self) -> TpResult<CellConfig> {
        match &self.cell {
            None => Ok(CellConfig::default()),
            Some(path) => {
                let text = std::fs::read_to_string(path)
                    .map_err(|e| TpError::Io(format!("{path}: {e}")))?;
                let cfg = CellConfig::from_toml_str(&text)?;
                cfg.validate()?;
                Ok(cfg)
            }
        }
    }
}

/// The spec of a depth image field.
pub fn image_field(name: &str, channels: usize, opts: &EnvOptions, max_range_m: f64) -> FieldSpec {
    let s = opts.image_size;
    match opts.image_dtype {
        ImageDtype::Uint8 => FieldSpec {
            name: name.into(),
            shape: vec![channels, s, s],
            dtype: Dtype::U8,
            low: 0.0,
            high: 255.0,
            is_image: true,
        },
        ImageDtype::Float32 => FieldSpec {
            name: name.into(),
            shape: vec![channels, s, s],
            dtype: Dtype::F32,
            low: 0.0,
            high: max_range_m as f32,
            is_image: true,
        },
    }
}

/// A float vector field.
pub fn vector_field(name: &str, len: usize, low: f32, high: f32) -> FieldSpec {
    FieldSpec {
        name: name.into(),
        shape: vec![len],
        dtype: Dtype::F32,
        low,
        high,
        is_image: false,
    }
}
