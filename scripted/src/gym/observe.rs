//! The sensed observation the action abstractions share: depth images from
//! the cell's cameras ([`Sensor`]), proprioception ([`write_proprio`]), the
//! `slot` and `progress` fields ([`write_slot_progress`]), and the helpers
//! that keep every observed value finite.
//!
//! Ground truth (object poses) is used only for rewards, the termination test
//! and the `slots_filled` statistic, never written into an observation
//! except the flagged `target_slot` index choice (the next slot not yet
//! filled), which the scripted pipeline would track from its own placements.

use nalgebra::{Point3, Vector3};
use rand_chacha::ChaCha8Rng;
use tightpack_env::arrangement::Slot;
use tightpack_env::camera::{DepthCamera, RenderOptions};
use tightpack_env::config::CameraConfig;
use tightpack_env::world::SimWorld;
use tightpack_env::{DepthFrame, Pose, SceneBox, TpResult};

use super::FieldBuf;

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
