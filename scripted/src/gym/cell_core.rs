//! What the ids built on the scripted crate's [`SimCell`] share
//! (`PackPlace-v0`, `PackPrimitive-v0`, `PackResidual-v0`): the episode set-up
//! (scenario, `SimCell`, [`PackingTask`]), the observation, the reward terms
//! and statistics, and [`GymCell`], a [`Cell`] wrapper through which a
//! scripted policy runs while the action changes its motions.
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

use nalgebra::{Translation3, UnitQuaternion, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use tightpack_env::arrangement::Slot;
use tightpack_env::camera::{DepthCamera, RenderOptions};
use tightpack_env::config::CellConfig;
use tightpack_env::geom::MASK_TOOL;
use tightpack_env::scenario::build_scenario;
use tightpack_env::{Pose, SceneBox, TpError, TpResult};

use super::common::{
    image_field, object_out_of_bins, progress, render_pair, slot_yaw, sorted_dims, vector_field,
    weights, write_proprio, write_slot_progress, zero_fields, EnvOptions, Progress, Sensor,
    SLOT_ERROR_CAP_M,
};
use super::{EnvSpec, FieldBuf, StepResult};
use crate::cell::{CameraId, CameraIntrinsics, Capture, Cell, CellError, MotionOutcome, Waypoint};
use crate::noise::NoiseLevel;
use crate::pick::{at_height, MotionParams};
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

/// The placement primitive's parameters (SI units), what ADAPTIVEPUSH
/// (Alg. 2) decides: where the held object is lowered, how high it stops,
/// how it is pushed into its slot.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PlaceParams {
    /// Pre-push offset of the object from its slot, slot frame (m).
    pub offset_m: [f64; 2],
    /// Height above the release height where lowering stops for the push (m).
    pub raise_m: f64,
    /// Planar push from the pre-push pose, slot frame (m).
    pub push_m: [f64; 2],
    /// Tool yaw added to the scripted one, about the cup axis (rad).
    pub yaw_correction_rad: f64,
}

/// Scales of [`PlaceParams::from_action`]: offset ±3 cm, raise 0..4 cm,
/// push ±4 cm, yaw ±0.2 rad.
pub const PLACE_SCALE: [f64; 4] = [0.03, 0.02, 0.04, 0.2];

impl PlaceParams {
    /// Scale six validated action components in [-1, 1] (`offset_x`,
    /// `offset_y`, `raise`, `push_x`, `push_y`, `yaw_correction`).
    pub fn from_action(a: &[f32]) -> Self {
        let a: Vec<f64> = a.iter().map(|&x| x as f64).collect();
        let [o, r, p, y] = PLACE_SCALE;
        Self {
            offset_m: [o * a[0], o * a[1]],
            raise_m: r * (a[2] + 1.0),
            push_m: [p * a[3], p * a[4]],
            yaw_correction_rad: y * a[5],
        }
    }

    /// The action components (clipped to [-1, 1]) of these parameters.
    pub fn to_action(&self, out: &mut [f32]) {
        let [o, r, p, y] = PLACE_SCALE;
        let c = |v: f64| v.clamp(-1.0, 1.0) as f32;
        out[0] = c(self.offset_m[0] / o);
        out[1] = c(self.offset_m[1] / o);
        out[2] = c(self.raise_m / r - 1.0);
        out[3] = c(self.push_m[0] / p);
        out[4] = c(self.push_m[1] / p);
        out[5] = c(self.yaw_correction_rad / y);
    }

