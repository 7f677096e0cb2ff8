//! `tightpack/PackPlace-v0`: one step is one placement decision.
//!
//! The scripted pipeline (V2 of Sec. VI-C: pose estimation, TOPPLE,
//! push-to-place; [`crate::pipeline::ScriptedPipeline`]) runs on the cell
//! from sensor data only: it senses B_init, picks the highest object showing
//! the slot's face, topples one that does not (Alg. 1), checks the held pose,
//! lifts the object to the transit height and takes its snapshot of B_goal.
//! There, at its **placement decision** ([`ScriptedPipeline::step_to_placement`]),
//! the env step ends: the observation is that snapshot, and the next action
//! is the placement ([`PlaceParams`], TIGHTPUSHPLACE's two push stages, Alg. 3
//! over ADAPTIVEPUSH, Alg. 2, relative to the slot):
//!
//! | index | name | range | meaning |
//! |---|---|---|---|
//! | 0, 1 | `high_offset_x`, `high_offset_y` | ±6 cm | first stage: pre-push position of the object's centre from the slot's, slot frame |
//! | 2 | `high_raise` | 0..12 cm | first stage: height of the object's centre above the slot's there |
//! | 3, 4 | `high_push_x`, `high_push_y` | ±8 cm | first stage: planar push, slot frame |
//! | 5-9 | `low_…` | as above | second stage |
//! | 10 | `yaw_correction` | ±0.2 rad | tool yaw added to the placement's |
//!
//! (all components in [-1, 1], scaled by [`crate::primitives::PLACE_SCALE`];
//! the slot frame's `x` is the slot's longest horizontal axis). The object is
//! lowered to each stage's pre-push pose and pushed, then lowered onto the
//! slot at the last push's end and released. The step then runs the
//! pipeline on to its next placement decision (picks, topples, drops back on
//! the way), where it ends again; or to the end of the run.
//!
//! **The scripted action is the pipeline's decision.**
//! [`GymEnv::baseline_action`] (`tightpack eval --env … --policy
//! scripted-v1`) is the pipeline's own TIGHTPUSHPLACE plan for the pending
//! placement, encoded ([`PlaceParams::from_plan`]). An action equal to it bit
//! for bit executes that plan itself (the f32 encoding rounds the plan by
//! about 1e-9 m; other actions are decoded, and the scripted action decoded
//! gives the same waypoints within 1e-6 m): an episode under the scripted
//! action *is* `tightpack eval --policy v2` on the same seed, step for step
//! (tested on the default 9-object task).
//!
//! Observation: `depth` (1 channel: the pipeline's snapshot of B_goal at the
//! decision; after the last step, B_goal with the arm out of view),
//! `proprio` (the held object's tool pose, suction on), `object_dims`,
//! `target_slot` (the slot of the pending decision), `task`. Reward terms:
//! slot_progress, success, damage, drop, failure, time (−0.01 per step),
//! pick_fail (−0.5 when the step placed nothing). Terminated on success or
//! the pipeline done or giving up, as `tightpack eval` ends a run (damage,
//! drops and objects leaving both bins are reward terms only); truncated
//! when the pipeline has used its budget of `pipeline_steps_per_object`
//! × count steps (eval's, [`PIPELINE_STEPS_PER_OBJECT`] = 6, by default;
//! or at `max_episode_steps`, by default that many).

use tightpack_env::config::CellConfig;
use tightpack_env::{TpError, TpResult};

use super::decision::{DecisionAgent, DecisionStep};
use super::options::EnvOptions;
use super::reward::reward_range;
use super::sim_env::{info_keys, obs_fields, SimEnvCore};
use super::{EnvSpec, FieldBuf, GymEnv, StepResult};
use crate::cell::{CameraId, Capture, Cell};
use crate::noise::NoiseLevel;
use crate::pipeline::{
    Choice, DecisionPoints, PackingTask, Pending, PendingPlacement, PipelineVersion,
    ScriptedPipeline,
};
pub use crate::primitives::PlaceParams;
use crate::primitives::{PlacementPlan, PLACE_ACTION_LEN, PLACE_ACTION_NAMES};

