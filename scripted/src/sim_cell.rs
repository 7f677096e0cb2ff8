//! [`SimCell`]: the [`Cell`] contract over the rapier world and two simulated
//! SR300 depth cameras, with seeded execution noise on commanded tool poses
//! (Sec. VI-E) and an optional segmentation-error model for the mask.
//!
//! Only this module touches the simulator; the policies above it see what a
//! real cell would give them.
//!
//! # Recording and replay
//! [`SimCell::attach_replay_recorder`] records the episode so that
//! `tightpack replay FILE --verify` can re-simulate it: every command the
//! cell applies to the world (tool speed limits and targets, with the
//! execution noise already applied, suction on/off with its result) goes
//! through a [`ReplayLogger`] onto `/replay/log`, with the world's
//! `state_hash()` every `every_ticks` ticks. Between two commands the world
//! only steps, so the log plus the recorded cell config, scenario and seed
//! determine the world's trajectory. Captures read the world but never
//! change it (the sensor and mask noise streams are the cell's own, not the
//! world's), so they need no log entry; the depth frames themselves are
//! recorded on the camera channels. Without a recorder none of this runs
//! (one `Option` check per command and tick).

use crate::cell::{
    validate_waypoints, CameraId, Capture, Cell, CellError, MotionOutcome, Waypoint,
};
use crate::noise::{NoiseLevel, NoiseModel};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use tightpack_env::camera::{DepthCamera, RenderOptions};
use tightpack_env::config::{CameraConfig, CellConfig};
use tightpack_env::geom::{Pose, SceneBox, MASK_BIN, MASK_NONE, MASK_TOOL};
use tightpack_env::record::replay::{ReplayEntry, ReplayInit, ReplayLogger};
use tightpack_env::record::world_log::log_world_state;
use tightpack_env::record::{PinholeIntrinsics, Recorder};
use tightpack_env::seeds::{self, Stream};
use tightpack_env::world::{SimEvent, SimWorld};
use tightpack_env::{TpError, TpResult};

/// Errors injected into the renderer's instance mask, standing in for an
/// imperfect learned segmenter.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SegmentationErrors {
    /// Probability that an object pixel bordering another object takes the
    /// neighbour's id (boundary bleeding).
    pub boundary_swap_prob: f64,
    /// Probability that an object's segment is missed (its pixels get id 0).
    pub miss_prob: f64,
}

/// Options of a simulated cell.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimCellOptions {
    /// Execution noise level (Sec. VI-E; the bounds are the noise model's).
    pub noise: NoiseLevel,
    /// Seed of the cell's streams (execution noise, sensor noise, mask errors).
    pub seed: u64,
    /// Deliver the renderer's instance mask (else masks are zero and a
    /// geometric segmenter must be used).
    pub provide_mask: bool,
    /// Optional segmentation errors on the mask.
    pub segmentation_errors: Option<SegmentationErrors>,
    /// Render with the camera's noise model (else exact depth).
    pub camera_noise: bool,
    /// Extra ticks a motion segment may take beyond its nominal duration,
    /// as a multiple of the nominal ticks. Default 3.
    pub timeout_factor: f64,
    /// Execution-noise bounds as a multiple of the noise level's perception
    /// bounds (Sec. VI-E lumps every source into perception; the execution
    /// share is ours). `None`: one fifth ([`NoiseModel::new`]).
    pub execution_noise_x: Option<f64>,
}

impl Default for SimCellOptions {
    fn default() -> Self {
        Self {
            noise: NoiseLevel::None,
            seed: 0,
            provide_mask: true,
            segmentation_errors: None,
            camera_noise: true,
            timeout_factor: 3.0,
            execution_noise_x: None,
        }
    }
}

/// The configuration of camera `c` in `cell` (`None` for an extra goal
/// camera the cell does not have).
pub fn camera_config(cell: &CellConfig, c: CameraId) -> Option<&CameraConfig> {
    match c {
        CameraId::Init => Some(&cell.init_camera),
        CameraId::Goal => cell.goal_camera_at(0),
        CameraId::ExtraGoal(i) => cell.goal_camera_at(i + 1),
    }
}

