//! The adapter lifecycle and its motion controller.
//!
//! * **Unconfigured**: no client exists; nothing can be sent.
//! * **Inactive** (read-only): the FRI client answers the robot, the
//!   controller monitors (joints, IO, vacuum) and, in COMMANDING_ACTIVE,
//!   stands still; motion requests are refused.
//! * **Active**: entered only by an explicit [`Adapter::arm`], which requires
//!   COMMANDING_ACTIVE, no latched stop and the commanded position inside the
//!   envelope. Motions are planned (trapezoid / timed Cartesian paths at a
//!   fraction of the limits) and streamed one sample per command cycle.
//!
//! A stop (safety stop, lost connection, lost vacuum while holding a part,
//! leaving COMMANDING_ACTIVE, an envelope violation, the link lagging, the
//! setpoint stream starving past the watchdog) aborts the motion in the same
//! step it is detected (the reply to that message already brakes), is
//! latched with its reason and the cycle, and drops the adapter to Inactive;
//! [`Adapter::clear_stop`] and a new [`Adapter::arm`] are needed to move
//! again. In dry-run mode motions are planned and recorded but the commands
//! sent stand still.

use crate::error::{HwError, HwResult};
use crate::fri::client::{
    ClientEvent, ClientOptions, Command, FriClient, FriEndpoint, HoldReason, LbrApplication,
    StepContext, StepOutcome,
};
use crate::fri::codec::{SafetyState, SessionState};
use crate::kinematics::{JointLimits, Joints, Pose};
use crate::safety::{EnvelopeConfig, SafetyEnvelope, Violation};
use crate::trajectory::{
    cartesian_path, CartesianPathOptions, JointTrajectory, PathLimits, TrapezoidMove,
};
use serde::Serialize;
use std::collections::VecDeque;

/// Lifecycle states.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum Lifecycle {
    /// Not configured: no client.
    Unconfigured,
    /// Read-only.
    Inactive,
    /// Commanding.
    Active,
}

/// Why the adapter stopped.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub enum StopReason {
    /// The robot reported a safety stop.
    SafetyStop(SafetyState),
    /// No datagram for the client's timeout.
    ConnectionLost,
    /// The vacuum broke down while a part was held.
    VacuumLost {
        /// Pressure read (bar).
        pressure: f64,
    },
    /// The session left COMMANDING_ACTIVE during a motion.
    LeftCommanding(SessionState),
    /// The envelope refused a command.
    Envelope(Violation),
    /// The client held (quality, drives, link lag).
    ClientHold(HoldReason),
    /// The setpoint stream starved for the watchdog's cycles.
    Watchdog {
        /// Cycles without a setpoint.
        cycles: u32,
    },
    /// Requested by the operator / caller.
    Operator(String),
}

/// A latched stop.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StopRecord {
    /// Why.
    pub reason: StopReason,
    /// Controller cycle (command steps and monitor steps counted) at which it
    /// was detected.
    pub cycle: u64,
    /// Robot sequence counter of the message in which it was detected (None
    /// for a connection loss).
    pub robot_sequence: Option<u32>,
}

/// Suction IO names and the vacuum threshold.
#[derive(Debug, Clone, PartialEq)]
pub struct VacuumConfig {
    /// BOOLEAN output opening the valve.
    pub valve_output: String,
    /// ANALOG input with the vacuum pressure (bar, relative).
    pub pressure_input: String,
    /// Vacuum is "ok" when the pressure is at or below this (bar).
    pub ok_below_bar: f64,
}

impl Default for VacuumConfig {
    fn default() -> Self {
        VacuumConfig {
            valve_output: crate::emulator::IO_VALVE.to_string(),
            pressure_input: crate::emulator::IO_VACUUM_PRESSURE.to_string(),
            ok_below_bar: -0.5,
        }
    }
}

