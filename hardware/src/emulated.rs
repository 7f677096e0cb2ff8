//! The emulated cell: the FRI robot emulator on loopback UDP, whose arm
//! drives the simulator's tool, and emulated SR300 cameras that render the
//! simulator's depth, so that a whole deployment rehearses end to end
//! through the real client stack (codec, session, envelope, lifecycle,
//! [`HardwareCell`]) without hardware.
//!
//! * The arm follows the commanded joints kinematically (the emulator); after
//!   every robot cycle the tool pose FK(q) (in the world, through the robot
//!   base pose) becomes the simulator tool's target and the world is stepped
//!   to the emulator's time (5 ms cycles over 1/240 s ticks: 6 ticks per 5
//!   cycles, by integer tick counts, no wall clock).
//! * The valve output opens and closes the simulator's suction (on its
//!   rising edge, as `SimCell::suction` does); the part-present input, and
//!   with it the vacuum pressure, is the world's vacuum-ok signal.
//! * [`ScheduledFault`]s inject robot-side faults at a cycle or once a part
//!   has been held for a while (mid-transfer).
//!
//! Everything is stepped in lockstep on the caller's thread: the same seed
//! gives the same run.

use crate::cell::depth::{DepthImage, DepthSource};
use crate::cell::link::{LockstepLink, RobotSide};
use crate::cell::{HardwareCell, HardwareCellOptions};
use crate::emulator::{EmulatorConfig, Faults, FriEmulator, UdpFriEmulator};
use crate::error::{HwError, HwResult};
use crate::fri::client::FriUdpClient;
use crate::fri::codec::{SafetyState, SessionState};
use crate::kinematics::IiwaModel;
use crate::lifecycle::{Adapter, AdapterConfig};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Duration;
use tightpack_cell::{CameraId, CellError};
use tightpack_env::camera::{DepthCamera, RenderOptions};
use tightpack_env::geom::{Pose, SceneBox, MASK_NONE, MASK_TOOL};
use tightpack_env::world::{SimEvent, SimWorld};
use tightpack_scripted::sim_cell::CellEventCounts;

/// The simulator world shared by the emulated robot and cameras.
pub type SharedWorld = Arc<Mutex<SimWorld>>;

fn lock(w: &SharedWorld) -> MutexGuard<'_, SimWorld> {
    w.lock().unwrap_or_else(|p| p.into_inner())
}

/// A robot-side fault to inject.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum InjectedFault {
    /// A safety stop (level 1) reported by the controller.
    SafetyStop,
    /// The vacuum breaks down: the part falls off the cup (the seal is
    /// good again once the valve has been closed).
    VacuumLost,
    /// The cable is pulled: nothing is sent or received any more.
    Disconnect,
}

/// When a [`ScheduledFault`] fires.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FaultTrigger {
    /// At this robot cycle.
    AtCycle(u64),
    /// Once a part has been held for this many consecutive cycles (the
    /// first transfer; 200 cycles = 1 s after the pick: mid-transfer).
    HeldFor(u64),
}

/// A fault injected on the robot side of the emulation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ScheduledFault {
    /// What.
    pub fault: InjectedFault,
    /// When.
    pub trigger: FaultTrigger,
}

/// Options of the emulation; defaults per field.
#[derive(Debug, Clone, PartialEq)]
pub struct EmulationOptions {
    /// Seed of the emulator (faults, sensor noise of the pressure) and of
    /// the cameras' noise. Default 0.
    pub seed: u64,
    /// Send period of the emulated controller (ms). Default 5.
    pub send_period_ms: u32,
    /// Network faults (loss, stalls). Default none.
    pub faults: Faults,
    /// Robot-side faults. Default none.
    pub schedule: Vec<ScheduledFault>,
    /// Deliver the renderer's instance mask (a perfect segmenter). Default true.
    pub provide_mask: bool,
    /// Render with the camera noise model. Default true.
    pub camera_noise: bool,
}

impl Default for EmulationOptions {
    fn default() -> Self {
        EmulationOptions {
            seed: 0,
            send_period_ms: 5,
            faults: Faults::default(),
            schedule: Vec::new(),
            provide_mask: true,
            camera_noise: true,
        }
    }
}