/// The simulated packing cell.
pub struct SimCell {
    world: SimWorld,
    init_cam: DepthCamera,
    goal_cam: DepthCamera,
    /// The cameras above the cell's `extra_goal_bins`.
    extra_goal_cams: Vec<DepthCamera>,
    opts: SimCellOptions,
    exec_noise: NoiseModel,
    sensor_rng: ChaCha8Rng,
    /// The stream of [`Cell::observe`]'s captures (never the cell's own).
    observe_rng: ChaCha8Rng,
    mask_rng: ChaCha8Rng,
    boxes: Vec<SceneBox>,
    stopped: bool,
    recording: Option<Recording>,
    events: CellEventCounts,
    grips: Vec<GripRecord>,
    /// The grip in progress, its release poses still the grip's.
    gripping: Option<GripRecord>,
}

/// One suction grip as the simulator saw it (ground truth, for metrics and
/// diagnostics only, never for a policy): the gripped object's and the
/// tool's poses when the vacuum went on and when it went off.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GripRecord {
    /// Index of the gripped object in the world.
    pub object: usize,
    /// The object's pose when it was gripped.
    pub object_on: Pose,
    /// The object's pose when it was released.
    pub object_off: Pose,
    /// The tool's pose when the object was gripped.
    pub tool_on: Pose,
    /// The tool's pose when it was released.
    pub tool_off: Pose,
    /// The highest the tool rose above its gripping height at the end of a
    /// motion segment while gripping (m).
    pub tool_rise_m: f64,
}

impl GripRecord {
    /// Planar distance the tool moved while gripping (m).
    pub fn tool_travel_xy_m(&self) -> f64 {
        (self.tool_off.translation.vector - self.tool_on.translation.vector)
            .xy()
            .norm()
    }

    /// Planar distance the object moved while gripped (m).
    pub fn object_travel_xy_m(&self) -> f64 {
        (self.object_off.translation.vector - self.object_on.translation.vector)
            .xy()
            .norm()
    }

    /// Whether the grip was a drag along the support (a fine correction's
    /// pull): the object released within `tol_m` of the height it was
    /// gripped at, the tool never lifted by `tol_m` or more (a pick, or a
    /// pick put back after its check, lifts) and moved at most
    /// [`DRAG_MAX_TRAVEL_M`] in the plane.
    pub fn is_drag(&self, tol_m: f64) -> bool {
        (self.object_off.translation.z - self.object_on.translation.z).abs() < tol_m
            && self.tool_rise_m < tol_m
            && self.tool_travel_xy_m() <= DRAG_MAX_TRAVEL_M
    }
}

/// The longest planar tool travel of a grip that [`GripRecord::is_drag`]
/// counts as a drag (m): longer than any pull, shorter than the distance
/// between the bins.
pub const DRAG_MAX_TRAVEL_M: f64 = 0.05;

/// The height tolerance of [`GripRecord::is_drag`] the metrics use (m): a
/// pick lifts by more, a drag stays within it.
pub const DRAG_HEIGHT_TOL_M: f64 = 0.005;

/// World events a [`SimCell`] has seen since it was created (its motions
/// drain the world's event queue; these counters keep what they drained, for
/// rewards and metrics — never for a policy).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct CellEventCounts {
    /// Contacts above `tool.damage_force_n` (`SimEvent::PossibleDamage`).
    pub possible_damage: u64,
    /// Objects that fell off the cup (`SimEvent::Detached`).
    pub detached: u64,
}

/// An attached episode recorder: world state every `every_ticks` ticks and
/// every captured depth frame; with `replay`, the world-command log.
struct Recording {
    rec: Recorder,
    every_ticks: u64,
    last_tick: u64,
    error: Option<TpError>,
    replay: Option<ReplayLogger>,
}

