//! [`HardwareCell`]: the [`Cell`] contract over the real stack.
//!
//! A motion is a list of Cartesian tool waypoints (world frame); each
//! segment is turned into a joint path by IK at 2 mm / 0.01 rad steps
//! ([`crate::trajectory::cartesian_path`]), time-parameterized within the
//! planning limits and the segment's speed, sampled at the FRI command
//! period and streamed one sample per cycle by the adapter's controller;
//! every sample passes the safety envelope inside the FRI client before it
//! reaches the socket. Where the straight line leaves the joint limits the
//! cell tries the half-turned twin of the target (the round cup), an arc
//! around the base, and a bounded joint-space line, in that order
//! ([`HardwareCellOptions`]). The whole motion is planned before any of it
//! is commanded, by the pure [`planner`] (no device I/O), which also answers
//! [`Cell::can_reach`]. Suction is the BOOLEAN valve output of the FRI
//! session, the vacuum the analog pressure input.
//!
//! Lifecycle: nothing moves unless the adapter is Active (armed by
//! [`HardwareCell::bring_up`]); in dry-run mode motions are planned and
//! recorded, the robot stands still and the valve is never written.
//!
//! Faults: a safety stop, a lost connection, lost vacuum while holding, the
//! watchdog, a degraded link or an envelope refusal latch a stop in the
//! adapter, whose reply to the very message that revealed it already
//! brakes; the cell keeps the link serviced until the arm is at rest and
//! returns [`CellError::Fault`] with the [`FaultKind`], then refuses every
//! further command with the same error. With
//! [`VacuumLostPolicy::Report`] a vacuum loss instead ends the motion (the
//! arm brakes within the cycle as well), re-arms, and is reported as
//! `lost_object` as the simulator does. [`VacuumLostPolicy::ByPhase`] judges
//! by where the cup is: inside a bin's [`BinZone`] (a part released or
//! knocked off during a placement push or a correction in the goal bin, or
//! during a topple or a set-down in the source bin: it drops at most an
//! object height into that bin) as `Report`, anywhere else (carrying over
//! free space) as `Stop`.

pub mod depth;
pub mod link;
pub mod planner;

use crate::error::HwError;
use crate::kinematics::pose_error;
use crate::lifecycle::{Adapter, Lifecycle, StopReason, StopRecord};
use depth::{to_capture, DepthSource};
use link::RobotLink;
pub use planner::base_arc;
use planner::{PlanError, Planner, Segment};
use serde::{Deserialize, Serialize};
use tightpack_cell::{
    validate_waypoints, CameraId, Capture, Cell, CellError, CellFault, FaultKind, MotionOutcome,
    Waypoint,
};
use tightpack_env::geom::Pose;
use tightpack_env::record::{PinholeIntrinsics, Recorder};
use tightpack_env::{TpError, TpResult};

/// What a vacuum loss while holding a part does.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum VacuumLostPolicy {
    /// Brake and stop the cell with [`FaultKind::VacuumLost`] (default: a
    /// part that fell off may lie anywhere; a person looks first).
    #[default]
    Stop,
    /// Brake, end the motion, re-arm and report `lost_object` to the
    /// policy (as the simulator does), recording the event.
    Report,
    /// By phase: a loss with the cup inside one of the bins'
    /// [`HardwareCellOptions::vacuum_loss_zones`] (the part drops at most an
    /// object height into that bin: a placement, topple or set-down outcome
    /// the pipeline handles, as in simulation) is reported as with
    /// `Report`; a loss anywhere else (carrying over free space) stops as
    /// with `Stop`. Without zones, `Stop`.
    ByPhase,
}

/// Where a vacuum loss is an outcome inside a bin
/// ([`VacuumLostPolicy::ByPhase`]): the bin's footprint (walls included,
/// plus a margin) from its floor up to the rim plus the largest object.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BinZone {
    /// Which bin (`"goal"`, `"init"`), for the report.
    pub bin: &'static str,
    /// The goal bin's pose in the world (its floor centre).
    pub world_from_bin: Pose,
    /// Half extents of the footprint along the bin's x and y (m).
    pub half_xy_m: [f64; 2],
    /// Top of the zone above the bin floor (m).
    pub top_m: f64,
}

