//! One episode of a cell-based id over any [`Cell`]: the simulated cell in
//! training ([`super::sim_env::SimEnvCore`]), the emulated or the real cell
//! in deployment (`tightpack_hardware::policy_env::CellEnv`). The same code
//! observes, scores and writes the observation and the info vector for all
//! of them; only where the ground truth comes from differs.
//!
//! **One sensor path.** An observation is captured through the cell
//! ([`Cell::observe`], the arm out of view: the simulator renders the scene
//! without the tool on a stream of its own, a real cell first moves the arm
//! home) at the camera's own resolution, and resampled into the id's
//! observation camera ([`Sensor::set_from_points`]). `proprio` is what the
//! cell reports: the tool pose, whether suction is commanded, the vacuum
//! sensor (observations are taken at rest: velocity 0).
//!
//! **Ground truth** ([`Truth`]: the world behind a simulated or emulated
//! cell, and its event tally) feeds the rewards, the termination test and
//! the statistics only, never an observation. The real cell has none: its
//! ground-truth reward terms read 0, `slots_filled` / `slot_error_m` stay at
//! their initial values and `success` is never set; what it reports instead
//! is the policy's own record (placements, in the observation's `task`
//! field) and, at the end of a deployment, the paper's metrics of the final
//! goal capture.

use tightpack_env::config::CellConfig;
use tightpack_env::world::SimWorld;
use tightpack_env::{TpError, TpResult};

use super::observe::{finite, sorted_dims, tool_yaw, write_slot_progress, zero_fields, Sensor};
use super::options::EnvOptions;
use super::reward::{objects_out_of_bins, progress, Progress};
use super::sim_env::{base_terms, BASE_STATS, BASE_TERMS, EPISODE_STATS};
use super::{EnvSpec, FieldBuf, ObsLayout, StepResult};
use crate::cell::{CameraId, Capture, Cell};
use crate::pick::MotionParams;
use crate::pipeline::PackingTask;
use crate::sim_cell::CellEventCounts;

/// The ground truth behind a simulated or emulated cell.
#[derive(Clone, Copy)]
pub struct Truth<'a> {
    /// The world.
    pub world: &'a SimWorld,
    /// The world's event tally (damage contacts, objects off the cup).
    pub events: CellEventCounts,
}

/// The observation, rewards and bookkeeping of one episode (see the module
/// docs).
pub struct Episode {
    spec: EnvSpec,
    layout: ObsLayout,
    task: PackingTask,
    success_tolerance_m: f64,
    placed: Vec<bool>,
    cams: Vec<CameraId>,
    sensors: Vec<Sensor>,
    last: Vec<Option<Capture>>,
    keep_captures: bool,
    proprio: [f32; 11],
    prog: Progress,
    events: CellEventCounts,
    /// The spec's reward keys (`reward/…`), in order.
    term_keys: Vec<String>,
    terms: Vec<f64>,
    time_penalty: f64,
    stats_len: usize,
    steps: u32,
    success: bool,
    /// The policy is inside one of its steps ([`Self::set_mid_step`]).
    mid_step: bool,
    time_s: f64,
    /// Objects outside both bins after the last step (ground truth).
    out_count: usize,
    has_truth: bool,
    final_stats: [f64; EPISODE_STATS.len()],
    /// [`EPISODE_STATS`]'s length where the spec has them, else 0.
    final_len: usize,
}

/// Index of `c` in the episode's kept captures (the env ids observe
/// B_init's and B_goal's cameras; an extra goal camera has none).
fn cam_index(c: CameraId) -> usize {
    match c {
        CameraId::Init => 0,
        CameraId::Goal => 1,
        CameraId::ExtraGoal(i) => 2 + i,
    }
}