impl Recording {
    /// Keeps the first error; a failed replay log stops (the file can no
    /// longer be verified, and the error is reported by `take_recorder`).
    fn fail(&mut self, e: TpError) {
        self.replay = None;
        self.error.get_or_insert(e);
    }
}

impl SimCell {
    /// A cell over `world`, with cameras from the world's configuration.
    pub fn new(world: SimWorld, opts: SimCellOptions) -> TpResult<Self> {
        let cfg = world.config().clone();
        let init_cam = DepthCamera::new(&cfg.init_camera)?;
        let goal_cam = DepthCamera::new(&cfg.goal_camera)?;
        let extra_goal_cams = cfg
            .extra_goal_bins
            .iter()
            .map(|e| DepthCamera::new(&e.camera))
            .collect::<TpResult<Vec<_>>>()?;
        let sensor_rng = seeds::rng(opts.seed, Stream::Sensor);
        let mask_rng = seeds::rng(opts.seed, Stream::MaskErrors);
        let mut exec_noise = NoiseModel::new(opts.noise, opts.seed);
        if let Some(x) = opts.execution_noise_x {
            if !(x.is_finite() && (0.0..=1.0).contains(&x)) {
                return Err(TpError::config("execution_noise_x", x, "[0, 1]"));
            }
            exec_noise = exec_noise.with_execution_bounds(
                x * opts.noise.max_translation_m(),
                x * opts.noise.max_rotation_rad(),
            )?;
        }
        Ok(Self {
            world,
            init_cam,
            goal_cam,
            extra_goal_cams,
            exec_noise,
            observe_rng: seeds::rng(opts.seed, Stream::Observation),
            opts,
            sensor_rng,
            mask_rng,
            boxes: Vec::new(),
            stopped: false,
            recording: None,
            events: CellEventCounts::default(),
            grips: Vec::new(),
            gripping: None,
        })
    }

    /// A capture of `camera` as it would be taken with the arm out of view
    /// (the tool's boxes left out; the objects do not move in between), on
    /// the caller's stream `rng`, with the camera's noise model where the
    /// cell's `camera_noise` is on: what [`Cell::observe`] returns (on the
    /// cell's own observation stream) and what a baseline looks at without
    /// moving the arm or touching any of the cell's streams.
    ///
    /// Errors with [`CellError::CameraUnavailable`] for a camera the cell
    /// does not have (an extra goal bin it was not configured with).
    pub fn capture_without_arm(
        &self,
        camera: CameraId,
        rng: &mut ChaCha8Rng,
    ) -> Result<Capture, CellError> {
        let cam = self
            .camera(camera)
            .ok_or(CellError::CameraUnavailable(camera))?;
        let mut boxes = Vec::new();
        self.world.scene_boxes_into(&mut boxes);
        boxes.retain(|b| b.mask_id != MASK_TOOL);
        let ro = if self.opts.camera_noise {
            RenderOptions::from_config(cam.config())
        } else {
            RenderOptions::exact()
        };
        let frame = cam.render(&boxes, &ro, rng, self.world.time_s());
        let k = *cam.intrinsics();
        Ok(Capture::deferred(
            camera,
            frame,
            cam.deprojection(),
            true,
            k,
            cam.world_from_camera(),
        ))
    }

    /// The world (ground truth: for metrics and tests only).
    pub fn world(&self) -> &SimWorld {
        &self.world
    }

    /// The world, mutably (tests and episode set-up only).
    pub fn world_mut(&mut self) -> &mut SimWorld {
        &mut self.world
    }

    /// Unwrap the world.
    pub fn into_world(self) -> SimWorld {
        self.world
    }

    /// Record the episode into `rec`: the world state (transforms and scene
    /// cubes) every `every_ticks` simulation ticks, and every depth frame the
    /// cell captures. Log times are simulation time.
    pub fn attach_recorder(&mut self, rec: Recorder, every_ticks: u64) {
        self.recording = Some(Recording {
            rec,
            every_ticks: every_ticks.max(1),
            last_tick: 0,
            error: None,
            replay: None,
        });
        self.record_state(true);
    }

