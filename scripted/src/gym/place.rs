//! `tightpack/PackPlace-v0`: one step places the next object.
//!
//! Inside the step the scripted pipeline (V2 of Sec. VI-C: pose estimation,
//! TOPPLE, push-to-place; [`crate::pipeline::ScriptedPipeline`]) runs on the
//! [`SimCell`](crate::sim_cell::SimCell) from sensor data only: it senses
//! B_init, picks the highest object showing the slot's face, topples one
//! that does not (Alg. 1), checks the held pose and carries the object over
//! B_goal. At its placement decision the action's parameters are used
//! ([`StepDecisions::placement`], [`crate::primitives::PlacementPlan::Params`])
//! in place of TIGHTPUSHPLACE, i.e. what ADAPTIVEPUSH (Alg. 2) decides:
//!
//! | index | name | range | meaning |
//! |---|---|---|---|
//! | 0, 1 | `offset_x`, `offset_y` | ±3 cm | pre-push offset of the object from the slot, slot frame |
//! | 2 | `raise` | 0..4 cm | height above the release height at which lowering stops |
//! | 3, 4 | `push_x`, `push_y` | ±4 cm | planar push from the pre-push pose, slot frame |
//! | 5 | `yaw_correction` | ±0.2 rad | tool yaw added to the scripted one |
//!
//! (all components are in [-1, 1] and scaled; [`PlaceParams::from_action`]).
//! After the push the object is lowered to the pipeline's release pose
//! (which accounts for the sensed grasp offset) and released. A pipeline step
//! that topples, drops back or fails a pick places nothing; the env step runs
//! pipeline steps until one places an object, the pipeline is done or gives
//! up, or [`MAX_ATTEMPTS`] steps have run.
//!
//! The scripted baseline in this action space ([`GymEnv::baseline_action`],
//! `tightpack evaluate --policy scripted-v1`) is ADAPTIVEPUSH itself on a
//! capture of B_goal ([`PlaceParams::adaptive_push`]).
//!
//! Observation: `depth` (1 channel, B_goal's camera, arm out of view),
//! `proprio`, `object_dims`, `target_slot` (the pipeline's next slot), `task`.
//! Reward terms: slot_progress, success, damage, drop, failure, time (−0.01
//! per step), pick_fail (−0.5 when the step placed nothing). Terminated on
//! success or the pipeline done or giving up, as `tightpack eval` ends a
//! run (damage, drops and objects leaving both bins are reward terms only); truncated after `2 × count` steps by default.

use tightpack_env::config::CellConfig;
use tightpack_env::{TpError, TpResult};

use super::common::EnvOptions;
use super::sim_env::{info_keys, obs_fields, SimEnvCore};
use super::{EnvSpec, FieldBuf, GymEnv, StepResult};
use crate::cell::{CameraId, Cell};
use crate::noise::NoiseLevel;
use crate::pipeline::{
    PackingPolicy, PackingTask, PipelineVersion, ScriptedPipeline, StepDecisions, StepOutcome,
};
pub use crate::primitives::PlaceParams;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use tightpack_env::seeds::{self, Stream};

/// The registered id.
pub const ID: &str = "tightpack/PackPlace-v0";

/// This id's reward terms after the base ones.
pub const EXTRA_TERMS: [&str; 1] = ["reward/pick_fail"];
/// This id's statistics after the base ones: an object was placed, the
/// placement was the action's, topples and pipeline steps in this step.
pub const EXTRA_STATS: [&str; 4] = ["placed", "placed_by_action", "topples", "pipeline_steps"];

/// Pipeline steps one env step runs at most to get an object placed.
pub const MAX_ATTEMPTS: usize = 4;

/// The spec of `PackPlace-v0` under `opts`.
pub fn spec(opts: &EnvOptions, cell: &CellConfig) -> EnvSpec {
    EnvSpec {
        id: ID.into(),
        obs: obs_fields(opts, cell, &[CameraId::Goal]),
        action_low: vec![-1.0; 6],
        action_high: vec![1.0; 6],
        action_names: [
            "offset_x",
            "offset_y",
            "raise",
            "push_x",
            "push_y",
            "yaw_correction",
        ]
        .map(String::from)
        .to_vec(),
        info_keys: info_keys(&EXTRA_TERMS, &EXTRA_STATS),
        max_episode_steps: opts
            .max_episode_steps
            .unwrap_or(2 * opts.scenario.count.max(1) as u32),
        render_shape: SimEnvCore::render_shape(),
        step_period_s: 0.0,
    }
}