impl Episode {
    /// An episode of `task` for `spec`, whose `depth` field has one channel
    /// per camera of `cams` (cameras of `cell`, images of `opts.image_size`).
    /// `truth`: the ground truth at the start, where the cell has one.
    /// `time_penalty`: the `reward/time` term of every step.
    pub fn new(
        spec: EnvSpec,
        opts: &EnvOptions,
        cell: &CellConfig,
        cams: &[CameraId],
        task: PackingTask,
        truth: Option<Truth<'_>>,
        time_penalty: f64,
    ) -> TpResult<Self> {
        let sensors = cams
            .iter()
            .map(|c| {
                let cfg = crate::sim_cell::camera_config(cell, *c).ok_or_else(|| {
                    TpError::NotFound(format!("camera {c:?}: the cell has no such camera"))
                })?;
                Sensor::new(cfg, opts.image_size, false)
            })
            .collect::<TpResult<Vec<_>>>()?;
        let term_keys: Vec<String> = spec
            .info_keys
            .iter()
            .filter(|k| k.starts_with("reward/"))
            .cloned()
            .collect();
        // the final-state metrics, where the id reports them (not PackMotion-v0)
        let has_final = spec.info_keys.iter().any(|k| k == EPISODE_STATS[0]);
        let final_len = if has_final { EPISODE_STATS.len() } else { 0 };
        let stats_len = spec
            .info_keys
            .len()
            .saturating_sub(term_keys.len() + BASE_STATS.len() + final_len);
        let (prog, events, time_s) = match truth {
            Some(t) => (
                progress(t.world, &task.target, opts.success_tolerance_m),
                t.events,
                t.world.time_s(),
            ),
            None => (Progress::default(), CellEventCounts::default(), 0.0),
        };
        Ok(Self {
            layout: ObsLayout::resolve(&spec)?,
            spec,
            placed: vec![false; task.target.slots.len()],
            task,
            success_tolerance_m: opts.success_tolerance_m,
            cams: cams.to_vec(),
            sensors,
            last: vec![None; 2 + cell.extra_goal_bins.len()],
            keep_captures: false,
            proprio: [0.0; 11],
            prog,
            events,
            terms: vec![0.0; term_keys.len()],
            term_keys,
            time_penalty,
            stats_len,
            steps: 0,
            success: false,
            mid_step: false,
            time_s,
            out_count: truth.map_or(0, |t| objects_out_of_bins(t.world)),
            has_truth: truth.is_some(),
            final_stats: [0.0; EPISODE_STATS.len()],
            final_len,
        })
    }

    /// Keep the last observation's captures ([`Self::last_capture`]): what a
    /// deployed id's scripted baseline decides on.
    pub fn keep_captures(mut self, keep: bool) -> Self {
        self.keep_captures = keep;
        self
    }

    /// The spec.
    pub fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    /// The task as the policy knows it.
    pub fn task(&self) -> &PackingTask {
        &self.task
    }

    /// Per slot: whether the policy has placed an object into it (its own
    /// record, in the pipeline's order).
    pub fn placed(&self) -> &[bool] {
        &self.placed
    }

    /// Record a placement into slot `j`.
    pub fn set_placed(&mut self, j: usize) {
        if let Some(p) = self.placed.get_mut(j) {
            *p = true;
        }
    }

    /// Take the policy's own record of filled slots (`filled[j]`: slot `j`
    /// holds an object it placed): a slot it emptied again (a part picked
    /// back out of the goal bin, [`crate::correction::find_misplaced`]) is
    /// open again. Slots beyond `filled` keep their record.
    pub fn sync_placed(&mut self, filled: &[bool]) {
        for (p, f) in self.placed.iter_mut().zip(filled) {
            *p = *f;
        }
    }

    /// The first slot not placed.
    pub fn first_unplaced(&self) -> Option<usize> {
        self.placed.iter().position(|p| !p)
    }

    /// How many id-specific statistics follow the base ones in the info
    /// vector.
    pub fn stats_len(&self) -> usize {
        self.stats_len
    }

    /// Steps finished.
    pub fn steps(&self) -> u32 {
        self.steps
    }

    /// Every slot is filled (ground truth; never set without it).
    pub fn success(&self) -> bool {
        self.success
    }

    /// Whether an object was outside both bins (ground truth) after the
    /// last step.
    pub fn object_out_of_bins(&self) -> bool {
        self.out_count > 0
    }

    /// The last observation's capture of `camera`, if kept.
    pub fn last_capture(&self, camera: CameraId) -> Option<&Capture> {
        self.last.get(cam_index(camera)).and_then(|c| c.as_ref())
    }

    /// Observe through the cell: move the arm out of both views first where
    /// the cell needs it (up to the transit height, then home), then
    /// [`Cell::observe`] each camera and resample it into the observation.
    /// Best effort: a refused or failed move leaves the arm where it is, a
    /// failed capture keeps the previous image. Returns whether the arm was
    /// moved home for it.
    pub fn observe(&mut self, cell: &mut dyn Cell) -> bool {
        let moved = !cell.observes_without_moving()
            && crate::primitives::go_home(cell, &self.task, &MotionParams::default()).is_ok();
        let stamp = cell.elapsed_ticks() as f64 * cell.tick_s();
        for (c, s) in self.cams.iter().zip(self.sensors.iter_mut()) {
            if let Ok(cap) = cell.observe(*c) {
                s.set_from_points(&cap.cloud().points_m, stamp);
                if self.keep_captures {
                    if let Some(slot) = self.last.get_mut(cam_index(*c)) {
                        *slot = Some(cap);
                    }
                }
            }
        }
        self.proprio_from(cell, [0.0; 3]);
        moved
    }

