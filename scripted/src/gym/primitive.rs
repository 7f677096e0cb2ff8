//! `tightpack/PackPrimitive-v0`: each step chooses one of the paper's
//! primitives and sets its continuous parameters; the primitive runs on the
//! [`SimCell`](crate::sim_cell::SimCell) through the scripted crate's
//! functions, from sensor data only.
//!
//! | primitive | what runs |
//! |---|---|
//! | 0 `pick_place` | sense B_init (segmentation, cuboid pose estimation, Sec. IV-A), pick a candidate showing the slot's face ([`primitives::pick`]), post-pick pose check ([`primitives::check_held`], Sec. IV-B), carry, and place with the placement parameters ([`primitives::place`] with [`PlacementPlan::Params`], as in `PackPlace-v0`) into the next slot; held by another face after all, the object is toppled as by `topple` (as V1 does) |
//! | 1 `topple` | sense B_init, pick a candidate showing another face, TOPPLE it (Alg. 1, [`primitives::plan_topple_on`] and [`primitives::execute_topple`], as the pipeline does) with the given GETOFFSET ε |
//! | 2 `push` | FINECORRECTION's tilt push (Alg. 4 lines 5-9, [`fine_correction_step_goals`], [`primitives::correct`]) on a placed object, plus a residual on the push |
//! | 3 `pull` | FINECORRECTION's pull (lines 10-13) on a placed object, plus a residual on the drag and its yaw |
//!
//! ## Action encoding
//! gymnasium's natural space here is `Dict(Discrete(4), Box(...))`, which
//! stable-baselines3 cannot train on (its algorithms take one `Box`,
//! `Discrete`, `MultiDiscrete` or `MultiBinary` action space). The action is
//! therefore one `Box` in [-1, 1]^20: components 0-3 are scores, the
//! primitive is their argmax (the first on ties); the other components are
//! continuous parameters, each used by the primitive(s) it names. A Gaussian
//! policy (PPO, SAC) learns the scores like any other output, and the
//! parameters stay continuous — a `MultiDiscrete` encoding would have to
//! discretize them.
//!
//! | index | name | used by | meaning |
//! |---|---|---|---|
//! | 0-3 | `score_pick_place`, `score_topple`, `score_push`, `score_pull` | — | the primitive is the argmax |
//! | 4 | `target` | all | which candidate: index ⌊(t+1)/2 · k⌋ of the k candidates (B_init objects by descending height; placed slots in placement order) |
//! | 5-15 | `high_offset_x` … `yaw_correction` | pick_place | the placement as in `PackPlace-v0`: TIGHTPUSHPLACE's two push stages and a yaw correction ([`PlaceParams::from_action`]) |
//! | 16 | `topple_eps` | topple | GETOFFSET's ε = 8 mm · (1 + 0.75 t): 2..14 mm |
//! | 17, 18 | `correct_x`, `correct_y` | push, pull | added to FINECORRECTION's planar motion, ±1 cm, world frame |
//! | 19 | `correct_yaw` | pull | added to the pull's yaw turn, ±0.2 rad |
//!
//! A primitive with nothing to act on (no candidate, FINECORRECTION finding
//! no error of its kind on the chosen slot) does nothing and costs the
//! `no_op` term. The scripted baseline in this space
//! ([`GymEnv::baseline_action`], `--policy scripted-v1`) follows V1: correct
//! a placed object FINECORRECTION finds wrong (at most 4 times per object),
//! else pick and place an object showing the slot's face with
//! TIGHTPUSHPLACE's plan on the B_goal observation
//! ([`PlaceParams::tight_push_place`]), else topple the highest object.
//! It is V1's choice re-made in this action space, not V1 itself: the
//! pipeline decides within a step (e.g. a wrong face seen only after the
//! pick is toppled right away, the placement planned on a snapshot taken
//! with the object held), which one primitive per step cannot express.
//!
//! Observation: `depth` (2 channels: B_init, B_goal, arm out of view),
//! `proprio`, `object_dims`, `target_slot` (the next slot not placed),
//! `task`. Reward terms: slot_progress, success, damage, drop, failure, time
//! (−0.01), no_op (−0.2). Terminated on success (damage, drops and objects
//! leaving both bins are reward terms only); truncated after
//! `10 × count` steps by default: `tightpack eval`'s budget of `6 × count`
//! pipeline steps plus FINECORRECTION's 4 corrections per slot (Sec. VI-E),
//! each of which is a step of its own here (at `4 × count` the scripted
//! action ran out of steps in most 9-bar episodes).