    /// Like [`SimCell::attach_recorder`], and also log every world command
    /// and the world's state hash every `every_ticks` ticks on
    /// `/replay/log`, so that `record::replay::verify` can re-simulate the
    /// episode. The world must still be in the state `init` describes (for
    /// [`ReplayInit::Scenario`]: as `build_scenario` returned it, and the
    /// recording must carry the input cell and scenario TOML). Errors only if
    /// the first records cannot be written.
    ///
    /// While it is attached, change the world only through the cell (not
    /// [`SimCell::world_mut`]), or verification will report a divergence.
    pub fn attach_replay_recorder(
        &mut self,
        mut rec: Recorder,
        every_ticks: u64,
        init: ReplayInit,
    ) -> TpResult<()> {
        let every_ticks = every_ticks.max(1);
        let replay = ReplayLogger::start(&self.world, &mut rec, init, every_ticks)?;
        self.recording = Some(Recording {
            rec,
            every_ticks,
            last_tick: 0,
            error: None,
            replay: Some(replay),
        });
        self.record_state(true);
        Ok(())
    }

    /// Detach the recorder, returning it with the first error recording hit
    /// (recording never interrupts the episode). A replay log gets its final
    /// state hash.
    pub fn take_recorder(&mut self) -> Option<(Recorder, Option<TpError>)> {
        self.record_state(true);
        let mut r = self.recording.take()?;
        if let Some(lg) = r.replay.take() {
            if let Err(e) = lg.finish(&self.world, &mut r.rec) {
                r.fail(e);
            }
        }
        Some((r.rec, r.error))
    }

    /// Whether a recorder with a replay log is attached and healthy.
    pub fn replay_logging(&self) -> bool {
        self.recording.as_ref().is_some_and(|r| r.replay.is_some())
    }

    /// Switch the vacuum off without stepping (e.g. before a final
    /// observation), logged like every other world command.
    pub fn release_suction(&mut self) {
        self.replay_before();
        self.world.suction_off();
        self.replay_logged(ReplayEntry::SuctionOff);
    }

    /// Logs a due state hash before a world command (replay log only).
    fn replay_before(&mut self) {
        let Some(r) = self.recording.as_mut() else {
            return;
        };
        if let Some(lg) = r.replay.as_mut() {
            if let Err(e) = lg.before_command(&self.world, &mut r.rec) {
                r.fail(e);
            }
        }
    }

    /// Logs a world command the world accepted (replay log only).
    fn replay_logged(&mut self, entry: ReplayEntry) {
        let Some(r) = self.recording.as_mut() else {
            return;
        };
        if let Some(lg) = r.replay.as_mut() {
            if let Err(e) = lg.logged(&self.world, &mut r.rec, entry) {
                r.fail(e);
            }
        }
    }

    /// Stop the tool at its acceleration limit: the target becomes the pose
    /// the current velocity reaches when braking at `tool.max_accel_mps2`
    /// (`v |v| / 2a` ahead, the rotation where it is), and the tool is
    /// stepped until it rests there (at most 2 s of ticks).
    fn brake(&mut self, path: &mut f64, prev: &mut Pose) -> Result<(), CellError> {
        let (v, _) = self.world.tool_velocity();
        let a = self.world.config().tool.max_accel_mps2;
        let now = self.world.tool_pose();
        let stop = Pose::from_parts(
            (now.translation.vector + v * (v.norm() / (2.0 * a))).into(),
            now.rotation,
        );
        self.set_target(stop)
            .map_err(|e| CellError::InvalidCommand(e.to_string()))?;
        let limit = (2.0 / self.world.dt_s()).ceil() as u64;
        let mut n = 0u64;
        while !self.world.tool_at_target() && n < limit {
            self.step_world(1);
            n += 1;
            let p = self.world.tool_pose();
            *path += (p.translation.vector - prev.translation.vector).norm();
            *prev = p;
            let _ = self.drain_lost();
        }
        Ok(())
    }