    /// Observe `cap`, a capture of `camera` the policy took through the
    /// cell (e.g. `PackPlace-v0`'s decision snapshot), resampled like any
    /// other; the other cameras keep their last image. `proprio` from the
    /// cell as it is (at rest).
    pub fn observe_capture(&mut self, cell: &dyn Cell, camera: CameraId, cap: &Capture) {
        let stamp = cell.elapsed_ticks() as f64 * cell.tick_s();
        for (c, s) in self.cams.iter().zip(self.sensors.iter_mut()) {
            if *c == camera {
                s.set_from_points(&cap.cloud().points_m, stamp);
                if self.keep_captures {
                    if let Some(slot) = self.last.get_mut(cam_index(*c)) {
                        *slot = Some(cap.clone());
                    }
                }
            }
        }
        self.proprio_from(cell, [0.0; 3]);
    }

    /// Take `truth` as the start of the next step's reward terms (progress,
    /// events, objects out of the bins), without counting a step.
    pub fn rebase(&mut self, truth: Truth<'_>) {
        self.prog = progress(truth.world, &self.task.target, self.success_tolerance_m);
        self.events = truth.events;
        self.out_count = objects_out_of_bins(truth.world);
        self.time_s = truth.world.time_s();
    }

    /// Observe through the cell as its cameras see it now, the arm in view
    /// ([`Cell::capture`]; tool-level control, where the arm cannot leave
    /// the views every step); `tool_velocity_mps` is the commanded tool
    /// velocity the observation reports.
    pub fn observe_in_view(&mut self, cell: &mut dyn Cell, tool_velocity_mps: [f64; 3]) {
        let stamp = cell.elapsed_ticks() as f64 * cell.tick_s();
        for (c, s) in self.cams.iter().zip(self.sensors.iter_mut()) {
            if let Ok(cap) = cell.capture(*c) {
                s.set_from_points(&cap.cloud().points_m, stamp);
                if self.keep_captures {
                    if let Some(slot) = self.last.get_mut(cam_index(*c)) {
                        *slot = Some(cap);
                    }
                }
            }
        }
        self.proprio_from(cell, tool_velocity_mps);
    }

    fn proprio_from(&mut self, cell: &dyn Cell, v: [f64; 3]) {
        let tool = cell.tool_pose();
        let t = tool.translation.vector;
        let yaw = tool_yaw(&tool);
        let vac = cell.vacuum_ok() as u8 as f32;
        self.proprio = [
            finite(t.x),
            finite(t.y),
            finite(t.z),
            finite(yaw.cos()),
            finite(yaw.sin()),
            finite(v[0]),
            finite(v[1]),
            finite(v[2]),
            cell.suction_commanded() as u8 as f32,
            vac,
            vac,
        ];
    }

    /// The first slot not filled by the ground truth's count (placement
    /// order), where there is ground truth; else the first not placed.
    pub fn next_unfilled(&self) -> Option<usize> {
        if self.has_truth {
            self.prog.next_slot
        } else {
            self.first_unplaced()
        }
    }

    /// Whether the policy is inside one of its own steps at the end of this
    /// env step (`PackPrimitive-v1` between the decisions of one pipeline
    /// step, e.g. a placement's corrections pending): then the arrangement
    /// being right is not yet success (no `success` term, no termination);
    /// it is judged where the policy's step ends, as `tightpack eval` judges
    /// a run.
    pub fn set_mid_step(&mut self, mid_step: bool) {
        self.mid_step = mid_step;
    }