    /// ADAPTIVEPUSH's own choice for `slot` on a capture of B_goal taken with
    /// the arm out of view (`crate::push::adaptive_push` with the paper's
    /// settings: `h` a quarter of the object height, expansion 1.25 × the
    /// noise bound): its pre-push offset and push, mapped to the slot frame,
    /// no yaw correction. Without a collision-free pre-push pose: lower
    /// straight onto the slot from `h`.
    pub fn adaptive_push(cap: &Capture, slot: &Slot, noise_m: f64) -> Self {
        let h = crate::pipeline::vertical_extent_m(&slot.pose, &slot.size_m);
        let params = crate::push::PushParams::paper(h, noise_m.max(0.004));
        let sy = slot_yaw(&slot.pose, &slot.size_m);
        let to_slot = |v: Vector3<f64>| {
            [
                sy.cos() * v.x + sy.sin() * v.y,
                -sy.sin() * v.x + sy.cos() * v.y,
            ]
        };
        match crate::push::adaptive_push(&cap.cloud, &slot.pose, &slot.size_m, &params) {
            Ok(plan) => Self {
                offset_m: to_slot(plan.pre_push.translation.vector - slot.pose.translation.vector),
                raise_m: plan.pre_push.translation.z - slot.pose.translation.z,
                push_m: to_slot(plan.push_m),
                yaw_correction_rad: 0.0,
            },
            Err(_) => Self {
                raise_m: params.raise_m,
                ..Self::default()
            },
        }
    }
}

/// The placement motion [`PlaceParams`] describe, from the tool pose that
/// rests the held object in its slot (`release`, the scripted pipeline's
/// final lowering pose): over the pre-push point at `from_z_m`, down to
/// `release + raise` there, the planar push, down to `release`. The tool
/// turns by the yaw correction about its own axis. Speeds: the pipeline's
/// approach speed, the push at its push speed.
pub fn place_motion(
    release: &Pose,
    slot_yaw_rad: f64,
    p: &PlaceParams,
    from_z_m: f64,
    m: &MotionParams,
) -> Vec<Waypoint> {
    let (c, s) = (slot_yaw_rad.cos(), slot_yaw_rad.sin());
    let rot = |v: [f64; 2]| Vector3::new(c * v[0] - s * v[1], s * v[0] + c * v[1], 0.0);
    let r = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), p.yaw_correction_rad)
        * release.rotation;
    let base = release.translation.vector;
    let start = base + rot(p.offset_m);
    let end = start + rot(p.push_m);
    let z_pre = base.z + p.raise_m;
    let pose = |v: Vector3<f64>, z: f64| Pose::from_parts(Translation3::new(v.x, v.y, z), r);
    vec![
        Waypoint::new(pose(start, from_z_m.max(z_pre)), m.approach_speed_mps),
        Waypoint::new(pose(start, z_pre), m.approach_speed_mps),
        Waypoint::new(pose(end, z_pre), m.push_speed_mps),
        Waypoint::new(pose(end, base.z), m.approach_speed_mps),
    ]
}

/// A bounded residual on the scripted pipeline's waypoints (SI units; see
/// `PackResidual-v0` for the bounds).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Residual {
    /// Added to every placement waypoint (held object, over B_goal), slot
    /// frame (m).
    pub place_xy_m: [f64; 2],
    /// Added to the placement waypoints below the transit height (m).
    pub place_z_m: f64,
    /// Tool yaw added on every placement waypoint (rad).
    pub place_yaw_rad: f64,
    /// Added to every waypoint over B_init while nothing is held (the pick
    /// approach and contact, pushes of the source pile), world frame (m).
    pub pick_xy_m: [f64; 2],
    /// Added to the fine-correction waypoints (over B_goal, below the
    /// transit height, after the step's placement), world frame (m).
    pub correct_xy_m: [f64; 2],
}

impl Residual {
    /// True when every component is zero (the waypoints pass unchanged).
    pub fn is_zero(&self) -> bool {
        self.place_xy_m == [0.0; 2]
            && self.place_z_m == 0.0
            && self.place_yaw_rad == 0.0
            && self.pick_xy_m == [0.0; 2]
            && self.correct_xy_m == [0.0; 2]
    }
}