/// What one `PackPlace-v0` step did ([`place_step`]).
#[derive(Debug, Clone, PartialEq)]
pub struct PlaceStep {
    /// The slot an object was placed into.
    pub placed: Option<usize>,
    /// The placement was the action's (always, when one was placed: the
    /// pipeline's placement decision is the action).
    pub by_action: bool,
    /// The pipeline is done or gave up (the episode ends).
    pub done: bool,
    /// Pipeline steps run.
    pub attempts: usize,
    /// Topples in this step.
    pub topples: usize,
    /// The last pipeline step's outcome.
    pub last: Option<StepOutcome>,
}

impl PlaceStep {
    /// The id's statistics `placed`, `placed_by_action`, `topples`,
    /// `pipeline_steps` ([`EXTRA_STATS`]).
    pub fn stats(&self) -> [f64; 4] {
        [
            self.placed.is_some() as u8 as f64,
            self.by_action as u8 as f64,
            self.topples as f64,
            self.attempts as f64,
        ]
    }

    /// The `reward/pick_fail` term: -0.5 when nothing was placed.
    pub fn pick_fail_reward(&self) -> f64 {
        if self.placed.is_some() {
            0.0
        } else {
            -0.5
        }
    }
}

/// The step of `PackPlace-v0` on any cell (the simulator's in training, the
/// hardware cell in deployment): pipeline steps with `params` as their
/// placement decision ([`StepDecisions::placement`]), until one places an
/// object, the pipeline is done or gives up, or [`MAX_ATTEMPTS`] steps have
/// run.
pub fn place_step(
    pipe: &mut ScriptedPipeline,
    cell: &mut dyn Cell,
    task: &PackingTask,
    params: &PlaceParams,
) -> PlaceStep {
    let topples0 = pipe.stats().topples;
    let mut out = PlaceStep {
        placed: None,
        by_action: false,
        done: false,
        attempts: 0,
        topples: 0,
        last: None,
    };
    let dec = StepDecisions {
        placement: Some(*params),
        ..StepDecisions::default()
    };
    while out.attempts < MAX_ATTEMPTS {
        out.attempts += 1;
        let o = pipe.step_with(cell, task, &dec);
        out.by_action |= pipe.placed_by_decision();
        out.last = Some(o.clone());
        match o {
            StepOutcome::Transferred { slot } => {
                out.placed = Some(slot);
                break;
            }
            StepOutcome::Progress(_) => {}
            StepOutcome::Done | StepOutcome::Failed(_) => {
                out.done = true;
                break;
            }
        }
    }
    out.topples = pipe.stats().topples - topples0;
    out
}

/// The scripted pipeline inside `PackPlace-v0`'s step for an episode of
/// `task` with `seed`: V2 with the paper's settings under `noise`, reset.
pub fn pipeline_for(task: &PackingTask, noise: NoiseLevel, seed: u64) -> ScriptedPipeline {
    super::sim_env::scripted_pipeline(PipelineVersion::V2, task, noise, seed)
}

/// One `PackPlace-v0` environment.
pub struct PackPlace {
    core: SimEnvCore,
    pipeline: Option<ScriptedPipeline>,
    baseline_rng: ChaCha8Rng,
    stats: [f64; 4],
}

impl PackPlace {
    /// Build from validated options.
    pub fn new(opts: EnvOptions) -> TpResult<Self> {
        let cell = opts.cell_config()?;
        let spec = spec(&opts, &cell);
        Ok(Self {
            core: SimEnvCore::new(spec, opts, cell, &[CameraId::Goal])?,
            pipeline: None,
            baseline_rng: ChaCha8Rng::seed_from_u64(1),
            stats: [0.0; 4],
        })
    }
}