/// Adapter configuration.
#[derive(Debug, Clone, PartialEq)]
pub struct AdapterConfig {
    /// The envelope (the client enforces it on every command).
    pub envelope: EnvelopeConfig,
    /// Client options.
    pub client: ClientOptions,
    /// Planning limits (a fraction of the envelope's, so that plans pass it).
    pub planning: JointLimits,
    /// Tool speed for Cartesian moves (m/s).
    pub cartesian_speed_mps: f64,
    /// Cartesian path options.
    pub cartesian: CartesianPathOptions,
    /// Command cycles a setpoint stream may starve before a stop.
    pub watchdog_cycles: u32,
    /// Suction IO.
    pub vacuum: VacuumConfig,
    /// Plan and record, never move.
    pub dry_run: bool,
}

impl Default for AdapterConfig {
    /// The default cell's envelope; planning at 50 % of the data-sheet
    /// velocity and acceleration limits, 5° inside the position limits;
    /// 0.2 m/s tool speed; watchdog 20 cycles (100 ms at 5 ms).
    fn default() -> Self {
        AdapterConfig {
            envelope: EnvelopeConfig::default_cell(),
            client: ClientOptions::default(),
            planning: JointLimits::iiwa14()
                .with_margins(0.0, 0.5, 0.5)
                .expect("constant factors are valid"),
            cartesian_speed_mps: 0.2,
            // Plans keep 2° more than the envelope's 3° position margin, so
            // that no planned sample (nor its braking point) is refused.
            cartesian: CartesianPathOptions {
                margin_rad: 5f64.to_radians(),
                ..CartesianPathOptions::default()
            },
            watchdog_cycles: 20,
            vacuum: VacuumConfig::default(),
            dry_run: false,
        }
    }
}

/// One controller cycle of the recording.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CycleRecord {
    /// Cycle index.
    pub cycle: u64,
    /// Robot sequence counter.
    pub robot_sequence: u32,
    /// Session state.
    pub state: SessionState,
    /// Lifecycle at the time.
    pub lifecycle: Lifecycle,
    /// Measured joints.
    pub measured: Joints,
    /// What the controller proposed (None = stand still / monitor only).
    pub proposed: Option<Joints>,
    /// Vacuum pressure read (bar).
    pub pressure: Option<f64>,
    /// Stop detected in this cycle.
    pub stop: Option<StopReason>,
}

/// A motion planned but not commanded: the joint setpoints, one per
/// command period (the start excluded).
#[derive(Debug, Clone, PartialEq)]
pub struct PlannedMotion {
    /// The joints the plan starts from.
    pub start: Joints,
    /// The setpoints.
    pub samples: Vec<Joints>,
    /// Planned duration (s).
    pub duration_s: f64,
}

impl PlannedMotion {
    /// The joints at the end of the plan.
    pub fn end(&self) -> Joints {
        self.samples.last().copied().unwrap_or(self.start)
    }
}

enum Motion {
    Samples { q: Vec<Joints>, next: usize },
    Stream,
}

/// The controller: an [`LbrApplication`] behind the FRI client.
pub struct Controller {
    cfg: AdapterConfig,
    lifecycle: Lifecycle,
    motion: Option<Motion>,
    stream: VecDeque<Joints>,
    starved: u32,
    valve_request: Option<bool>,
    valve_open: bool,
    holding_part: bool,
    pressure: Option<f64>,
    stop: Option<StopRecord>,
    cycle: u64,
    last_commanded: Option<Joints>,
    last_state: SessionState,
    last_sequence: u32,
    log: Vec<CycleRecord>,
    planned: Vec<Vec<Joints>>,
    period_s: f64,
}

impl Controller {
    fn new(cfg: AdapterConfig) -> Self {
        Controller {
            cfg,
            lifecycle: Lifecycle::Inactive,
            motion: None,
            stream: VecDeque::new(),
            starved: 0,
            valve_request: None,
            valve_open: false,
            holding_part: false,
            pressure: None,
            stop: None,
            cycle: 0,
            last_commanded: None,
            last_state: SessionState::Idle,
            last_sequence: 0,
            log: Vec::new(),
            planned: Vec::new(),
            period_s: 0.0,
        }
    }

