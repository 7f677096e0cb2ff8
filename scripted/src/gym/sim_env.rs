//! What the ids built on the scripted crate's [`SimCell`] share
//! (`PackPlace-v0`, `PackPrimitive-v1`, `PackResidual-v0`): the episode set-up
//! (scenario, `SimCell`, [`PackingTask`]), the observation, the reward terms
//! and statistics. The actions reach the primitives as parameters at the
//! pipeline's named decision points ([`crate::pipeline::StepDecisions`]) or
//! as a primitive's own parameters ([`crate::primitives`]); nothing
//! rewrites a motion after the fact.
//!
//! Policies (the scripted pipeline, the primitives) only see the `Cell`
//! contract: captures, the tool pose, the vacuum sensor, the object
//! dimensions and the target arrangement. Ground truth feeds the rewards, the
//! termination test and the statistics only.
//!
//! Observations are captured through the cell ([`super::episode::Episode`]:
//! the simulated cell renders the scene without the arm on its observation
//! stream, so observing never changes what the policy senses), the same path
//! the emulated and the real cell take in deployment.

use tightpack_env::arrangement::Slot;
use tightpack_env::camera::DepthCamera;
use tightpack_env::config::CellConfig;
use tightpack_env::scenario::build_scenario;
use tightpack_env::{TpError, TpResult};

use super::episode::{Episode, Truth};
use super::observe::{zero_fields, Sensor};
use super::options::{image_field, vector_field, EnvOptions};
use super::render::render_pair;
use super::reward::{counted_events, weights, Progress, SLOT_ERROR_CAP_M};
use super::{EnvSpec, FieldBuf, StepResult};
use crate::cell::{CameraId, Cell};
use crate::noise::NoiseLevel;
use crate::pipeline::{
    PackingPolicy, PackingTask, PipelineParams, PipelineVersion, ScriptedPipeline,
};
use crate::sim_cell::{SimCell, SimCellOptions};

/// The reward terms every cell-based id reports first (`info["reward/…"]`).
pub const BASE_TERMS: [&str; 6] = [
    "reward/slot_progress",
    "reward/success",
    "reward/damage",
    "reward/drop",
    "reward/failure",
    "reward/time",
];

/// The statistics every cell-based id reports after its reward terms.
pub const BASE_STATS: [&str; 4] = ["slots_filled", "slot_error_m", "success", "sim_time_s"];

/// The paper's metrics of an episode's final state (Sec. VI-B), after the
/// base statistics: written on the step that ends the episode (terminated,
/// or at the step limit) and 0 on every other step. The simulated cell
/// scores the end as `tightpack eval` scores a run: suction off, the arm
/// home out of view, the bin settled, one capture of B_goal (volumetric
/// error) and the ground-truth poses (slots filled by Eq. 1, ADI, recall).
/// `episode/adi_mm_mean` reads 0 when no object reached B_goal
/// (`episode/transfer_success_rate` 0): average it over the others.
/// `episode/damage_contacts` and `episode/drops` are the episode's totals
/// of contacts above `tool.damage_force_n` and of objects falling off the
/// cup (what `tightpack eval` reports per pipeline run).
pub const EPISODE_STATS: [&str; 10] = [
    "episode/final",
    "episode/slots_filled_rate",
    "episode/transfer_success_rate",
    "episode/volumetric_error_pct",
    "episode/adi_mm_mean",
    "episode/recall_5mm",
    "episode/recall_10mm",
    "episode/recall_20mm",
    "episode/damage_contacts",
    "episode/drops",
];

/// The [`EPISODE_STATS`] values of `m` and the episode's `events`, in order.
pub fn episode_stats(
    m: &tightpack_env::metrics::EpisodeMetrics,
    events: &crate::sim_cell::CellEventCounts,
) -> [f64; 10] {
    let rate = |a: usize, b: usize| if b == 0 { 0.0 } else { a as f64 / b as f64 };
    let recall = |k: &str| m.pose_recall.get(k).copied().unwrap_or(0.0);
    let v = [
        1.0,
        rate(m.slots_filled, m.num_slots),
        rate(m.objects_transferred, m.num_objects),
        m.volumetric_error_pct,
        m.adi_mm_mean.unwrap_or(0.0),
        recall("5"),
        recall("10"),
        recall("20"),
        events.possible_damage as f64,
        events.detached as f64,
    ];
    v.map(|x| if x.is_finite() { x } else { 0.0 })
}