/// The registered id.
pub const ID: &str = "tightpack/PackPlace-v0";

/// This id's reward terms after the base ones.
pub const EXTRA_TERMS: [&str; 1] = ["reward/pick_fail"];
/// The `reward/pick_fail` term of a step that placed nothing.
pub const PICK_FAIL_PENALTY: f64 = -0.5;
/// This id's statistics after the base ones: an object was placed, the
/// placement was the action's, topples and pipeline steps in this step.
pub const EXTRA_STATS: [&str; 5] = [
    "placed",
    "placed_by_action",
    "topples",
    "pipeline_steps",
    "push_m",
];

/// Pipeline steps per object an episode may use: `tightpack eval`'s budget
/// (a run of `count` objects gets `6 × count` pipeline steps).
pub const PIPELINE_STEPS_PER_OBJECT: usize = 6;

/// The spec of `PackPlace-v0` under `opts`.
pub fn spec(opts: &EnvOptions, cell: &CellConfig) -> EnvSpec {
    EnvSpec {
        id: ID.into(),
        obs: obs_fields(opts, cell, &[CameraId::Goal]),
        action_low: vec![-1.0; PLACE_ACTION_LEN],
        action_high: vec![1.0; PLACE_ACTION_LEN],
        action_names: PLACE_ACTION_NAMES.map(String::from).to_vec(),
        info_keys: info_keys(&EXTRA_TERMS, &EXTRA_STATS),
        max_episode_steps: opts
            .max_episode_steps
            .unwrap_or((opts.pipeline_steps_per_object * opts.scenario.count.max(1)) as u32),
        render_shape: SimEnvCore::render_shape(),
        step_period_s: 0.0,
        reward_range: reward_range(
            opts.scenario.num_objects(),
            super::sim_env::TIME_PENALTY,
            PICK_FAIL_PENALTY,
            0.0,
        ),
    }
}

/// What one `PackPlace-v0` step did ([`PlaceAgent::step`]).
pub type PlaceStep = DecisionStep;

impl DecisionStep {
    /// The id's statistics `placed`, `placed_by_action`, `topples`,
    /// `pipeline_steps`, `push_m` ([`EXTRA_STATS`]).
    pub fn stats(&self) -> [f64; 5] {
        [
            self.placed.is_some() as u8 as f64,
            // every placement is the action's (the step boundary is the
            // placement decision)
            self.placed.is_some() as u8 as f64,
            self.topples as f64,
            self.attempts as f64,
            self.push_m,
        ]
    }

    /// The `reward/pick_fail` term: -0.5 when nothing was placed.
    pub fn pick_fail_reward(&self) -> f64 {
        if self.placed.is_some() {
            0.0
        } else {
            PICK_FAIL_PENALTY
        }
    }
}

/// The scripted pipeline inside `PackPlace-v0` for an episode of `task`
/// with `seed`: V2 with the paper's settings under `noise`, reset.
pub fn pipeline_for(task: &PackingTask, noise: NoiseLevel, seed: u64) -> ScriptedPipeline {
    super::sim_env::scripted_pipeline(PipelineVersion::V2, task, noise, seed)
}

/// The policy state of one `PackPlace-v0` episode on any cell (the
/// simulator's in training, the hardware cell in deployment): the V2
/// pipeline stopped at its placement decisions ([`DecisionAgent`]), its
/// step budget, and the pending decision's encoding (the scripted action).
pub struct PlaceAgent {
    inner: DecisionAgent,
}

/// The pipeline's plan for a pending placement, encoded
/// ([`PlaceParams::from_plan`], [`PlaceParams::to_action`]).
fn encode(p: &Pending, task: &PackingTask, out: &mut [f32]) {
    if let Pending::Placement(p) = p {
        p.params(task).to_action(out);
    }
}