/// How [`GymCell`] changes the motions a policy commands.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Intercept {
    /// Every command passes unchanged.
    None,
    /// The step's placement motion — the first `move_through` while an
    /// object is held whose last waypoint lies low (below the transit
    /// height) over B_goal, i.e. the pipeline's lowering (and TIGHTPUSHPLACE
    /// pushes) into the slot — is replaced by [`place_motion`] from its last
    /// waypoint (the scripted release pose); the lift after the release
    /// starts straight up.
    Place {
        /// The placement parameters.
        params: PlaceParams,
        /// Yaw of the slot frame the parameters are expressed in (rad).
        slot_yaw_rad: f64,
    },
    /// Add a residual to the waypoints (see [`Residual`]).
    Residual {
        /// The residual.
        residual: Residual,
        /// Yaw of the slot frame of the placement residual (rad).
        slot_yaw_rad: f64,
    },
}

/// A [`Cell`] over another (a [`SimCell`] in training, the hardware cell in
/// deployment) that applies an [`Intercept`] to the motions a policy
/// commands; everything else passes through.
pub struct GymCell<'a> {
    inner: &'a mut dyn Cell,
    intercept: Intercept,
    init_xy: [f64; 4],
    goal_xy: [f64; 4],
    transit_z_m: f64,
    motion: MotionParams,
    released_in_goal: bool,
    lift_from: Option<Pose>,
    fresh: bool,
    /// The placement motion was replaced by the action's.
    pub placed_by_action: bool,
}

fn inside(xy: [f64; 4], p: &Pose) -> bool {
    let t = p.translation.vector;
    t.x >= xy[0] && t.x <= xy[2] && t.y >= xy[1] && t.y <= xy[3]
}

impl<'a> GymCell<'a> {
    /// Wrap `inner` for one step of a policy on `task`.
    pub fn new(inner: &'a mut dyn Cell, task: &PackingTask, intercept: Intercept) -> Self {
        let grow = |(r, _): ([f64; 4], f64)| [r[0] - 0.02, r[1] - 0.02, r[2] + 0.02, r[3] + 0.02];
        Self {
            inner,
            intercept,
            init_xy: grow(PackingTask::bin_region(&task.init_bin, 0.0)),
            goal_xy: grow(PackingTask::bin_region(&task.goal_bin, 0.0)),
            transit_z_m: task.transit_z_m(),
            motion: MotionParams::default(),
            released_in_goal: false,
            lift_from: None,
            fresh: false,
            placed_by_action: false,
        }
    }

    /// For the step right after an observation moved the arm home
    /// (`observed`; deployment on the hardware cell): the first command,
    /// when it is a motion whose every waypoint is where the tool already is
    /// (0.1 mm, 1 mrad; the step's own move home), is answered as reached
    /// without commanding it again, so the cell receives the commands it
    /// would without the observation. Off by default.
    pub fn after_observation(mut self, observed: bool) -> Self {
        self.fresh = observed;
        self
    }

    /// The outcome of a motion to where the tool already is, if `w` is one.
    fn already_there(&self, w: &[Waypoint]) -> Option<MotionOutcome> {
        let here = self.inner.tool_pose();
        let there = |w: &Waypoint| {
            (w.pose.translation.vector - here.translation.vector).norm() <= 1e-4
                && w.pose.rotation.angle_to(&here.rotation) <= 1e-3
        };
        (!w.is_empty() && w.iter().all(there)).then_some(MotionOutcome {
            reached: true,
            ticks: 0,
            final_pose: here,
            path_length_m: 0.0,
            lost_object: false,
        })
    }

    fn low(&self, p: &Pose) -> bool {
        p.translation.z < self.transit_z_m - 0.005
    }