/// Time penalty per step (one step is a whole primitive or placement).
pub const TIME_PENALTY: f64 = -0.01;

const RENDER_W: usize = 160;
const RENDER_H: usize = 120;

/// The info keys of an id: base terms, its own terms, base stats, its own
/// stats.
pub fn info_keys(extra_terms: &[&str], extra_stats: &[&str]) -> Vec<String> {
    BASE_TERMS
        .iter()
        .chain(extra_terms)
        .chain(BASE_STATS.iter())
        .chain(EPISODE_STATS.iter())
        .chain(extra_stats)
        .map(|s| s.to_string())
        .collect()
}

/// The cameras an id observes in `cell`: `base` (the id's: B_init's and/or
/// B_goal's), and where it observes B_goal, the camera of every extra goal
/// bin after it (one `depth` channel each).
pub fn observed_cameras(cell: &CellConfig, base: &[CameraId]) -> Vec<CameraId> {
    let mut v = base.to_vec();
    if base.contains(&CameraId::Goal) {
        v.extend((0..cell.extra_goal_bins.len()).map(CameraId::ExtraGoal));
    }
    v
}

/// The observation fields of a cell-based id: `depth` (one channel per
/// camera of `cams`), `proprio`, `object_dims`, `target_slot`, `task`.
pub fn obs_fields(
    opts: &EnvOptions,
    cell: &CellConfig,
    cams: &[CameraId],
) -> Vec<super::FieldSpec> {
    let cams = &observed_cameras(cell, cams);
    let range = cams
        .iter()
        .filter_map(|c| crate::sim_cell::camera_config(cell, *c).map(|k| k.max_range_m))
        .fold(0.0, f64::max);
    vec![
        image_field("depth", cams.len(), opts, range),
        vector_field("proprio", 11, -10.0, 10.0),
        vector_field("object_dims", 3, 0.0, 1.0),
        vector_field("target_slot", 5, -10.0, 10.0),
        vector_field("task", 2, 0.0, 1.0),
    ]
}

/// The base reward terms of a step, in [`BASE_TERMS`] order, from the
/// ground-truth progress before and after it, whether every slot is filled,
/// the new damage contacts and drops, and the objects that newly left both
/// bins.
pub fn base_terms(
    before: &Progress,
    after: &Progress,
    success: bool,
    damage: u64,
    drops: u64,
    newly_out: usize,
) -> [f64; 6] {
    [
        weights::SLOT_PROGRESS * (before.mean_clipped_error_m - after.mean_clipped_error_m)
            / SLOT_ERROR_CAP_M,
        if success { weights::SUCCESS } else { 0.0 },
        weights::DAMAGE * counted_events(damage),
        weights::DROP * counted_events(drops),
        weights::FAILURE * newly_out as f64,
        TIME_PENALTY,
    ]
}

/// The scripted pipeline `version` with the paper's settings under `noise`,
/// reset for an episode of `task` with `seed` (what `eval::run_episode`
/// builds): the pipeline inside the steps of `PackPlace-v0` (V2) and
/// `PackResidual-v0` (V1).
pub fn scripted_pipeline(
    version: PipelineVersion,
    task: &PackingTask,
    noise: NoiseLevel,
    seed: u64,
) -> ScriptedPipeline {
    let mut p = ScriptedPipeline::new(version, PipelineParams::paper(task, noise), noise);
    p.reset(task, seed);
    p
}

/// One episode of a cell-based id on the simulated cell: the scenario of
/// the seed, the [`SimCell`] `tightpack eval` builds for it, and the
/// [`Episode`] (observation through the cell, ground-truth rewards).
pub struct SimEnvCore {
    /// The id's spec.
    pub spec: EnvSpec,
    /// The options.
    pub opts: EnvOptions,
    cell_cfg: CellConfig,
    cams: Vec<CameraId>,
    /// The simulated cell (None before the first reset).
    pub sim: Option<SimCell>,
    /// The task as the policy knows it (None before the first reset).
    pub task: Option<PackingTask>,
    episode: Option<Episode>,
    render_cams: [DepthCamera; 2],
}