impl BinZone {
    /// The zone of the bin named `bin`, of `inner_size_m`, `wall_thickness_m` and
    /// `wall_height_m` at `world_from_bin`, for objects up to
    /// `largest_object_m`.
    pub fn of_bin(
        bin: &'static str,
        world_from_bin: Pose,
        inner_size_m: [f64; 2],
        wall_thickness_m: f64,
        wall_height_m: f64,
        largest_object_m: f64,
    ) -> Self {
        let margin = 0.01;
        BinZone {
            bin,
            world_from_bin,
            half_xy_m: inner_size_m.map(|s| s / 2.0 + wall_thickness_m + margin),
            top_m: wall_height_m + largest_object_m,
        }
    }

    /// Whether the world point `p` lies in the zone.
    pub fn contains(&self, p: &nalgebra::Point3<f64>) -> bool {
        let q = self.world_from_bin.inverse() * p;
        q.x.abs() <= self.half_xy_m[0] && q.y.abs() <= self.half_xy_m[1] && q.z <= self.top_m
    }
}

/// Options of a [`HardwareCell`]; defaults per field.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HardwareCellOptions {
    /// Robot base pose in the world (`robot.base_pose` of the cell config).
    /// Default identity.
    pub world_from_base: Pose,
    /// Cycles a motion may take: `planned * factor + margin`. Default 2.
    pub motion_timeout_factor: f64,
    /// See `motion_timeout_factor` (s). Default 1.0.
    pub motion_timeout_margin_s: f64,
    /// Most cycles to wait after a motion for whatever follows the arm to
    /// catch up ([`RobotLink::settled`]). Default 400 (2 s at 5 ms).
    pub settle_cycles: u64,
    /// Wait after opening the valve before reading the vacuum (s). Default
    /// 0.06 (the simulator waits 12 ticks of 1/240 s).
    pub suction_settle_s: f64,
    /// Wait after closing the valve (s). Default 0.01.
    pub release_settle_s: f64,
    /// Most time to reach COMMANDING_ACTIVE in [`HardwareCell::bring_up`]
    /// (s). Default 10.
    pub bring_up_timeout_s: f64,
    /// Most cycles to service the link while the arm brakes after a fault.
    /// Default 400.
    pub brake_cycles: u64,
    /// Reaction to a vacuum loss while holding. Default [`VacuumLostPolicy::Stop`].
    pub vacuum_lost: VacuumLostPolicy,
    /// Where [`VacuumLostPolicy::ByPhase`] counts a loss as an outcome
    /// inside a bin. Default none (set from the cell's goal and source bins
    /// by the hardware config).
    pub vacuum_loss_zones: [Option<BinZone>; 2],
    /// A motion counts as reached when the final tool pose is within this
    /// of the last waypoint (m). Default 1e-3.
    pub reach_tolerance_m: f64,
    /// Expected command period (s) until the robot reports its own.
    /// Default 0.005.
    pub tick_s: f64,
    /// When a waypoint is out of reach (joint 7 spans ±175°, so not every
    /// tool yaw is), try it turned by half a turn about the vertical: the
    /// suction cup is round and the packed cuboids look the same after a
    /// half turn, so the outcome is the same. The twin needing less wrist
    /// turn from the current pose is tried first (so a turned tool stays
    /// turned); a held part is swung round by the extra half turn only when
    /// both ends of the segment are at or above `swing_min_z_m` (lower it
    /// may hit a wall). `tool_pose` always reports the true pose.
    /// Default true.
    pub half_turn_yaw: bool,
    /// Lowest tool height (world z, m) at which a held part may be swung
    /// round (see `half_turn_yaw`). Default infinity (never);
    /// [`crate::config::HardwareConfig::adapter`] sets the bins' wall top
    /// plus the largest catalog object plus 2 cm.
    pub swing_min_z_m: f64,
    /// When neither a straight line nor an arc around the base stays inside
    /// the joint limits, move along the straight line in joint space
    /// instead, if the tool (FK, checked at 64 points) then never dips more
    /// than this below the lower end of the segment, never strays more than
    /// 3 cm from the straight segment nor turns more than 3° from the
    /// interpolated orientation, and stays inside the envelope's workspace
    /// box (m). `None` disables. Default 0.01.
    pub joint_fallback_max_dip_m: Option<f64>,
}

