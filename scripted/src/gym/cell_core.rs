//! What the ids built on the scripted crate's [`SimCell`] share
//! (`PackPlace-v0`, `PackPrimitive-v0`, `PackResidual-v0`): the episode set-up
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
//! Observation images are rendered with the arm out of view (the scene as
//! the cameras would capture it after the arm moved away; the objects do not
//! move in between), on the observation's own noise stream, so observing
//! never changes what the policy senses.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use tightpack_env::arrangement::Slot;
use tightpack_env::camera::{DepthCamera, RenderOptions};
use tightpack_env::config::CellConfig;
use tightpack_env::geom::MASK_TOOL;
use tightpack_env::scenario::build_scenario;
use tightpack_env::{SceneBox, TpError, TpResult};

use super::common::{
    image_field, object_out_of_bins, progress, render_pair, sorted_dims, vector_field, weights,
    write_proprio, write_slot_progress, zero_fields, EnvOptions, Progress, Sensor,
    SLOT_ERROR_CAP_M,
};
use super::{EnvSpec, FieldBuf, StepResult};
use crate::cell::{CameraId, CameraIntrinsics, Capture};
use crate::noise::NoiseLevel;
use crate::pipeline::{
    PackingPolicy, PackingTask, PipelineParams, PipelineVersion, ScriptedPipeline,
};
use crate::sim_cell::{CellEventCounts, SimCell, SimCellOptions};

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
        .chain(extra_stats)
        .map(|s| s.to_string())
        .collect()
}

