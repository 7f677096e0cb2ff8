//! What the action abstractions share: options, the sensed observation
//! (depth images from the cell's cameras, proprioception), the reward terms
//! computed from the metrics, failure detection and the shaded render.
//!
//! Ground truth (object poses) is used only for rewards, the termination test
//! and the `slots_filled` statistic, never written into an observation
//! except the flagged `target_slot` index choice (the next slot not yet
//! filled), which the scripted pipeline would track from its own placements.

use nalgebra::{Point3, Vector3};
use rand_chacha::ChaCha8Rng;
use serde::Deserialize;
use tightpack_env::arrangement::{Slot, TargetArrangement};
use tightpack_env::camera::{DepthCamera, RenderOptions};
use tightpack_env::config::{CameraConfig, CellConfig};
use tightpack_env::geom::{MASK_BIN, MASK_NONE, MASK_TOOL};
use tightpack_env::metrics::{assign_slots, PlacedObject};
use tightpack_env::scenario::ScenarioConfig;
use tightpack_env::world::{SimEvent, SimWorld};
use tightpack_env::{DepthFrame, Pose, SceneBox, TpError, TpResult};

use super::{Dtype, FieldBuf, FieldSpec};

/// How the depth image is delivered.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum ImageDtype {
    /// `uint8`, nearer = brighter, 0 = no return (CNN policies).
    #[default]
    Uint8,
    /// `float32` depth in metres, 0 = no return (`normalized_image=True`).
    Float32,
}

/// Options shared by every environment id (JSON object; unknown keys are
/// rejected). Defaults in parentheses.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EnvOptions {
    /// Path of a cell TOML (None: the default cell, `config/cell.toml`).
    pub cell: Option<String>,
    /// The scenario (default: 9 soap bars, wide face, auto grid).
    pub scenario: ScenarioConfig,
    /// Side of the square depth images (64).
    pub image_size: usize,
    /// Element type of the depth images (`uint8`).
    pub image_dtype: ImageDtype,
    /// Step limit (None: the id's default).
    pub max_episode_steps: Option<u32>,
    /// Pipeline steps per object an episode of the ids that run the scripted
    /// pipeline may use (`PackPlace-v0`'s budget, `PackResidual-v0`'s
    /// default step limit): `tightpack eval`'s budget, 6 (1..=100).
    pub pipeline_steps_per_object: usize,
    /// Control rate of the motion-level env (10 Hz).
    pub control_hz: f64,
    /// Simulate the SR300 noise model on the observation images (true).
    pub camera_noise: bool,
    /// A slot counts as filled when an object is within this ADI (m) of it
    /// (0.01, the paper's ε of Sec. III).
    pub success_tolerance_m: f64,
    /// Noise level of Sec. VI-E (`"none"`, `"low"`, `"high"`; `"low"`) for
    /// the ids that run the scripted primitives on a `SimCell`
    /// (`PackPlace-v0`, `PackPrimitive-v1`, `PackResidual-v0`): execution
    /// noise on every commanded motion and perception noise on the pose
    /// estimates, as in `tightpack eval --noise`.
    pub noise: crate::noise::NoiseLevel,
    /// A testing knob: panic inside a chosen step of a chosen episode
    /// (`{"seed": S, "panic_at_step": K}`, see [`super::fault`]; None).
    #[serde(deserialize_with = "super::fault::deserialize_option")]
    pub fault_injection: Option<super::fault::FaultInjection>,
}

impl Default for EnvOptions {
    fn default() -> Self {
        Self {
            cell: None,
            scenario: ScenarioConfig::default(),
            image_size: 64,
            image_dtype: ImageDtype::Uint8,
            max_episode_steps: None,
            pipeline_steps_per_object: 6,
            control_hz: 10.0,
            camera_noise: true,
            success_tolerance_m: 0.01,
            noise: crate::noise::NoiseLevel::Low,
            fault_injection: None,
        }
    }
}