use nalgebra::Vector3;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use tightpack_env::config::CellConfig;
use tightpack_env::seeds::{self, Stream};
use tightpack_env::{TpError, TpResult};

use super::common::{reward_range, EnvOptions};
use super::sim_env::{info_keys, obs_fields, SimEnvCore};
use super::{EnvSpec, FieldBuf, GymEnv, StepResult};
use crate::cell::{CameraId, Capture, Cell, CellError};
use crate::correction::{fine_correction_step_goals, CorrectionAction, CorrectionKind, SlotGoal};
use crate::noise::NoiseModel;
use crate::perception::{
    estimate_cuboid_pose, face_up, select_pick_point, CuboidEstimate, OrganizedCloud,
    PickPointParams,
};
use crate::pick::{segments_of, wrap_pi, yaw_of};
use crate::pipeline::{PackingTask, PipelineParams};
pub use crate::primitives::PlaceParams;
use crate::primitives::{
    self, HeldCheck, PickOutcome, PlaceOutcome, PlacementPlan, Residual, PLACE_ACTION_LEN,
    PLACE_ACTION_NAMES,
};
use crate::topple::ToppleParams;

/// The registered id.
pub const ID: &str = "tightpack/PackPrimitive-v0";

/// The primitives, in score order. Every one runs the shared functions of
/// [`crate::primitives`], the same the scripted pipelines run.
pub const PRIMITIVES: [&str; 4] = ["pick_place", "topple", "push", "pull"];

/// This id's reward terms after the base ones.
pub const EXTRA_TERMS: [&str; 1] = ["reward/no_op"];
/// This id's statistics after the base ones: the primitive chosen (index
/// into [`PRIMITIVES`]), whether it acted, whether it placed an object, the
/// planar push length its placement commanded (m).
pub const EXTRA_STATS: [&str; 4] = ["primitive", "acted", "placed", "push_m"];

/// Penalty of a primitive with nothing to act on.
pub const NO_OP_PENALTY: f64 = -0.2;
/// Bound of the correction residual (m) and of its yaw (rad).
pub const CORRECT_BOUNDS: [f64; 2] = [0.01, 0.2];
/// Corrections per placed object the scripted baseline allows (Sec. VI-E).
pub const BASELINE_CORRECTIONS: usize = 4;

/// Components of the action.
pub const ACTION_LEN: usize = 20;

/// The placement parameters' components in the action
/// ([`PlaceParams::from_action`]).
pub const PLACE_RANGE: std::ops::Range<usize> = 5..5 + PLACE_ACTION_LEN;
/// Index of `topple_eps`.
pub const TOPPLE_EPS: usize = 16;
/// Index of `correct_x` (`correct_y`, `correct_yaw` follow).
pub const CORRECT: usize = 17;

/// The action's component names, in order.
pub fn action_names() -> Vec<String> {
    let mut v: Vec<String> = [
        "score_pick_place",
        "score_topple",
        "score_push",
        "score_pull",
        "target",
    ]
    .map(String::from)
    .to_vec();
    v.extend(PLACE_ACTION_NAMES.map(String::from));
    v.extend(["topple_eps", "correct_x", "correct_y", "correct_yaw"].map(String::from));
    v
}

/// The default step limit per object (see the module docs).
pub const STEPS_PER_OBJECT: u32 = 10;

