//! Fault injection, a testing knob: the env option
//! `"fault_injection": {"seed": S, "panic_at_step": K}` makes an env panic,
//! deterministically, inside step `K` of every episode whose reset got the
//! seed `S`, so that the panic safety of [`GymBatch`](super::batch::GymBatch)
//! and of the Python boundary can be tested. Nothing else changes: an env
//! with the option behaves bit for bit like one without it until the panic.
//!
//! `S` is the seed the env's own `reset` receives: `s` for a single env
//! reset with `seed=s`, `s + i` for env `i` of a vector env reset with
//! `seed=s`, and [`episode_seed`](super::episode_seed) of those for the
//! episodes that follow.
//! `K` counts the steps of that episode from 1; `K = 0` panics inside the
//! reset itself. The panic comes after the wrapped env's own `reset` /
//! `step` ran, so the env's state has moved on while the batch never saw the
//! result (the worst case a real panic can leave behind).
//!
//! Only the simulated envs of [`registry::make_env`](super::registry::make_env)
//! apply the option; the deploy env on the cell ignores it.

use serde::{Deserialize, Deserializer};

use super::{EnvSpec, FieldBuf, GymEnv, StepResult};
use tightpack_env::TpResult;

/// Where to panic (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FaultInjection {
    /// The seed of the episode to fail (the seed its reset receives).
    pub seed: u64,
    /// Panic inside this step of that episode (counted from 1); 0 panics
    /// inside the reset.
    pub panic_at_step: u32,
}

/// Deserializes `fault_injection` with errors prefixed by the field's name
/// (serde's messages name only the inner field: `unknown field `x``).
pub(crate) fn deserialize_option<'de, D: Deserializer<'de>>(
    d: D,
) -> Result<Option<FaultInjection>, D::Error> {
    let Some(v) = Option::<serde_json::Value>::deserialize(d)? else {
        return Ok(None);
    };
    FaultInjection::deserialize(v)
        .map(Some)
        .map_err(|e| serde::de::Error::custom(format!("fault_injection: {e}")))
}

/// An env that panics where its [`FaultInjection`] says and otherwise
/// forwards every call to the env it wraps.
pub struct FaultInjected {
    inner: Box<dyn GymEnv>,
    fault: FaultInjection,
    armed: bool,
    steps: u32,
}

impl FaultInjected {
    /// Wrap `inner`.
    pub fn new(inner: Box<dyn GymEnv>, fault: FaultInjection) -> Self {
        Self {
            inner,
            fault,
            armed: false,
            steps: 0,
        }
    }
}

impl GymEnv for FaultInjected {
    fn spec(&self) -> &EnvSpec {
        self.inner.spec()
    }

    fn reset(&mut self, seed: u64) -> TpResult<()> {
        self.armed = false;
        self.steps = 0;
        self.inner.reset(seed)?;
        self.armed = seed == self.fault.seed;
        if self.armed && self.fault.panic_at_step == 0 {
            panic!("fault injection: panic in the reset of the episode seeded {seed}");
        }
        Ok(())
    }

    fn step(&mut self, action: &[f32]) -> TpResult<StepResult> {
        let r = self.inner.step(action)?;
        self.steps = self.steps.saturating_add(1);
        if self.armed && self.steps == self.fault.panic_at_step {
            panic!(
                "fault injection: panic in step {} of the episode seeded {}",
                self.steps, self.fault.seed
            );
        }
        Ok(r)
    }

    fn write_obs(&self, out: &mut [FieldBuf<'_>]) {
        self.inner.write_obs(out)
    }

    fn write_info(&self, out: &mut [f64]) {
        self.inner.write_info(out)
    }

    fn render_rgb(&self, out: &mut [u8]) {
        self.inner.render_rgb(out)
    }

    fn baseline_action(&mut self, out: &mut [f32]) -> bool {
        self.inner.baseline_action(out)
    }
}
