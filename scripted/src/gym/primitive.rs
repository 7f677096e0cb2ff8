//! `tightpack/PackPrimitive-v1`: one step is one of V1's decisions.
//!
//! The full pipeline (V1 of Sec. VI-C, [`crate::pipeline::ScriptedPipeline`])
//! runs on the cell from sensor data only and is the oracle: it decides
//! which primitive runs next. Each time it has to decide *how* (which
//! object, which offset, which placement, which correction) the env step
//! ends with that decision pending ([`DecisionAgent`], [`DecisionPoints::ALL`]),
//! and the action decides it:
//!
//! | decision | when | the action's part | the primitive it parameterises |
//! |---|---|---|---|
//! | `pick` | B_init sensed, its objects' poses estimated and ranked (Sec. IV-A) | `candidate` | [`primitives::pick`](crate::primitives::pick) of that candidate first (the others follow in the pipeline's order as fall-backs), the post-pick check ([`primitives::check_held`](crate::primitives::check_held), Sec. IV-B) |
//! | `topple` | the check found the held object on the wrong face | `topple_eps` | TOPPLE (Alg. 1: [`primitives::plan_topple_on`](crate::primitives::plan_topple_on), [`primitives::execute_topple`](crate::primitives::execute_topple)) with GETOFFSET's ε |
//! | `placement` | the object held above B_goal, B_goal's snapshot taken | `high_offset_x` … `yaw_correction` | TIGHTPUSHPLACE's two pushes (Alg. 2-3, [`primitives::place`](crate::primitives::place) with [`PlaceParams`]) as in `PackPlace-v0` |
//! | `correction` | after a placement, FINECORRECTION (Alg. 4) found an error on a snapshot | `correct_x`, `correct_y`, `correct_yaw`, `correct_stop` | the tilt push or pull ([`primitives::correct`](crate::primitives::correct)) with a residual, or stop correcting this placement |
//!
//! A part in the goal bin that no correction can fix (on the wrong face, on
//! top of another; [`crate::correction::find_misplaced`]) is picked out and
//! put back into B_init by the pipeline itself, before the correction
//! decision: no decision is asked for, and the observation's slot record
//! shows its slot open again.
//!
//! ## Action encoding
//! One `Box` in [-1, 1]^17 (stable-baselines3 takes one `Box`; a `Dict`
//! of a discrete and a continuous part it cannot train on). Only the
//! components of the pending decision count; the observation's `decision`
//! field says which it is.
//!
//! | index | name | decision | meaning |
//! |---|---|---|---|
//! | 0 | `candidate` | pick | candidate index ⌊(t+1)/2 · k⌋ of the k ranked candidates the `candidates` observation lists (at most [`MAX_CANDIDATES`], in the pipeline's order) |
//! | 1-11 | `high_offset_x` … `yaw_correction` | placement | [`PlaceParams::from_action`] (ranges in `PackPlace-v0`'s docs) |
//! | 12 | `topple_eps` | topple | ε = 8 mm · (1 + 0.75 t): 2..14 mm (the paper's 8 mm at 0) |
//! | 13, 14 | `correct_x`, `correct_y` | correction | added to the push or drag, ±1 cm, world frame |
//! | 15 | `correct_yaw` | correction | added to a pull's yaw turn, ±0.2 rad |
//! | 16 | `correct_stop` | correction | > 0: do not execute it; this placement's corrections end |
//!
//! **The scripted action is the pipeline's decision.**
//! [`GymEnv::baseline_action`] (`--policy scripted-v1`) encodes the pending
//! decision: candidate 0, the pipeline's TIGHTPUSHPLACE plan, ε = 8 mm,
//! the correction unchanged and not stopped. An action whose components for
//! the pending decision equal the scripted ones bit for bit executes the
//! pipeline's own decision (the f32 encoding of a plan rounds it by about
//! 1e-9 m; other actions are decoded): an episode under the scripted action
//! *is* `tightpack eval --policy v1` on the same seed, decision for decision
//! (tested on the default 9-object task at low and high noise).
//!
//! Observation: `depth` (2 channels: B_init, B_goal; the channel of the
//! camera the pending decision was made on shows that capture, the other
//! the last capture of its camera: the pipeline's own, or the one taken
//! with the arm out of view at the reset), `proprio`, `object_dims`,
//! `target_slot` (the next slot not placed), `task`, and
//! - `decision` (6): one-hot of the pending kind (pick, topple, placement,
//!   correction), then for a correction 1 for a pull (0 for a tilt push) and
//!   its detected error (rad for a tilt, Hausdorff distance in m for a
//!   pull); all zero after the last step;
//! - `candidates` ([`MAX_CANDIDATES`] × 5, row-major): at a pick decision,
//!   per ranked candidate its estimated top-face centre (x, y, z, world, m),
//!   1 if it shows the slot's face, 1 for a row in use; zero rows after the
//!   last candidate and at other decisions.
//!
//! Reward terms: slot_progress, success, damage, drop, failure, time
//! (−0.01 per step). Terminated on success or when the pipeline is done or
//! gives up, as `tightpack eval` ends a run (damage, drops and objects
//! leaving both bins are reward terms only); truncated when the pipeline has
//! used eval's budget of `pipeline_steps_per_object` × count pipeline steps
//! (6 by default), or at `max_episode_steps` (by default
//! [`STEPS_PER_OBJECT`] × count: every pipeline step has at most one pick and
//! one topple or placement decision, and FINECORRECTION at most 4
//! corrections per object).
//!
//! `PackPrimitive-v0` (one primitive of the policy's free choice per step,
//! its scripted action V1's choice re-made one primitive at a time) is
//! gone: its scripted action filled 17.7 % fewer slots than V1 (low noise,
//! 50 piles), since V1 decides within a step what v0 had to decide before
//! it.