    fn apply_residual(&self, w: &[Waypoint], r: &Residual, slot_yaw: f64) -> Vec<Waypoint> {
        let held = self.inner.vacuum_ok();
        let (c, s) = (slot_yaw.cos(), slot_yaw.sin());
        let place = Vector3::new(
            c * r.place_xy_m[0] - s * r.place_xy_m[1],
            s * r.place_xy_m[0] + c * r.place_xy_m[1],
            0.0,
        );
        let turn = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), r.place_yaw_rad);
        w.iter()
            .map(|wp| {
                let mut p = wp.pose;
                if held && !self.released_in_goal && inside(self.goal_xy, &p) {
                    if place != Vector3::zeros() {
                        p.translation.vector += place;
                    }
                    if r.place_z_m != 0.0 && self.low(&wp.pose) {
                        p.translation.vector.z += r.place_z_m;
                    }
                    if r.place_yaw_rad != 0.0 {
                        p.rotation = turn * p.rotation;
                    }
                } else if !held && inside(self.init_xy, &p) {
                    if r.pick_xy_m != [0.0; 2] {
                        p.translation.vector += Vector3::new(r.pick_xy_m[0], r.pick_xy_m[1], 0.0);
                    }
                } else if self.released_in_goal
                    && inside(self.goal_xy, &p)
                    && self.low(&wp.pose)
                    && r.correct_xy_m != [0.0; 2]
                {
                    p.translation.vector += Vector3::new(r.correct_xy_m[0], r.correct_xy_m[1], 0.0);
                }
                Waypoint::new(p, wp.speed_mps)
            })
            .collect()
    }
}

impl Cell for GymCell<'_> {
    fn move_through(&mut self, waypoints: &[Waypoint]) -> Result<MotionOutcome, CellError> {
        if std::mem::take(&mut self.fresh) {
            if let Some(out) = self.already_there(waypoints) {
                return Ok(out);
            }
        }
        match self.intercept {
            Intercept::None => self.inner.move_through(waypoints),
            Intercept::Residual {
                residual,
                slot_yaw_rad,
            } => {
                if residual.is_zero() {
                    return self.inner.move_through(waypoints);
                }
                let w = self.apply_residual(waypoints, &residual, slot_yaw_rad);
                self.inner.move_through(&w)
            }
            Intercept::Place {
                params,
                slot_yaw_rad,
            } => {
                if let Some(from) = self.lift_from.take() {
                    // after the action's release: straight up first
                    let mut w = vec![Waypoint::new(
                        at_height(&from, self.transit_z_m.max(from.translation.z)),
                        self.motion.approach_speed_mps,
                    )];
                    w.extend_from_slice(waypoints);
                    return self.inner.move_through(&w);
                }
                let last = waypoints.last().map(|w| w.pose);
                match last {
                    Some(release)
                        if !self.placed_by_action
                            && self.inner.vacuum_ok()
                            && inside(self.goal_xy, &release)
                            && self.low(&release) =>
                    {
                        let from_z = self.inner.tool_pose().translation.z;
                        let w = place_motion(&release, slot_yaw_rad, &params, from_z, &self.motion);
                        let out = self.inner.move_through(&w);
                        // a motion the cell refused before moving (out of
                        // the arm's reach) placed nothing: the pipeline tries
                        // another slot, whose placement is intercepted again
                        if !matches!(out, Err(CellError::Unreachable(_))) {
                            self.placed_by_action = true;
                            self.lift_from = w.last().map(|w| w.pose);
                        }
                        out
                    }
                    _ => self.inner.move_through(waypoints),
                }
            }
        }
    }

    fn suction(&mut self, on: bool) -> Result<bool, CellError> {
        self.fresh = false;
        if !on && self.inner.vacuum_ok() && inside(self.goal_xy, &self.inner.tool_pose()) {
            self.released_in_goal = true;
        }
        self.inner.suction(on)
    }

    fn vacuum_ok(&self) -> bool {
        self.inner.vacuum_ok()
    }

    fn capture(&mut self, camera: CameraId) -> Result<Capture, CellError> {
        self.inner.capture(camera)
    }

    fn hold(&mut self, duration_s: f64) -> Result<(), CellError> {
        self.fresh = false;
        self.inner.hold(duration_s)
    }

    fn stop(&mut self) {
        self.inner.stop()
    }

    fn tool_pose(&self) -> Pose {
        self.inner.tool_pose()
    }

    fn elapsed_ticks(&self) -> u64 {
        self.inner.elapsed_ticks()
    }

    fn tick_s(&self) -> f64 {
        self.inner.tick_s()
    }

    fn can_reach(&self, poses: &[Pose]) -> bool {
        self.inner.can_reach(poses)
    }
}