    /// A controller with this one's configuration, command period and
    /// commanded joints and nothing else (no motion, stream, log or stop):
    /// for planning ([`Controller::plan_cartesian_from`],
    /// [`Controller::check_plan`], ...) away from the adapter, so that on a
    /// realtime link the FRI thread's lock is held only for the copy, not
    /// for the planning (which takes milliseconds: replies came a period
    /// late when the planner held it).
    pub fn planning_copy(&self) -> Controller {
        let mut c = Controller::new(self.cfg.clone());
        c.period_s = self.period_s;
        c.last_commanded = self.last_commanded;
        c
    }

    /// The recording, one record per answered message.
    pub fn log(&self) -> &[CycleRecord] {
        &self.log
    }

    /// The recording as compact JSON lines ([`crate::cycle_log`]: every
    /// state change and stop exact, every cycle's joints delta-coded to
    /// 1 µrad), for the deploy command's `--record` directory.
    pub fn log_jsonl(&self) -> HwResult<String> {
        crate::cycle_log::encode(&self.log)
    }

    /// The recording as JSON lines, one full [`CycleRecord`] per cycle
    /// (about 20 times the size of [`Controller::log_jsonl`]).
    pub fn log_jsonl_full(&self) -> HwResult<String> {
        let mut out = String::new();
        for r in &self.log {
            let line = serde_json::to_string(r)
                .map_err(|e| HwError::Io(format!("cannot serialize the recording: {e}")))?;
            out.push_str(&line);
            out.push('\n');
        }
        Ok(out)
    }

    /// Motions planned so far (also in dry-run), as sampled joint paths.
    pub fn planned(&self) -> &[Vec<Joints>] {
        &self.planned
    }

    /// The latched stop, if any.
    pub fn stop(&self) -> Option<&StopRecord> {
        self.stop.as_ref()
    }

    /// Whether no motion is in progress.
    pub fn motion_done(&self) -> bool {
        self.motion.is_none()
    }

    /// Whether the vacuum reads ok (pressure below the threshold).
    pub fn vacuum_ok(&self) -> bool {
        self.pressure
            .is_some_and(|p| p <= self.cfg.vacuum.ok_below_bar)
    }

    /// Whether the valve is open (as last written).
    pub fn valve_open(&self) -> bool {
        self.valve_open
    }

    /// The robot's last commanded joints.
    pub fn commanded(&self) -> Option<Joints> {
        self.last_commanded
    }

    /// Tool pose of the robot's commanded joints (FK).
    pub fn tool_pose(&self) -> Option<Pose> {
        self.last_commanded
            .map(|q| self.cfg.envelope.model.fk_tool(&q))
    }

    /// The configuration.
    pub fn config(&self) -> &AdapterConfig {
        &self.cfg
    }

    fn latch(&mut self, reason: StopReason, seq: Option<u32>) {
        self.motion = None;
        self.stream.clear();
        self.lifecycle = Lifecycle::Inactive;
        if self.stop.is_none() {
            self.stop = Some(StopRecord {
                reason: reason.clone(),
                cycle: self.cycle,
                robot_sequence: seq,
            });
        }
        if let Some(r) = self.log.last_mut() {
            if r.cycle == self.cycle && r.stop.is_none() {
                r.stop = Some(reason);
            }
        }
    }

    fn read_inputs(&mut self, ctx: &StepContext<'_>) {
        self.pressure = ctx.analog_io(&self.cfg.vacuum.pressure_input);
        self.last_commanded = Some(ctx.commanded);
        self.last_sequence = ctx.msg.header.sequence_counter;
        self.period_s = ctx.command_period_s;
    }

    fn record(&mut self, ctx: &StepContext<'_>, proposed: Option<Joints>) {
        self.log.push(CycleRecord {
            cycle: self.cycle,
            robot_sequence: ctx.msg.header.sequence_counter,
            state: ctx.state,
            lifecycle: self.lifecycle,
            measured: ctx.measured,
            proposed,
            pressure: self.pressure,
            stop: None,
        });
    }