impl GymEnv for PackPlace {
    fn spec(&self) -> &EnvSpec {
        &self.core.spec
    }

    fn reset(&mut self, seed: u64) -> TpResult<()> {
        self.core.reset(seed)?;
        let task = self.core.task.as_ref().expect("set by reset");
        self.pipeline = Some(pipeline_for(task, self.core.opts.noise, seed));
        self.baseline_rng = seeds::rng(seed, Stream::PlaceBaseline);
        self.stats = [0.0; 4];
        Ok(())
    }

    fn step(&mut self, action: &[f32]) -> TpResult<StepResult> {
        let params = PlaceParams::from_action(action);
        let pipe = self
            .pipeline
            .as_mut()
            .ok_or_else(|| TpError::Command(format!("{ID}: reset() before step()")))?;
        let (sim, task) = self.core.parts()?;
        let out = place_step(pipe, sim, task, &params);
        if let Some(j) = out.placed {
            self.core.set_placed(j);
        }
        self.stats = out.stats();
        Ok(self
            .core
            .end_step(&[(EXTRA_TERMS[0], out.pick_fail_reward())], out.done))
    }

    fn write_obs(&self, out: &mut [FieldBuf<'_>]) {
        self.core.write_obs(out);
    }

    fn write_info(&self, out: &mut [f64]) {
        self.core.write_info(out, &self.stats);
    }

    fn render_rgb(&self, out: &mut [u8]) {
        self.core.render_rgb(out);
    }

    /// ADAPTIVEPUSH (Alg. 2, [`PlaceParams::adaptive_push`]) for the next
    /// slot on a capture of B_goal with the arm out of view, on its own
    /// noise stream (asking does not change what later steps observe).
    fn baseline_action(&mut self, out: &mut [f32]) -> bool {
        let Some(sim) = &self.core.sim else {
            return false;
        };
        out.fill(0.0);
        let Some(slot) = self.core.next_slot_ref() else {
            return true;
        };
        let cap = sim.capture_without_arm(CameraId::Goal, &mut self.baseline_rng);
        let noise_m = self.core.opts.noise.max_translation_m();
        PlaceParams::adaptive_push(&cap, slot, noise_m).to_action(out);
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gym::registry::make_env;

    #[test]
    fn action_scaling_matches_the_documented_ranges() {
        let p = PlaceParams::from_action(&[1.0, -1.0, -1.0, 0.5, -0.5, 1.0]);
        assert_eq!(p.offset_m, [0.03, -0.03]);
        assert_eq!(p.raise_m, 0.0);
        assert_eq!(p.push_m, [0.02, -0.02]);
        assert!((p.yaw_correction_rad - 0.2).abs() < 1e-12);
        let up = PlaceParams::from_action(&[0.0, 0.0, 1.0, 0.0, 0.0, 0.0]);
        assert!((up.raise_m - 0.04).abs() < 1e-12);
        let mut a = [0.0f32; 6];
        p.to_action(&mut a);
        assert_eq!(a, [1.0, -1.0, -1.0, 0.5, -0.5, 1.0]);
    }

    /// The full pipeline runs inside the step and the action, not the
    /// pipeline's own push, does every placement; the scripted baseline
    /// fills slots with it.
    #[test]
    fn every_placement_is_the_actions_and_the_baseline_fills_slots() {
        let mut env = make_env(ID, r#"{"scenario": {"count": 2}, "image_size": 16}"#).unwrap();
        env.reset(0).unwrap();
        let keys = env.spec().info_keys.clone();
        let at = |k: &str| keys.iter().position(|x| x == k).unwrap();
        let mut info = vec![0.0; keys.len()];
        let mut placed = 0.0;
        for _ in 0..4 {
            let mut a = [0.0f32; 6];
            assert!(env.baseline_action(&mut a));
            let r = env.step(&a).unwrap();
            env.write_info(&mut info);
            assert_eq!(info[at("placed")], info[at("placed_by_action")]);
            placed += info[at("placed")];
            if r.terminated {
                break;
            }
        }
        assert!(placed >= 1.0, "nothing placed");
        assert!(info[at("slots_filled")] >= 1.0, "{info:?}");
    }
}