/// The spec of `PackPrimitive-v0` under `opts`.
pub fn spec(opts: &EnvOptions, cell: &CellConfig) -> EnvSpec {
    EnvSpec {
        id: ID.into(),
        obs: obs_fields(opts, cell, &[CameraId::Init, CameraId::Goal]),
        action_low: vec![-1.0; ACTION_LEN],
        action_high: vec![1.0; ACTION_LEN],
        action_names: action_names(),
        info_keys: info_keys(&EXTRA_TERMS, &EXTRA_STATS),
        max_episode_steps: opts
            .max_episode_steps
            .unwrap_or(STEPS_PER_OBJECT * opts.scenario.count.max(1) as u32),
        render_shape: SimEnvCore::render_shape(),
        step_period_s: 0.0,
        reward_range: reward_range(
            opts.scenario.num_objects(),
            super::sim_env::TIME_PENALTY,
            NO_OP_PENALTY,
            0.0,
        ),
    }
}

/// The primitive a validated action chooses (argmax of the scores, the
/// first on ties).
pub fn chosen_primitive(a: &[f32]) -> usize {
    let mut best = 0;
    for k in 1..PRIMITIVES.len() {
        if a[k] > a[best] {
            best = k;
        }
    }
    best
}

/// Candidate index `⌊(t+1)/2 · k⌋` (clamped) of `k` candidates.
pub fn candidate_index(t: f32, k: usize) -> usize {
    let x = ((t as f64 + 1.0) / 2.0 * k as f64).floor();
    (x.max(0.0) as usize).min(k.saturating_sub(1))
}

/// The `target` value that selects candidate `i` of `k` (its bin's centre).
pub fn candidate_value(i: usize, k: usize) -> f32 {
    ((2.0 * (i as f64 + 0.5) / k.max(1) as f64) - 1.0) as f32
}

/// What a primitive did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Effect {
    /// Nothing to act on.
    NoOp,
    /// It moved the arm (toppled, pushed, failed a pick, dropped back).
    Acted,
    /// It placed an object into slot `.0`.
    Placed(usize),
}

/// Sensed B_init: the estimates a top-down pick can reach, split by whether
/// the target face is the upper one (tilted or not: the post-pick check
/// decides whether a tilted one is placed).
struct InitView {
    oc: OrganizedCloud,
    valid: Vec<CuboidEstimate>,
    other: Vec<CuboidEstimate>,
}

fn sense_init(
    cap: &Capture,
    task: &PackingTask,
    pp: &PipelineParams,
    noise: Option<&mut NoiseModel>,
) -> InitView {
    let (region, floor) = PackingTask::bin_region(&task.init_bin, 0.0);
    let oc = OrganizedCloud::from_capture(cap);
    let segs = segments_of(cap, &oc, floor, region, pp.min_segment_pixels);
    let target_face = task.target_face();
    let (mut valid, mut other) = (Vec::new(), Vec::new());
    let mut noise = noise;
    for seg in &segs {
        let Ok(mut est) = estimate_cuboid_pose(&oc, seg, &task.size_m, &pp.pose) else {
            continue;
        };
        if let Some(n) = noise.as_deref_mut() {
            perturb(n, &mut est);
        }
        if est.top_normal.z.clamp(-1.0, 1.0).acos() > task.align_tolerance_rad {
            continue;
        }
        if est.face_up == target_face {
            valid.push(est);
        } else {
            other.push(est);
        }
    }
    InitView { oc, valid, other }
}

/// The pipeline's perception noise on an estimate (Sec. VI-E).
fn perturb(noise: &mut NoiseModel, est: &mut CuboidEstimate) {
    if noise.level() == crate::noise::NoiseLevel::None {
        return;
    }
    let old = est.pose;
    est.pose = noise.perturb_pose(&old);
    let delta = est.pose * old.inverse();
    est.top_center_m = delta * est.top_center_m;
    est.top_normal = delta.rotation * est.top_normal;
}

/// The correction FINECORRECTION finds for one placed slot, if any.
fn correction_for(
    cap: &Capture,
    task: &PackingTask,
    slot: usize,
    pp: &PipelineParams,
) -> Option<CorrectionAction> {
    let s = &task.target.slots[slot];
    let goal = [SlotGoal {
        pose: s.pose,
        size_m: s.size_m,
    }];
    fine_correction_step_goals(&cap.cloud, &goal, &task.target.bin_pose, &pp.correction)
}