    fn require_active(&self, what: &str) -> HwResult<()> {
        if self.lifecycle != Lifecycle::Active {
            return Err(HwError::Lifecycle {
                state: format!("{:?}", self.lifecycle),
                what: what.to_string(),
            });
        }
        if self.motion.is_some() {
            return Err(HwError::Command("a motion is in progress".into()));
        }
        Ok(())
    }

    fn start_from(&self) -> HwResult<Joints> {
        self.last_commanded
            .ok_or_else(|| HwError::Protocol("no robot state yet".into()))
    }

    /// Plans are sampled at the command period of the FRI session.
    fn period_s(&self) -> HwResult<f64> {
        if self.period_s > 0.0 && self.period_s.is_finite() {
            Ok(self.period_s)
        } else {
            Err(HwError::Protocol(
                "no command period from the robot yet".into(),
            ))
        }
    }

    /// Plan a synchronized trapezoid to `goal` and start it (Active only).
    pub fn move_joints(&mut self, goal: &Joints) -> HwResult<f64> {
        self.require_active("move_joints")?;
        let start = self.start_from()?;
        let env = SafetyEnvelope::new(self.cfg.envelope)?;
        env.check_static(goal)
            .map_err(|v| HwError::Command(format!("goal outside the envelope: {v}")))?;
        let mv = TrapezoidMove::plan(&start, goal, &self.cfg.planning)?;
        let dt = self.period_s()?;
        let n = (mv.duration_s / dt).ceil() as usize;
        let q: Vec<Joints> = (1..=n.max(1)).map(|k| mv.sample(k as f64 * dt).0).collect();
        self.begin(q);
        Ok(mv.duration_s)
    }

    /// Plan a Cartesian path through tool waypoints at the configured tool
    /// speed and start it (Active only). Returns the planned duration (s).
    pub fn move_cartesian(&mut self, waypoints: &[Pose]) -> HwResult<f64> {
        let v = self.cfg.cartesian_speed_mps;
        self.move_cartesian_at(waypoints, v)
    }

    /// As [`Controller::move_cartesian`] with a tool speed (m/s) of at most
    /// the configured one (the Cell contract's per-motion speed limit).
    pub fn move_cartesian_at(&mut self, waypoints: &[Pose], speed_mps: f64) -> HwResult<f64> {
        self.check_speed(speed_mps)?;
        self.require_active("move_cartesian")?;
        let start = self.start_from()?;
        let plan = self.plan_cartesian_from(&start, waypoints, speed_mps)?;
        let d = plan.duration_s;
        self.execute(plan)?;
        Ok(d)
    }

    fn check_speed(&self, speed_mps: f64) -> HwResult<()> {
        if !(speed_mps.is_finite() && speed_mps > 0.0 && speed_mps <= self.cfg.cartesian_speed_mps)
        {
            return Err(HwError::config(
                "speed_mps",
                speed_mps,
                format!("(0, {}]", self.cfg.cartesian_speed_mps),
            ));
        }
        Ok(())
    }

    /// Plan, without commanding anything, the Cartesian path from the
    /// joints `start` through tool waypoints (base frame) at a tool speed of
    /// at most `speed_mps` (at most the configured one) within the planning
    /// limits, sampled at the command period. Any lifecycle state (it only
    /// needs the robot's command period).
    pub fn plan_cartesian_from(
        &self,
        start: &Joints,
        waypoints: &[Pose],
        speed_mps: f64,
    ) -> HwResult<PlannedMotion> {
        self.check_speed(speed_mps)?;
        let model = self.cfg.envelope.model;
        let path = cartesian_path(&model, start, waypoints, &self.cfg.cartesian)?;
        self.timed(start, &path.joints, &path.tool_points_m, speed_mps)
    }