impl Default for HardwareCellOptions {
    fn default() -> Self {
        HardwareCellOptions {
            world_from_base: Pose::identity(),
            motion_timeout_factor: 2.0,
            motion_timeout_margin_s: 1.0,
            settle_cycles: 400,
            suction_settle_s: 0.06,
            release_settle_s: 0.01,
            bring_up_timeout_s: 10.0,
            brake_cycles: 400,
            vacuum_lost: VacuumLostPolicy::Stop,
            vacuum_loss_zones: [None; 2],
            reach_tolerance_m: 1e-3,
            tick_s: 0.005,
            half_turn_yaw: true,
            swing_min_z_m: f64::INFINITY,
            joint_fallback_max_dip_m: Some(0.01),
        }
    }
}

/// The fault kind of a latched stop of the adapter.
pub fn fault_of(stop: &StopRecord) -> CellFault {
    use crate::fri::client::HoldReason;
    let (kind, detail) = match &stop.reason {
        StopReason::SafetyStop(s) => (FaultKind::SafetyStop, format!("robot safety state {s:?}")),
        StopReason::ConnectionLost => (
            FaultKind::ConnectionLost,
            "no datagram from the robot for the client's timeout".to_string(),
        ),
        StopReason::VacuumLost { pressure } => (
            FaultKind::VacuumLost,
            format!("vacuum pressure {pressure:.3} bar while holding a part"),
        ),
        StopReason::LeftCommanding(s) => (
            FaultKind::LinkDegraded,
            format!("the session left COMMANDING_ACTIVE for {s:?}"),
        ),
        StopReason::Envelope(v) => (FaultKind::Envelope, v.to_string()),
        StopReason::ClientHold(HoldReason::SafetyStop(s)) => {
            (FaultKind::SafetyStop, format!("robot safety state {s:?}"))
        }
        StopReason::ClientHold(h) => (FaultKind::LinkDegraded, format!("{h:?}")),
        StopReason::Watchdog { cycles } => (
            FaultKind::Watchdog,
            format!("no setpoint for {cycles} command cycles"),
        ),
        StopReason::Operator(w) => (FaultKind::Operator, w.clone()),
    };
    CellFault {
        kind,
        cycle: stop.cycle,
        detail,
    }
}

fn plan_error(e: HwError) -> CellError {
    match e {
        HwError::Unreachable(m) => CellError::Unreachable(m),
        HwError::Config { .. } | HwError::Command(_) => CellError::InvalidCommand(e.to_string()),
        other => CellError::Device(other.to_string()),
    }
}

/// Called with the recorder and the cell time (s) at every recorded state,
/// e.g. to log the emulated world's ground truth.
pub type StateLogger = Box<dyn FnMut(&mut Recorder, f64) -> TpResult<()> + Send>;

struct CellRecording {
    rec: Recorder,
    every_cycles: u64,
    last_cycle: Option<u64>,
    error: Option<TpError>,
    extra: Option<StateLogger>,
}

#[derive(Debug, Clone, Copy)]
struct Snapshot {
    tool_b: Option<Pose>,
    vacuum_ok: bool,
    lifecycle: Lifecycle,
}

/// The real packing cell (or its emulation) behind the [`Cell`] contract.
pub struct HardwareCell<L: RobotLink, D: DepthSource> {
    link: L,
    depth: D,
    opts: HardwareCellOptions,
    snap: Snapshot,
    fault: Option<CellFault>,
    faults_reported: Vec<CellFault>,
    stopped: bool,
    lost: bool,
    recording: Option<CellRecording>,
    dry_run: bool,
    motions: u64,
}