impl EnvOptions {
    /// Parse and validate the JSON options.
    pub fn from_json(json: &str) -> TpResult<Self> {
        let o: EnvOptions =
            serde_json::from_str(json).map_err(|e| TpError::Parse(format!("env options: {e}")))?;
        if !(8..=256).contains(&o.image_size) {
            return Err(TpError::config("image_size", o.image_size, "[8, 256]"));
        }
        if !(o.control_hz.is_finite() && o.control_hz >= 1.0 && o.control_hz <= 120.0) {
            return Err(TpError::config("control_hz", o.control_hz, "[1, 120]"));
        }
        if !(o.success_tolerance_m.is_finite()
            && o.success_tolerance_m > 0.0
            && o.success_tolerance_m <= 0.1)
        {
            return Err(TpError::config(
                "success_tolerance_m",
                o.success_tolerance_m,
                "(0, 0.1]",
            ));
        }
        if !(1..=100).contains(&o.pipeline_steps_per_object) {
            return Err(TpError::config(
                "pipeline_steps_per_object",
                o.pipeline_steps_per_object,
                "[1, 100]",
            ));
        }
        if o.max_episode_steps == Some(0) {
            return Err(TpError::config("max_episode_steps", 0, ">= 1"));
        }
        Ok(o)
    }

    /// The cell configuration these options name.
    pub fn cell_config(&self) -> TpResult<CellConfig> {
        match &self.cell {
            None => Ok(CellConfig::default()),
            Some(path) => {
                let text = std::fs::read_to_string(path)
                    .map_err(|e| TpError::Io(format!("{path}: {e}")))?;
                let cfg = CellConfig::from_toml_str(&text)?;
                cfg.validate()?;
                Ok(cfg)
            }
        }
    }
}

/// The spec of a depth image field.
pub fn image_field(name: &str, channels: usize, opts: &EnvOptions, max_range_m: f64) -> FieldSpec {
    let s = opts.image_size;
    match opts.image_dtype {
        ImageDtype::Uint8 => FieldSpec {
            name: name.into(),
            shape: vec![channels, s, s],
            dtype: Dtype::U8,
            low: 0.0,
            high: 255.0,
            is_image: true,
        },
        ImageDtype::Float32 => FieldSpec {
            name: name.into(),
            shape: vec![channels, s, s],
            dtype: Dtype::F32,
            low: 0.0,
            high: max_range_m as f32,
            is_image: true,
        },
    }
}

/// A float vector field.
pub fn vector_field(name: &str, len: usize, low: f32, high: f32) -> FieldSpec {
    FieldSpec {
        name: name.into(),
        shape: vec![len],
        dtype: Dtype::F32,
        low,
        high,
        is_image: false,
    }
}

/// A depth camera at observation resolution plus the state needed to render
/// it deterministically (its own noise stream).
#[derive(Debug, Clone)]
pub struct Sensor {
    cam: DepthCamera,
    opts: RenderOptions,
    frame: DepthFrame,
    near_m: f32,
    far_m: f32,
}

impl Sensor {
    /// A `size`×`size` version of `cfg` (the focal length scaled with the
    /// width, a square crop's intrinsics per [`DepthCamera::with_resolution`]).
    pub fn new(cfg: &CameraConfig, size: usize, noise: bool) -> TpResult<Self> {
        let cam = DepthCamera::new(cfg)?.with_resolution(size, size)?;
        let mut opts = RenderOptions::from_config(cfg);
        opts.noise = opts.noise && noise;
        // uint8 encoding window: from 2 cm beyond the floor under the camera
        // to 30 cm above it (the bins are 11 cm deep, the tool passes above).
        let h = (cfg.eye_m[2] - cfg.look_at_m[2]).abs().max(0.3);
        Ok(Self {
            cam,
            opts,
            frame: DepthFrame {
                width: size,
                height: size,
                depth_m: vec![0.0; size * size],
                mask: vec![0; size * size],
                stamp_s: 0.0,
            },
            near_m: (h - 0.30) as f32,
            far_m: (h + 0.02) as f32,
        })
    }

    /// Render the current scene.
    pub fn capture(&mut self, boxes: &[SceneBox], rng: &mut ChaCha8Rng, stamp_s: f64) {
        self.cam
            .render_into(boxes, &self.opts, rng, stamp_s, &mut self.frame);
    }

    /// The last frame.
    pub fn frame(&self) -> &DepthFrame {
        &self.frame
    }