    fn timed(
        &self,
        start: &Joints,
        knots: &[Joints],
        tool_points_m: &[nalgebra::Vector3<f64>],
        speed_mps: f64,
    ) -> HwResult<PlannedMotion> {
        let dt = self.period_s()?;
        let traj = JointTrajectory::time_path(
            knots,
            Some(tool_points_m),
            &PathLimits {
                joints: self.cfg.planning,
                cartesian_speed_mps: Some(speed_mps),
                sample_period_s: Some(dt),
            },
        )?;
        let mut q = traj.resample(dt)?;
        if !q.is_empty() {
            q.remove(0);
        }
        Ok(PlannedMotion {
            start: *start,
            samples: q,
            duration_s: traj.duration_s(),
        })
    }

    /// Move along the straight line in joint space to `goal` with the tool
    /// speed (FK at 0.01 rad joint steps) capped at `speed_mps` (at most the
    /// configured one) and the planning limits (Active only). Returns the
    /// planned duration (s).
    pub fn move_joint_line(&mut self, goal: &Joints, speed_mps: f64) -> HwResult<f64> {
        self.check_speed(speed_mps)?;
        self.require_active("move_joint_line")?;
        let start = self.start_from()?;
        let plan = self.plan_joint_line_from(&start, goal, speed_mps)?;
        let d = plan.duration_s;
        self.execute(plan)?;
        Ok(d)
    }

    /// Plan, without commanding anything, [`Controller::move_joint_line`]'s
    /// motion from the joints `start`.
    pub fn plan_joint_line_from(
        &self,
        start: &Joints,
        goal: &Joints,
        speed_mps: f64,
    ) -> HwResult<PlannedMotion> {
        self.check_speed(speed_mps)?;
        let env = SafetyEnvelope::new(self.cfg.envelope)?;
        env.check_static(goal)
            .map_err(|v| HwError::Command(format!("goal outside the envelope: {v}")))?;
        let model = self.cfg.envelope.model;
        let span = (0..7)
            .map(|i| (goal[i] - start[i]).abs())
            .fold(0.0, f64::max);
        let n = ((span / 0.01).ceil() as usize).clamp(1, 100_000);
        let knots: Vec<Joints> = (0..=n)
            .map(|k| {
                let f = k as f64 / n as f64;
                std::array::from_fn(|i| start[i] + f * (goal[i] - start[i]))
            })
            .collect();
        let pts: Vec<_> = knots
            .iter()
            .map(|q| model.fk_tool(q).translation.vector)
            .collect();
        self.timed(start, &knots, &pts, speed_mps)
    }

    /// Whether every sample of `plan`, streamed from rest at its start one
    /// per command period, passes the safety envelope (position, velocity,
    /// acceleration, stopping distance, workspace box, Cartesian speed):
    /// the first violation otherwise. The FRI client checks every command
    /// again on its way out; this lets a caller refuse a plan before
    /// anything moves.
    pub fn check_plan(&self, plan: &PlannedMotion) -> HwResult<Result<(), Violation>> {
        let dt = self.period_s()?;
        let mut env = SafetyEnvelope::new(self.cfg.envelope)?;
        env.reset(&plan.start);
        for q in &plan.samples {
            if let (_, Some(v)) = env.filter(q, dt) {
                return Ok(Err(v));
            }
        }
        Ok(Ok(()))
    }

    /// Start streaming a planned motion (Active only, no motion in
    /// progress). Outside dry-run mode the plan must start at the robot's
    /// commanded joints (within 1e-9 rad).
    pub fn execute(&mut self, plan: PlannedMotion) -> HwResult<()> {
        self.require_active("execute a planned motion")?;
        if !self.cfg.dry_run {
            let q = self.start_from()?;
            let off = (0..7)
                .map(|i| (q[i] - plan.start[i]).abs())
                .fold(0.0, f64::max);
            if off.is_nan() || off > 1e-9 {
                return Err(HwError::Command(format!(
                    "the plan starts {off:.3e} rad from the commanded joints"
                )));
            }
        }
        self.begin(plan.samples);
        Ok(())
    }

