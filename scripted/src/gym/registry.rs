//! The registered environment ids and their constructors.

use super::common::EnvOptions;
use super::{motion, place, primitive, residual, EnvSpec, GymEnv};
use tightpack_env::{TpError, TpResult};

/// Every id this crate can build.
pub const ENV_IDS: &[&str] = &[place::ID, motion::ID, primitive::ID, residual::ID];

/// Build one environment of `id` from JSON options (`"{}"` for defaults).
pub fn make_env(id: &str, options_json: &str) -> TpResult<Box<dyn GymEnv>> {
    let opts = EnvOptions::from_json(options_json)?;
    match id {
        motion::ID => Ok(Box::new(motion::PackMotion::new(opts)?)),
        place::ID => Ok(Box::new(place::PackPlace::new(opts)?)),
        primitive::ID => Ok(Box::new(primitive::PackPrimitive::new(opts)?)),
        residual::ID => Ok(Box::new(residual::PackResidual::new(opts)?)),
        other => Err(unknown(other)),
    }
}

/// The spec of `id` under the JSON options, without building a world.
pub fn spec(id: &str, options_json: &str) -> TpResult<EnvSpec> {
    let opts = EnvOptions::from_json(options_json)?;
    let cell = opts.cell_config()?;
    match id {
        motion::ID => Ok(motion::spec(&opts, &cell)),
        place::ID => Ok(place::spec(&opts, &cell)),
        primitive::ID => Ok(primitive::spec(&opts, &cell)),
        residual::ID => Ok(residual::spec(&opts, &cell)),
        other => Err(unknown(other)),
    }
}

fn unknown(id: &str) -> TpError {
    TpError::NotFound(format!(
        "environment id `{id}` (known: {})",
        ENV_IDS.join(", ")
    ))
}