impl PlaceAgent {
    /// The agent of an episode of `task` with `seed` under `noise`
    /// ([`pipeline_for`]), with a budget of `steps_per_object` pipeline
    /// steps per object ([`PIPELINE_STEPS_PER_OBJECT`] is eval's);
    /// [`Self::start`] runs it to its first decision.
    pub fn new(task: &PackingTask, noise: NoiseLevel, seed: u64, steps_per_object: usize) -> Self {
        Self {
            inner: DecisionAgent::new(
                pipeline_for(task, noise, seed),
                DecisionPoints::PLACEMENT,
                task,
                steps_per_object,
                PLACE_ACTION_LEN,
                encode,
            ),
        }
    }

    /// The pipeline.
    pub fn pipeline(&self) -> &ScriptedPipeline {
        self.inner.pipeline()
    }

    /// The placement decision the episode waits at, if any.
    pub fn pending(&self) -> Option<&PendingPlacement> {
        self.inner.pipeline().pending_placement()
    }

    /// The snapshot of B_goal the pending decision was made on.
    pub fn pending_snapshot(&self) -> Option<&Capture> {
        self.pending().and_then(|p| p.snapshot.as_ref())
    }

    /// The slot of the pending decision.
    pub fn pending_slot(&self) -> Option<usize> {
        self.pending().map(|p| p.slot)
    }

    /// Write the scripted action (the pending decision's encoding; zeros
    /// when nothing is pending). Always true.
    pub fn scripted_action(&self, out: &mut [f32]) -> bool {
        self.inner.scripted_action(out)
    }

    /// Run the pipeline from the start of the episode to its first
    /// placement decision (or the end of the run).
    pub fn start(&mut self, cell: &mut dyn Cell, task: &PackingTask) -> PlaceStep {
        self.inner.start(cell, task)
    }

    /// One step: the pending placement decided by `action` (a validated
    /// action of [`PLACE_ACTION_LEN`] components; bit for bit the scripted
    /// action: the pipeline's own plan), then the pipeline on to its next
    /// decision or the end of the run.
    pub fn step(&mut self, cell: &mut dyn Cell, task: &PackingTask, action: &[f32]) -> PlaceStep {
        let own = self.inner.scripted().is_some_and(|s| {
            s.iter()
                .zip(action)
                .all(|(a, b)| a.to_bits() == b.to_bits())
        });
        let choice = if own {
            Choice::Own
        } else {
            Choice::Placement(PlacementPlan::Params(PlaceParams::from_action(action)))
        };
        self.inner.step(cell, task, choice)
    }
}

/// One `PackPlace-v0` environment.
pub struct PackPlace {
    core: SimEnvCore,
    agent: Option<PlaceAgent>,
    stats: [f64; 5],
}

impl PackPlace {
    /// Build from validated options.
    pub fn new(opts: EnvOptions) -> TpResult<Self> {
        let cell = opts.cell_config()?;
        let spec = spec(&opts, &cell);
        Ok(Self {
            core: SimEnvCore::new(spec, opts, cell, &[CameraId::Goal])?,
            agent: None,
            stats: [0.0; 5],
        })
    }

    /// The observation after a step: the pending decision's snapshot (of
    /// the goal bin it places into), else the goal bins with the arm out of
    /// view.
    fn observe(&mut self) {
        let snap = self.agent.as_ref().and_then(|a| a.pending_snapshot());
        self.core.observe(snap.map(|c| (c.camera, c)));
    }
}

impl GymEnv for PackPlace {
    fn spec(&self) -> &EnvSpec {
        &self.core.spec
    }

    fn reset(&mut self, seed: u64) -> TpResult<()> {
        self.core.reset_unobserved(seed)?;
        let noise = self.core.opts.noise;
        let per_object = self.core.opts.pipeline_steps_per_object;
        let (sim, task) = self.core.parts()?;
        let mut agent = PlaceAgent::new(task, noise, seed, per_object);
        let first = agent.start(sim, task);
        self.agent = Some(agent);
        // the first step's rewards count from the first decision
        self.core.rebase();
        self.stats = [0.0; 5];
        self.stats[3] = first.attempts as f64;
        self.observe();
        Ok(())
    }