    /// Resample a capture of a real (or emulated) camera into this sensor's
    /// image: each pixel takes the depth, along this camera's optical axis,
    /// of the world point (`points_m`, a capture's cloud) that projects
    /// nearest to its centre within half a pixel; 0 (no return) where none
    /// does. The sensor's pose and intrinsics are those of the cell
    /// configuration, so a policy sees the image it was trained on whatever
    /// the capturing camera's resolution; no noise is added (the capture
    /// has its own).
    pub fn set_from_points(&mut self, points_m: &[Point3<f64>], stamp_s: f64) {
        let k = *self.cam.intrinsics();
        let (w, h) = (k.width, k.height);
        let cam_from_world = self.cam.world_from_camera().inverse();
        let mut best = vec![f64::INFINITY; w * h];
        self.frame.depth_m.iter_mut().for_each(|d| *d = 0.0);
        for p in points_m {
            let c = cam_from_world * p;
            if !(c.z.is_finite() && c.z > 1e-6) {
                continue;
            }
            let u = k.fx * c.x / c.z + k.cx;
            let v = k.fy * c.y / c.z + k.cy;
            let (ui, vi) = (u.round(), v.round());
            if !(ui >= 0.0 && vi >= 0.0 && ui < w as f64 && vi < h as f64) {
                continue;
            }
            let i = vi as usize * w + ui as usize;
            let d2 = (u - ui).powi(2) + (v - vi).powi(2);
            if d2 < best[i] {
                best[i] = d2;
                self.frame.depth_m[i] = c.z as f32;
            }
        }
        self.frame.mask.iter_mut().for_each(|m| *m = 0);
        self.frame.stamp_s = stamp_s;
    }

    /// Write the last frame into one channel of an image field.
    pub fn write(&self, out: &mut FieldBuf<'_>, channel: usize) {
        let n = self.frame.depth_m.len();
        let depth = &self.frame.depth_m;
        match out {
            FieldBuf::F32(s) => {
                let dst = &mut s[channel * n..(channel + 1) * n];
                for (d, &v) in dst.iter_mut().zip(depth) {
                    *d = if v.is_finite() && v > 0.0 { v } else { 0.0 };
                }
            }
            FieldBuf::U8(s) => {
                let dst = &mut s[channel * n..(channel + 1) * n];
                let span = self.far_m - self.near_m;
                for (d, &v) in dst.iter_mut().zip(depth) {
                    *d = if v.is_finite() && v > 0.0 {
                        let x = ((self.far_m - v) / span).clamp(0.0, 1.0);
                        (1.0 + x * 254.0).round() as u8
                    } else {
                        0
                    };
                }
            }
        }
    }
}

/// Reward weights (documented in `python/tightpack/envs.py` too).
pub mod weights {
    /// Per unit of mean clipped slot error removed (fraction of
    /// [`super::SLOT_ERROR_CAP_M`]).
    pub const SLOT_PROGRESS: f64 = 10.0;
    /// Once, when every slot is filled.
    pub const SUCCESS: f64 = 10.0;
    /// Per possible-damage contact.
    pub const DAMAGE: f64 = -1.0;
    /// Per object falling off the cup.
    pub const DROP: f64 = -0.5;
    /// Per object newly outside both bins (once, on the step it leaves).
    pub const FAILURE: f64 = -5.0;
}

/// Slot errors are clipped at this ADI (m) in the shaping potential.
pub const SLOT_ERROR_CAP_M: f64 = 0.2;

/// At most this many possible-damage contacts, and this many drops, count
/// in one step's reward (the info's episode statistics count every one):
/// a contact flickering around the threshold during a long primitive step
/// cannot dominate a return, and every reward lies inside the spec's
/// declared `reward_range`.
pub const MAX_COUNTED_EVENTS_PER_STEP: u64 = 10;

/// The number of damage contacts or drops `n` one step's reward counts.
pub fn counted_events(n: u64) -> f64 {
    n.min(MAX_COUNTED_EVENTS_PER_STEP) as f64
}