    fn set_speed_limit(&mut self, v: f64) -> TpResult<()> {
        self.replay_before();
        self.world.set_tool_speed_limit(v)?;
        self.replay_logged(ReplayEntry::ToolSpeedLimit { speed_mps: v });
        Ok(())
    }

    fn set_target(&mut self, pose: Pose) -> TpResult<()> {
        self.replay_before();
        self.world.set_tool_target(pose)?;
        if self.recording.is_some() {
            // An accepted target is finite, so the entry builds.
            match ReplayEntry::tool_target(&pose) {
                Ok(e) => self.replay_logged(e),
                Err(e) => {
                    if let Some(r) = self.recording.as_mut() {
                        r.fail(e)
                    }
                }
            }
        }
        Ok(())
    }

    fn suction_on_logged(&mut self) -> bool {
        self.replay_before();
        let attached = self.world.suction_on();
        self.replay_logged(ReplayEntry::SuctionOn { attached });
        attached
    }

    fn record_state(&mut self, force: bool) {
        let Some(r) = self.recording.as_mut() else {
            return;
        };
        let t = self.world.ticks();
        if !force && t < r.last_tick + r.every_ticks {
            return;
        }
        r.last_tick = t;
        if let Err(e) = log_world_state(&mut r.rec, &self.world) {
            r.error.get_or_insert(e);
        }
    }

    fn step_world(&mut self, n: u64) {
        for _ in 0..n {
            self.world.step();
            if let Some(r) = self.recording.as_mut() {
                if let Some(lg) = r.replay.as_mut() {
                    if let Err(e) = lg.after_step(&self.world, &mut r.rec) {
                        r.fail(e);
                    }
                }
                self.record_state(false);
            }
        }
    }

    /// The camera of `id` (`None` for an extra goal camera the cell does
    /// not have).
    pub fn camera(&self, id: CameraId) -> Option<&DepthCamera> {
        match id {
            CameraId::Init => Some(&self.init_cam),
            CameraId::Goal => Some(&self.goal_cam),
            CameraId::ExtraGoal(i) => self.extra_goal_cams.get(i),
        }
    }

    fn apply_mask_errors(&mut self, mask: &mut [u16], w: usize, h: usize) {
        let Some(e) = self.opts.segmentation_errors else {
            return;
        };
        let is_obj = |m: u16| m != MASK_NONE && m != MASK_BIN && m != MASK_TOOL;
        if e.miss_prob > 0.0 {
            let mut ids: Vec<u16> = mask.iter().copied().filter(|&m| is_obj(m)).collect();
            ids.sort_unstable();
            ids.dedup();
            for id in ids {
                if self.mask_rng.random::<f64>() < e.miss_prob {
                    mask.iter_mut()
                        .filter(|m| **m == id)
                        .for_each(|m| *m = MASK_NONE);
                }
            }
        }
        if e.boundary_swap_prob > 0.0 {
            let src = mask.to_vec();
            for v in 0..h {
                for u in 0..w {
                    let i = v * w + u;
                    if !is_obj(src[i]) {
                        continue;
                    }
                    let mut nb = None;
                    for (du, dv) in [(-1i64, 0i64), (1, 0), (0, -1), (0, 1)] {
                        let (uu, vv) = (u as i64 + du, v as i64 + dv);
                        if uu < 0 || vv < 0 || uu >= w as i64 || vv >= h as i64 {
                            continue;
                        }
                        let j = vv as usize * w + uu as usize;
                        if is_obj(src[j]) && src[j] != src[i] {
                            nb = Some(src[j]);
                        }
                    }
                    if let Some(o) = nb {
                        if self.mask_rng.random::<f64>() < e.boundary_swap_prob {
                            mask[i] = o;
                        }
                    }
                }
            }
        }
    }

    fn drain_lost(&mut self) -> bool {
        let mut lost = false;
        for e in self.world.drain_events() {
            match e {
                SimEvent::Detached { .. } => {
                    lost = true;
                    self.events.detached += 1;
                }
                SimEvent::PossibleDamage { .. } => self.events.possible_damage += 1,
                _ => {}
            }
        }
        lost
    }