use tightpack_env::config::CellConfig;
use tightpack_env::{TpError, TpResult};

use super::decision::{DecisionAgent, DecisionStep};
use super::options::{vector_field, EnvOptions};
use super::reward::reward_range;
use super::sim_env::{info_keys, obs_fields, SimEnvCore};
use super::{EnvSpec, FieldBuf, GymEnv, StepResult};
use crate::cell::{CameraId, Capture, Cell};
use crate::correction::CorrectionKind;
use crate::noise::NoiseLevel;
use crate::pipeline::{
    Choice, DecisionKind, DecisionPoints, PackingTask, Pending, PipelineVersion, ScriptedPipeline,
};
pub use crate::primitives::PlaceParams;
use crate::primitives::{PlacementPlan, PLACE_ACTION_LEN, PLACE_ACTION_NAMES};
use crate::topple::ToppleParams;

/// The registered id.
pub const ID: &str = "tightpack/PackPrimitive-v1";

/// The decision kinds, in the `decision` observation's order.
pub const DECISIONS: [&str; 4] = ["pick", "topple", "placement", "correction"];

/// This id's statistics after the base ones: the decision the step acted
/// on (index into [`DECISIONS`]; -1 for none), whether it was the
/// pipeline's own, an object was placed, topples and corrections executed,
/// pipeline steps begun, the planar push length the placements commanded
/// (m).
pub const EXTRA_STATS: [&str; 7] = [
    "decision",
    "own_decision",
    "placed",
    "topples",
    "corrections",
    "pipeline_steps",
    "push_m",
];

/// Components of the action.
pub const ACTION_LEN: usize = 17;
/// Index of `candidate`.
pub const CANDIDATE: usize = 0;
/// The placement parameters' components ([`PlaceParams::from_action`]).
pub const PLACE_RANGE: std::ops::Range<usize> = 1..1 + PLACE_ACTION_LEN;
/// Index of `topple_eps`.
pub const TOPPLE_EPS: usize = 12;
/// Index of `correct_x` (`correct_y`, `correct_yaw`, `correct_stop`
/// follow).
pub const CORRECT: usize = 13;
/// Bound of the correction residual (m) and of its yaw (rad).
pub const CORRECT_BOUNDS: [f64; 2] = [0.01, 0.2];
/// GETOFFSET's ε at `topple_eps` = 0 (m), the paper's 8 mm (Sec. VI-A).
pub const EPS_M: f64 = 0.008;
/// Rows of the `candidates` observation.
pub const MAX_CANDIDATES: usize = 8;
/// Values per row of the `candidates` observation.
pub const CANDIDATE_ROW: usize = 5;
/// Length of the `decision` observation.
pub const DECISION_LEN: usize = 6;
/// The default step limit per object (see the module docs).
pub const STEPS_PER_OBJECT: u32 = 16;