/// Bounds `[low, high]` of one step's reward for a task of `num_objects`:
/// the base terms at their extremes (slot progress at most ±
/// [`weights::SLOT_PROGRESS`], the mean clipped error lying in
/// `[0, SLOT_ERROR_CAP_M]`; success once; damage and drops at most
/// [`MAX_COUNTED_EVENTS_PER_STEP`] each; every object leaving both bins at
/// once), the time term `time_penalty` (<= 0), and `extra_low` /
/// `extra_high`: the sums of the id's own terms' extremes.
pub fn reward_range(
    num_objects: usize,
    time_penalty: f64,
    extra_low: f64,
    extra_high: f64,
) -> [f64; 2] {
    let k = MAX_COUNTED_EVENTS_PER_STEP as f64;
    let low = -weights::SLOT_PROGRESS
        + weights::DAMAGE * k
        + weights::DROP * k
        + weights::FAILURE * num_objects.max(1) as f64
        + time_penalty
        + extra_low;
    let high = weights::SLOT_PROGRESS + weights::SUCCESS + time_penalty.max(0.0) + extra_high;
    [low, high]
}

/// Ground-truth progress of the target arrangement.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Progress {
    /// Mean over slots of min(ADI of the assigned object, cap) (m).
    pub mean_clipped_error_m: f64,
    /// Slots with an object within the success tolerance.
    pub slots_filled: usize,
    /// Index of the first slot (placement order) not filled, if any.
    pub next_slot: Option<usize>,
}

/// Evaluate the arrangement (Hungarian assignment of objects to slots, ADI).
pub fn progress(world: &SimWorld, target: &TargetArrangement, tol_m: f64) -> Progress {
    let objects: Vec<PlacedObject> = (0..world.num_objects())
        .filter(|&i| world.attached() != Some(i))
        .map(|i| {
            let info = world.object_info(i);
            PlacedObject {
                catalog: info.catalog.clone(),
                size_m: info.size_m,
                pose: world.object_pose(i),
            }
        })
        .collect();
    let m = assign_slots(target, &objects);
    let ns = target.slots.len().max(1);
    let mut sum = 0.0;
    let mut filled = 0;
    let mut next = None;
    for (j, s) in m.iter().enumerate() {
        let e = s
            .map(|s| s.adi_m)
            .filter(|e| e.is_finite())
            .unwrap_or(SLOT_ERROR_CAP_M);
        sum += e.min(SLOT_ERROR_CAP_M);
        if e <= tol_m {
            filled += 1;
        } else if next.is_none() {
            next = Some(j);
        }
    }
    Progress {
        mean_clipped_error_m: sum / ns as f64,
        slots_filled: filled,
        next_slot: next,
    }
}

/// Events of a step, counted.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct EventCounts {
    /// Possible-damage contacts.
    pub damage: u32,
    /// Objects that fell off the cup.
    pub drops: u32,
    /// Releases (suction off while holding).
    pub releases: u32,
    /// Attachments.
    pub attaches: u32,
}

/// Drain and count the world's events.
pub fn count_events(world: &mut SimWorld) -> EventCounts {
    let mut c = EventCounts::default();
    for e in world.drain_events() {
        match e {
            SimEvent::PossibleDamage { .. } => c.damage += 1,
            SimEvent::Detached { .. } => c.drops += 1,
            SimEvent::Released { .. } => c.releases += 1,
            SimEvent::Attached { .. } => c.attaches += 1,
        }
    }
    c
}

/// How many objects lie outside both bins ([`object_out_of_bins`]).
pub fn objects_out_of_bins(world: &SimWorld) -> usize {
    (0..world.num_objects())
        .filter(|&i| out_of_bins(world, i))
        .count()
}

/// The first object lying outside both bins (not held, below the rims,
/// centre outside both bins' outer footprints): lost to the task (its slot
/// can no longer be filled; the others still can, as the pipeline goes on).
pub fn object_out_of_bins(world: &SimWorld) -> Option<usize> {
    (0..world.num_objects()).find(|&i| out_of_bins(world, i))
}