/// What one `PackPrimitive-v0` step did ([`PrimitiveAgent::step`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PrimitiveStep {
    /// The primitive chosen (index into [`PRIMITIVES`]).
    pub primitive: usize,
    /// What it did.
    pub did: Effect,
    /// Planar push length of the placement it made (m; 0 without one).
    pub push_m: f64,
}

impl PrimitiveStep {
    /// The id's statistics ([`EXTRA_STATS`]): the primitive, whether it
    /// acted, whether it placed an object, its placement's push length.
    pub fn stats(&self) -> [f64; 4] {
        [
            self.primitive as f64,
            (self.did != Effect::NoOp) as u8 as f64,
            matches!(self.did, Effect::Placed(_)) as u8 as f64,
            self.push_m,
        ]
    }

    /// The `reward/no_op` term.
    pub fn no_op_reward(&self) -> f64 {
        if self.did == Effect::NoOp {
            NO_OP_PENALTY
        } else {
            0.0
        }
    }
}

/// One `PackPrimitive-v0` environment.
pub struct PackPrimitive {
    core: SimEnvCore,
    agent: Option<PrimitiveAgent>,
    baseline_rng: ChaCha8Rng,
    stats: [f64; 4],
}

impl PackPrimitive {
    /// Build from validated options.
    pub fn new(opts: EnvOptions) -> TpResult<Self> {
        let cell = opts.cell_config()?;
        let spec = spec(&opts, &cell);
        Ok(Self {
            core: SimEnvCore::new(spec, opts, cell, &[CameraId::Init, CameraId::Goal])?,
            agent: None,
            baseline_rng: ChaCha8Rng::seed_from_u64(2),
            stats: [0.0; 4],
        })
    }
}

/// The state of the primitives over one episode (what `PackPrimitive-v0`
/// runs on the simulator in training and `tightpack deploy` on the cell):
/// the pipeline's parameters, the perception noise stream, the placement
/// order, the corrections per slot and where cup topples were tried. It
/// sees the cell only through the [`Cell`] contract.
pub struct PrimitiveAgent {
    params: PipelineParams,
    noise: NoiseModel,
    /// Slots in placement order.
    order: Vec<usize>,
    /// Corrections per slot (the baseline's budget).
    corrections: Vec<usize>,
    /// Where cup topples were tried (sensed positions).
    topple_history: Vec<Vector3<f64>>,
    /// Push length of the current step's placement (m).
    push_m: f64,
    /// Push length of all placements so far (m).
    push_total_m: f64,
}

impl PrimitiveAgent {
    /// A fresh episode of `task` with `seed` under `noise`.
    pub fn new(task: &PackingTask, noise: crate::noise::NoiseLevel, seed: u64) -> Self {
        Self {
            params: PipelineParams::paper(task, noise),
            noise: NoiseModel::new(noise, seed),
            order: Vec::new(),
            corrections: vec![0; task.target.slots.len()],
            topple_history: Vec::new(),
            push_m: 0.0,
            push_total_m: 0.0,
        }
    }

    /// Planar push length the placements so far commanded, summed (m).
    pub fn push_distance_m(&self) -> f64 {
        self.push_total_m
    }

    /// Slots placed, in placement order.
    pub fn order(&self) -> &[usize] {
        &self.order
    }

    /// Run the primitive a validated action chooses on `cell`; `next` is the
    /// next slot not placed. A motion timeout or an unreachable pose is a
    /// primitive that acted and failed (the vacuum is released so the next
    /// step starts clean); other cell errors (faults) are returned.
    pub fn step(
        &mut self,
        cell: &mut dyn Cell,
        task: &PackingTask,
        next: Option<usize>,
        action: &[f32],
    ) -> Result<PrimitiveStep, CellError> {
        let prim = chosen_primitive(action);
        self.push_m = 0.0;
        let did = match self.run(cell, task, next, prim, action) {
            Ok(d) => d,
            Err(CellError::MotionTimeout { .. }) | Err(CellError::Unreachable(_)) => {
                let _ = cell.suction(false);
                Effect::Acted
            }
            Err(e) => return Err(e),
        };
        if let Effect::Placed(j) = did {
            self.order.push(j);
            self.push_total_m += self.push_m;
        }
        Ok(PrimitiveStep {
            primitive: prim,
            did,
            // reset above, set only where a placement placed the object
            push_m: self.push_m,
        })
    }