/// The action's component names, in order.
pub fn action_names() -> Vec<String> {
    let mut v = vec!["candidate".to_string()];
    v.extend(PLACE_ACTION_NAMES.map(String::from));
    v.extend(
        [
            "topple_eps",
            "correct_x",
            "correct_y",
            "correct_yaw",
            "correct_stop",
        ]
        .map(String::from),
    );
    v
}

/// The spec of `PackPrimitive-v1` under `opts`.
pub fn spec(opts: &EnvOptions, cell: &CellConfig) -> EnvSpec {
    let mut obs = obs_fields(opts, cell, &[CameraId::Init, CameraId::Goal]);
    obs.push(vector_field("decision", DECISION_LEN, -1.0, 1.0));
    obs.push(vector_field(
        "candidates",
        MAX_CANDIDATES * CANDIDATE_ROW,
        -10.0,
        10.0,
    ));
    EnvSpec {
        id: ID.into(),
        obs,
        action_low: vec![-1.0; ACTION_LEN],
        action_high: vec![1.0; ACTION_LEN],
        action_names: action_names(),
        info_keys: info_keys(&[], &EXTRA_STATS),
        max_episode_steps: opts
            .max_episode_steps
            .unwrap_or(STEPS_PER_OBJECT * opts.scenario.count.max(1) as u32),
        render_shape: SimEnvCore::render_shape(),
        step_period_s: 0.0,
        reward_range: reward_range(
            opts.scenario.num_objects(),
            super::sim_env::TIME_PENALTY,
            0.0,
            0.0,
        ),
    }
}

/// Candidate index `⌊(t+1)/2 · k⌋` (clamped) of `k` candidates.
pub fn candidate_index(t: f32, k: usize) -> usize {
    let x = ((t as f64 + 1.0) / 2.0 * k as f64).floor();
    (x.max(0.0) as usize).min(k.saturating_sub(1))
}

/// The `candidate` value that selects candidate `i` of `k` (its bin's
/// centre).
pub fn candidate_value(i: usize, k: usize) -> f32 {
    ((2.0 * (i as f64 + 0.5) / k.max(1) as f64) - 1.0) as f32
}

/// The candidates of a pick decision the action chooses from: the first
/// [`MAX_CANDIDATES`] (those the observation lists).
pub fn listed(p: &crate::pipeline::PendingPick) -> usize {
    p.candidates.len().min(MAX_CANDIDATES)
}

/// The components of the action the decision `kind` reads.
pub fn components(kind: DecisionKind) -> std::ops::Range<usize> {
    match kind {
        DecisionKind::Pick => CANDIDATE..CANDIDATE + 1,
        DecisionKind::Placement => PLACE_RANGE,
        DecisionKind::Topple => TOPPLE_EPS..TOPPLE_EPS + 1,
        DecisionKind::Correction => CORRECT..CORRECT + 4,
    }
}

/// The scripted pipeline inside `PackPrimitive-v1` for an episode of `task`
/// with `seed`: V1 with the paper's settings under `noise`, reset.
pub fn pipeline_for(task: &PackingTask, noise: NoiseLevel, seed: u64) -> ScriptedPipeline {
    super::sim_env::scripted_pipeline(PipelineVersion::V1, task, noise, seed)
}

/// The pipeline's own pending decision, encoded (see the module docs):
/// candidate 0 of those listed, the placement plan, the pipeline's ε (the
/// paper's 8 mm, the pipelines' default, is 0), the correction unchanged
/// and not stopped.
fn encode(p: &Pending, task: &PackingTask, a: &mut [f32]) {
    match p {
        Pending::Pick(p) => a[CANDIDATE] = candidate_value(0, listed(p)),
        Pending::Topple(_) => {
            let eps_m = ToppleParams::default().eps_m;
            a[TOPPLE_EPS] = ((eps_m / EPS_M - 1.0) / 0.75) as f32;
        }
        Pending::Placement(p) => p.params(task).to_action(&mut a[PLACE_RANGE]),
        Pending::Correction(_) => a[CORRECT + 3] = -1.0,
    }
}

/// The policy state of one `PackPrimitive-v1` episode on any cell (the
/// simulator's in training, the hardware cell in deployment): V1 stopped at
/// every decision ([`DecisionAgent`]) and the pending decision's encoding
/// (the scripted action).
pub struct PrimitiveAgent {
    inner: DecisionAgent,
    topple: ToppleParams,
}