    /// Every grip released so far ([`GripRecord`], ground truth), in order.
    pub fn grips(&self) -> &[GripRecord] {
        &self.grips
    }

    /// The world events this cell's motions have drained so far (ground
    /// truth: for rewards and metrics only).
    /// Every `Cell` call drains the queue before it returns.
    pub fn event_counts(&self) -> CellEventCounts {
        self.events
    }
}

impl Cell for SimCell {
    fn move_through(&mut self, waypoints: &[Waypoint]) -> Result<MotionOutcome, CellError> {
        if self.stopped {
            return Err(CellError::Stopped);
        }
        validate_waypoints(waypoints)?;
        // one execution offset per commanded motion (calibration-like error)
        let off = self.exec_noise.sample_execution();
        let dt = self.world.dt_s();
        let start_ticks = self.world.ticks();
        let mut lost = false;
        let mut path = 0.0;
        let max_speed = self.world.config().tool.max_speed_mps;
        let max_yaw = self.world.config().tool.max_yaw_rate_radps;
        let accel = self.world.config().tool.max_accel_mps2;
        'waypoints: for w in waypoints {
            let target = off.apply(&w.pose);
            let from = self.world.tool_pose();
            let dist = (target.translation.vector - from.translation.vector).norm();
            let dyaw = from.rotation.angle_to(&target.rotation);
            let v = w.speed_mps.min(max_speed);
            self.set_speed_limit(v)
                .map_err(|e| CellError::InvalidCommand(e.to_string()))?;
            self.set_target(target)
                .map_err(|e| CellError::InvalidCommand(e.to_string()))?;
            let nominal_s = dist / v + dyaw / max_yaw + 2.0 * v / accel + 0.1;
            let budget = ((nominal_s * self.opts.timeout_factor + 0.5) / dt).ceil() as u64;
            let mut spent = 0u64;
            let mut prev = from;
            while !self.world.tool_at_target() {
                if spent >= budget {
                    return Err(CellError::MotionTimeout {
                        ticks: self.world.ticks() - start_ticks,
                    });
                }
                self.step_world(1);
                spent += 1;
                let now = self.world.tool_pose();
                path += (now.translation.vector - prev.translation.vector).norm();
                prev = now;
                if self.drain_lost() {
                    // As the real cell does (its vacuum switch trips a stop;
                    // `HardwareCell::move_through` skips the remaining
                    // segments): the tool brakes to rest where the object
                    // came off, and the motion ends there.
                    lost = true;
                    self.brake(&mut path, &mut prev)?;
                    break 'waypoints;
                }
            }
            if let Some(g) = self.gripping.as_mut() {
                let rise = self.world.tool_pose().translation.z - g.tool_on.translation.z;
                g.tool_rise_m = g.tool_rise_m.max(rise);
            }
        }
        Ok(MotionOutcome {
            reached: !lost,
            ticks: self.world.ticks() - start_ticks,
            final_pose: self.world.tool_pose(),
            path_length_m: path,
            lost_object: lost,
        })
    }

    fn suction(&mut self, on: bool) -> Result<bool, CellError> {
        if self.stopped {
            return Err(CellError::Stopped);
        }
        if on {
            let ok = self.suction_on_logged();
            // let the cup spring pull the face onto the cup
            self.step_world(12);
            let _ = self.drain_lost();
            if self.gripping.is_none() {
                if let Some(object) = self.world.attached() {
                    let (obj, tool) = (self.world.object_pose(object), self.world.tool_pose());
                    self.gripping = Some(GripRecord {
                        object,
                        object_on: obj,
                        object_off: obj,
                        tool_on: tool,
                        tool_off: tool,
                        tool_rise_m: 0.0,
                    });
                }
            }
            Ok(ok && self.world.vacuum_ok())
        } else {
            if let Some(mut g) = self.gripping.take() {
                g.object_off = self.world.object_pose(g.object);
                g.tool_off = self.world.tool_pose();
                self.grips.push(g);
            }
            self.release_suction();
            self.step_world(2);
            let _ = self.drain_lost();
            Ok(false)
        }
    }

    fn vacuum_ok(&self) -> bool {
        self.world.vacuum_ok()
    }

    fn suction_commanded(&self) -> bool {
        self.world.suction_active()
    }

    /// Rendered without the tool on the cell's observation stream: no
    /// motion, and the cell's own captures are unchanged.
    fn observe(&mut self, camera: CameraId) -> Result<Capture, CellError> {
        if self.stopped {
            return Err(CellError::Stopped);
        }
        let mut rng = self.observe_rng.clone();
        let cap = self.capture_without_arm(camera, &mut rng)?;
        self.observe_rng = rng;
        Ok(cap)
    }

    fn observes_without_moving(&self) -> bool {
        true
    }

    fn capture(&mut self, camera: CameraId) -> Result<Capture, CellError> {
        if self.camera(camera).is_none() {
            return Err(CellError::CameraUnavailable(camera));
        }
        let mut boxes = std::mem::take(&mut self.boxes);
        self.world.scene_boxes_into(&mut boxes);
        // field by field, so the sensor stream can be borrowed beside it
        let cam = match camera {
            CameraId::Init => &self.init_cam,
            CameraId::Goal => &self.goal_cam,
            CameraId::ExtraGoal(i) => &self.extra_goal_cams[i],
        };
        let mut ro = RenderOptions::from_config(cam.config());
        if !self.opts.camera_noise {
            ro = RenderOptions::exact();
        }
        let mut frame = cam.render(&boxes, &ro, &mut self.sensor_rng, self.world.time_s());
        self.boxes = boxes;
        let intrinsics = *cam.intrinsics();
        let world_from_camera = cam.world_from_camera();
        let (w, h) = (frame.width, frame.height);
        if !self.opts.provide_mask {
            frame.mask.iter_mut().for_each(|m| {
                if *m != MASK_TOOL {
                    *m = MASK_NONE
                }
            });
        } else {
            let mut mask = std::mem::take(&mut frame.mask);
            self.apply_mask_errors(&mut mask, w, h);
            frame.mask = mask;
        }
        let deproject = self.camera(camera).expect("checked above").deprojection();
        if let Some(r) = self.recording.as_mut() {
            let extra;
            let name = match camera {
                CameraId::Init => "init",
                CameraId::Goal => "goal",
                CameraId::ExtraGoal(i) => {
                    extra = format!("goal{}", i + 1);
                    extra.as_str()
                }
            };
            if let Err(e) = r.rec.log_depth(
                name,
                &frame,
                &world_from_camera,
                &PinholeIntrinsics::from(&intrinsics),
            ) {
                r.error.get_or_insert(e);
            }
        }
        let cap = Capture::deferred(
            camera,
            frame,
            deproject,
            self.opts.provide_mask,
            intrinsics,
            world_from_camera,
        );
        if !cap.has_returns() {
            return Err(CellError::CameraUnavailable(camera));
        }
        Ok(cap)
    }

    fn hold(&mut self, duration_s: f64) -> Result<(), CellError> {
        if !(duration_s.is_finite() && duration_s >= 0.0) {
            return Err(CellError::InvalidCommand(format!(
                "hold duration {duration_s}"
            )));
        }
        let n = (duration_s / self.world.dt_s()).round() as u64;
        self.step_world(n);
        let _ = self.drain_lost();
        Ok(())
    }

    fn stop(&mut self) {
        let p = self.world.tool_pose();
        let _ = self.set_target(p);
        self.stopped = true;
    }

    fn tool_pose(&self) -> Pose {
        self.world.tool_pose()
    }

    fn elapsed_ticks(&self) -> u64 {
        self.world.ticks()
    }

    fn tick_s(&self) -> f64 {
        self.world.dt_s()
    }
}