/// The robot side of the emulated cell: the FRI emulator on loopback UDP,
/// the robot application's behaviour (open the session, start the overlay
/// motion once ready), and the coupling to the simulator.
pub struct EmulatedRobot {
    emu: UdpFriEmulator,
    world: SharedWorld,
    model: IiwaModel,
    world_from_base: Pose,
    valve: bool,
    motion_started: bool,
    held_cycles: u64,
    schedule: Vec<(ScheduledFault, bool)>,
    fired: Vec<(u64, InjectedFault)>,
    reply_wait: Duration,
    vacuum_broken: bool,
    events: CellEventCounts,
}

impl EmulatedRobot {
    /// The emulator.
    pub fn emulator(&self) -> &FriEmulator {
        self.emu.emulator()
    }

    /// The emulator, mutably (inject faults directly).
    pub fn emulator_mut(&mut self) -> &mut FriEmulator {
        self.emu.emulator_mut()
    }

    /// The emulator's socket side (the realtime robot thread receives on it).
    pub(crate) fn udp_mut(&mut self) -> &mut UdpFriEmulator {
        &mut self.emu
    }

    /// The simulator's events so far (objects that fell off the cup,
    /// contacts above the damage force): ground truth, for metrics only.
    pub fn event_counts(&self) -> CellEventCounts {
        self.events
    }

    /// The shared world.
    pub fn world(&self) -> &SharedWorld {
        &self.world
    }

    /// Faults fired so far `(cycle, fault)`.
    pub fn fired(&self) -> &[(u64, InjectedFault)] {
        &self.fired
    }

    /// Add a fault to the schedule.
    pub fn schedule(&mut self, f: ScheduledFault) {
        self.schedule.push((f, false));
    }

    fn inject(&mut self, f: InjectedFault) {
        let t = self.emu.emulator().tick_count();
        self.fired.push((t, f));
        let e = self.emu.emulator_mut();
        match f {
            InjectedFault::SafetyStop => e.inject_safety_stop(SafetyState::SafetyStopLevel1),
            InjectedFault::VacuumLost => {
                e.set_vacuum_lost(true);
                self.vacuum_broken = true;
                lock(&self.world).suction_off();
            }
            InjectedFault::Disconnect => e.disconnect(),
        }
    }
}

impl RobotSide for EmulatedRobot {
    fn begin_cycle(&mut self) -> HwResult<usize> {
        // The robot application (robot-app/): open the FRI session, start
        // the overlay motion once the connection is ready.
        let st = self.emu.emulator().state();
        if st == SessionState::Idle && !self.motion_started {
            self.emu.emulator_mut().open_session();
        }
        if st == SessionState::MonitoringReady && !self.motion_started {
            self.emu.emulator_mut().start_motion();
            self.motion_started = true;
        }
        let tick = self.emu.emulator().tick_count();
        let held = self.held_cycles;
        let due: Vec<InjectedFault> = self
            .schedule
            .iter_mut()
            .filter(|(s, fired)| {
                !fired
                    && match s.trigger {
                        FaultTrigger::AtCycle(c) => tick >= c,
                        FaultTrigger::HeldFor(n) => held >= n,
                    }
            })
            .map(|(s, fired)| {
                *fired = true;
                s.fault
            })
            .collect();
        for f in due {
            self.inject(f);
        }
        self.emu.send_tick()
    }

    fn end_cycle(&mut self, replies: usize) -> HwResult<()> {
        self.emu.collect(replies, self.reply_wait)?;
        self.couple()
    }

    fn settled(&self) -> bool {
        lock(&self.world).tool_at_target()
    }
}