    /// V1's decision in this action space (see the module docs) on
    /// captures of B_goal and (asked for only when no correction is due) of
    /// B_init, taken with the arm out of view; `slot` the next slot not
    /// placed, `noise_m` the noise bound of ADAPTIVEPUSH's expansion. False
    /// when `init` has no capture.
    pub fn baseline(
        &self,
        goal: &Capture,
        init: impl FnOnce() -> Option<Capture>,
        task: &PackingTask,
        slot: Option<usize>,
        noise_m: f64,
        out: &mut [f32],
    ) -> bool {
        let pp = &self.params;
        out.fill(0.0);
        let choose = |out: &mut [f32], prim: usize, i: usize, k: usize| {
            for (j, s) in out[..4].iter_mut().enumerate() {
                *s = if j == prim { 1.0 } else { -1.0 };
            }
            out[4] = candidate_value(i, k);
        };
        for (i, &s) in self.order.iter().enumerate() {
            if self.corrections[s] >= BASELINE_CORRECTIONS {
                continue;
            }
            if let Some(a) = correction_for(goal, task, s, pp) {
                let prim = if a.kind == CorrectionKind::Tilt { 2 } else { 3 };
                choose(out, prim, i, self.order.len());
                return true;
            }
        }
        let Some(init) = init() else {
            return false;
        };
        let view = sense_init(&init, task, pp, None);
        if !view.valid.is_empty() || view.other.is_empty() {
            choose(out, 0, 0, view.valid.len().max(1));
            if let Some(slot) = slot {
                PlaceParams::tight_push_place(goal, task, slot, noise_m)
                    .to_action(&mut out[PLACE_RANGE]);
            }
        } else {
            choose(out, 1, 0, view.other.len());
        }
        true
    }

