//! `tightpack/PackPlace-v0`: one step places the next object.
//!
//! A built-in sense-pick-carry routine that reads only sensed data (the B_init
//! camera's depth, point cloud and instance mask, and the known box
//! dimensions — Sec. IV-A) picks the highest visible object at its top-face
//! centre, lifts it and carries it over the next target slot; the action then
//! sets the placement primitive's parameters, i.e. what ADAPTIVEPUSH
//! (Alg. 2) decides:
//!
//! | index | name | range | meaning |
//! |---|---|---|---|
//! | 0, 1 | `offset_x`, `offset_y` | ±3 cm | pre-push offset from the slot, slot frame |
//! | 2 | `raise` | 0..4 cm | height above the slot at which lowering stops |
//! | 3, 4 | `push_x`, `push_y` | ±4 cm | push vector applied while lowering into the slot |
//! | 5 | `yaw_correction` | ±0.2 rad | added to the slot's yaw |
//!
//! (all components are in [-1, 1] and scaled). ADAPTIVEPUSH's own choice is
//! an offset away from the neighbours with `push = -offset` and `raise` about
//! a quarter of the object height (Sec. VI-E).
//!
//! Not in this core (yet): TOPPLE — an object picked from a face other than
//! the slot's resting face is placed as it is held; FINECORRECTION.
//!
//! Observation: `depth` (1 channel, B_goal's camera), `proprio`,
//! `object_dims`, `target_slot`, `task` as in `PackMotion-v0`.
//! Reward terms: slot_progress, success, damage, drop, failure, pick_fail
//! (−0.5 when no object could be picked), time (−0.01 per step).
//! Terminated on success, damage or an object outside both bins; truncated
//! after `2 × count` steps by default.

use nalgebra::{Point3, Translation3, UnitQuaternion, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use tightpack_env::arrangement::TargetArrangement;
use tightpack_env::camera::DepthCamera;
use tightpack_env::config::CellConfig;
use tightpack_env::scenario::build_scenario;
use tightpack_env::world::SimWorld;
use tightpack_env::{Pose, SceneBox, TpError, TpResult};

use super::common::{
    count_events, image_field, object_out_of_bins, progress, render_pair, slot_yaw, sorted_dims,
    tool_yaw, vector_field, weights, write_proprio, write_slot_progress, zero_fields, EnvOptions,
    EventCounts, Progress, Sensor, SLOT_ERROR_CAP_M,
};
use super::{EnvSpec, FieldBuf, GymEnv, StepResult};

/// The registered id.
pub const ID: &str = "tightpack/PackPlace-v0";

/// Names of the info vector entries, in order.
pub const INFO_KEYS: [&str; 12] = [
    "reward/slot_progress",
    "reward/success",
    "reward/damage",
    "reward/drop",
    "reward/failure",
    "reward/pick_fail",
    "reward/time",
    "slots_filled",
    "slot_error_m",
    "success",
    "sim_time_s",
    "picked",
];

const RENDER_W: usize = 160;
const RENDER_H: usize = 120;
/// Resolution of the pick camera (B_init).
const PICK_W: usize = 213;
const PICK_H: usize = 160;
/// Carry height of the cup (m): above the 11 cm walls with a bar hanging.
const CARRY_Z_M: f64 = 0.24;
/// Longest a motion phase may take (s of simulated time).
const PHASE_TIMEOUT_S: f64 = 6.0;

/// The spec of `PackPlace-v0` under `opts`.
pub fn spec(opts: &EnvOptions, cell: &CellConfig) -> EnvSpec {
    EnvSpec {
        id: ID.into(),
        obs: vec![
            image_field("depth", 1, opts, cell.goal_camera.max_range_m),
            vector_field("proprio", 11, -10.0, 10.0),
            vector_field("object_dims", 3, 0.0, 1.0),
            vector_field("target_slot", 5, -10.0, 10.0),
            vector_field("task", 2, 0.0, 1.0),
        ],
        action_low: vec![-1.0; 6],
        action_high: vec![1.0; 6],
        action_names: [
            "offset_x",
            "offset_y",
            "raise",
            "push_x",
            "push_y",
            "yaw_correction",
        ]
        .map(String::from)
        .to_vec(),
        info_keys: INFO_KEYS.map(String::from).to_vec(),
        max_episode_steps: opts
            .max_episode_steps
            .unwrap_or(2 * opts.scenario.count.max(1) as u32),
        render_shape: [RENDER_H, 2 * RENDER_W, 3],
        step_period_s: 0.0,
    }
}

/// The placement parameters an action stands for (SI units).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlaceParams {
    /// Pre-push offset from the slot in the slot frame (m).
    pub offset_m: [f64; 2],
    /// Height above the slot where lowering stops before the push (m).
    pub raise_m: f64,
    /// Push vector applied while lowering into the slot, slot frame (m).
    pub push_m: [f64; 2],
    /// Yaw added to the slot's (rad).
    pub yaw_correction_rad: f64,
}