/// The observation fields of a cell-based id: `depth` (one channel per
/// camera of `cams`), `proprio`, `object_dims`, `target_slot`, `task`.
pub fn obs_fields(
    opts: &EnvOptions,
    cell: &CellConfig,
    cams: &[CameraId],
) -> Vec<super::FieldSpec> {
    let range = cams
        .iter()
        .map(|c| match c {
            CameraId::Init => cell.init_camera.max_range_m,
            CameraId::Goal => cell.goal_camera.max_range_m,
        })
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
/// the new damage contacts and drops, and whether an object left both bins.
pub fn base_terms(
    before: &Progress,
    after: &Progress,
    success: bool,
    damage: u64,
    drops: u64,
    out: bool,
) -> [f64; 6] {
    [
        weights::SLOT_PROGRESS * (before.mean_clipped_error_m - after.mean_clipped_error_m)
            / SLOT_ERROR_CAP_M,
        if success { weights::SUCCESS } else { 0.0 },
        weights::DAMAGE * damage as f64,
        weights::DROP * drops as f64,
        if out { weights::FAILURE } else { 0.0 },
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

/// One episode's cell, task and bookkeeping.
pub struct CellCore {
    /// The id's spec.
    pub spec: EnvSpec,
    /// The options.
    pub opts: EnvOptions,
    cell_cfg: CellConfig,
    /// The simulated cell (None before the first reset).
    pub sim: Option<SimCell>,
    /// The task as the policy knows it (None before the first reset).
    pub task: Option<PackingTask>,
    /// Slots the policy has placed an object into (its own record, in the
    /// pipeline's order: the next slot is the first not placed).
    pub placed: Vec<bool>,
    sensors: Vec<Sensor>,
    render_cams: [DepthCamera; 2],
    obs_rng: ChaCha8Rng,
    boxes: Vec<SceneBox>,
    prog: Progress,
    events: CellEventCounts,
    terms: Vec<f64>,
    steps: u32,
    success: bool,
}

impl CellCore {
    /// A core for `spec` whose `depth` field has one channel per camera in
    /// `cams`.
    pub fn new(
        spec: EnvSpec,
        opts: EnvOptions,
        cell_cfg: CellConfig,
        cams: &[CameraId],
    ) -> TpResult<Self> {
        let sensors = cams
            .iter()
            .map(|c| {
                let cfg = match c {
                    CameraId::Init => &cell_cfg.init_camera,
                    CameraId::Goal => &cell_cfg.goal_camera,
                };
                Sensor::new(cfg, opts.image_size, opts.camera_noise)
            })
            .collect::<TpResult<Vec<_>>>()?;
        let render_cams = [
            DepthCamera::new(&cell_cfg.init_camera)?.with_resolution(RENDER_W, RENDER_H)?,
            DepthCamera::new(&cell_cfg.goal_camera)?.with_resolution(RENDER_W, RENDER_H)?,
        ];
        let n_terms = spec
            .info_keys
            .iter()
            .filter(|k| k.starts_with("reward/"))
            .count();
        Ok(Self {
            spec,
            opts,
            cell_cfg,
            sim: None,
            task: None,
            placed: Vec::new(),
            sensors,
            render_cams,
            obs_rng: ChaCha8Rng::seed_from_u64(0),
            boxes: Vec::new(),
            prog: Progress::default(),
            events: CellEventCounts::default(),
            terms: vec![0.0; n_terms],
            steps: 0,
            success: false,
        })
    }

    /// The render shape of every cell-based id.
    pub fn render_shape() -> [usize; 3] {
        [RENDER_H, 2 * RENDER_W, 3]
    }

    /// Start an episode: the scenario of `seed`, a `SimCell` seeded with it
    /// (the same cell `tightpack eval` builds for that seed) and the task.
    pub fn reset(&mut self, seed: u64) -> TpResult<()> {
        let sc = build_scenario(&self.cell_cfg, &self.opts.scenario, seed)?;
        let task = PackingTask::new(&self.cell_cfg, &self.opts.scenario.object, sc.target)?;
        let mut world = sc.world;
        world.drain_events();
        let sim = SimCell::new(
            world,
            SimCellOptions {
                noise: self.opts.noise,
                seed,
                provide_mask: true,
                segmentation_errors: None,
                sensor_noise: self.opts.camera_noise,
                ..SimCellOptions::default()
            },
        )?;
        self.obs_rng = ChaCha8Rng::seed_from_u64(seed ^ 0x0B5E_4CE1_1000_0003);
        self.prog = progress(sim.world(), &task.target, self.opts.success_tolerance_m);
        self.events = sim.event_counts();
        self.placed = vec![false; task.target.slots.len()];
        self.sim = Some(sim);
        self.task = Some(task);
        self.terms.iter_mut().for_each(|t| *t = 0.0);
        self.steps = 0;
        self.success = false;
        self.sense();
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

    /// The next slot the policy fills (the first it has not placed).
    pub fn next_slot(&self) -> Option<usize> {
        self.placed.iter().position(|p| !p)
    }

    /// The next slot's pose and size.
    pub fn next_slot_ref(&self) -> Option<&Slot> {
        let t = self.task.as_ref()?;
        self.next_slot().and_then(|j| t.target.slots.get(j))
    }

    /// Finish a step: reward terms from the metrics (the base terms, then the
    /// id's `extra` terms), termination (success, an object outside both
    /// bins, damage, or `policy_done`), a new observation.
    pub fn end_step(&mut self, extra: &[f64], policy_done: bool) -> StepResult {
        let (Some(sim), Some(task)) = (self.sim.as_ref(), self.task.as_ref()) else {
            return StepResult {
                reward: 0.0,
                terminated: true,
                truncated: false,
            };
        };
        let world = sim.world();
        let prog = progress(world, &task.target, self.opts.success_tolerance_m);
        let ev = sim.event_counts();
        let damage = ev.possible_damage - self.events.possible_damage;
        let drops = ev.detached - self.events.detached;
        let out = object_out_of_bins(world).is_some();
        let success = prog.slots_filled == task.target.slots.len();
        let base = base_terms(&self.prog, &prog, success, damage, drops, out);
        self.terms.clear();
        self.terms.extend_from_slice(&base);
        self.terms.extend_from_slice(extra);
        self.prog = prog;
        self.events = ev;
        self.steps += 1;
        self.success = success;
        self.sense();
        StepResult {
            reward: self.terms.iter().sum(),
            terminated: success || out || damage > 0 || policy_done,
            truncated: false,
        }
    }

    /// Write the info vector: the terms of the last step, the base stats,
    /// then the id's `stats`.
    pub fn write_info(&self, out: &mut [f64], stats: &[f64]) {
        let nt = self.terms.len();
        out[..nt].copy_from_slice(&self.terms);
        out[nt] = self.prog.slots_filled as f64;
        out[nt + 1] = self.prog.mean_clipped_error_m;
        out[nt + 2] = self.success as u8 as f64;
        out[nt + 3] = self.sim.as_ref().map_or(0.0, |s| s.world().time_s());
        out[nt + 4..nt + 4 + stats.len()].copy_from_slice(stats);
    }

    /// Write the observation.
    pub fn write_obs(&self, out: &mut [FieldBuf<'_>]) {
        let (Some(sim), Some(task)) = (&self.sim, &self.task) else {
            zero_fields(out);
            return;
        };
        for (c, s) in self.sensors.iter().enumerate() {
            s.write(&mut out[0], c);
        }
        write_proprio(&mut out[1], sim.world());
        let slot = self.next_slot().and_then(|j| task.target.slots.get(j));
        let dims = slot.map_or([0.0; 3], |s| sorted_dims(&s.size_m));
        if let Some(s) = out[2].as_f32_mut() {
            s.copy_from_slice(&dims);
        }
        let filled = self.placed.iter().filter(|p| **p).count();
        write_slot_progress(
            out,
            slot,
            filled,
            task.target.slots.len(),
            self.steps,
            self.spec.max_episode_steps,
        );
    }

    /// The shaded image of both bins.
    pub fn render_rgb(&self, out: &mut [u8]) {
        match &self.sim {
            Some(s) => render_pair(s.world(), &self.render_cams, out, RENDER_W, RENDER_H),
            None => out.fill(0),
        }
    }

    fn sense(&mut self) {
        let Some(sim) = &self.sim else { return };
        let world = sim.world();
        world.scene_boxes_into(&mut self.boxes);
        self.boxes.retain(|b| b.mask_id != MASK_TOOL);
        let t = world.time_s();
        for s in &mut self.sensors {
            s.capture(&self.boxes, &mut self.obs_rng, t);
        }
    }
}

/// A capture of `cam` as the cell's camera would take it with the arm out
/// of view (tool boxes left out), on the caller's noise stream: what a
/// baseline policy looks at before a step without moving the arm or
/// touching the cell's own sensor stream. `noise`: the camera's noise model
/// (else exact depth), as the cell's `sensor_noise`.
pub fn capture_without_arm(
    sim: &SimCell,
    camera: CameraId,
    noise: bool,
    rng: &mut ChaCha8Rng,
    boxes: &mut Vec<SceneBox>,
) -> Capture {
    let world = sim.world();
    world.scene_boxes_into(boxes);
    boxes.retain(|b| b.mask_id != MASK_TOOL);
    let cam = sim.camera(camera);
    let ro = if noise {
        RenderOptions::from_config(cam.config())
    } else {
        RenderOptions::exact()
    };
    let frame = cam.render(boxes, &ro, rng, world.time_s());
    let k = *cam.intrinsics();
    let cloud = cam.point_cloud(&frame);
    Capture {
        camera,
        frame,
        cloud,
        has_mask: true,
        intrinsics: CameraIntrinsics {
            width: k.width,
            height: k.height,
            fx: k.fx,
            fy: k.fy,
            cx: k.cx,
            cy: k.cy,
        },
        world_from_camera: cam.world_from_camera(),
    }
}

pub use crate::primitives::{place_motion, PlaceParams, Residual, PLACE_SCALE};