fn out_of_bins(world: &SimWorld, i: usize) -> bool {
    let cfg = world.config();
    let inside = |p: &Point3<f64>, bin: &tightpack_env::config::BinConfig| {
        let local = bin.pose.pose().inverse_transform_point(p);
        let hx = 0.5 * bin.inner_size_m[0] + bin.wall_thickness_m;
        let hy = 0.5 * bin.inner_size_m[1] + bin.wall_thickness_m;
        local.x.abs() <= hx && local.y.abs() <= hy
    };
    let rim = cfg.init_bin.wall_height_m.min(cfg.goal_bin.wall_height_m);
    if world.attached() == Some(i) {
        return false;
    }
    let p = Point3::from(world.object_pose(i).translation.vector);
    if !p.coords.iter().all(|v| v.is_finite()) {
        return true;
    }
    p.z < rim && !inside(&p, &cfg.init_bin) && !inside(&p, &cfg.goal_bin)
}

pub use crate::primitives::slot_yaw;

/// Tool yaw (rad) from its pose (top-down tool: a pure yaw).
pub fn tool_yaw(pose: &Pose) -> f64 {
    let x = pose.rotation * Vector3::x();
    x.y.atan2(x.x)
}

/// A finite value or 0 (no NaN ever reaches an observation).
pub fn finite(v: f64) -> f32 {
    if v.is_finite() {
        v as f32
    } else {
        0.0
    }
}

/// Object sizes sorted largest first.
pub fn sorted_dims(size_m: &Vector3<f64>) -> [f32; 3] {
    let mut d = [size_m.x, size_m.y, size_m.z];
    d.sort_by(|a, b| b.total_cmp(a));
    [finite(d[0]), finite(d[1]), finite(d[2])]
}

/// Render a shaded image of both bins side by side into `out` (`h`×`2w`×3):
/// exact depth (no noise) from each camera at `w`×`h`, colour by what the
/// pixel sees (floor grey, bins tan, objects in hues by index, tool red),
/// brightness from a headlight Lambert term on normals estimated from the
/// depth, and a nearer-is-brighter term.
pub fn render_pair(world: &SimWorld, cams: &[DepthCamera; 2], out: &mut [u8], w: usize, h: usize) {
    let mut boxes = Vec::new();
    world.scene_boxes_into(&mut boxes);
    let mut rng = <ChaCha8Rng as rand::SeedableRng>::seed_from_u64(0);
    for (c, cam) in cams.iter().enumerate() {
        let frame = cam.render(&boxes, &RenderOptions::exact(), &mut rng, world.time_s());
        let point = |u: usize, v: usize| -> Option<Point3<f64>> {
            let d = frame.depth_m[v * w + u];
            (d > 0.0).then(|| cam.deproject(u as f64, v as f64, d as f64))
        };
        let eye = Point3::from(cam.world_from_camera().translation.vector);
        for v in 0..h {
            for u in 0..w {
                let idx = v * w + u;
                let o = (v * 2 * w + c * w + u) * 3;
                let Some(p) = point(u, v) else {
                    out[o..o + 3].copy_from_slice(&[20, 20, 28]);
                    continue;
                };
                let pu = point((u + 1).min(w - 1), v).or_else(|| point(u.saturating_sub(1), v));
                let pv = point(u, (v + 1).min(h - 1)).or_else(|| point(u, v.saturating_sub(1)));
                let to_eye = (eye - p).normalize();
                let lambert = match (pu, pv) {
                    (Some(a), Some(b)) => {
                        let n = (a - p).cross(&(b - p));
                        if n.norm() > 1e-12 {
                            n.normalize().dot(&to_eye).abs()
                        } else {
                            1.0
                        }
                    }
                    _ => 1.0,
                };
                let mask = frame.mask[idx];
                let base: [f64; 3] = match mask {
                    MASK_NONE => [0.55, 0.55, 0.58],
                    MASK_BIN => [0.76, 0.62, 0.42],
                    MASK_TOOL => [0.85, 0.15, 0.12],
                    m => hue(m as usize - 1),
                };
                let shade = 0.35 + 0.65 * lambert;
                for k in 0..3 {
                    out[o + k] = (255.0 * (base[k] * shade).clamp(0.0, 1.0)).round() as u8;
                }
            }
        }
    }
}