    fn begin(&mut self, q: Vec<Joints>) {
        self.planned.push(q.clone());
        self.motion = Some(Motion::Samples { q, next: 0 });
    }

    /// Start a setpoint stream (policy outputs, one per command cycle): the
    /// watchdog stops the adapter when it starves.
    pub fn start_stream(&mut self) -> HwResult<()> {
        self.require_active("start_stream")?;
        self.stream.clear();
        self.starved = 0;
        self.motion = Some(Motion::Stream);
        Ok(())
    }

    /// Queue one setpoint of the stream (any values: the envelope decides).
    pub fn push_setpoint(&mut self, q: Joints) -> HwResult<()> {
        match self.motion {
            Some(Motion::Stream) => {
                self.stream.push_back(q);
                Ok(())
            }
            _ => Err(HwError::Command("no setpoint stream running".into())),
        }
    }

    /// End the setpoint stream.
    pub fn end_stream(&mut self) {
        if matches!(self.motion, Some(Motion::Stream)) {
            self.motion = None;
            self.stream.clear();
        }
    }

    /// Open or close the suction valve (written in the next command cycle;
    /// closing is always allowed, opening only when Active).
    pub fn set_suction(&mut self, on: bool) -> HwResult<()> {
        if on && self.lifecycle != Lifecycle::Active {
            return Err(HwError::Lifecycle {
                state: format!("{:?}", self.lifecycle),
                what: "open the suction valve".into(),
            });
        }
        self.valve_request = Some(on);
        Ok(())
    }

    /// Whether a valve write is still waiting for a command cycle.
    pub fn suction_pending(&self) -> bool {
        self.valve_request.is_some()
    }
}

impl LbrApplication for Controller {
    fn on_state_change(&mut self, old: SessionState, new: SessionState) {
        self.last_state = new;
        if old == SessionState::CommandingActive && self.lifecycle == Lifecycle::Active {
            let seq = self.last_sequence;
            self.latch(StopReason::LeftCommanding(new), Some(seq));
        }
    }

    fn monitor(&mut self, ctx: &StepContext<'_>) {
        self.cycle += 1;
        self.read_inputs(ctx);
        self.record(ctx, None);
    }

    fn wait_for_command(&mut self, ctx: &StepContext<'_>) {
        self.monitor(ctx);
    }

    fn command(&mut self, ctx: &StepContext<'_>, cmd: &mut Command) {
        self.cycle += 1;
        self.read_inputs(ctx);
        self.record(ctx, None);
        let seq = ctx.msg.header.sequence_counter;
        // Vacuum supervision (a part counts as held once the vacuum built up
        // with the valve open).
        if self.valve_open && self.vacuum_ok() {
            self.holding_part = true;
        }
        if self.holding_part && self.valve_open && !self.vacuum_ok() {
            self.holding_part = false;
            let p = self.pressure.unwrap_or(f64::NAN);
            self.latch(StopReason::VacuumLost { pressure: p }, Some(seq));
            cmd.hold("vacuum lost");
            return;
        }
        if !ctx.will_reply {
            // Nothing of this step is sent: keep the setpoint and the valve
            // write for the next step that is.
            return;
        }
        if let Some(on) = self.valve_request {
            if !self.cfg.dry_run
                && cmd
                    .set_boolean_io(&self.cfg.vacuum.valve_output, on)
                    .is_ok()
            {
                self.valve_open = on;
                if !on {
                    self.holding_part = false;
                }
            }
            self.valve_request = None;
        }
        if self.lifecycle != Lifecycle::Active {
            cmd.stand_still();
            return;
        }
        let next = match &mut self.motion {
            None => None,
            Some(Motion::Samples { q, next }) => {
                let s = q.get(*next).copied();
                *next += 1;
                if *next >= q.len() {
                    self.motion = None;
                }
                s
            }
            Some(Motion::Stream) => match self.stream.pop_front() {
                Some(q) => {
                    self.starved = 0;
                    Some(q)
                }
                None => {
                    self.starved += 1;
                    if self.starved >= self.cfg.watchdog_cycles {
                        let c = self.starved;
                        self.latch(StopReason::Watchdog { cycles: c }, Some(seq));
                        cmd.hold("watchdog");
                    } else {
                        cmd.hold("setpoint stream starved");
                    }
                    return;
                }
            },
        };
        match next {
            Some(q) if !self.cfg.dry_run => {
                cmd.set_joint_position(&q);
                if let Some(r) = self.log.last_mut() {
                    r.proposed = Some(q);
                }
            }
            _ => cmd.stand_still(),
        }
    }