impl<L: RobotLink, D: DepthSource> HardwareCell<L, D> {
    /// A cell over a link whose adapter is configured, and a depth source.
    /// Call [`HardwareCell::bring_up`] before moving.
    pub fn new(link: L, depth: D, opts: HardwareCellOptions) -> Result<Self, CellError> {
        for (f, v, ok) in [
            (
                "motion_timeout_factor",
                opts.motion_timeout_factor,
                opts.motion_timeout_factor >= 1.0,
            ),
            (
                "motion_timeout_margin_s",
                opts.motion_timeout_margin_s,
                opts.motion_timeout_margin_s >= 0.0,
            ),
            (
                "suction_settle_s",
                opts.suction_settle_s,
                opts.suction_settle_s >= 0.0,
            ),
            (
                "release_settle_s",
                opts.release_settle_s,
                opts.release_settle_s >= 0.0,
            ),
            (
                "bring_up_timeout_s",
                opts.bring_up_timeout_s,
                opts.bring_up_timeout_s > 0.0,
            ),
            (
                "reach_tolerance_m",
                opts.reach_tolerance_m,
                opts.reach_tolerance_m > 0.0,
            ),
            (
                "tick_s",
                opts.tick_s,
                opts.tick_s > 0.0 && opts.tick_s <= 0.1,
            ),
        ] {
            if !(v.is_finite() && ok) {
                return Err(CellError::InvalidCommand(format!(
                    "hardware cell option `{f}` = {v} out of range"
                )));
            }
        }
        let dry_run = link.read_adapter(|a| a.controller().map(|c| c.config().dry_run));
        let dry_run = dry_run.map_err(|e| CellError::Device(e.to_string()))?;
        let mut cell = HardwareCell {
            link,
            depth,
            opts,
            snap: Snapshot {
                tool_b: None,
                vacuum_ok: false,
                lifecycle: Lifecycle::Inactive,
            },
            fault: None,
            faults_reported: Vec::new(),
            stopped: false,
            lost: false,
            recording: None,
            dry_run,
            motions: 0,
        };
        cell.refresh();
        Ok(cell)
    }

    /// Wait for the robot's COMMANDING_ACTIVE (the robot application starts
    /// the FRI overlay) and arm the adapter. Errors: the robot did not get
    /// there in `bring_up_timeout_s`, or arming was refused (latched stop,
    /// outside the envelope).
    pub fn bring_up(&mut self) -> Result<(), CellError> {
        use crate::fri::codec::SessionState;
        let max = (self.opts.bring_up_timeout_s / self.opts.tick_s).ceil() as u64;
        for _ in 0..max {
            let st = self
                .link
                .read_adapter(|a| a.fri().map(|f| f.state()).unwrap_or(SessionState::Idle));
            if st == SessionState::CommandingActive {
                // one more cycle so that the controller has the robot state
                self.cycle()?;
                let r = self.link.with_adapter(|a| a.arm());
                self.refresh();
                return r.map_err(|e| CellError::Device(e.to_string()));
            }
            self.cycle()?;
        }
        Err(CellError::Device(format!(
            "the robot did not reach COMMANDING_ACTIVE within {} s",
            self.opts.bring_up_timeout_s
        )))
    }

    /// The link (fault injection, the adapter's recording).
    pub fn link(&self) -> &L {
        &self.link
    }

    /// The link, mutably.
    pub fn link_mut(&mut self) -> &mut L {
        &mut self.link
    }

    /// The depth source.
    pub fn depth_mut(&mut self) -> &mut D {
        &mut self.depth
    }

    /// The fault that stopped the cell, if any.
    pub fn fault(&self) -> Option<&CellFault> {
        self.fault.as_ref()
    }

    /// Every fault seen, including vacuum losses reported as `lost_object`.
    pub fn faults(&self) -> &[CellFault] {
        &self.faults_reported
    }

    /// Whether motions only plan (dry run).
    pub fn dry_run(&self) -> bool {
        self.dry_run
    }

    /// Motions commanded so far (waypoint segments).
    pub fn motions(&self) -> u64 {
        self.motions
    }

    /// Record into `rec`: the tool pose and the controller state every
    /// `every_cycles` cycles, every client event, motion, fault and capture;
    /// `extra` adds more at each recorded state (the emulated world).
    pub fn attach_recorder(
        &mut self,
        rec: Recorder,
        every_cycles: u64,
        extra: Option<StateLogger>,
    ) {
        self.recording = Some(CellRecording {
            rec,
            every_cycles: every_cycles.max(1),
            last_cycle: None,
            error: None,
            extra,
        });
        self.record_state(true);
    }

    /// Detach the recorder with the first error recording hit (recording
    /// never interrupts the run).
    pub fn take_recorder(&mut self) -> Option<(Recorder, Option<TpError>)> {
        self.record_state(true);
        self.recording.take().map(|r| (r.rec, r.error))
    }

    fn now_s(&self) -> f64 {
        self.link.cycles() as f64 * self.opts.tick_s
    }

    fn log_json(&mut self, topic: &str, v: serde_json::Value) {
        let t = self.now_s();
        if let Some(r) = self.recording.as_mut() {
            if let Err(e) = r.rec.log_json(topic, t, &v) {
                r.error.get_or_insert(e);
            }
        }
    }