impl EmulatedRobot {
    /// The arm's state after a robot cycle into the simulator: the valve
    /// edge to the suction, FK(q) to the tool target, the world stepped to
    /// the emulator's time, the part-present input from the world's vacuum.
    pub(crate) fn couple(&mut self) -> HwResult<()> {
        let e = self.emu.emulator();
        let q = e.joints();
        let valve = e.valve_open();
        let t_s = e.tick_count() as f64 * e.send_period_s();
        let target = self.world_from_base * self.model.fk_tool(&q);
        let mut w = lock(&self.world);
        if valve != self.valve {
            if valve {
                w.suction_on();
            } else {
                w.suction_off();
                if self.vacuum_broken {
                    self.vacuum_broken = false;
                    self.emu.emulator_mut().set_vacuum_lost(false);
                }
            }
            self.valve = valve;
        }
        w.set_tool_target(target)
            .map_err(|e| HwError::Command(format!("simulator tool target: {e}")))?;
        let goal_ticks = (t_s / w.dt_s() + 1e-9).floor() as u64;
        while w.ticks() < goal_ticks {
            w.step();
        }
        // the pipeline's own vacuum supervision reads the pressure; the
        // events are only tallied (ground truth for a deployed policy's
        // reward terms, never shown to it)
        for e in w.drain_events() {
            match e {
                SimEvent::Detached { .. } => self.events.detached += 1,
                SimEvent::PossibleDamage { .. } => self.events.possible_damage += 1,
                _ => {}
            }
        }
        let present = w.vacuum_ok();
        self.held_cycles = if w.attached().is_some() {
            self.held_cycles + 1
        } else {
            0
        };
        drop(w);
        self.emu.emulator_mut().set_part_present(present);
        Ok(())
    }
}

/// Emulated SR300s over the shared world: the simulator's renderer with
/// its noise model, as `SimCell` renders (same seed stream).
pub struct SimDepthSource {
    world: SharedWorld,
    init_cam: DepthCamera,
    goal_cam: DepthCamera,
    rng: ChaCha8Rng,
    provide_mask: bool,
    camera_noise: bool,
    boxes: Vec<SceneBox>,
}

impl SimDepthSource {
    /// Cameras from the world's configuration; `seed` drives the noise.
    pub fn new(
        world: SharedWorld,
        seed: u64,
        provide_mask: bool,
        camera_noise: bool,
    ) -> HwResult<Self> {
        let cfg = lock(&world).config().clone();
        let cam = |c| DepthCamera::new(c).map_err(|e| HwError::Command(e.to_string()));
        let init_cam = cam(&cfg.init_camera)?;
        let goal_cam = cam(&cfg.goal_camera)?;
        // the stream of a simulated cell's own captures (parity with SimCell)
        let rng = tightpack_env::seeds::rng(seed, tightpack_env::seeds::Stream::Sensor);
        Ok(SimDepthSource {
            world,
            init_cam,
            goal_cam,
            rng,
            provide_mask,
            camera_noise,
            boxes: Vec::new(),
        })
    }
}

impl DepthSource for SimDepthSource {
    fn grab(&mut self, camera: CameraId, stamp_s: f64) -> Result<DepthImage, CellError> {
        let cam = match camera {
            CameraId::Init => &self.init_cam,
            CameraId::Goal => &self.goal_cam,
            // the emulated cell has the real cell's two cameras
            CameraId::ExtraGoal(_) => return Err(CellError::CameraUnavailable(camera)),
        };
        lock(&self.world).scene_boxes_into(&mut self.boxes);
        let ro = if self.camera_noise {
            RenderOptions::from_config(cam.config())
        } else {
            RenderOptions::exact()
        };
        let mut frame = cam.render(&self.boxes, &ro, &mut self.rng, stamp_s);
        if !self.provide_mask {
            frame.mask.iter_mut().for_each(|m| {
                if *m != MASK_TOOL {
                    *m = MASK_NONE
                }
            });
        }
        let cloud = cam.point_cloud(&frame);
        let k = *cam.intrinsics();
        Ok(DepthImage {
            frame,
            intrinsics: k,
            world_from_camera: cam.world_from_camera(),
            has_mask: self.provide_mask,
            cloud: Some(cloud),
        })
    }
}

/// The emulated hardware cell.
pub type EmulatedCell = HardwareCell<LockstepLink<EmulatedRobot>, SimDepthSource>;