    fn on_hold(&mut self, ctx: &StepContext<'_>, event: &ClientEvent) {
        let seq = Some(ctx.msg.header.sequence_counter);
        // A hold decided by the client before `command` was called: this
        // step still gets its record.
        if self
            .log
            .last()
            .is_none_or(|r| r.robot_sequence != ctx.msg.header.sequence_counter)
        {
            self.cycle += 1;
            self.read_inputs(ctx);
            self.record(ctx, None);
        }
        let reason = match event {
            ClientEvent::Held(HoldReason::SafetyStop(s)) => StopReason::SafetyStop(*s),
            ClientEvent::Held(HoldReason::Application(_)) => return,
            ClientEvent::Held(h) => StopReason::ClientHold(h.clone()),
            ClientEvent::EnvelopeViolation(v) => StopReason::Envelope(v.clone()),
            _ => return,
        };
        if self.lifecycle == Lifecycle::Active || self.motion.is_some() {
            self.latch(reason, seq);
        }
    }

    fn on_connection_lost(&mut self) {
        self.latch(StopReason::ConnectionLost, None);
    }
}

/// The adapter: lifecycle around the FRI client and its controller.
pub struct Adapter {
    inner: Option<FriClient<Controller>>,
}

impl Default for Adapter {
    fn default() -> Self {
        Adapter::new()
    }
}

impl Adapter {
    /// An unconfigured adapter.
    pub fn new() -> Self {
        Adapter { inner: None }
    }

    /// Lifecycle state.
    pub fn lifecycle(&self) -> Lifecycle {
        self.inner
            .as_ref()
            .map_or(Lifecycle::Unconfigured, |c| c.app().lifecycle)
    }

    /// Unconfigured -> Inactive: build the envelope and the client.
    pub fn configure(&mut self, cfg: AdapterConfig) -> HwResult<()> {
        if self.inner.is_some() {
            return Err(HwError::Lifecycle {
                state: format!("{:?}", self.lifecycle()),
                what: "configure twice".into(),
            });
        }
        if !(cfg.cartesian_speed_mps.is_finite()
            && cfg.cartesian_speed_mps > 0.0
            && cfg.cartesian_speed_mps <= cfg.envelope.cartesian_speed_mps)
        {
            return Err(HwError::config(
                "cartesian_speed_mps",
                cfg.cartesian_speed_mps,
                "(0, envelope cap]",
            ));
        }
        if cfg.watchdog_cycles == 0 {
            return Err(HwError::config("watchdog_cycles", 0, ">= 1"));
        }
        for i in 0..7 {
            if cfg.planning.velocity_radps[i] > cfg.envelope.limits.velocity_radps[i]
                || cfg.planning.acceleration_radps2[i] > cfg.envelope.limits.acceleration_radps2[i]
            {
                return Err(HwError::config(
                    format!("planning[{i}]"),
                    "above the envelope",
                    "<= envelope limits",
                ));
            }
        }
        let env = SafetyEnvelope::new(cfg.envelope)?;
        let opts = cfg.client;
        self.inner = Some(FriClient::new(Controller::new(cfg), env, opts));
        Ok(())
    }

    fn client(&self) -> HwResult<&FriClient<Controller>> {
        self.inner.as_ref().ok_or_else(|| HwError::Lifecycle {
            state: "Unconfigured".into(),
            what: "use the robot".into(),
        })
    }