impl PrimitiveAgent {
    /// The agent of an episode of `task` with `seed` under `noise`
    /// ([`pipeline_for`]), with a budget of `steps_per_object` pipeline
    /// steps per object (eval's is 6); [`Self::start`] runs it to its first
    /// decision.
    pub fn new(task: &PackingTask, noise: NoiseLevel, seed: u64, steps_per_object: usize) -> Self {
        let pipe = pipeline_for(task, noise, seed);
        let topple = pipe.params().topple;
        Self {
            inner: DecisionAgent::new(
                pipe,
                DecisionPoints::ALL,
                task,
                steps_per_object,
                ACTION_LEN,
                encode,
            ),
            topple,
        }
    }

    /// The pipeline.
    pub fn pipeline(&self) -> &ScriptedPipeline {
        self.inner.pipeline()
    }

    /// The decision the episode waits at, if any.
    pub fn pending(&self) -> Option<&Pending> {
        self.inner.pending()
    }

    /// Whether the pipeline is inside one of its steps: a decision after
    /// the pick decision is pending (a topple, a placement or a correction;
    /// a pick decision starts a step).
    pub fn mid_step(&self) -> bool {
        self.pending()
            .is_some_and(|p| p.kind() != DecisionKind::Pick)
    }

    /// The pending decision's capture and its camera.
    pub fn pending_capture(&self) -> Option<(CameraId, &Capture)> {
        self.pending()
            .and_then(Pending::capture)
            .map(|c| (c.camera, c))
    }

    /// Write the scripted action (the pending decision's encoding; zeros
    /// when nothing is pending). Always true.
    pub fn scripted_action(&self, out: &mut [f32]) -> bool {
        self.inner.scripted_action(out)
    }

    /// Run the pipeline from the start of the episode to its first decision
    /// (or the end of the run).
    pub fn start(&mut self, cell: &mut dyn Cell, task: &PackingTask) -> DecisionStep {
        self.inner.start(cell, task)
    }

    /// The choice a validated action makes at the pending decision, and
    /// whether it is the pipeline's own (the decision's components equal
    /// the scripted action's bit for bit).
    pub fn choice(&self, action: &[f32]) -> (Choice, bool) {
        let (Some(p), Some(s)) = (self.pending(), self.inner.scripted()) else {
            return (Choice::Own, true);
        };
        let r = components(p.kind());
        if s[r.clone()]
            .iter()
            .zip(&action[r])
            .all(|(a, b)| a.to_bits() == b.to_bits())
        {
            return (Choice::Own, true);
        }
        let c = match p {
            Pending::Pick(p) => Choice::Pick(candidate_index(action[CANDIDATE], listed(p))),
            Pending::Topple(_) => Choice::Topple(ToppleParams {
                eps_m: EPS_M * (1.0 + 0.75 * action[TOPPLE_EPS] as f64),
                ..self.topple
            }),
            Pending::Placement(_) => Choice::Placement(PlacementPlan::Params(
                PlaceParams::from_action(&action[PLACE_RANGE]),
            )),
            Pending::Correction(_) => Choice::Correction {
                shift_m: [
                    CORRECT_BOUNDS[0] * action[CORRECT] as f64,
                    CORRECT_BOUNDS[0] * action[CORRECT + 1] as f64,
                ],
                yaw_rad: CORRECT_BOUNDS[1] * action[CORRECT + 2] as f64,
                stop: action[CORRECT + 3] > 0.0,
            },
        };
        (c, false)
    }

    /// One step: the pending decision decided by `action` (a validated
    /// action of [`ACTION_LEN`] components; bit for bit the scripted action:
    /// the pipeline's own decision), then the pipeline on to its next
    /// decision or the end of the run.
    pub fn step(
        &mut self,
        cell: &mut dyn Cell,
        task: &PackingTask,
        action: &[f32],
    ) -> PrimitiveStep {
        let decision = self.pending().map(Pending::kind);
        let (choice, own) = self.choice(action);
        let inner = self.inner.step(cell, task, choice);
        PrimitiveStep {
            decision,
            own,
            inner,
            pipeline_steps: self.inner.pipeline_steps(),
        }
    }