impl PlaceParams {
    /// Scale a validated action in [-1, 1]^6.
    pub fn from_action(a: &[f32]) -> Self {
        let a: Vec<f64> = a.iter().map(|&x| x as f64).collect();
        Self {
            offset_m: [0.03 * a[0], 0.03 * a[1]],
            raise_m: 0.02 * (a[2] + 1.0),
            push_m: [0.04 * a[3], 0.04 * a[4]],
            yaw_correction_rad: 0.2 * a[5],
        }
    }
}

/// What the pick camera saw of the chosen object.
#[derive(Debug, Clone, Copy)]
struct SensedTop {
    centre_m: Point3<f64>,
    yaw_rad: f64,
    height_m: f64,
}

/// One `PackPlace-v0` environment.
pub struct PackPlace {
    spec: EnvSpec,
    opts: EnvOptions,
    cell: CellConfig,
    world: Option<SimWorld>,
    target: Option<TargetArrangement>,
    goal_sensor: Sensor,
    pick_cam: DepthCamera,
    pick_opts: tightpack_env::camera::RenderOptions,
    render_cams: [DepthCamera; 2],
    rng: ChaCha8Rng,
    boxes: Vec<SceneBox>,
    prog: Progress,
    terms: [f64; 7],
    steps: u32,
    success: bool,
    picked: bool,
    /// B_goal camera at pick resolution, for the scripted baseline.
    goal_pick_cam: DepthCamera,
    baseline_rng: ChaCha8Rng,
    /// Segments (mask ids) whose pick failed since the last successful pick.
    failed: Vec<u16>,
    last_pick: Option<u16>,
}

fn ticks_for(world: &SimWorld, s: f64) -> u64 {
    (s / world.dt_s()).ceil() as u64
}

/// Move the tool to `pose` and step until it arrives or the phase times out.
fn move_to(world: &mut SimWorld, pose: Pose, ev: &mut EventCounts) -> TpResult<bool> {
    world.set_tool_target(pose)?;
    let limit = ticks_for(world, PHASE_TIMEOUT_S);
    for _ in 0..limit {
        world.step();
        if world.tool_at_target() {
            break;
        }
    }
    let e = count_events(world);
    ev.damage += e.damage;
    ev.drops += e.drops;
    Ok(world.tool_at_target())
}

fn top_down(p: Point3<f64>, yaw: f64) -> Pose {
    Pose::from_parts(
        Translation3::from(p.coords),
        UnitQuaternion::from_euler_angles(0.0, 0.0, yaw),
    )
}

/// The equivalent of `yaw` modulo π closest to `reference` (a cuboid held at
/// its top-face centre looks the same turned by half a turn).
fn closest_half_turn(yaw: f64, reference: f64) -> f64 {
    let mut y = yaw;
    while y - reference > std::f64::consts::FRAC_PI_2 {
        y -= std::f64::consts::PI;
    }
    while y - reference < -std::f64::consts::FRAC_PI_2 {
        y += std::f64::consts::PI;
    }
    y
}