    fn run(
        &mut self,
        cell: &mut dyn Cell,
        task: &PackingTask,
        next: Option<usize>,
        prim: usize,
        a: &[f32],
    ) -> Result<Effect, CellError> {
        let pp = self.params.clone();
        let ex = pp.exec();
        let order = self.order.clone();
        if (prim == 0 && next.is_none()) || (prim >= 2 && order.is_empty()) {
            return Ok(Effect::NoOp);
        }
        let m = pp.motion;
        primitives::go_home(cell, task, &m)?;
        match prim {
            0 | 1 => {
                let slot_i = next.unwrap_or_default();
                let cap = cell.capture(CameraId::Init)?;
                let view = sense_init(&cap, task, &pp, Some(&mut self.noise));
                let cands = if prim == 0 { &view.valid } else { &view.other };
                if cands.is_empty() {
                    return Ok(Effect::NoOp);
                }
                let est = &cands[candidate_index(a[4], cands.len())];
                if prim == 1 && tried_topples(&self.topple_history, est) >= 1 {
                    // a cup topple of this object already failed: tip it
                    // with a rigid side push instead (as the pipeline does)
                    if primitives::push_topple(cell, task, &cap, est, [0.0; 2], &ex)? {
                        self.topple_history.push(est.pose.translation.vector);
                        return Ok(Effect::Acted);
                    }
                }
                let pick_p = PickPointParams::for_cup(task.cup_radius_m);
                let Ok(pick) = select_pick_point(&view.oc, est, &pick_p) else {
                    return Ok(Effect::NoOp);
                };
                let yaw = wrap_pi(yaw_of(&est.pose));
                match primitives::pick(cell, task, &pick.position_m, yaw, [0.0; 2], &m)? {
                    PickOutcome::Sealed => {}
                    PickOutcome::Missed | PickOutcome::Refused => return Ok(Effect::Acted),
                }
                let (estimate, hcap) = match primitives::check_held(cell, task, &pp.held_check())? {
                    HeldCheck::Lost => return Ok(Effect::Acted),
                    HeldCheck::DoubleLift => {
                        primitives::set_down(cell, est.top_center_m.z, &m)?;
                        return Ok(Effect::Acted);
                    }
                    HeldCheck::Held { estimate, capture } => (estimate, capture),
                };
                let tool = cell.tool_pose();
                let estimate = estimate.map(|mut h| {
                    perturb(&mut self.noise, &mut h);
                    h
                });
                let held_pose = primitives::held_pose(estimate.as_ref(), est, &tool);
                let (face, tilt) = face_up(&task.size_m, &held_pose);
                let right = face == task.target_face()
                    && tilt <= pp.valid_face_tilt_rad.unwrap_or(task.align_tolerance_rad) + 0.15;
                // pick_place of an object the post-pick check sees on another
                // face topples it (with the action's ε), as V1 does
                if prim == 0 && right {
                    let tool_from_obj = tool.inverse() * held_pose;
                    let g = primitives::placement_geometry(&*cell, task, slot_i, &tool_from_obj);
                    let plan = PlacementPlan::Params(PlaceParams::from_action(&a[PLACE_RANGE]));
                    match primitives::place(
                        cell,
                        task,
                        &g,
                        &tool_from_obj,
                        &plan,
                        &Residual::default(),
                        &ex,
                    )? {
                        PlaceOutcome::Placed { .. } => {
                            self.push_m = plan.push_distance_m(&g);
                            Ok(Effect::Placed(slot_i))
                        }
                        PlaceOutcome::Lost => Ok(Effect::Acted),
                        PlaceOutcome::Refused => {
                            primitives::put_back(cell, task, &ex)?;
                            Ok(Effect::Acted)
                        }
                    }
                } else {
                    // TOPPLE as the pipeline runs it (the reachability-
                    // filtered plane, the arc), with the action's ε
                    let params = ToppleParams {
                        eps_m: 0.008 * (1.0 + 0.75 * a[TOPPLE_EPS] as f64),
                        ..pp.topple
                    };
                    let plan = primitives::plan_topple_on(
                        &*cell, task, &hcap, &held_pose, &tool, &params, &m,
                    );
                    let plan = match plan {
                        Ok(p) => p,
                        Err(_) => {
                            // no plane (or nothing to topple): the object
                            // lands back about where it was held
                            self.topple_history.push(held_pose.translation.vector);
                            primitives::drop_back(cell, task, &ex)?;
                            return Ok(Effect::Acted);
                        }
                    };
                    self.topple_history.push(plan.p_plane.translation.vector);
                    primitives::execute_topple(cell, task, &plan, &ex)?;
                    Ok(Effect::Acted)
                }
            }
            _ => {
                let slot = order[candidate_index(a[4], order.len())];
                let cap = cell.capture(CameraId::Goal)?;
                let Some(mut act) = correction_for(&cap, task, slot, &pp) else {
                    return Ok(Effect::NoOp);
                };
                let want = if prim == 2 {
                    CorrectionKind::Tilt
                } else {
                    CorrectionKind::Pull
                };
                if act.kind != want {
                    return Ok(Effect::NoOp);
                }
                act.push_m += Vector3::new(
                    CORRECT_BOUNDS[0] * a[CORRECT] as f64,
                    CORRECT_BOUNDS[0] * a[CORRECT + 1] as f64,
                    0.0,
                );
                if act.kind == CorrectionKind::Pull {
                    act.yaw_rad += CORRECT_BOUNDS[1] * a[CORRECT + 2] as f64;
                }
                primitives::correct(cell, task, &act, [0.0; 2], &ex)?;
                if let Some(c) = self.corrections.get_mut(slot) {
                    *c += 1;
                }
                Ok(Effect::Acted)
            }
        }
    }
}

/// Cup topples attempted near this object's position (within 4 cm).
fn tried_topples(history: &[Vector3<f64>], e: &CuboidEstimate) -> usize {
    let p = e.pose.translation.vector;
    history
        .iter()
        .filter(|q| (q.xy() - p.xy()).norm() < 0.04)
        .count()
}