    /// Write the `decision` and `candidates` fields, the last two of the
    /// spec's observation ([`spec`]), of the pending decision.
    pub fn write_decision_fields(&self, task: &PackingTask, out: &mut [FieldBuf<'_>]) {
        let n = out.len();
        if n < 2 {
            return;
        }
        let (head, tail) = out.split_at_mut(n - 1);
        if let (Some(d), Some(c)) = (head[n - 2].as_f32_mut(), tail[0].as_f32_mut()) {
            self.write_decision(task, d, c);
        }
    }

    /// Write the `decision` and `candidates` observations of the pending
    /// decision ([`DECISION_LEN`] and [`MAX_CANDIDATES`] × [`CANDIDATE_ROW`]
    /// values; zeros with nothing pending).
    pub fn write_decision(&self, task: &PackingTask, decision: &mut [f32], candidates: &mut [f32]) {
        decision.fill(0.0);
        candidates.fill(0.0);
        let Some(p) = self.pending() else {
            return;
        };
        decision[p.kind().index()] = 1.0;
        match p {
            Pending::Correction(c) => {
                decision[4] = (c.action.kind == CorrectionKind::Pull) as u8 as f32;
                decision[5] = c.action.error as f32;
            }
            Pending::Pick(p) => {
                let face = task.target_face();
                for (row, e) in candidates
                    .chunks_exact_mut(CANDIDATE_ROW)
                    .zip(&p.candidates)
                {
                    let t = e.top_center_m;
                    row.copy_from_slice(&[
                        t.x as f32,
                        t.y as f32,
                        t.z as f32,
                        (e.face_up == face) as u8 as f32,
                        1.0,
                    ]);
                }
            }
            _ => {}
        }
    }
}

/// What one `PackPrimitive-v1` step did ([`PrimitiveAgent::step`]).
#[derive(Debug, Clone, PartialEq)]
pub struct PrimitiveStep {
    /// The decision the action decided (none after the end).
    pub decision: Option<DecisionKind>,
    /// The decision was the pipeline's own.
    pub own: bool,
    /// What the pipeline did up to the next decision.
    pub inner: DecisionStep,
    /// Pipeline steps begun in the episode so far.
    pub pipeline_steps: usize,
}

impl PrimitiveStep {
    /// The id's statistics ([`EXTRA_STATS`]).
    pub fn stats(&self) -> [f64; 7] {
        [
            self.decision.map_or(-1.0, |k| k.index() as f64),
            self.own as u8 as f64,
            self.inner.placed.is_some() as u8 as f64,
            self.inner.topples as f64,
            self.inner.corrections as f64,
            self.inner.attempts as f64,
            self.inner.push_m,
        ]
    }
}

/// One `PackPrimitive-v1` environment.
pub struct PackPrimitive {
    core: SimEnvCore,
    agent: Option<PrimitiveAgent>,
    stats: [f64; 7],
}

impl PackPrimitive {
    /// Build from validated options.
    pub fn new(opts: EnvOptions) -> TpResult<Self> {
        let cell = opts.cell_config()?;
        let spec = spec(&opts, &cell);
        Ok(Self {
            core: SimEnvCore::new(spec, opts, cell, &[CameraId::Init, CameraId::Goal])?,
            agent: None,
            stats: [0.0; 7],
        })
    }

    /// The observation after a step: the pending decision's capture in its
    /// camera's channel, the other keeps its last capture.
    fn observe(&mut self) {
        let given = self.agent.as_ref().and_then(|a| a.pending_capture());
        self.core.observe(given);
    }
}

impl GymEnv for PackPrimitive {
    fn spec(&self) -> &EnvSpec {
        &self.core.spec
    }

    fn reset(&mut self, seed: u64) -> TpResult<()> {
        self.core.reset_unobserved(seed)?;
        let noise = self.core.opts.noise;
        let per_object = self.core.opts.pipeline_steps_per_object;
        // both channels first (rendered with the arm out of view, on the
        // observation's own noise stream: the pipeline's captures are
        // unchanged), then the first decision's capture over its channel
        self.core.observe(None);
        let (sim, task) = self.core.parts()?;
        let mut agent = PrimitiveAgent::new(task, noise, seed, per_object);
        let first = agent.start(sim, task);
        self.agent = Some(agent);
        // the first step's rewards count from the first decision
        self.core.rebase();
        self.stats = [0.0; 7];
        self.stats[0] = -1.0;
        self.stats[5] = first.attempts as f64;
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
        // the pipeline's record: a placement fills a slot, a re-pick from
        // the goal bin empties one again
        self.core.sync_placed(agent.pipeline().filled_slots());
        self.stats = out.stats();
        // success is judged where V1's step ends, not between its decisions
        // (after the last placement its corrections are still to come)
        let mid_step = agent.mid_step();
        self.core.set_mid_step(mid_step);
        let r = self
            .core
            .finish_step(&[], out.inner.done, out.inner.out_of_budget);
        self.observe();
        Ok(r)
    }