impl SimEnvCore {
    /// A core for `spec` whose `depth` field has one channel per camera in
    /// `cams`.
    pub fn new(
        spec: EnvSpec,
        opts: EnvOptions,
        cell_cfg: CellConfig,
        cams: &[CameraId],
    ) -> TpResult<Self> {
        // validate the observation cameras now (the first reset builds them)
        let cams = observed_cameras(&cell_cfg, cams);
        for c in &cams {
            let cfg = crate::sim_cell::camera_config(&cell_cfg, *c).ok_or_else(|| {
                TpError::NotFound(format!("camera {c:?}: the cell has no such camera"))
            })?;
            Sensor::new(cfg, opts.image_size, false)?;
        }
        let render_cams = [
            DepthCamera::new(&cell_cfg.init_camera)?.with_resolution(RENDER_W, RENDER_H)?,
            DepthCamera::new(&cell_cfg.goal_camera)?.with_resolution(RENDER_W, RENDER_H)?,
        ];
        Ok(Self {
            spec,
            opts,
            cell_cfg,
            cams,
            sim: None,
            task: None,
            episode: None,
            render_cams,
        })
    }

    /// The render shape of every cell-based id.
    pub fn render_shape() -> [usize; 3] {
        [RENDER_H, 2 * RENDER_W, 3]
    }

    /// Start an episode: the scenario of `seed`, a `SimCell` seeded with it
    /// (the same cell `tightpack eval` builds for that seed), the task, and
    /// the first observation.
    pub fn reset(&mut self, seed: u64) -> TpResult<()> {
        self.reset_unobserved(seed)?;
        self.observe(None);
        Ok(())
    }

    /// [`Self::reset`] without the first observation (the caller observes,
    /// [`Self::observe`]).
    pub fn reset_unobserved(&mut self, seed: u64) -> TpResult<()> {
        let sc = build_scenario(&self.cell_cfg, &self.opts.scenario, seed)?;
        let task = PackingTask::for_target(sc.world.config(), sc.target)?;
        let mut world = sc.world;
        world.drain_events();
        let sim = SimCell::new(
            world,
            SimCellOptions {
                noise: self.opts.noise,
                seed,
                provide_mask: true,
                segmentation_errors: None,
                camera_noise: self.opts.camera_noise,
                ..SimCellOptions::default()
            },
        )?;
        let truth = Truth {
            world: sim.world(),
            events: sim.event_counts(),
        };
        let ep = Episode::new(
            self.spec.clone(),
            &self.opts,
            &self.cell_cfg,
            &self.cams,
            task.clone(),
            Some(truth),
            TIME_PENALTY,
        )?;
        self.sim = Some(sim);
        self.task = Some(task);
        self.episode = Some(ep);
        Ok(())
    }

    /// The cell and the task, or the "reset first" error.
    pub fn parts(&mut self) -> TpResult<(&mut SimCell, &PackingTask)> {
        match (self.sim.as_mut(), self.task.as_ref()) {
            (Some(s), Some(t)) => Ok((s, t)),
            _ => Err(TpError::Command(format!(
                "{}: reset() before step()",
                self.spec.id
            ))),
        }
    }

    /// Whether the policy is inside one of its steps ([`Episode::set_mid_step`]).
    pub fn set_mid_step(&mut self, mid_step: bool) {
        if let Some(ep) = self.episode.as_mut() {
            ep.set_mid_step(mid_step);
        }
    }

    /// Record a placement into slot `j` (the policy's own record).
    pub fn set_placed(&mut self, j: usize) {
        if let Some(ep) = self.episode.as_mut() {
            ep.set_placed(j);
        }
    }

    /// Take the policy's record of filled slots ([`Episode::sync_placed`]).
    pub fn sync_placed(&mut self, filled: &[bool]) {
        if let Some(ep) = self.episode.as_mut() {
            ep.sync_placed(filled);
        }
    }

    /// The next slot the policy fills (the first it has not placed).
    pub fn next_slot(&self) -> Option<usize> {
        self.episode.as_ref().and_then(Episode::first_unplaced)
    }

    /// The next slot's pose and size.
    pub fn next_slot_ref(&self) -> Option<&Slot> {
        let t = self.task.as_ref()?;
        self.next_slot().and_then(|j| t.target.slots.get(j))
    }

    /// Finish a step and observe ([`Self::finish_step`], not truncating,
    /// then [`Self::observe`] with the arm out of view).
    pub fn end_step(&mut self, extra: &[(&str, f64)], policy_done: bool) -> StepResult {
        let r = self.finish_step(extra, policy_done, false);
        self.observe(None);
        r
    }

