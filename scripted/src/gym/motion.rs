//! `tightpack/PackMotion-v0`: tool-level control at `control_hz` (10 Hz).
//!
//! Action (all in [-1, 1]): tool Cartesian velocity x, y, z and yaw rate as
//! fractions of the cell's limits (`tool.max_speed_mps`,
//! `tool.max_yaw_rate_radps`), and suction (> 0 on, <= 0 off). The tool is
//! kept inside a workspace box over both bins (velocity components pushing
//! out of it are zeroed; [`workspace_m`]). The whole task — pick from the
//! random pile in B_init, carry, place in the grid of B_goal (Sec. III) — is
//! learnable here; a cell with `[[extra_goal_bins]]` (a pile sorted into
//! separate boxes, Sec. VI-D) works the same way over every goal bin.
//!
//! Observation: `depth` (B_init's camera, B_goal's camera, then the camera
//! of every extra goal bin: 2 channels for the paper's cell),
//! `proprio` (tool x, y, z, cos yaw, sin yaw, vx, vy, vz, suction, attached,
//! vacuum-ok), `object_dims` (of the held object, else of the next slot's
//! object; largest first), `target_slot` (x, y, z, cos yaw, sin yaw of the
//! next slot not filled), `task` (fraction of slots filled, fraction of the
//! step limit used).
//!
//! Reward terms (`info["reward/…"]`): slot_progress (reduction of the
//! clipped mean slot error, ×10 over the whole task), reach (reduction of
//! the tool's distance to the nearest object not yet in B_goal while nothing
//! is held, ×2 per metre), success (+10), damage (−1 per contact above
//! `tool.damage_force_n`), drop (−0.5 per object falling off the cup),
//! failure (−5 per object leaving both bins), time (−0.001 per step).
//! Terminated on success (damage, drops and objects leaving the bins are
//! reward terms only); truncated at the step limit.