    fn record_state(&mut self, force: bool) {
        let cyc = self.link.cycles();
        let t = self.now_s();
        let due = match self.recording.as_ref() {
            None => return,
            Some(r) => force || r.last_cycle.is_none_or(|l| cyc >= l + r.every_cycles),
        };
        if !due {
            return;
        }
        let state = self.link.read_adapter(|a| {
            let fri = a.fri().ok()?;
            let c = fri.app();
            let last = c.log().last();
            Some(serde_json::json!({
                "cycle": cyc,
                "fri_state": format!("{:?}", fri.state()),
                "lifecycle": format!("{:?}", a.lifecycle()),
                "measured_rad": last.map(|r| r.measured.to_vec()),
                "commanded_rad": c.commanded().map(|q| q.to_vec()),
                "vacuum_ok": c.vacuum_ok(),
                "valve_open": c.valve_open(),
                "pressure_bar": last.and_then(|r| r.pressure),
            }))
        });
        let tool = self.tool_pose();
        let Some(r) = self.recording.as_mut() else {
            return;
        };
        r.last_cycle = Some(cyc);
        let mut res = r.rec.log_transforms(t, &[("tool", tool)]);
        if let (Ok(()), Some(s)) = (&res, state) {
            res = r.rec.log_json("/hardware/state", t, &s);
        }
        if let (Ok(()), Some(f)) = (&res, r.extra.as_mut()) {
            res = f(&mut r.rec, t);
        }
        if let Err(e) = res {
            r.error.get_or_insert(e);
        }
    }

    fn refresh(&mut self) {
        self.snap = self.link.read_adapter(|a| {
            let c = a.controller().ok();
            Snapshot {
                tool_b: c.and_then(|c| c.tool_pose()),
                vacuum_ok: c.is_some_and(|c| c.vacuum_ok()),
                lifecycle: a.lifecycle(),
            }
        });
    }

    /// One robot cycle; client events go to the recording.
    fn cycle(&mut self) -> Result<(), CellError> {
        self.link
            .wait_cycle()
            .map_err(|e| CellError::Device(e.to_string()))?;
        self.refresh();
        let events = self.link.drain_events();
        if self.recording.is_some() {
            for (c, e) in events {
                use crate::fri::client::ClientEvent;
                if matches!(e, ClientEvent::ReplySkipped) {
                    continue;
                }
                self.log_json(
                    "/hardware/events",
                    serde_json::json!({"cycle": c, "event": format!("{e:?}")}),
                );
            }
        }
        self.record_state(false);
        Ok(())
    }

    /// One cycle, then the fault check.
    fn step(&mut self) -> Result<(), CellError> {
        self.cycle()?;
        self.check()
    }

    fn latched(&self) -> Option<StopRecord> {
        self.link
            .read_adapter(|a| a.controller().ok().and_then(|c| c.stop().cloned()))
    }

    /// Keep the link serviced until the arm is at rest, the robot left
    /// commanding (it brakes on its own) or the link is gone (bounded).
    fn brake_out(&mut self) {
        use crate::fri::codec::SessionState;
        for _ in 0..self.opts.brake_cycles {
            let done = self.link.read_adapter(|a| {
                let Ok(f) = a.fri() else { return true };
                let gone = f
                    .app()
                    .stop()
                    .is_some_and(|s| s.reason == StopReason::ConnectionLost);
                gone || f.envelope().at_rest() || f.state() != SessionState::CommandingActive
            });
            if done {
                break;
            }
            if self.cycle().is_err() {
                break;
            }
        }
    }