impl PackPlace {
    /// Build from validated options.
    pub fn new(opts: EnvOptions) -> TpResult<Self> {
        let cell = opts.cell_config()?;
        let spec = spec(&opts, &cell);
        let goal_sensor = Sensor::new(&cell.goal_camera, opts.image_size, opts.camera_noise)?;
        let pick_cam = DepthCamera::new(&cell.init_camera)?.with_resolution(PICK_W, PICK_H)?;
        let mut pick_opts = tightpack_env::camera::RenderOptions::from_config(&cell.init_camera);
        pick_opts.noise = pick_opts.noise && opts.camera_noise;
        let render_cams = [
            DepthCamera::new(&cell.init_camera)?.with_resolution(RENDER_W, RENDER_H)?,
            DepthCamera::new(&cell.goal_camera)?.with_resolution(RENDER_W, RENDER_H)?,
        ];
        let goal_pick_cam = DepthCamera::new(&cell.goal_camera)?.with_resolution(PICK_W, PICK_H)?;
        Ok(Self {
            spec,
            opts,
            cell,
            world: None,
            target: None,
            goal_sensor,
            pick_cam,
            pick_opts,
            render_cams,
            rng: ChaCha8Rng::seed_from_u64(0),
            boxes: Vec::new(),
            prog: Progress::default(),
            terms: [0.0; 7],
            steps: 0,
            success: false,
            picked: false,
            failed: Vec::new(),
            last_pick: None,
            goal_pick_cam,
            baseline_rng: ChaCha8Rng::seed_from_u64(1),
        })
    }