fn hue(i: usize) -> [f64; 3] {
    // Golden-angle hues, saturated enough to tell neighbours apart.
    let h = (i as f64 * 0.618_033_988_75).fract() * 6.0;
    let x = 1.0 - (h % 2.0 - 1.0).abs();
    let (r, g, b) = match h as usize {
        0 => (1.0, x, 0.0),
        1 => (x, 1.0, 0.0),
        2 => (0.0, 1.0, x),
        3 => (0.0, x, 1.0),
        4 => (x, 0.0, 1.0),
        _ => (1.0, 0.0, x),
    };
    [0.25 + 0.7 * r, 0.25 + 0.7 * g, 0.25 + 0.7 * b]
}

/// Write the observation fields shared by every id: `slot` (field 3: the next
/// slot's x, y, z in m and cos/sin of its yaw; zeros when none is left) and
/// `progress` (field 4: fraction of slots filled, fraction of the step limit
/// used).
pub fn write_slot_progress(
    out: &mut [FieldBuf<'_>],
    layout: &super::ObsLayout,
    slot: Option<&Slot>,
    slots_filled: usize,
    num_slots: usize,
    steps: u32,
    max_steps: u32,
) {
    let slot_v = match slot {
        Some(s) => {
            let p = s.pose.translation.vector;
            let y = slot_yaw(&s.pose, &s.size_m);
            [
                finite(p.x),
                finite(p.y),
                finite(p.z),
                finite(y.cos()),
                finite(y.sin()),
            ]
        }
        None => [0.0; 5],
    };
    if let Some(s) = out[layout.target_slot].as_f32_mut() {
        s.copy_from_slice(&slot_v);
    }
    if let Some(s) = out[layout.task].as_f32_mut() {
        s[0] = slots_filled as f32 / num_slots.max(1) as f32;
        s[1] = (steps as f32 / max_steps.max(1) as f32).min(1.0);
    }
}

/// Fill every field with zeros (an env observed before its first reset).
pub fn zero_fields(out: &mut [FieldBuf<'_>]) {
    for b in out.iter_mut() {
        match b {
            FieldBuf::U8(s) => s.fill(0),
            FieldBuf::F32(s) => s.fill(0.0),
        }
    }
}

/// Write the `proprio` field shared by every id: tool position (m), cos/sin
/// of the tool yaw, tool linear velocity (m/s), suction on, attached,
/// vacuum ok.
pub fn write_proprio(out: &mut FieldBuf<'_>, world: &SimWorld) {
    let tool = world.tool_pose();
    let (lin, _) = world.tool_velocity();
    let yaw = tool_yaw(&tool);
    let t = tool.translation.vector;
    let proprio = [
        finite(t.x),
        finite(t.y),
        finite(t.z),
        finite(yaw.cos()),
        finite(yaw.sin()),
        finite(lin.x),
        finite(lin.y),
        finite(lin.z),
        world.suction_active() as u8 as f32,
        world.attached().is_some() as u8 as f32,
        world.vacuum_ok() as u8 as f32,
    ];
    if let Some(s) = out.as_f32_mut() {
        s.copy_from_slice(&proprio);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reward_range_is_the_sum_of_the_terms_extremes() {
        // PackPlace-v0 on the default task: slot progress -10 .. 10, success
        // 10, damage and drops at most 10 each (-10, -5), 9 objects leaving
        // both bins (-45), time -0.01, pick_fail -0.5.
        let [lo, hi] = reward_range(9, -0.01, -0.5, 0.0);
        assert!(
            (lo - (-10.0 - 10.0 - 5.0 - 45.0 - 0.01 - 0.5)).abs() < 1e-12,
            "{lo}"
        );
        assert_eq!(hi, 20.0);
        // A term's count beyond the cap does not lower the reward further.
        assert_eq!(counted_events(3), 3.0);
        assert_eq!(counted_events(MAX_COUNTED_EVENTS_PER_STEP), 10.0);
        assert_eq!(counted_events(u64::MAX), 10.0);
        // The worst step the base terms allow is exactly the bound.
        let worst = -weights::SLOT_PROGRESS
            + weights::DAMAGE * counted_events(1_000)
            + weights::DROP * counted_events(1_000)
            + weights::FAILURE * 9.0
            - 0.01
            - 0.5;
        assert_eq!(worst, lo);
    }
}