    /// Turn a latched stop into the cell's state: a fault (returned), or a
    /// reported vacuum loss (re-armed, `lost` set).
    fn check(&mut self) -> Result<(), CellError> {
        if self.stopped {
            return Err(CellError::Stopped);
        }
        if let Some(f) = &self.fault {
            return Err(CellError::Fault(f.clone()));
        }
        let Some(stop) = self.latched() else {
            return Ok(());
        };
        let mut fault = fault_of(&stop);
        // the cell's clock (robot cycles, message or not); the controller's
        // own count of answered messages goes into the detail
        fault.detail = format!("{} (controller cycle {})", fault.detail, fault.cycle);
        fault.cycle = self.link.cycles();
        self.faults_reported.push(fault.clone());
        self.log_json(
            "/hardware/fault",
            serde_json::to_value(&fault).unwrap_or_default(),
        );
        self.brake_out();
        let cup = self.tool_pose().translation.vector.into();
        let zone = self
            .opts
            .vacuum_loss_zones
            .iter()
            .flatten()
            .find(|z| z.contains(&cup))
            .map(|z| z.bin);
        let report = match self.opts.vacuum_lost {
            VacuumLostPolicy::Stop => false,
            VacuumLostPolicy::Report => true,
            VacuumLostPolicy::ByPhase => zone.is_some(),
        };
        if fault.kind == FaultKind::VacuumLost {
            let phase = match (zone, report) {
                (Some(bin), true) => format!(
                    "in the {bin} bin: the part came off inside it and is left to the policy"
                ),
                (None, true) => "reported to the policy (vacuum_lost = report)".to_string(),
                (_, false) => {
                    "carrying: the part came off outside both bins; the cell stops".to_string()
                }
            };
            fault.detail = format!("{} [{phase}]", fault.detail);
            if let Some(f) = self.faults_reported.last_mut() {
                f.detail.clone_from(&fault.detail);
            }
            self.log_json(
                "/hardware/vacuum_lost",
                serde_json::json!({ "reported_as_lost_object": report, "phase": phase }),
            );
        }
        if fault.kind == FaultKind::VacuumLost && report {
            let rearmed = self.link.with_adapter(|a| {
                a.clear_stop()?;
                a.arm()
            });
            self.refresh();
            if rearmed.is_ok() {
                self.lost = true;
                return Ok(());
            }
        }
        self.fault = Some(fault.clone());
        Err(CellError::Fault(fault))
    }

    fn guard(&mut self) -> Result<(), CellError> {
        self.check()?;
        self.refresh();
        if self.snap.lifecycle != Lifecycle::Active {
            return Err(CellError::Device(format!(
                "the adapter is {:?}, not armed (call bring_up)",
                self.snap.lifecycle
            )));
        }
        Ok(())
    }

    fn wait_cycles(&mut self, duration_s: f64) -> Result<(), CellError> {
        let n = (duration_s / self.opts.tick_s).round() as u64;
        for _ in 0..n {
            self.step()?;
        }
        Ok(())
    }

    fn motion_done(&self) -> bool {
        self.link
            .read_adapter(|a| a.controller().map(|c| c.motion_done()).unwrap_or(true))
    }