    /// Score a finished step: the base reward terms from the ground truth
    /// before and after it and the id's `extra` terms (by key), each written
    /// where the spec's `info_keys` name it (a key given by neither reads
    /// 0); `time_s` is the time the info reports where there is no truth
    /// (the cell's clock). Terminated as `tightpack eval` ends a run: on
    /// success (every slot filled) or `policy_done` (the pipeline is done or
    /// gave up). Damage, drops and objects leaving both bins are reward
    /// terms only (each contact above `tool.damage_force_n` costs
    /// [`super::reward::weights::DAMAGE`], each object newly outside both
    /// bins [`super::reward::weights::FAILURE`]) and the episode goes on, as
    /// the pipeline goes on filling the other slots. The caller observes
    /// afterwards.
    pub fn end_step(
        &mut self,
        truth: Option<Truth<'_>>,
        time_s: f64,
        extra: &[(&str, f64)],
        policy_done: bool,
    ) -> StepResult {
        let (prog, ev, out_count, time_s) = match truth {
            Some(t) => (
                progress(t.world, &self.task.target, self.success_tolerance_m),
                t.events,
                objects_out_of_bins(t.world),
                t.world.time_s(),
            ),
            None => (self.prog, self.events, self.out_count, time_s),
        };
        let newly_out = out_count.saturating_sub(self.out_count);
        let damage = ev.possible_damage - self.events.possible_damage;
        let drops = ev.detached - self.events.detached;
        let success =
            truth.is_some() && !self.mid_step && prog.slots_filled == self.task.target.slots.len();
        let mut base = base_terms(&self.prog, &prog, success, damage, drops, newly_out);
        base[5] = self.time_penalty;
        if truth.is_none() {
            // no ground truth (the real cell): only the time term
            base[..5].iter_mut().for_each(|t| *t = 0.0);
        }
        for (k, t) in self.term_keys.iter().zip(self.terms.iter_mut()) {
            *t = match BASE_TERMS.iter().position(|b| b == k) {
                Some(i) => base[i],
                None => extra.iter().find(|(e, _)| e == k).map_or(0.0, |(_, v)| *v),
            };
        }
        self.has_truth |= truth.is_some();
        self.final_stats = [0.0; EPISODE_STATS.len()];
        self.prog = prog;
        self.events = ev;
        self.steps += 1;
        self.success = success;
        self.time_s = time_s;
        self.out_count = out_count;
        StepResult {
            reward: self.terms.iter().sum(),
            terminated: success || policy_done,
            truncated: false,
        }
    }

    /// Write the observation (the spec's fields: `depth`, `proprio`,
    /// `object_dims`, `target_slot`, `task`); `next_slot` is the slot the
    /// policy fills next.
    pub fn write_obs(&self, out: &mut [FieldBuf<'_>], next_slot: Option<usize>) {
        zero_fields(out);
        let l = self.layout;
        for (c, s) in self.sensors.iter().enumerate() {
            s.write(&mut out[l.depth], c);
        }
        if let Some(s) = out[l.proprio].as_f32_mut() {
            s.copy_from_slice(&self.proprio);
        }
        let slot = next_slot.and_then(|j| self.task.target.slots.get(j));
        let dims = slot.map_or([0.0; 3], |s| sorted_dims(&s.size_m));
        if let Some(s) = out[l.object_dims].as_f32_mut() {
            s.copy_from_slice(&dims);
        }
        let filled = self.placed.iter().filter(|p| **p).count();
        write_slot_progress(
            out,
            &l,
            slot,
            filled,
            self.task.target.slots.len(),
            self.steps,
            self.spec.max_episode_steps,
        );
    }

    /// The paper's metrics of the final state ([`EPISODE_STATS`] order, the
    /// first entry 1), reported in the info of the step that ended the
    /// episode (the next `end_step` clears them).
    pub fn set_final(&mut self, stats: [f64; EPISODE_STATS.len()]) {
        self.final_stats = stats;
    }

    /// Write the info vector (the spec's `info_keys`): the last step's reward
    /// terms, `slots_filled`, `slot_error_m`, `success`, `sim_time_s`, the
    /// final-state metrics ([`EPISODE_STATS`], on the last step only), then
    /// the id's `stats`.
    pub fn write_info(&self, out: &mut [f64], stats: &[f64]) {
        let nt = self.terms.len();
        out[..nt].copy_from_slice(&self.terms);
        out[nt] = self.prog.slots_filled as f64;
        out[nt + 1] = self.prog.mean_clipped_error_m;
        out[nt + 2] = self.success as u8 as f64;
        out[nt + 3] = self.time_s;
        let e = nt + BASE_STATS.len();
        out[e..e + self.final_len].copy_from_slice(&self.final_stats[..self.final_len]);
        let s = e + self.final_len;
        let n = stats.len().min(self.stats_len);
        out[s..s + n].copy_from_slice(&stats[..n]);
    }
}