    fn step(&mut self, action: &[f32]) -> TpResult<StepResult> {
        let agent = self
            .agent
            .as_mut()
            .ok_or_else(|| TpError::Command(format!("{ID}: reset() before step()")))?;
        let (sim, task) = self.core.parts()?;
        let out = agent.step(sim, task, action);
        self.core.sync_placed(agent.pipeline().filled_slots());
        self.stats = out.stats();
        let r = self.core.finish_step(
            &[(EXTRA_TERMS[0], out.pick_fail_reward())],
            out.done,
            out.out_of_budget,
        );
        self.observe();
        Ok(r)
    }

    fn write_obs(&self, out: &mut [FieldBuf<'_>]) {
        let slot = self.agent.as_ref().and_then(PlaceAgent::pending_slot);
        self.core
            .write_obs_for(out, slot.or_else(|| self.core.next_slot()));
    }

    fn write_info(&self, out: &mut [f64]) {
        self.core.write_info(out, &self.stats);
    }

    fn render_rgb(&self, out: &mut [u8]) {
        self.core.render_rgb(out);
    }

    /// The pipeline's own TIGHTPUSHPLACE decision for the pending placement,
    /// encoded (see the module docs).
    fn baseline_action(&mut self, out: &mut [f32]) -> bool {
        match &self.agent {
            Some(a) => a.scripted_action(out),
            None => false,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gym::registry::make_env;
    use crate::primitives::PushStage;

    #[test]
    fn action_scaling_matches_the_documented_ranges() {
        let a = [1.0, -1.0, -1.0, 0.5, -0.5, 0.0, 0.25, 1.0, -1.0, 1.0, 1.0];
        let p = PlaceParams::from_action(&a);
        assert_eq!(p.high.offset_m, [0.06, -0.06]);
        assert_eq!(p.high.raise_m, 0.0);
        assert_eq!(p.high.push_m, [0.04, -0.04]);
        assert_eq!(p.low.offset_m, [0.0, 0.015]);
        assert!((p.low.raise_m - 0.12).abs() < 1e-12);
        assert_eq!(p.low.push_m, [-0.08, 0.08]);
        assert!((p.yaw_correction_rad - 0.2).abs() < 1e-12);
        let mut b = [0.0f32; PLACE_ACTION_LEN];
        p.to_action(&mut b);
        assert_eq!(a, b);
        // beyond the ranges the encoding clips
        let far = PlaceParams {
            high: PushStage {
                offset_m: [0.5, 0.0],
                ..PushStage::default()
            },
            ..PlaceParams::default()
        };
        far.to_action(&mut b);
        assert_eq!(b[0], 1.0);
        assert_eq!(
            spec(&EnvOptions::default(), &CellConfig::default())
                .action_names
                .len(),
            11
        );
    }

    /// Every step ends at the pipeline's next placement decision: the
    /// observation's slot is the pending one, the scripted action is the
    /// pipeline's own plan, and any action places the held object.
    #[test]
    fn every_step_is_a_placement_decision() {
        let mut env = make_env(ID, r#"{"scenario": {"count": 3}, "image_size": 16}"#).unwrap();
        env.reset(0).unwrap();
        let keys = env.spec().info_keys.clone();
        let at = |k: &str| keys.iter().position(|x| x == k).unwrap();
        let mut info = vec![0.0; keys.len()];
        let mut placed = 0.0;
        let mut steps = 0;
        for k in 0..9 {
            let mut a = [0.0f32; PLACE_ACTION_LEN];
            assert!(env.baseline_action(&mut a));
            // a TIGHTPUSHPLACE plan: the high stage above the low one
            assert!(a[2] >= a[7], "{a:?}");
            if k == 1 {
                // not the scripted action: decoded, still placed
                a[5] += 0.01;
            }
            let r = env.step(&a).unwrap();
            steps += 1;
            env.write_info(&mut info);
            assert_eq!(info[at("placed")], info[at("placed_by_action")]);
            placed += info[at("placed")];
            if r.terminated || r.truncated {
                break;
            }
        }
        assert_eq!(placed, 3.0, "{info:?}");
        assert_eq!(steps, 3, "one step per placement");
        assert_eq!(info[at("episode/final")], 1.0);
        assert!(info[at("slots_filled")] >= 2.0, "{info:?}");
    }
}