    /// Sense B_init and choose the highest object: top-face centre, yaw of
    /// the face's principal axis, height from matching the face's extents to
    /// the known box dimensions (Sec. IV-A, simplified: instance mask from
    /// the renderer, no model registration).
    fn sense_pick(&mut self) -> Option<SensedTop> {
        let world = self.world.as_ref()?;
        world.scene_boxes_into(&mut self.boxes);
        let frame =
            self.pick_cam
                .render(&self.boxes, &self.pick_opts, &mut self.rng, world.time_s());
        let cloud = self.pick_cam.point_cloud(&frame);
        let bin = &world.config().init_bin;
        let bp = bin.pose.pose();
        let n = world.num_objects();
        let mut max_z = vec![f64::NEG_INFINITY; n + 1];
        let mut inside = Vec::with_capacity(cloud.points_m.len());
        for (p, &m) in cloud.points_m.iter().zip(&cloud.mask) {
            let m = m as usize;
            if m == 0 || m > n || self.failed.contains(&(m as u16)) {
                continue;
            }
            let l = bp.inverse_transform_point(p);
            if l.x.abs() > 0.5 * bin.inner_size_m[0] || l.y.abs() > 0.5 * bin.inner_size_m[1] {
                continue;
            }
            max_z[m] = max_z[m].max(p.z);
            inside.push((*p, m));
        }
        // The segment with the largest horizontal top band (points within
        // 4 mm of its highest point): a face lying flat shows its whole area
        // there, a tilted one only a strip. Ties go to the higher object.
        let mut band = vec![0usize; n + 1];
        for (p, m) in &inside {
            if p.z >= max_z[*m] - 0.004 {
                band[*m] += 1;
            }
        }
        let id = (1..=n)
            .filter(|&m| band[m] >= 20)
            .max_by(|&a, &b| band[a].cmp(&band[b]).then(max_z[a].total_cmp(&max_z[b])))?
            as u16;
        let zmax = max_z[id as usize];
        self.last_pick = Some(id);
        let top: Vec<Point3<f64>> = inside
            .iter()
            .filter(|(p, m)| *m == id as usize && p.z >= zmax - 0.004)
            .map(|(p, _)| *p)
            .collect();
        if top.len() < 10 {
            return None;
        }
        let c = top.iter().fold(Vector3::zeros(), |a, p| a + p.coords) / top.len() as f64;
        let (mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0);
        for p in &top {
            let d = p.coords - c;
            sxx += d.x * d.x;
            sxy += d.x * d.y;
            syy += d.y * d.y;
        }
        let yaw = 0.5 * (2.0 * sxy).atan2(sxx - syy);
        let (u, v) = (
            Vector3::new(yaw.cos(), yaw.sin(), 0.0),
            Vector3::new(-yaw.sin(), yaw.cos(), 0.0),
        );
        let range = |axis: &Vector3<f64>| {
            let (lo, hi) = top
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| {
                    let s = (p.coords - c).dot(axis);
                    (lo.min(s), hi.max(s))
                });
            hi - lo
        };
        let (len, wid) = (range(&u), range(&v));
        let size = world.object_info(id as usize - 1).size_m;
        let mut d = [size.x, size.y, size.z];
        d.sort_by(|a, b| b.total_cmp(a));
        let faces = [(d[0], d[1], d[2]), (d[0], d[2], d[1]), (d[1], d[2], d[0])];
        let (_, _, height) = faces
            .iter()
            .copied()
            .min_by(|a, b| {
                let ea = (a.0 - len).abs() + (a.1 - wid).abs();
                let eb = (b.0 - len).abs() + (b.1 - wid).abs();
                ea.total_cmp(&eb)
            })
            .unwrap_or(faces[0]);
        Some(SensedTop {
            centre_m: Point3::new(c.x, c.y, zmax),
            yaw_rad: yaw,
            height_m: height,
        })
    }

    /// Pick at the sensed top-face centre: approach above, descend, suction
    /// on (lowering 2 mm per try, three tries), lift to the carry height.
    fn pick(&mut self, top: &SensedTop, ev: &mut EventCounts) -> TpResult<bool> {
        let Some(world) = self.world.as_mut() else {
            return Ok(false);
        };
        let yaw = closest_half_turn(top.yaw_rad, tool_yaw(&world.tool_pose()));
        let above = Point3::new(top.centre_m.x, top.centre_m.y, CARRY_Z_M);
        move_to(world, top_down(above, yaw), ev)?;
        let mut attached = false;
        for k in 0..3 {
            let z = top.centre_m.z + 0.002 - 0.002 * k as f64;
            move_to(world, top_down(Point3::new(above.x, above.y, z), yaw), ev)?;
            if world.suction_on() {
                attached = true;
                break;
            }
        }
        if !attached {
            world.suction_off();
        }
        move_to(world, top_down(above, yaw), ev)?;
        Ok(attached && world.attached().is_some())
    }

    /// Carry the held object over the slot and run the parametrized
    /// placement: lower at slot + offset to `raise` above the slot, push by
    /// the push vector while lowering to the slot, release, lift.
    fn place(
        &mut self,
        slot: usize,
        held_h: f64,
        p: &PlaceParams,
        ev: &mut EventCounts,
    ) -> TpResult<()> {
        let (Some(world), Some(target)) = (self.world.as_mut(), self.target.as_ref()) else {
            return Ok(());
        };
        let s = &target.slots[slot];
        let sy = slot_yaw(&s.pose, &s.size_m);
        let yaw = closest_half_turn(sy + p.yaw_correction_rad, tool_yaw(&world.tool_pose()));
        let (c, si) = (sy.cos(), sy.sin());
        let rot = |v: [f64; 2]| Vector3::new(c * v[0] - si * v[1], si * v[0] + c * v[1], 0.0);
        let centre = Point3::from(s.pose.translation.vector);
        // Cup height with the held object resting in the slot: the slot's
        // bottom plus the held object's (sensed) height — a bar held on
        // another face than the slot's rests taller or lower (no TOPPLE here).
        let r = s.pose.rotation.to_rotation_matrix();
        let slot_h: f64 = (0..3).map(|k| (r[(2, k)] * s.size_m[k]).abs()).sum();
        let rest_z = centre.z - 0.5 * slot_h + held_h;
        let start = centre + rot(p.offset_m);
        move_to(
            world,
            top_down(Point3::new(start.x, start.y, CARRY_Z_M), yaw),
            ev,
        )?;
        move_to(
            world,
            top_down(Point3::new(start.x, start.y, rest_z + p.raise_m), yaw),
            ev,
        )?;
        let end = start + rot(p.push_m);
        world.set_tool_speed_limit(0.5 * world.config().tool.max_speed_mps)?;
        move_to(
            world,
            top_down(Point3::new(end.x, end.y, rest_z + 0.001), yaw),
            ev,
        )?;
        let max = world.config().tool.max_speed_mps;
        world.set_tool_speed_limit(max)?;
        world.suction_off();
        let settle = ticks_for(world, 0.3);
        world.step_n(settle);
        let e = count_events(world);
        ev.damage += e.damage;
        ev.drops += e.drops;
        move_to(
            world,
            top_down(Point3::new(end.x, end.y, CARRY_Z_M), yaw),
            ev,
        )?;
        Ok(())
    }
}