/// Joints of the arm with the tool at `tool_world` (top down), nearest to
/// an elbow-up posture.
pub fn home_joints(
    model: &IiwaModel,
    world_from_base: &Pose,
    tool_world: &Pose,
) -> HwResult<crate::Joints> {
    let p = world_from_base.inverse() * tool_world;
    Ok(model
        .ik_nearest(&p, &[0.0, 0.6, 0.0, -1.4, 0.0, 1.1, 0.0], 0.0, 0.1)?
        .q)
}

/// Build the emulated cell around `world` (a built scenario): the emulator
/// with the arm at the world's tool pose, the client on loopback with
/// `adapter`, the cameras, brought up and armed. Returns the cell and the
/// shared world (ground truth for metrics).
pub fn emulated_cell(
    world: SimWorld,
    adapter: AdapterConfig,
    cell_opts: HardwareCellOptions,
    emu_opts: &EmulationOptions,
) -> Result<(EmulatedCell, SharedWorld), CellError> {
    let dev = |e: HwError| CellError::Device(e.to_string());
    let model = adapter.envelope.model;
    let mut a = Adapter::new();
    a.configure(adapter).map_err(dev)?;
    let loopback = std::net::SocketAddr::from(([127, 0, 0, 1], 0));
    let udp = FriUdpClient::bind(loopback, a).map_err(dev)?;
    let client_addr = udp.local_addr().map_err(dev)?;
    let shared: SharedWorld = Arc::new(Mutex::new(world));
    let robot = emulated_robot(
        &shared,
        model,
        &cell_opts.world_from_base,
        emu_opts,
        client_addr,
    )?;
    let link = LockstepLink::new(udp, robot, Duration::from_secs(2));
    let cell = assemble(link, &shared, cell_opts, emu_opts)?;
    Ok((cell, shared))
}

/// The emulated cameras over `world`, the cell on `link` at the emulator's
/// period, brought up and armed: the part both emulations (lockstep and
/// [`crate::realtime`]) share.
pub(crate) fn assemble<L: crate::cell::link::RobotLink>(
    link: L,
    world: &SharedWorld,
    cell_opts: HardwareCellOptions,
    emu_opts: &EmulationOptions,
) -> Result<HardwareCell<L, SimDepthSource>, CellError> {
    let depth = SimDepthSource::new(
        world.clone(),
        emu_opts.seed,
        emu_opts.provide_mask,
        emu_opts.camera_noise,
    )
    .map_err(|e| CellError::Device(e.to_string()))?;
    let mut opts = cell_opts;
    opts.tick_s = f64::from(emu_opts.send_period_ms) * 1e-3;
    let mut cell = HardwareCell::new(link, depth, opts)?;
    cell.bring_up()?;
    Ok(cell)
}

/// The robot side over `world`: the emulator with the arm at the world's
/// tool pose, on loopback, talking to the client at `client_addr`.
pub(crate) fn emulated_robot(
    world: &SharedWorld,
    model: IiwaModel,
    world_from_base: &Pose,
    emu_opts: &EmulationOptions,
    client_addr: std::net::SocketAddr,
) -> Result<EmulatedRobot, CellError> {
    let dev = |e: HwError| CellError::Device(e.to_string());
    let tool = lock(world).tool_pose();
    let q0 = home_joints(&model, world_from_base, &tool).map_err(dev)?;
    let emu = FriEmulator::new(EmulatorConfig {
        initial_q: q0,
        seed: emu_opts.seed,
        send_period_ms: emu_opts.send_period_ms,
        faults: emu_opts.faults.clone(),
        ..EmulatorConfig::default()
    })
    .map_err(dev)?;
    let loopback = std::net::SocketAddr::from(([127, 0, 0, 1], 0));
    let emu = UdpFriEmulator::bind(emu, loopback, client_addr).map_err(dev)?;
    Ok(EmulatedRobot {
        emu,
        world: world.clone(),
        model,
        world_from_base: *world_from_base,
        valve: false,
        motion_started: false,
        held_cycles: 0,
        schedule: emu_opts.schedule.iter().map(|s| (*s, false)).collect(),
        fired: Vec::new(),
        reply_wait: Duration::from_secs(2),
        vacuum_broken: false,
        events: CellEventCounts::default(),
    })
}