    fn write_obs(&self, out: &mut [FieldBuf<'_>]) {
        self.core.write_obs_for(out, self.core.next_slot());
        if let (Some(agent), Some(task)) = (&self.agent, self.core.task.as_ref()) {
            agent.write_decision_fields(task, out);
        }
    }

    fn write_info(&self, out: &mut [f64]) {
        self.core.write_info(out, &self.stats);
    }

    fn render_rgb(&self, out: &mut [u8]) {
        self.core.render_rgb(out);
    }

    /// The pipeline's own pending decision, encoded (see the module docs).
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

    #[test]
    fn candidate_encoding_round_trips() {
        assert_eq!(candidate_index(-1.0, 3), 0);
        assert_eq!(candidate_index(1.0, 3), 2);
        assert_eq!(candidate_index(0.0, 3), 1);
        assert_eq!(candidate_index(0.5, 0), 0);
        for k in 1..9 {
            for i in 0..k {
                assert_eq!(candidate_index(candidate_value(i, k), k), i);
            }
        }
        let names = action_names();
        assert_eq!(names.len(), ACTION_LEN);
        assert_eq!(names[TOPPLE_EPS], "topple_eps");
        assert_eq!(names[CORRECT], "correct_x");
        assert_eq!(names[PLACE_RANGE.end - 1], "yaw_correction");
        // ε at 0 is the paper's, exactly
        assert_eq!(EPS_M * (1.0 + 0.75 * 0.0f32 as f64), 0.008);
    }

    /// Every step ends at a decision of V1: the observation names it, the
    /// scripted action encodes the pipeline's own choice, and a pick
    /// decision lists its ranked candidates.
    #[test]
    fn every_step_is_one_of_v1s_decisions() {
        let mut env = make_env(ID, r#"{"scenario": {"count": 3}, "image_size": 16}"#).unwrap();
        env.reset(0).unwrap();
        let spec = env.spec().clone();
        let keys = spec.info_keys.clone();
        let at = |k: &str| keys.iter().position(|x| x == k).unwrap();
        let mut info = vec![0.0; keys.len()];
        let mut seen = [0usize; 4];
        let mut placed = 0.0;
        for _ in 0..spec.max_episode_steps {
            let mut bytes: Vec<Vec<u8>> = spec.obs.iter().map(|f| vec![0; f.len()]).collect();
            let mut bufs: Vec<Vec<f32>> = spec.obs.iter().map(|f| vec![0.0; f.len()]).collect();
            {
                let mut fb: Vec<FieldBuf<'_>> = spec
                    .obs
                    .iter()
                    .zip(bytes.iter_mut().zip(bufs.iter_mut()))
                    .map(|(f, (u, x))| match f.dtype {
                        crate::gym::Dtype::U8 => FieldBuf::U8(u),
                        crate::gym::Dtype::F32 => FieldBuf::F32(x),
                    })
                    .collect();
                env.write_obs(&mut fb);
            }
            let d = &bufs[bufs.len() - 2];
            let kind = (0..4).find(|&k| d[k] == 1.0).expect("a pending decision");
            assert_eq!(d[..4].iter().sum::<f32>(), 1.0, "{d:?}");
            seen[kind] += 1;
            let c = &bufs[bufs.len() - 1];
            if kind == 0 {
                assert_eq!(c[4], 1.0, "the first candidate is listed");
            } else {
                assert!(c.iter().all(|v| *v == 0.0));
            }
            let mut a = [0.0f32; ACTION_LEN];
            assert!(env.baseline_action(&mut a));
            let r = env.step(&a).unwrap();
            env.write_info(&mut info);
            assert_eq!(info[at("own_decision")], 1.0);
            assert_eq!(info[at("decision")], kind as f64);
            placed += info[at("placed")];
            if r.terminated || r.truncated {
                break;
            }
        }
        assert_eq!(placed, 3.0, "{info:?} {seen:?}");
        assert!(seen[0] >= 3 && seen[2] >= 3, "{seen:?}");
        assert_eq!(info[at("episode/final")], 1.0);
    }
}