    /// The motion planner over this cell's link and options.
    fn planner(&self) -> Planner<'_, L> {
        Planner::new(&self.link, &self.opts, self.snap.vacuum_ok)
    }

    /// A planning failure as the cell reports it; a latched stop found by
    /// the fault check comes first.
    fn plan_failure(&mut self, e: PlanError) -> CellError {
        match e {
            PlanError::NotConfigured => CellError::Device("the adapter is not configured".into()),
            PlanError::Failed(e) => match self.check() {
                Err(fault) => fault,
                Ok(()) => plan_error(e),
            },
        }
    }

    /// Plan a whole motion before any of it is commanded ([`planner`]):
    /// [`CellError::Unreachable`] (naming the waypoint) when a segment has
    /// no plan within the joint limits and the envelope; nothing has moved
    /// then.
    fn plan_motion(&mut self, waypoints: &[Waypoint]) -> Result<Vec<Segment>, CellError> {
        let Some(q) = self
            .link
            .read_adapter(|a| a.controller().ok().and_then(|c| c.commanded()))
        else {
            return Err(CellError::Device("no robot state yet".into()));
        };
        let n = waypoints.len();
        let planned = self.planner().plan_motion(&q, waypoints);
        planned.map_err(|(i, e)| match self.plan_failure(e) {
            CellError::Unreachable(m) => {
                CellError::Unreachable(format!("waypoint {} of {n} (nothing moved): {m}", i + 1))
            }
            other => other,
        })
    }

    /// Command a planned segment and run it to its end. Where the arm is
    /// not where the plan starts (the robot missed commands, or, on the wall
    /// clock, its echo of the last setpoint of the previous motion came in
    /// after that motion had ended), the segment is planned again from
    /// where it is. The comparison and the command are one step on the
    /// adapter, so the start cannot move in between (a few retries: the
    /// echo settles within a cycle or two).
    fn run_planned(&mut self, mut seg: Segment, path: &mut f64) -> Result<Pose, CellError> {
        const ATTEMPTS: usize = 5;
        let dry = self.dry_run;
        for attempt in 0..ATTEMPTS {
            let plan = seg.plan.clone();
            let r = self.link.with_adapter(|a| {
                let c = a.controller_mut()?;
                let here = c.commanded();
                if let Some(q) = here.filter(|_| !dry) {
                    let off = (0..7)
                        .map(|i| (q[i] - plan.start[i]).abs())
                        .fold(0.0, f64::max);
                    if off > 1e-9 {
                        return Ok(Some(q));
                    }
                }
                c.execute(plan).map(|()| None)
            });
            match r.map_err(plan_error)? {
                None => {
                    let (t, v, d) = (seg.target_b, seg.speed_mps, seg.plan.duration_s);
                    self.start_segment(&t, v, d, path)?;
                    return Ok(t);
                }
                Some(q) if attempt + 1 < ATTEMPTS => {
                    // planned outside the adapter's lock, then compared again
                    seg = self
                        .planner()
                        .plan_segment(&q, &seg.target_b, seg.speed_mps)
                        .map_err(|e| self.plan_failure(e))?;
                }
                Some(q) => {
                    return Err(CellError::Device(format!(
                        "the robot's commanded joints kept moving while a motion was planned \
                         ({ATTEMPTS} attempts; now {q:?})"
                    )))
                }
            }
        }
        unreachable!("the loop returns on its last attempt")
    }

    fn start_segment(
        &mut self,
        target_b: &Pose,
        v: f64,
        duration_s: f64,
        path: &mut f64,
    ) -> Result<(), CellError> {
        self.motions += 1;
        let t = target_b.translation.vector;
        self.log_json(
            "/hardware/motion",
            serde_json::json!({
                "target_base_m": [t.x, t.y, t.z],
                "speed_mps": v,
                "planned_s": duration_s,
                "dry_run": self.dry_run,
            }),
        );
        let budget = ((duration_s * self.opts.motion_timeout_factor
            + self.opts.motion_timeout_margin_s)
            / self.opts.tick_s)
            .ceil() as u64;
        let mut spent = 0u64;
        let mut prev = self.snap.tool_b;
        while !self.motion_done() {
            if spent >= budget {
                let _ = self.link.with_adapter(|a| a.disarm());
                self.brake_out();
                let _ = self.link.with_adapter(|a| a.arm());
                self.refresh();
                return Err(CellError::MotionTimeout { ticks: spent });
            }
            self.step()?;
            spent += 1;
            if let (Some(a), Some(b)) = (prev, self.snap.tool_b) {
                *path += (b.translation.vector - a.translation.vector).norm();
            }
            prev = self.snap.tool_b;
            if self.lost {
                return Ok(());
            }
        }
        let mut s = 0;
        while !self.link.settled() && s < self.opts.settle_cycles {
            self.step()?;
            s += 1;
        }
        Ok(())
    }
}

impl<L: RobotLink, D: DepthSource> Cell for HardwareCell<L, D> {
    fn move_through(&mut self, waypoints: &[Waypoint]) -> Result<MotionOutcome, CellError> {
        self.guard()?;
        validate_waypoints(waypoints)?;
        let start = self.link.cycles();
        let vac0 = self.snap.vacuum_ok;
        self.lost = false;
        let mut path = 0.0;
        let mut last = None;
        // every segment is planned before the first is commanded
        let plans = self.plan_motion(waypoints)?;
        for seg in plans {
            let planned = self.run_planned(seg, &mut path)?;
            last = Some(planned);
            if self.lost {
                break;
            }
        }
        let lost = std::mem::take(&mut self.lost);
        let reached = !lost
            && !self.dry_run
            && match (last, self.snap.tool_b) {
                (Some(t), Some(p)) => pose_error(&p, &t).0 <= self.opts.reach_tolerance_m,
                _ => false,
            };
        Ok(MotionOutcome {
            reached,
            ticks: self.link.cycles() - start,
            final_pose: self.tool_pose(),
            path_length_m: path,
            lost_object: lost || (vac0 && !self.snap.vacuum_ok),
        })
    }