impl GymEnv for PackPlace {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    fn reset(&mut self, seed: u64) -> TpResult<()> {
        let sc = build_scenario(&self.cell, &self.opts.scenario, seed)?;
        let mut world = sc.world;
        world.drain_events();
        self.rng = ChaCha8Rng::seed_from_u64(seed ^ 0x91AC_E5EE_D000_0001);
        self.baseline_rng = ChaCha8Rng::seed_from_u64(seed ^ 0xBA5E_11E0_0000_0002);
        self.prog = progress(&world, &sc.target, self.opts.success_tolerance_m);
        self.world = Some(world);
        self.target = Some(sc.target);
        self.terms = [0.0; 7];
        self.steps = 0;
        self.success = false;
        self.picked = false;
        self.failed.clear();
        self.last_pick = None;
        self.sense_goal();
        Ok(())
    }

    fn step(&mut self, action: &[f32]) -> TpResult<StepResult> {
        if self.world.is_none() {
            return Err(TpError::Command(format!("{ID}: reset() before step()")));
        }
        let params = PlaceParams::from_action(action);
        let mut ev = EventCounts::default();
        let slot = self.prog.next_slot;
        let picked = match (slot, self.sense_pick()) {
            (Some(_), Some(top)) => {
                let ok = self.pick(&top, &mut ev)?;
                (ok, top.height_m)
            }
            _ => (false, 0.0),
        };
        self.picked = picked.0;
        match (self.picked, self.last_pick.take()) {
            (true, _) => self.failed.clear(),
            (false, Some(id)) => self.failed.push(id),
            (false, None) => self.failed.clear(),
        }
        if let (true, Some(j)) = (picked.0, slot) {
            self.place(j, picked.1, &params, &mut ev)?;
        }
        let (Some(world), Some(target)) = (self.world.as_mut(), self.target.as_ref()) else {
            unreachable!("checked above")
        };
        let e = count_events(world);
        ev.damage += e.damage;
        ev.drops += e.drops;
        let prog = progress(world, target, self.opts.success_tolerance_m);
        let out = object_out_of_bins(world).is_some();
        let success = prog.slots_filled == target.slots.len();
        self.terms = [
            weights::SLOT_PROGRESS * (self.prog.mean_clipped_error_m - prog.mean_clipped_error_m)
                / SLOT_ERROR_CAP_M,
            if success { weights::SUCCESS } else { 0.0 },
            weights::DAMAGE * ev.damage as f64,
            weights::DROP * ev.drops as f64,
            if out { weights::FAILURE } else { 0.0 },
            if self.picked { 0.0 } else { -0.5 },
            -0.01,
        ];
        self.prog = prog;
        self.steps += 1;
        self.success = success;
        self.sense_goal();
        Ok(StepResult {
            reward: self.terms.iter().sum(),
            terminated: success || out || ev.damage > 0,
            truncated: false,
        })
    }