    /// Finish a step: reward terms from the ground truth (the base terms,
    /// and the id's `extra` terms by key), termination (success or
    /// `policy_done`; damage and objects leaving both bins are reward terms
    /// only), truncation (`truncate`, or the step limit). The step that ends
    /// the episode is scored as `tightpack eval` scores a run (suction off,
    /// the arm home, one capture of B_goal, [`EPISODE_STATS`]). The caller
    /// observes afterwards ([`Self::observe`]).
    pub fn finish_step(
        &mut self,
        extra: &[(&str, f64)],
        policy_done: bool,
        truncate: bool,
    ) -> StepResult {
        let (Some(sim), Some(ep)) = (self.sim.as_mut(), self.episode.as_mut()) else {
            return StepResult {
                reward: 0.0,
                terminated: true,
                truncated: false,
            };
        };
        let truth = Truth {
            world: sim.world(),
            events: sim.event_counts(),
        };
        let time_s = sim.world().time_s();
        let mut r = ep.end_step(Some(truth), time_s, extra, policy_done);
        r.truncated = !r.terminated && truncate;
        if r.terminated || r.truncated || ep.steps() >= self.spec.max_episode_steps {
            if let Some(task) = &self.task {
                // score the end as `tightpack eval` does (the metrics feed
                // the info only: the episode is over)
                sim.release_suction();
                crate::eval::return_home(sim, task);
                // a final capture per goal bin of the target
                let caps: Result<Vec<_>, _> = task
                    .target
                    .bins()
                    .into_iter()
                    .map(|k| sim.capture(CameraId::goal(k)))
                    .collect();
                if let Ok(caps) = caps {
                    let clouds: Vec<_> = caps.iter().map(|c| c.cloud()).collect();
                    let params = tightpack_env::metrics::MetricsParams::default();
                    if let Ok(m) =
                        crate::eval::world_metrics_bins(sim.world(), &clouds, task, &params)
                    {
                        ep.set_final(episode_stats(&m, &sim.event_counts()));
                    }
                }
            }
        }
        r
    }

    /// Observe through the cell ([`Episode::observe`]: the arm out of
    /// view), or, with `given`, that capture of its camera (a capture the
    /// policy took through the cell, e.g. `PackPlace-v0`'s decision
    /// snapshot; [`Episode::observe_capture`]).
    pub fn observe(&mut self, given: Option<(CameraId, &crate::cell::Capture)>) {
        let (Some(sim), Some(ep)) = (self.sim.as_mut(), self.episode.as_mut()) else {
            return;
        };
        match given {
            Some((cam, cap)) => ep.observe_capture(sim, cam, cap),
            None => {
                ep.observe(sim);
            }
        }
    }

    /// Take the ground truth now as the start of the next step's reward
    /// terms ([`Episode::rebase`]: what happened before, e.g. the
    /// pipeline's run to its first decision in a reset, is not the first
    /// step's doing).
    pub fn rebase(&mut self) {
        if let (Some(sim), Some(ep)) = (self.sim.as_ref(), self.episode.as_mut()) {
            ep.rebase(Truth {
                world: sim.world(),
                events: sim.event_counts(),
            });
        }
    }

    /// Write the info vector: the terms of the last step, the base stats,
    /// then the id's `stats`.
    pub fn write_info(&self, out: &mut [f64], stats: &[f64]) {
        match &self.episode {
            Some(ep) => ep.write_info(out, stats),
            None => out.fill(0.0),
        }
    }

    /// Write the observation (`target_slot` the first slot not placed).
    pub fn write_obs(&self, out: &mut [FieldBuf<'_>]) {
        self.write_obs_for(out, self.next_slot());
    }

    /// Write the observation with `next_slot` as its `target_slot`.
    pub fn write_obs_for(&self, out: &mut [FieldBuf<'_>], next_slot: Option<usize>) {
        match &self.episode {
            Some(ep) => ep.write_obs(out, next_slot),
            None => zero_fields(out),
        }
    }

    /// The shaded image of both bins.
    pub fn render_rgb(&self, out: &mut [u8]) {
        match &self.sim {
            Some(s) => render_pair(s.world(), &self.render_cams, out, RENDER_W, RENDER_H),
            None => out.fill(0),
        }
    }
}

pub use crate::primitives::{PlaceParams, PushStage, Residual, PLACE_SCALE};