use nalgebra::{Point3, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use tightpack_env::arrangement::TargetArrangement;
use tightpack_env::camera::DepthCamera;
use tightpack_env::config::CellConfig;
use tightpack_env::scenario::build_scenario;
use tightpack_env::world::SimWorld;
use tightpack_env::{SceneBox, TpError, TpResult};

use super::observe::{sorted_dims, write_proprio, write_slot_progress, zero_fields, Sensor};
use super::options::{image_field, vector_field, EnvOptions};
use super::render::render_pair;
use super::reward::{
    count_events, counted_events, objects_out_of_bins, progress, reward_range, weights, Progress,
    SLOT_ERROR_CAP_M,
};
use super::{EnvSpec, FieldBuf, GymEnv, ObsLayout, StepResult};

/// The registered id.
pub const ID: &str = "tightpack/PackMotion-v0";

/// Names of the info vector entries, in order.
pub const INFO_KEYS: [&str; 11] = [
    "reward/slot_progress",
    "reward/reach",
    "reward/success",
    "reward/damage",
    "reward/drop",
    "reward/failure",
    "reward/time",
    "slots_filled",
    "slot_error_m",
    "success",
    "sim_time_s",
];

const RENDER_W: usize = 160;
const RENDER_H: usize = 120;

/// Lower corner of the tool workspace (world m): over both bins of the
/// default cell, below the cameras.
pub const WS_MIN: [f64; 3] = [0.25, -0.40, 0.0];
/// Upper corner of the tool workspace (world m).
pub const WS_MAX: [f64; 3] = [0.75, 0.55, 0.45];

/// How far the workspace reaches beyond an extra goal bin's outer walls
/// (m, in x and y).
pub const WS_BIN_MARGIN_M: f64 = 0.05;

/// The tool workspace of `cell` (world m, lower and upper corner):
/// [`WS_MIN`]..[`WS_MAX`], grown in x and y to cover every extra goal bin's
/// outer footprint plus [`WS_BIN_MARGIN_M`]. The paper's cell (no extra goal
/// bin) keeps the constant box.
pub fn workspace_m(cell: &CellConfig) -> ([f64; 3], [f64; 3]) {
    let (mut lo, mut hi) = (WS_MIN, WS_MAX);
    for k in 1..cell.num_goal_bins() {
        let Some(b) = cell.goal_bin_at(k) else {
            continue;
        };
        let pose = b.pose.pose();
        let hx = 0.5 * b.inner_size_m[0] + b.wall_thickness_m + WS_BIN_MARGIN_M;
        let hy = 0.5 * b.inner_size_m[1] + b.wall_thickness_m + WS_BIN_MARGIN_M;
        for (sx, sy) in [(-1.0, -1.0), (-1.0, 1.0), (1.0, -1.0), (1.0, 1.0)] {
            let c = pose * Point3::new(sx * hx, sy * hy, 0.0);
            for (j, v) in [c.x, c.y].into_iter().enumerate() {
                lo[j] = lo[j].min(v);
                hi[j] = hi[j].max(v);
            }
        }
    }
    (lo, hi)
}

/// The spec of `PackMotion-v0` under `opts`.
pub fn spec(opts: &EnvOptions, cell: &CellConfig) -> EnvSpec {
    let cams = cameras(cell);
    let max_range = cams
        .iter()
        .filter_map(|c| crate::sim_cell::camera_config(cell, *c).map(|k| k.max_range_m))
        .fold(0.0, f64::max);
    EnvSpec {
        id: ID.into(),
        obs: vec![
            image_field("depth", cams.len(), opts, max_range),
            vector_field("proprio", 11, -10.0, 10.0),
            vector_field("object_dims", 3, 0.0, 1.0),
            vector_field("target_slot", 5, -10.0, 10.0),
            vector_field("task", 2, 0.0, 1.0),
        ],
        action_low: vec![-1.0; 5],
        action_high: vec![1.0; 5],
        action_names: ["vx", "vy", "vz", "yaw_rate", "suction"]
            .map(String::from)
            .to_vec(),
        info_keys: INFO_KEYS.map(String::from).to_vec(),
        max_episode_steps: opts.max_episode_steps.unwrap_or(1500),
        render_shape: [RENDER_H, 2 * RENDER_W, 3],
        step_period_s: 1.0 / opts.control_hz,
        reward_range: reward_range(
            opts.scenario.num_objects(),
            TIME_PENALTY,
            -REACH_WEIGHT * REACH_CAP_M,
            REACH_WEIGHT * REACH_CAP_M,
        ),
    }
}

/// The cameras observed, one `depth` channel each: B_init's, B_goal's, then
/// every extra goal bin's.
fn cameras(cell: &CellConfig) -> Vec<crate::cell::CameraId> {
    use crate::cell::CameraId;
    super::sim_env::observed_cameras(cell, &[CameraId::Init, CameraId::Goal])
}

/// One `PackMotion-v0` environment.
pub struct PackMotion {
    spec: EnvSpec,
    layout: ObsLayout,
    opts: EnvOptions,
    cell: CellConfig,
    ticks_per_step: u64,
    world: Option<SimWorld>,
    target: Option<TargetArrangement>,
    sensors: Vec<Sensor>,
    render_cams: [DepthCamera; 2],
    /// The tool workspace ([`workspace_m`]).
    workspace_m: ([f64; 3], [f64; 3]),
    rng: ChaCha8Rng,
    boxes: Vec<SceneBox>,
    prog: Progress,
    reach_m: f64,
    /// Objects outside both bins after the last step.
    out_count: usize,
    terms: [f64; 7],
    steps: u32,
    success: bool,
}

impl PackMotion {
    /// Build from validated options.
    pub fn new(opts: EnvOptions) -> TpResult<Self> {
        let cell = opts.cell_config()?;
        let spec = spec(&opts, &cell);
        let dt = cell.physics.dt_s;
        let ticks_per_step = ((1.0 / opts.control_hz) / dt).round().max(1.0) as u64;
        let sensors = cameras(&cell)
            .into_iter()
            .map(|c| {
                let cfg = crate::sim_cell::camera_config(&cell, c).ok_or_else(|| {
                    TpError::NotFound(format!("camera {c:?}: the cell has no such camera"))
                })?;
                Sensor::new(cfg, opts.image_size, opts.camera_noise)
            })
            .collect::<TpResult<Vec<_>>>()?;
        let workspace_m = workspace_m(&cell);
        let render_cams = [
            DepthCamera::new(&cell.init_camera)?.with_resolution(RENDER_W, RENDER_H)?,
            DepthCamera::new(&cell.goal_camera)?.with_resolution(RENDER_W, RENDER_H)?,
        ];
        Ok(Self {
            layout: ObsLayout::resolve(&spec)?,
            spec,
            opts,
            cell,
            ticks_per_step,
            world: None,
            target: None,
            sensors,
            render_cams,
            workspace_m,
            rng: ChaCha8Rng::seed_from_u64(0),
            boxes: Vec::new(),
            prog: Progress::default(),
            reach_m: 0.0,
            out_count: 0,
            terms: [0.0; 7],
            steps: 0,
            success: false,
        })
    }

    fn sense(&mut self) {
        let Some(world) = &self.world else { return };
        world.scene_boxes_into(&mut self.boxes);
        let t = world.time_s();
        for s in &mut self.sensors {
            s.capture(&self.boxes, &mut self.rng, t);
        }
    }

    /// Distance from the cup to the top centre of the nearest object not yet
    /// inside a goal bin (0 when there is none).
    fn reach_distance(world: &SimWorld) -> f64 {
        reach_distance(world)
    }

    fn world(&self) -> TpResult<&SimWorld> {
        self.world
            .as_ref()
            .ok_or_else(|| TpError::Command(format!("{ID}: reset() before step()")))
    }
}

/// The `reward/time` term of every step.
pub const TIME_PENALTY: f64 = -0.001;

/// Weight of the `reward/reach` term (per metre the cup comes closer).
pub const REACH_WEIGHT: f64 = 2.0;

/// The `reward/reach` term's distance is clipped at this (m): an object
/// knocked far off the cell changes the term by at most
/// `REACH_WEIGHT * REACH_CAP_M` in a step.
pub const REACH_CAP_M: f64 = 2.0;

/// Distance (ground truth, m) from the cup to the top centre of the nearest
/// object not yet inside a goal bin (B_goal or an extra goal bin; 0 when
/// there is none): the `reward/reach` term's measure.
pub fn reach_distance(world: &SimWorld) -> f64 {
    {
        let tool = Point3::from(world.tool_pose().translation.vector);
        let cfg = world.config();
        let goals: Vec<_> = (0..cfg.num_goal_bins())
            .filter_map(|k| cfg.goal_bin_at(k))
            .map(|b| (b.pose.pose(), b.inner_size_m))
            .collect();
        (0..world.num_objects())
            .filter(|&i| {
                let p = Point3::from(world.object_pose(i).translation.vector);
                !goals.iter().any(|(gp, inner)| {
                    let l = gp.inverse_transform_point(&p);
                    l.x.abs() <= 0.5 * inner[0] && l.y.abs() <= 0.5 * inner[1]
                })
            })
            .map(|i| {
                let pose = world.object_pose(i);
                let half_h = 0.5 * world.object_info(i).size_m.min();
                let top = Point3::from(pose.translation.vector) + Vector3::new(0.0, 0.0, half_h);
                (top - tool).norm()
            })
            .fold(None, |acc: Option<f64>, d| {
                Some(acc.map_or(d, |a| a.min(d)))
            })
            .unwrap_or(0.0)
            .min(REACH_CAP_M)
    }
}

impl GymEnv for PackMotion {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    fn reset(&mut self, seed: u64) -> TpResult<()> {
        let sc = build_scenario(&self.cell, &self.opts.scenario, seed)?;
        let mut world = sc.world;
        world.drain_events();
        self.rng = tightpack_env::seeds::rng(seed, tightpack_env::seeds::Stream::MotionEnv);
        self.prog = progress(&world, &sc.target, self.opts.success_tolerance_m);
        self.reach_m = Self::reach_distance(&world);
        self.out_count = objects_out_of_bins(&world);
        self.world = Some(world);
        self.target = Some(sc.target);
        self.terms = [0.0; 7];
        self.steps = 0;
        self.success = false;
        self.sense();
        Ok(())
    }

    fn step(&mut self, action: &[f32]) -> TpResult<StepResult> {
        self.world()?;
        let ticks = self.ticks_per_step;
        let tol = self.opts.success_tolerance_m;
        let (Some(world), Some(target)) = (self.world.as_mut(), self.target.as_ref()) else {
            unreachable!("checked above")
        };
        let tool_cfg = &world.config().tool;
        let (max_v, max_w) = (tool_cfg.max_speed_mps, tool_cfg.max_yaw_rate_radps);
        let p = world.tool_pose().translation.vector;
        let mut v = Vector3::new(action[0] as f64, action[1] as f64, action[2] as f64) * max_v;
        let (lo, hi) = self.workspace_m;
        for k in 0..3 {
            if (p[k] <= lo[k] && v[k] < 0.0) || (p[k] >= hi[k] && v[k] > 0.0) {
                v[k] = 0.0;
            }
        }
        world.set_tool_velocity(v, action[3] as f64 * max_w)?;
        let want_suction = action[4] > 0.0;
        if want_suction && !world.suction_active() {
            world.suction_on();
        } else if !want_suction && world.suction_active() {
            world.suction_off();
        }
        world.step_n(ticks);
        let ev = count_events(world);
        let prog = progress(world, target, tol);
        let reach = if world.attached().is_none() {
            Self::reach_distance(world)
        } else {
            self.reach_m
        };
        let out_count = objects_out_of_bins(world);
        let newly_out = out_count.saturating_sub(self.out_count);
        self.out_count = out_count;
        let success = prog.slots_filled == target.slots.len();
        self.terms = [
            weights::SLOT_PROGRESS * (self.prog.mean_clipped_error_m - prog.mean_clipped_error_m)
                / SLOT_ERROR_CAP_M,
            REACH_WEIGHT * (self.reach_m - reach),
            if success { weights::SUCCESS } else { 0.0 },
            weights::DAMAGE * counted_events(ev.damage.into()),
            weights::DROP * counted_events(ev.drops.into()),
            weights::FAILURE * newly_out as f64,
            TIME_PENALTY,
        ];
        self.prog = prog;
        self.reach_m = reach;
        self.steps += 1;
        self.success = success;
        self.sense();
        Ok(StepResult {
            reward: self.terms.iter().sum(),
            terminated: success,
            truncated: false,
        })
    }

    fn write_obs(&self, out: &mut [FieldBuf<'_>]) {
        let (Some(world), Some(target)) = (&self.world, &self.target) else {
            // Never reset: zeros (the batch refuses to step before reset).
            zero_fields(out);
            return;
        };
        let l = self.layout;
        for (c, s) in self.sensors.iter().enumerate() {
            s.write(&mut out[l.depth], c);
        }
        write_proprio(&mut out[l.proprio], world);
        let slot = self.prog.next_slot.and_then(|j| target.slots.get(j));
        let dims = match (world.attached(), slot) {
            (Some(i), _) => sorted_dims(&world.object_info(i).size_m),
            (None, Some(s)) => sorted_dims(&s.size_m),
            (None, None) => [0.0; 3],
        };
        if let Some(s) = out[l.object_dims].as_f32_mut() {
            s.copy_from_slice(&dims);
        }
        write_slot_progress(
            out,
            &l,
            slot,
            self.prog.slots_filled,
            target.slots.len(),
            self.steps,
            self.spec.max_episode_steps,
        );
    }

    fn write_info(&self, out: &mut [f64]) {
        out[..7].copy_from_slice(&self.terms);
        out[7] = self.prog.slots_filled as f64;
        out[8] = self.prog.mean_clipped_error_m;
        out[9] = self.success as u8 as f64;
        out[10] = self.world.as_ref().map_or(0.0, |w| w.time_s());
    }

    fn render_rgb(&self, out: &mut [u8]) {
        match &self.world {
            Some(w) => render_pair(w, &self.render_cams, out, RENDER_W, RENDER_H),
            None => out.fill(0),
        }
    }
}
