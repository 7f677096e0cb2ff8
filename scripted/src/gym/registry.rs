//! The registered environment ids and their constructors.

use super::fault::FaultInjected;
use super::options::EnvOptions;
use super::{motion, place, primitive, residual, EnvSpec, GymEnv};
use tightpack_env::{TpError, TpResult};

/// Every id this crate can build.
pub const ENV_IDS: &[&str] = &[place::ID, motion::ID, primitive::ID, residual::ID];

/// Build one environment of `id` from JSON options (`"{}"` for defaults).
/// With the `fault_injection` testing option the env is wrapped in a
/// [`FaultInjected`].
pub fn make_env(id: &str, options_json: &str) -> TpResult<Box<dyn GymEnv>> {
    let opts = EnvOptions::from_json(options_json)?;
    let fault = opts.fault_injection;
    let env: Box<dyn GymEnv> = match id {
        motion::ID => Box::new(motion::PackMotion::new(opts)?),
        place::ID => Box::new(place::PackPlace::new(opts)?),
        primitive::ID => Box::new(primitive::PackPrimitive::new(opts)?),
        "tightpack/PackPrimitive-v0" => return Err(removed_v0()),
        residual::ID => Box::new(residual::PackResidual::new(opts)?),
        other => return Err(unknown(other)),
    };
    Ok(match fault {
        Some(f) => Box::new(FaultInjected::new(env, f)),
        None => env,
    })
}

/// The spec of `id` under the JSON options, without building a world.
pub fn spec(id: &str, options_json: &str) -> TpResult<EnvSpec> {
    let opts = EnvOptions::from_json(options_json)?;
    let cell = opts.cell_config()?;
    match id {
        motion::ID => Ok(motion::spec(&opts, &cell)),
        place::ID => Ok(place::spec(&opts, &cell)),
        primitive::ID => Ok(primitive::spec(&opts, &cell)),
        "tightpack/PackPrimitive-v0" => Err(removed_v0()),
        residual::ID => Ok(residual::spec(&opts, &cell)),
        other => Err(unknown(other)),
    }
}

/// `PackPrimitive-v0` was replaced by `PackPrimitive-v1` (its scripted
/// action was not the pipeline's; see [`primitive`]).
fn removed_v0() -> TpError {
    TpError::NotFound(format!(
        "environment id `tightpack/PackPrimitive-v0` was replaced by `{}`: one step per decision \
         of V1 (pick, topple, placement, correction), whose scripted action is V1 itself",
        primitive::ID
    ))
}

fn unknown(id: &str) -> TpError {
    TpError::NotFound(format!(
        "environment id `{id}` (known: {})",
        ENV_IDS.join(", ")
    ))
}