impl GymEnv for PackPrimitive {
    fn spec(&self) -> &EnvSpec {
        &self.core.spec
    }

    fn reset(&mut self, seed: u64) -> TpResult<()> {
        self.core.reset(seed)?;
        let task = self.core.task.as_ref().expect("set by reset");
        self.agent = Some(PrimitiveAgent::new(task, self.core.opts.noise, seed));
        self.baseline_rng = seeds::rng(seed, Stream::PrimitiveBaseline);
        self.stats = [0.0; 4];
        Ok(())
    }

    fn step(&mut self, action: &[f32]) -> TpResult<StepResult> {
        let next = self.core.next_slot();
        let (Some(agent), Some(sim), Some(task)) = (
            self.agent.as_mut(),
            self.core.sim.as_mut(),
            self.core.task.as_ref(),
        ) else {
            return Err(TpError::Command(format!("{ID}: reset() before step()")));
        };
        let out = agent
            .step(sim, task, next, action)
            .map_err(|e| TpError::Command(format!("{ID}: {e}")))?;
        if let Effect::Placed(j) = out.did {
            self.core.set_placed(j);
        }
        self.stats = out.stats();
        Ok(self
            .core
            .end_step(&[(EXTRA_TERMS[0], out.no_op_reward())], false))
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

    /// V1's decision in this action space (see the module docs), on
    /// captures taken with the arm out of view on the baseline's own noise
    /// stream (asking does not change what later steps observe).
    fn baseline_action(&mut self, out: &mut [f32]) -> bool {
        let (Some(sim), Some(task), Some(agent)) = (&self.core.sim, &self.core.task, &self.agent)
        else {
            return false;
        };
        let goal = sim.capture_without_arm(CameraId::Goal, &mut self.baseline_rng);
        let rng = &mut self.baseline_rng;
        let init = || Some(sim.capture_without_arm(CameraId::Init, rng));
        let noise_m = self.core.opts.noise.max_translation_m();
        agent.baseline(&goal, init, task, self.core.next_slot(), noise_m, out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gym::registry::make_env;

    #[test]
    fn the_encoding_selects_primitives_and_candidates() {
        let mut a = [0.0f32; ACTION_LEN];
        assert_eq!(chosen_primitive(&a), 0, "ties go to the first");
        a[2] = 0.5;
        assert_eq!(chosen_primitive(&a), 2);
        a[3] = 0.9;
        assert_eq!(chosen_primitive(&a), 3);
        assert_eq!(candidate_index(-1.0, 3), 0);
        assert_eq!(candidate_index(1.0, 3), 2);
        assert_eq!(candidate_index(0.0, 3), 1);
        assert_eq!(candidate_index(0.5, 0), 0);
        for k in 1..6 {
            for i in 0..k {
                assert_eq!(candidate_index(candidate_value(i, k), k), i);
            }
        }
    }

    /// The scripted baseline, acting in this space, fills slots; a
    /// correction chosen with nothing placed is a no-op.
    #[test]
    fn baseline_fills_slots_and_empty_corrections_are_no_ops() {
        let mut env = make_env(ID, r#"{"scenario": {"count": 2}, "image_size": 16}"#).unwrap();
        env.reset(1).unwrap();
        let keys = env.spec().info_keys.clone();
        let at = |k: &str| keys.iter().position(|x| x == k).unwrap();
        let mut info = vec![0.0; keys.len()];
        let mut push = [0.0f32; ACTION_LEN];
        push[2] = 1.0;
        env.step(&push).unwrap();
        env.write_info(&mut info);
        assert_eq!(info[at("acted")], 0.0);
        assert_eq!(info[at("reward/no_op")], NO_OP_PENALTY);
        let mut placed = 0.0;
        for _ in 0..8 {
            let mut a = [0.0f32; ACTION_LEN];
            assert!(env.baseline_action(&mut a));
            let r = env.step(&a).unwrap();
            env.write_info(&mut info);
            placed += info[at("placed")];
            if r.terminated {
                break;
            }
        }
        assert!(placed >= 1.0, "nothing placed");
        assert!(info[at("slots_filled")] >= 1.0, "{info:?}");
    }
}