    fn suction(&mut self, on: bool) -> Result<bool, CellError> {
        if on {
            self.guard()?;
        } else {
            self.check()?;
        }
        self.link
            .with_adapter(|a| a.controller_mut().and_then(|c| c.set_suction(on)))
            .map_err(|e| CellError::Device(e.to_string()))?;
        self.log_json(
            "/hardware/suction",
            serde_json::json!({"on": on, "dry_run": self.dry_run}),
        );
        let mut n = 0;
        while self
            .link
            .read_adapter(|a| a.controller().map(|c| c.suction_pending()).unwrap_or(false))
        {
            if n >= 200 {
                return Err(CellError::Device(
                    "the valve write found no command cycle in 200 cycles".into(),
                ));
            }
            self.step()?;
            n += 1;
        }
        self.wait_cycles(if on {
            self.opts.suction_settle_s
        } else {
            self.opts.release_settle_s
        })?;
        Ok(on && self.snap.vacuum_ok)
    }

    fn vacuum_ok(&self) -> bool {
        self.snap.vacuum_ok
    }

    fn suction_commanded(&self) -> bool {
        self.link
            .read_adapter(|a| a.controller().map(|c| c.valve_open()).unwrap_or(false))
    }

    fn capture(&mut self, camera: CameraId) -> Result<Capture, CellError> {
        let t = self.now_s();
        let img = self.depth.grab(camera, t)?;
        let cap = to_capture(camera, img)?;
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
            let k = PinholeIntrinsics {
                fx: cap.intrinsics.fx,
                fy: cap.intrinsics.fy,
                cx: cap.intrinsics.cx,
                cy: cap.intrinsics.cy,
            };
            let mut frame = cap.frame.clone();
            frame.stamp_s = t;
            if let Err(e) = r.rec.log_depth(name, &frame, &cap.world_from_camera, &k) {
                r.error.get_or_insert(e);
            }
        }
        Ok(cap)
    }

    fn hold(&mut self, duration_s: f64) -> Result<(), CellError> {
        if !(duration_s.is_finite() && duration_s >= 0.0) {
            return Err(CellError::InvalidCommand(format!(
                "hold duration {duration_s} s, allowed [0, inf)"
            )));
        }
        self.check()?;
        self.wait_cycles(duration_s)
    }

    fn stop(&mut self) {
        let _ = self.link.with_adapter(|a| a.stop("Cell::stop"));
        self.brake_out();
        self.stopped = true;
        self.log_json(
            "/hardware/fault",
            serde_json::json!({"kind": "operator", "detail": "Cell::stop"}),
        );
    }

    fn tool_pose(&self) -> Pose {
        match self.snap.tool_b {
            Some(p) => self.opts.world_from_base * p,
            None => self.opts.world_from_base,
        }
    }

    fn elapsed_ticks(&self) -> u64 {
        self.link.cycles()
    }

    fn tick_s(&self) -> f64 {
        self.opts.tick_s
    }

    /// [`Planner::can_reach`]: the first pose by IK nearest to the
    /// commanded joints, then the Cartesian path through the rest (no
    /// fallbacks); nothing moves.
    fn can_reach(&self, poses: &[Pose]) -> bool {
        self.planner().can_reach(poses)
    }
}

/// A configured adapter's full cycle recording as JSON lines (for the
/// deploy command's record folder).
pub fn adapter_log_jsonl(adapter: &Adapter) -> Result<String, HwError> {
    adapter.controller()?.log_jsonl()
}

#[cfg(test)]
mod tests {
    use super::BinZone;
    use nalgebra::{Point3, Translation3, UnitQuaternion};
    use tightpack_env::geom::Pose;

    #[test]
    fn the_placement_zone_is_the_bins_footprint_up_to_rim_plus_object() {
        // a 0.2 x 0.1 m bin, walls 5 mm thick and 0.06 m high, turned a
        // quarter turn, at (0.5, 0.2, 0.01); objects up to 0.09 m
        let pose = Pose::from_parts(
            Translation3::new(0.5, 0.2, 0.01),
            UnitQuaternion::from_euler_angles(0.0, 0.0, std::f64::consts::FRAC_PI_2),
        );
        let z = BinZone::of_bin("goal", pose, [0.2, 0.1], 0.005, 0.06, 0.09);
        assert!((z.half_xy_m[0] - 0.115).abs() < 1e-12);
        assert!((z.top_m - 0.15).abs() < 1e-12);
        // the bin's x runs along the world's y
        assert!(z.contains(&Point3::new(0.5, 0.2 + 0.114, 0.05)));
        assert!(!z.contains(&Point3::new(0.5 + 0.114, 0.2, 0.05)));
        assert!(z.contains(&Point3::new(0.5 + 0.064, 0.2, 0.159)));
        assert!(!z.contains(&Point3::new(0.5, 0.2, 0.161)));
    }
}