    fn client_mut(&mut self) -> HwResult<&mut FriClient<Controller>> {
        self.inner.as_mut().ok_or_else(|| HwError::Lifecycle {
            state: "Unconfigured".into(),
            what: "use the robot".into(),
        })
    }

    /// The controller (motion requests, suction, recording).
    pub fn controller(&self) -> HwResult<&Controller> {
        Ok(self.client()?.app())
    }

    /// The controller, mutably.
    pub fn controller_mut(&mut self) -> HwResult<&mut Controller> {
        Ok(self.client_mut()?.app_mut())
    }

    /// The FRI client.
    pub fn fri(&self) -> HwResult<&FriClient<Controller>> {
        self.client()
    }

    /// Handle one monitoring datagram (returns the reply to send).
    pub fn step(&mut self, datagram: &[u8]) -> HwResult<StepOutcome> {
        Ok(self.client_mut()?.step(datagram))
    }

    /// A cycle passed without a datagram.
    pub fn on_receive_timeout(&mut self) -> HwResult<Option<ClientEvent>> {
        Ok(self.client_mut()?.on_receive_timeout())
    }

    /// Inactive -> Active, explicitly. Requires COMMANDING_ACTIVE, no latched
    /// stop, and the robot's commanded position inside the envelope.
    pub fn arm(&mut self) -> HwResult<()> {
        let client = self.client_mut()?;
        let state = client.state();
        let env_ok = {
            let c = client.app().last_commanded;
            c.map(|q| client.envelope().check_static(&q))
        };
        let at_rest = client.envelope().at_rest();
        let ctl = client.app_mut();
        let refuse = |what: String| HwError::Lifecycle {
            state: format!("{:?}", ctl.lifecycle),
            what,
        };
        if ctl.lifecycle == Lifecycle::Active {
            return Ok(());
        }
        if let Some(s) = &ctl.stop {
            return Err(refuse(format!("arm with a latched stop ({:?})", s.reason)));
        }
        if state != SessionState::CommandingActive {
            return Err(refuse(format!("arm in FRI state {state:?}")));
        }
        if !at_rest {
            return Err(refuse("arm while still braking".into()));
        }
        match env_ok {
            Some(Ok(_)) => {}
            Some(Err(v)) => return Err(refuse(format!("arm outside the envelope: {v}"))),
            None => return Err(refuse("arm without robot state".into())),
        }
        ctl.lifecycle = Lifecycle::Active;
        Ok(())
    }

    /// Active -> Inactive (the motion is aborted, the robot brakes).
    pub fn disarm(&mut self) -> HwResult<()> {
        let ctl = self.controller_mut()?;
        ctl.motion = None;
        ctl.stream.clear();
        ctl.lifecycle = Lifecycle::Inactive;
        Ok(())
    }

    /// Operator stop: latched like any other stop.
    pub fn stop(&mut self, why: &str) -> HwResult<()> {
        let ctl = self.controller_mut()?;
        let seq = ctl.last_sequence;
        ctl.latch(StopReason::Operator(why.to_string()), Some(seq));
        Ok(())
    }

    /// Clear a latched stop (the adapter stays Inactive until armed).
    pub fn clear_stop(&mut self) -> HwResult<Option<StopRecord>> {
        Ok(self.controller_mut()?.stop.take())
    }
}

impl FriEndpoint for Adapter {
    /// An unconfigured adapter answers nothing (the datagram is reported as
    /// rejected).
    fn handle_datagram(&mut self, datagram: &[u8]) -> StepOutcome {
        match self.step(datagram) {
            Ok(o) => o,
            Err(e) => StepOutcome {
                events: vec![ClientEvent::Rejected(e.to_string())],
                ..StepOutcome::default()
            },
        }
    }

    fn handle_timeout(&mut self) -> Option<ClientEvent> {
        self.on_receive_timeout().ok().flatten()
    }
}