    fn write_obs(&self, out: &mut [FieldBuf<'_>]) {
        let (Some(world), Some(target)) = (&self.world, &self.target) else {
            // Never reset: zeros (the batch refuses to step before reset).
            zero_fields(out);
            return;
        };
        self.goal_sensor.write(&mut out[0], 0);
        write_proprio(&mut out[1], world);
        let slot = self.prog.next_slot.and_then(|j| target.slots.get(j));
        let dims = slot.map_or([0.0; 3], |s| sorted_dims(&s.size_m));
        if let Some(s) = out[2].as_f32_mut() {
            s.copy_from_slice(&dims);
        }
        write_slot_progress(
            out,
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
        out[11] = self.picked as u8 as f64;
    }

    fn render_rgb(&self, out: &mut [u8]) {
        match &self.world {
            Some(w) => render_pair(w, &self.render_cams, out, RENDER_W, RENDER_H),
            None => out.fill(0),
        }
    }

    /// ADAPTIVEPUSH (Alg. 2, `crate::push::adaptive_push`) on a capture of
    /// B_goal: the pre-push offset and push vector it plans for the next
    /// slot, its raise (a quarter of the object height, Sec. VI-E), no yaw
    /// correction; mapped into the action box (clipped). When it finds no
    /// collision-free pre-push pose: lower straight onto the slot. Uses its
    /// own noise stream, so asking does not change later observations.
    fn baseline_action(&mut self, out: &mut [f32]) -> bool {
        let (Some(world), Some(target)) = (&self.world, &self.target) else {
            return false;
        };
        out.fill(0.0);
        let Some(slot) = self.prog.next_slot.and_then(|j| target.slots.get(j)) else {
            return true;
        };
        world.scene_boxes_into(&mut self.boxes);
        let frame = self.goal_pick_cam.render(
            &self.boxes,
            &self.pick_opts,
            &mut self.baseline_rng,
            world.time_s(),
        );
        let cloud = self.goal_pick_cam.point_cloud(&frame);
        let r = slot.pose.rotation.to_rotation_matrix();
        let slot_h: f64 = (0..3).map(|k| (r[(2, k)] * slot.size_m[k]).abs()).sum();
        let params = crate::push::PushParams::paper(slot_h, 0.01);
        let sy = slot_yaw(&slot.pose, &slot.size_m);
        let to_slot = |v: Vector3<f64>| {
            [
                sy.cos() * v.x + sy.sin() * v.y,
                -sy.sin() * v.x + sy.cos() * v.y,
            ]
        };
        let raise = match crate::push::adaptive_push(&cloud, &slot.pose, &slot.size_m, &params) {
            Ok(plan) => {
                let off = to_slot(plan.pre_push.translation.vector - slot.pose.translation.vector);
                let push = to_slot(plan.push_m);
                out[0] = (off[0] / 0.03).clamp(-1.0, 1.0) as f32;
                out[1] = (off[1] / 0.03).clamp(-1.0, 1.0) as f32;
                out[3] = (push[0] / 0.04).clamp(-1.0, 1.0) as f32;
                out[4] = (push[1] / 0.04).clamp(-1.0, 1.0) as f32;
                plan.pre_push.translation.z - slot.pose.translation.z
            }
            Err(_) => params.raise_m,
        };
        out[2] = (raise / 0.02 - 1.0).clamp(-1.0, 1.0) as f32;
        true
    }
}

impl PackPlace {
    fn sense_goal(&mut self) {
        let Some(world) = &self.world else { return };
        world.scene_boxes_into(&mut self.boxes);
        let t = world.time_s();
        self.goal_sensor.capture(&self.boxes, &mut self.rng, t);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn action_scaling_matches_the_documented_ranges() {
        let p = PlaceParams::from_action(&[1.0, -1.0, -1.0, 0.5, -0.5, 1.0]);
        assert_eq!(p.offset_m, [0.03, -0.03]);
        assert_eq!(p.raise_m, 0.0);
        assert_eq!(p.push_m, [0.02, -0.02]);
        assert!((p.yaw_correction_rad - 0.2).abs() < 1e-12);
        assert!(
            (PlaceParams::from_action(&[0.0, 0.0, 1.0, 0.0, 0.0, 0.0]).raise_m - 0.04).abs()
                < 1e-12
        );
    }

    #[test]
    fn half_turn_equivalents() {
        use std::f64::consts::PI;
        assert!((closest_half_turn(PI, 0.0)).abs() < 1e-12);
        assert!((closest_half_turn(-0.9 * PI, 0.0) - 0.1 * PI).abs() < 1e-12);
        assert!((closest_half_turn(0.3, 0.2) - 0.3).abs() < 1e-12);
    }
}
