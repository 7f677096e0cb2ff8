//! An FRI 1.15 robot emulator (the robot-controller side), for tests and for
//! rehearsing a deployment without hardware.
//!
//! [`FriEmulator`] is tick driven and deterministic (seeded ChaCha8, no
//! wall-clock time): every [`FriEmulator::tick`] is one send period. It
//! returns the monitoring datagrams delivered to the client in that tick;
//! replies go back through [`FriEmulator::deliver`]. [`UdpFriEmulator`] runs
//! the same emulator on a loopback UDP socket (127.0.0.1 only).
//!
//! Modelled: the session states (IDLE -> MONITORING_WAIT -> MONITORING_READY
//! -> COMMANDING_WAIT -> COMMANDING_ACTIVE and back), the connection quality
//! from the fraction of on-time replies over a window, the sequence and
//! reflected counters, the IO registry (boolean / digital / analog, writes
//! applied in COMMANDING_ACTIVE only), a suction cup (valve output, part
//! present and vacuum pressure inputs), injected safety stops, and faults:
//! packet loss per direction, link stalls (delay spikes), disconnects. The
//! arm follows the commanded joints kinematically; a command that breaks the
//! data-sheet limits (position, or velocity over the time since the previous
//! command) is refused with a safety stop, as the controller would.

use crate::error::{HwError, HwResult};
use crate::fri::codec::{
    ClientCommandMode, CommandMessage, ConnectionInfo, ConnectionQuality, ControlMode, DriveState,
    FriIoValue, IoDirection, IoType, IpoData, MessageHeader, MonitorData, MonitoringMessage,
    OperationMode, OverlayType, RobotInfo, SafetyState, SessionState, TimeStamp,
    COMMAND_MESSAGE_ID, MONITORING_MESSAGE_ID,
};
use crate::kinematics::{JointLimits, Joints, NUM_JOINTS};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use std::collections::VecDeque;
use std::net::{SocketAddr, UdpSocket};
use std::time::{Duration, Instant};

/// Name of the suction valve output (as in the fixtures' IO configuration).
pub const IO_VALVE: &str = "Suction.VacuumOn";
/// Name of the part-present input.
pub const IO_PART_PRESENT: &str = "Part.Present";
/// Name of the vacuum pressure input (bar, relative; about -0.8 when a part
/// is held).
pub const IO_VACUUM_PRESSURE: &str = "Vacuum.Pressure";

/// An IO of the robot-side FRI configuration.
#[derive(Debug, Clone, PartialEq)]
pub struct IoSpec {
    /// `Group.Name`.
    pub name: String,
    /// Type.
    pub io_type: IoType,
    /// Direction.
    pub direction: IoDirection,
}

/// Injected faults.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Faults {
    /// Probability that a monitoring datagram is lost.
    pub loss_to_client: f64,
    /// Probability that a reply is lost.
    pub loss_to_robot: f64,
    /// Link stalls `(first tick, length in ticks)`: every datagram sent in
    /// either direction during a stall is delivered at its end.
    pub stalls: Vec<(u64, u64)>,
}

/// Emulator settings.
#[derive(Debug, Clone, PartialEq)]
pub struct EmulatorConfig {
    /// Send period (ms).
    pub send_period_ms: u32,
    /// Receive multiplier.
    pub receive_multiplier: u32,
    /// Initial joints.
    pub initial_q: Joints,
    /// Seed of the fault and sensor noise generator.
    pub seed: u64,
    /// Cycles in the quality window.
    pub quality_window: usize,
    /// Consecutive cycles at GOOD or better before MONITORING_READY.
    pub ready_cycles: u32,
    /// Consecutive matching echoes in COMMANDING_WAIT before COMMANDING_ACTIVE.
    pub wait_cycles: u32,
    /// Tolerance of the echo in COMMANDING_WAIT (rad).
    pub echo_tolerance_rad: f64,
    /// Robot-side limits (data sheet).
    pub limits: JointLimits,
    /// The IO registry.
    pub io: Vec<IoSpec>,
    /// Faults.
    pub faults: Faults,
    /// Timestamp of tick 0 (s).
    pub start_sec: u32,
}

impl Default for EmulatorConfig {
    /// 5 ms, receive multiplier 1, the suction IOs of `robot-app/`.
    fn default() -> Self {
        let io = |n: &str, t, d| IoSpec {
            name: n.to_string(),
            io_type: t,
            direction: d,
        };
        EmulatorConfig {
            send_period_ms: 5,
            receive_multiplier: 1,
            initial_q: [0.0, 0.5, 0.0, -1.5, 0.0, 1.1, 0.0],
            seed: 0,
            quality_window: 50,
            ready_cycles: 20,
            wait_cycles: 5,
            echo_tolerance_rad: 1e-9,
            limits: JointLimits::iiwa14(),
            io: vec![
                io(IO_VALVE, IoType::Boolean, IoDirection::Output),
                io(IO_PART_PRESENT, IoType::Boolean, IoDirection::Input),
                io(IO_VACUUM_PRESSURE, IoType::Analog, IoDirection::Input),
            ],
            faults: Faults::default(),
            start_sec: 1_700_000_000,
        }
    }
}

/// One reply the robot received, for inspection by tests.
#[derive(Debug, Clone, PartialEq)]
pub struct ReceivedReply {
    /// Tick at which it arrived.
    pub tick: u64,
    /// Session state of the monitoring message it answered (the robot's
    /// record of what it sent with that sequence counter).
    pub answered_state: Option<SessionState>,
    /// The sequence counter of the monitoring message it answered.
    pub answered_seq: u32,
    /// Its joint positions.
    pub joint_position: Vec<f64>,
    /// Its IO writes.
    pub io_writes: Vec<FriIoValue>,
    /// Whether the joints equal the echo the answered state asks for
    /// (commanded position in MONITORING_*, interpolator in COMMANDING_WAIT).
    pub is_echo: bool,
    /// Whether it answered the latest monitoring message (on time).
    pub on_time: bool,
}

/// Something the robot side logged.
#[derive(Debug, Clone, PartialEq)]
pub enum RobotEvent {
    /// Session state change.
    State(SessionState, SessionState),
    /// A command was refused (with the safety stop it triggered).
    CommandRefused(String),
    /// An IO write was applied.
    IoWritten(String),
    /// An IO write was refused (unknown, not an output, outside COMMANDING_ACTIVE).
    IoRefused(String),
    /// Undecodable reply.
    BadReply(String),
}

#[derive(Debug, Clone, Copy)]
struct Sent {
    seq: u32,
    state: SessionState,
    echo: Joints,
}

/// The emulated robot controller.
pub struct FriEmulator {
    cfg: EmulatorConfig,
    rng: ChaCha8Rng,
    tick: u64,
    state: SessionState,
    seq: u32,
    reflected: u32,
    sent: VecDeque<Sent>,
    history: VecDeque<bool>,
    quality: ConnectionQuality,
    good_run: u32,
    echo_run: u32,
    motion_requested: bool,
    commanded: Joints,
    ipo: Joints,
    last_cmd_tick: u64,
    safety: SafetyState,
    safety_pending: Option<SafetyState>,
    io_values: Vec<(IoSpec, u64, f64)>,
    part_present: bool,
    vacuum_lost: bool,
    disconnected: bool,
    to_client: VecDeque<(u64, Vec<u8>)>,
    to_robot: VecDeque<(u64, Vec<u8>)>,
    replies: Vec<ReceivedReply>,
    events: Vec<(u64, RobotEvent)>,
    answered_current: bool,
    missed: MissedReplies,
}

/// Receive groups without an on-time reply, as the controller counts them
/// for its connection quality (a lost monitoring datagram, a lost reply,
/// or one that came after its period).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct MissedReplies {
    /// Over the whole session (IDLE excluded).
    pub total: u64,
    /// While COMMANDING_ACTIVE.
    pub commanding: u64,
    /// Receive groups counted (IDLE excluded).
    pub groups: u64,
}

impl FriEmulator {
    /// A robot in IDLE at `initial_q`.
    pub fn new(cfg: EmulatorConfig) -> HwResult<Self> {
        if cfg.send_period_ms == 0 || cfg.send_period_ms > 100 {
            return Err(HwError::config(
                "send_period_ms",
                cfg.send_period_ms,
                "1..=100",
            ));
        }
        if cfg.receive_multiplier == 0 || cfg.receive_multiplier > 10 {
            return Err(HwError::config(
                "receive_multiplier",
                cfg.receive_multiplier,
                "1..=10",
            ));
        }
        if cfg.quality_window == 0 || cfg.quality_window > 10_000 {
            return Err(HwError::config(
                "quality_window",
                cfg.quality_window,
                "1..=10000",
            ));
        }
        for (f, p) in [
            ("faults.loss_to_client", cfg.faults.loss_to_client),
            ("faults.loss_to_robot", cfg.faults.loss_to_robot),
        ] {
            if !(0.0..=1.0).contains(&p) {
                return Err(HwError::config(f, p, "[0, 1]"));
            }
        }
        if !cfg.limits.contains(&cfg.initial_q, 0.0) {
            return Err(HwError::config(
                "initial_q",
                "outside limits",
                "within limits",
            ));
        }
        let io_values = cfg.io.iter().map(|s| (s.clone(), 0u64, 0.0)).collect();
        Ok(FriEmulator {
            rng: tightpack_env::seeds::rng(cfg.seed, tightpack_env::seeds::Stream::Emulator),
            tick: 0,
            state: SessionState::Idle,
            seq: 0,
            reflected: 0,
            sent: VecDeque::new(),
            history: VecDeque::new(),
            quality: ConnectionQuality::Poor,
            good_run: 0,
            echo_run: 0,
            motion_requested: false,
            commanded: cfg.initial_q,
            ipo: cfg.initial_q,
            last_cmd_tick: 0,
            safety: SafetyState::NormalOperation,
            safety_pending: None,
            io_values,
            part_present: false,
            vacuum_lost: false,
            disconnected: false,
            to_client: VecDeque::new(),
            to_robot: VecDeque::new(),
            replies: Vec::new(),
            events: Vec::new(),
            answered_current: false,
            missed: MissedReplies::default(),
            cfg,
        })
    }

    /// Current tick.
    pub fn tick_count(&self) -> u64 {
        self.tick
    }

    /// The sequence counter the next monitoring message will carry (the
    /// last one sent carried one less, modulo 2^32).
    pub fn next_sequence_counter(&self) -> u32 {
        self.seq
    }

    /// Receive groups without an on-time reply so far.
    pub fn missed_replies(&self) -> MissedReplies {
        self.missed
    }

    /// Session state.
    pub fn state(&self) -> SessionState {
        self.state
    }

    /// Connection quality.
    pub fn quality(&self) -> ConnectionQuality {
        self.quality
    }

    /// The arm's joints (commanded = measured: the arm follows exactly).
    pub fn joints(&self) -> Joints {
        self.commanded
    }

    /// Tool pose of the arm (FK of [`FriEmulator::joints`]): what drives the
    /// simulator's tool when rehearsing against a simulated cell.
    pub fn tool_pose(&self, model: &crate::kinematics::IiwaModel) -> crate::kinematics::Pose {
        model.fk_tool(&self.commanded)
    }

    /// Every reply received so far.
    pub fn replies(&self) -> &[ReceivedReply] {
        &self.replies
    }

    /// The robot-side log `(tick, event)`.
    pub fn events(&self) -> &[(u64, RobotEvent)] {
        &self.events
    }

    /// Safety state.
    pub fn safety_state(&self) -> SafetyState {
        self.safety
    }

    /// The value of a boolean / digital IO.
    pub fn digital_io(&self, name: &str) -> Option<u64> {
        self.io_values
            .iter()
            .find(|(s, _, _)| s.name == name)
            .map(|v| v.1)
    }

    /// Whether the suction valve output is set.
    pub fn valve_open(&self) -> bool {
        self.digital_io(IO_VALVE).unwrap_or(0) != 0
    }

    /// Whether a part is under the cup (as last set).
    pub fn part_present(&self) -> bool {
        self.part_present
    }

    /// Send period (s).
    pub fn send_period_s(&self) -> f64 {
        f64::from(self.cfg.send_period_ms) * 1e-3
    }

    /// Whether the cable was pulled ([`FriEmulator::disconnect`]).
    pub fn is_disconnected(&self) -> bool {
        self.disconnected
    }

    /// Open an FRI session (IDLE -> MONITORING_WAIT).
    pub fn open_session(&mut self) {
        if self.state == SessionState::Idle {
            self.set_state(SessionState::MonitoringWait);
            self.history.clear();
            self.good_run = 0;
        }
    }

    /// Close the session (-> IDLE).
    pub fn close_session(&mut self) {
        self.motion_requested = false;
        self.set_state(SessionState::Idle);
    }

    /// The robot application starts a motion with FRI overlay
    /// (MONITORING_READY -> COMMANDING_WAIT once ready).
    pub fn start_motion(&mut self) {
        self.motion_requested = true;
    }

    /// The robot application ends the overlay motion (-> MONITORING_READY).
    pub fn end_motion(&mut self) {
        self.motion_requested = false;
        if matches!(
            self.state,
            SessionState::CommandingWait | SessionState::CommandingActive
        ) {
            self.set_state(SessionState::MonitoringReady);
        }
    }

    /// Inject a safety stop: the next message reports it, the one after has
    /// left COMMANDING_ACTIVE.
    pub fn inject_safety_stop(&mut self, level: SafetyState) {
        self.safety = level;
        self.safety_pending = Some(level);
    }

    /// Clear the safety stop (the operator acknowledged it).
    pub fn clear_safety_stop(&mut self) {
        self.safety = SafetyState::NormalOperation;
        self.safety_pending = None;
    }

    /// Put a part under the cup (or remove it).
    pub fn set_part_present(&mut self, present: bool) {
        self.part_present = present;
    }

    /// The vacuum breaks down (the part falls off) while the valve is open.
    pub fn set_vacuum_lost(&mut self, lost: bool) {
        self.vacuum_lost = lost;
    }

    /// Replace the injected faults (e.g. loss that starts mid-motion).
    pub fn set_faults(&mut self, faults: Faults) -> HwResult<()> {
        for (f, p) in [
            ("faults.loss_to_client", faults.loss_to_client),
            ("faults.loss_to_robot", faults.loss_to_robot),
        ] {
            if !(0.0..=1.0).contains(&p) {
                return Err(HwError::config(f, p, "[0, 1]"));
            }
        }
        self.cfg.faults = faults;
        Ok(())
    }

    /// Pull the cable: nothing is sent or received any more.
    pub fn disconnect(&mut self) {
        self.disconnected = true;
    }

    fn set_state(&mut self, s: SessionState) {
        if s != self.state {
            self.events
                .push((self.tick, RobotEvent::State(self.state, s)));
            if s == SessionState::CommandingWait {
                self.ipo = self.commanded;
                self.echo_run = 0;
            }
            self.state = s;
        }
    }

    fn stalled(&self, t: u64) -> Option<u64> {
        self.cfg
            .faults
            .stalls
            .iter()
            .find(|(s, l)| t >= *s && t < s + l)
            .map(|(s, l)| s + l)
    }

    /// A reply datagram from the client, through the fault layer.
    pub fn deliver(&mut self, datagram: &[u8]) {
        if self.disconnected {
            return;
        }
        if self.rng.random::<f64>() < self.cfg.faults.loss_to_robot {
            return;
        }
        let at = self.stalled(self.tick).unwrap_or(self.tick);
        self.to_robot.push_back((at, datagram.to_vec()));
    }

    fn process_reply(&mut self, bytes: &[u8]) {
        let m = match CommandMessage::decode(bytes) {
            Ok(m) if m.header.message_identifier == COMMAND_MESSAGE_ID => m,
            Ok(m) => {
                self.events.push((
                    self.tick,
                    RobotEvent::BadReply(format!("identifier {:#x}", m.header.message_identifier)),
                ));
                return;
            }
            Err(e) => {
                self.events
                    .push((self.tick, RobotEvent::BadReply(e.to_string())));
                return;
            }
        };
        let answered = self
            .sent
            .iter()
            .find(|s| s.seq == m.header.reflected_sequence_counter)
            .copied();
        // On time: it answers one of the messages of the current receive
        // group (the last `receive_multiplier` messages).
        let group = self.cfg.receive_multiplier as usize;
        let on_time = self
            .sent
            .iter()
            .rev()
            .take(group)
            .any(|s| s.seq == m.header.reflected_sequence_counter);
        let cd = m.command_data.unwrap_or_default();
        let jp = cd.joint_position.unwrap_or_default();
        let is_echo = answered.is_some_and(|s| {
            jp.len() == NUM_JOINTS
                && jp
                    .iter()
                    .zip(&s.echo)
                    .all(|(a, b)| a.to_bits() == b.to_bits())
        });
        self.reflected = m.header.sequence_counter;
        if on_time {
            self.answered_current = true;
        }
        self.replies.push(ReceivedReply {
            tick: self.tick,
            answered_state: answered.map(|s| s.state),
            answered_seq: m.header.reflected_sequence_counter,
            joint_position: jp.clone(),
            io_writes: cd.write_io_request.clone(),
            is_echo,
            on_time,
        });
        let answered_state = answered.map(|s| s.state);
        match self.state {
            SessionState::CommandingWait => {
                let ok = jp.len() == NUM_JOINTS
                    && jp
                        .iter()
                        .zip(&self.ipo)
                        .all(|(a, b)| (a - b).abs() <= self.cfg.echo_tolerance_rad);
                self.echo_run = if ok { self.echo_run + 1 } else { 0 };
            }
            SessionState::CommandingActive
                if answered_state == Some(SessionState::CommandingActive)
                    && self.safety == SafetyState::NormalOperation =>
            {
                self.apply_command(&jp);
                for io in &cd.write_io_request {
                    self.apply_io(io);
                }
            }
            _ => {
                for io in &cd.write_io_request {
                    self.events.push((
                        self.tick,
                        RobotEvent::IoRefused(format!("{} outside COMMANDING_ACTIVE", io.name)),
                    ));
                }
            }
        }
    }

    fn apply_command(&mut self, jp: &[f64]) {
        let dt = f64::from(self.cfg.send_period_ms)
            * 1e-3
            * (self.tick.saturating_sub(self.last_cmd_tick)).max(1) as f64;
        let l = &self.cfg.limits;
        let problem = if jp.len() != NUM_JOINTS {
            Some(format!("{} joint values", jp.len()))
        } else {
            (0..NUM_JOINTS).find_map(|i| {
                if !jp[i].is_finite() || jp[i].abs() > l.position_rad[i] {
                    Some(format!("joint {} position {}", i + 1, jp[i]))
                } else if (jp[i] - self.commanded[i]).abs() / dt > l.velocity_radps[i] {
                    Some(format!(
                        "joint {} velocity {:.3} rad/s",
                        i + 1,
                        (jp[i] - self.commanded[i]) / dt
                    ))
                } else {
                    None
                }
            })
        };
        match problem {
            Some(p) => {
                self.events.push((self.tick, RobotEvent::CommandRefused(p)));
                self.inject_safety_stop(SafetyState::SafetyStopLevel1);
            }
            None => {
                self.commanded.copy_from_slice(jp);
                self.last_cmd_tick = self.tick;
            }
        }
    }

    fn apply_io(&mut self, io: &FriIoValue) {
        let entry = self
            .io_values
            .iter_mut()
            .find(|(s, _, _)| s.name == io.name);
        match entry {
            Some((spec, d, a))
                if spec.direction == IoDirection::Output && spec.io_type == io.io_type =>
            {
                if let Some(v) = io.digital_value {
                    *d = v;
                }
                if let Some(v) = io.analog_value {
                    *a = v;
                }
                self.events.push((
                    self.tick,
                    RobotEvent::IoWritten(format!(
                        "{}={:?}{:?}",
                        io.name, io.digital_value, io.analog_value
                    )),
                ));
            }
            _ => self.events.push((
                self.tick,
                RobotEvent::IoRefused(format!("{} is not a registered output", io.name)),
            )),
        }
    }

    fn update_quality(&mut self) {
        let misses = self.history.iter().filter(|ok| !**ok).count();
        let w = self.cfg.quality_window;
        let filled = self.history.len();
        // Until the window is full, the unfilled part counts as missed.
        let missed = misses + (w - filled.min(w));
        let frac = missed as f64 / w as f64;
        self.quality = if frac <= 0.02 {
            ConnectionQuality::Excellent
        } else if frac <= 0.10 {
            ConnectionQuality::Good
        } else if frac <= 0.25 {
            ConnectionQuality::Fair
        } else {
            ConnectionQuality::Poor
        };
    }

    /// One send period: receive the replies that arrived, update quality and
    /// state, move the arm, send the next monitoring message. Returns the
    /// datagrams the client receives during this tick.
    pub fn tick(&mut self) -> Vec<Vec<u8>> {
        // 1. Replies that arrived since the last tick.
        while let Some((at, _)) = self.to_robot.front() {
            if *at > self.tick {
                break;
            }
            let (_, b) = self.to_robot.pop_front().expect("front exists");
            self.process_reply(&b);
        }
        // One quality sample per receive group of `receive_multiplier` ticks.
        let rm = u64::from(self.cfg.receive_multiplier);
        if self.state != SessionState::Idle && !self.sent.is_empty() && self.tick % rm == 0 {
            self.history.push_back(self.answered_current);
            self.missed.groups += 1;
            if !self.answered_current {
                self.missed.total += 1;
                if self.state == SessionState::CommandingActive {
                    self.missed.commanding += 1;
                }
            }
            while self.history.len() > self.cfg.quality_window {
                self.history.pop_front();
            }
            self.answered_current = false;
        }
        self.update_quality();
        // 2. State machine.
        if let Some(level) = self.safety_pending.take() {
            // The stop is reported in this message; the session leaves
            // commanding in the next one.
            self.safety = level;
        } else if self.safety != SafetyState::NormalOperation {
            self.motion_requested = false;
            if matches!(
                self.state,
                SessionState::CommandingWait | SessionState::CommandingActive
            ) {
                self.set_state(SessionState::MonitoringReady);
            }
        }
        let good = self.quality >= ConnectionQuality::Good;
        self.good_run = if good { self.good_run + 1 } else { 0 };
        match self.state {
            SessionState::Idle => {}
            SessionState::MonitoringWait => {
                if self.good_run >= self.cfg.ready_cycles {
                    self.set_state(SessionState::MonitoringReady);
                }
            }
            SessionState::MonitoringReady => {
                if self.quality == ConnectionQuality::Poor {
                    self.set_state(SessionState::MonitoringWait);
                } else if self.motion_requested
                    && good
                    && self.safety == SafetyState::NormalOperation
                {
                    self.set_state(SessionState::CommandingWait);
                }
            }
            SessionState::CommandingWait | SessionState::CommandingActive => {
                if self.quality == ConnectionQuality::Poor {
                    self.set_state(SessionState::MonitoringReady);
                } else if self.state == SessionState::CommandingWait
                    && self.echo_run >= self.cfg.wait_cycles
                {
                    self.set_state(SessionState::CommandingActive);
                    self.last_cmd_tick = self.tick;
                }
            }
        }
        if self.state != SessionState::CommandingActive
            && self.state != SessionState::CommandingWait
        {
            self.ipo = self.commanded;
        }
        // 3. The message of this tick.
        let msg = self.build_message();
        let echo = match self.state {
            SessionState::CommandingWait | SessionState::CommandingActive => self.ipo,
            _ => self.commanded,
        };
        if self.state != SessionState::Idle {
            self.sent.push_back(Sent {
                seq: self.seq,
                state: self.state,
                echo,
            });
            while self.sent.len() > 256 {
                self.sent.pop_front();
            }
        }
        self.seq = self.seq.wrapping_add(1);
        let now = self.tick;
        self.tick += 1;
        if !self.disconnected {
            if self.rng.random::<f64>() >= self.cfg.faults.loss_to_client {
                let at = self.stalled(now).unwrap_or(now);
                self.to_client.push_back((at, msg.encode()));
            }
        } else {
            self.to_client.clear();
        }
        let mut out = Vec::new();
        while let Some((at, _)) = self.to_client.front() {
            if *at > now {
                break;
            }
            out.push(self.to_client.pop_front().expect("front exists").1);
        }
        out
    }

    fn build_message(&mut self) -> MonitoringMessage {
        let stopped = self.safety != SafetyState::NormalOperation;
        let period_ns = u64::from(self.cfg.send_period_ms) * 1_000_000;
        let t_ns = self.tick * period_ns;
        // Vacuum physics: about -0.82 bar with the valve open on a part.
        let valve = self.digital_io(IO_VALVE).unwrap_or(0) != 0;
        let noise: f64 = self.rng.random_range(-0.003..0.003);
        let pressure = if valve && self.part_present && !self.vacuum_lost {
            -0.82 + noise
        } else {
            noise
        };
        let part = u64::from(self.part_present);
        for (s, d, a) in self.io_values.iter_mut() {
            match s.name.as_str() {
                IO_VACUUM_PRESSURE => *a = pressure,
                IO_PART_PRESENT => *d = part,
                _ => {}
            }
        }
        let read_io_request = self
            .io_values
            .iter()
            .map(|(s, d, a)| FriIoValue {
                name: s.name.clone(),
                io_type: s.io_type,
                direction: s.direction,
                digital_value: (s.io_type != IoType::Analog).then_some(*d),
                analog_value: (s.io_type == IoType::Analog).then_some(*a),
            })
            .collect();
        let commanding = matches!(
            self.state,
            SessionState::CommandingWait | SessionState::CommandingActive
        );
        MonitoringMessage {
            header: MessageHeader {
                message_identifier: MONITORING_MESSAGE_ID,
                sequence_counter: self.seq,
                reflected_sequence_counter: self.reflected,
            },
            robot_info: Some(RobotInfo {
                number_of_joints: Some(NUM_JOINTS as i32),
                safety_state: Some(self.safety),
                drive_state: vec![
                    if stopped {
                        DriveState::Transitioning
                    } else {
                        DriveState::Active
                    };
                    NUM_JOINTS
                ],
                operation_mode: Some(OperationMode::AutomaticMode),
                control_mode: Some(ControlMode::PositionControlMode),
            }),
            monitor_data: Some(MonitorData {
                measured_joint_position: Some(self.commanded.to_vec()),
                measured_torque: Some(vec![0.0; NUM_JOINTS]),
                commanded_joint_position: Some(self.commanded.to_vec()),
                commanded_torque: Some(vec![0.0; NUM_JOINTS]),
                external_torque: Some(vec![0.0; NUM_JOINTS]),
                read_io_request,
                timestamp: Some(TimeStamp {
                    sec: self
                        .cfg
                        .start_sec
                        .wrapping_add((t_ns / 1_000_000_000) as u32),
                    nanosec: (t_ns % 1_000_000_000) as u32,
                }),
            }),
            connection_info: (self.state != SessionState::Idle).then_some(ConnectionInfo {
                session_state: self.state,
                quality: self.quality,
                send_period_ms: Some(self.cfg.send_period_ms),
                receive_multiplier: Some(self.cfg.receive_multiplier),
            }),
            ipo_data: Some(IpoData {
                joint_position: commanding.then(|| self.ipo.to_vec()),
                client_command_mode: Some(ClientCommandMode::Position),
                overlay_type: Some(OverlayType::Joint),
                tracking_performance: Some(if commanding { 1.0 } else { 0.0 }),
            }),
            requested_transformations: Vec::new(),
            end_of_message_data: None,
        }
    }
}

/// The emulator on a loopback UDP socket.
pub struct UdpFriEmulator {
    emu: FriEmulator,
    socket: UdpSocket,
    client: SocketAddr,
    buf: Vec<u8>,
    next_tick: Option<Instant>,
}

impl UdpFriEmulator {
    /// Bind to a loopback address (port 0 = any) and talk to the client at
    /// `client` (also loopback).
    pub fn bind(emu: FriEmulator, local: SocketAddr, client: SocketAddr) -> HwResult<Self> {
        if !local.ip().is_loopback() || !client.ip().is_loopback() {
            return Err(HwError::config(
                "address",
                format!("{local} / {client}"),
                "loopback (127.0.0.1) only",
            ));
        }
        let socket = UdpSocket::bind(local)?;
        Ok(UdpFriEmulator {
            emu,
            socket,
            client,
            buf: vec![0u8; 65536],
            next_tick: None,
        })
    }

    /// One tick in real time (for rehearsals with a client that runs on
    /// its own clock): collect replies until the end of the send period,
    /// then wait for the next period boundary. Returns the replies received.
    pub fn cycle_realtime(&mut self) -> HwResult<usize> {
        let period = Duration::from_millis(u64::from(self.emu.cfg.send_period_ms));
        let start = *self.next_tick.get_or_insert_with(Instant::now);
        let got = self.cycle(period.saturating_sub(start.elapsed()))?;
        let next = start + period;
        let now = Instant::now();
        if next > now {
            std::thread::sleep(next - now);
        }
        // A late cycle does not try to catch up (the real controller does not).
        self.next_tick = Some(next.max(now));
        Ok(got)
    }

    /// The emulator.
    pub fn emulator(&self) -> &FriEmulator {
        &self.emu
    }

    /// The emulator, mutably (to inject faults and drive the robot app).
    pub fn emulator_mut(&mut self) -> &mut FriEmulator {
        &mut self.emu
    }

    /// The first half of [`UdpFriEmulator::cycle`], for a client stepped in
    /// lockstep on the same thread: one tick, its datagrams sent to the
    /// client. Returns how many were sent (0 when lost, stalled or
    /// disconnected).
    pub fn send_tick(&mut self) -> HwResult<usize> {
        let out = self.emu.tick();
        for d in &out {
            self.socket.send_to(d, self.client)?;
        }
        Ok(out.len())
    }

    /// The second half of [`UdpFriEmulator::cycle`]: receive up to `n`
    /// replies, waiting at most `wait` in total; each goes through the fault
    /// layer. Returns the number received.
    pub fn collect(&mut self, n: usize, wait: Duration) -> HwResult<usize> {
        self.collect_until(n, Instant::now() + wait, None)
    }

    /// Receive up to `n` replies until `deadline` (each goes through the
    /// fault layer); with `arrivals`, the wall-clock instant each came in
    /// and the sequence counter it reflects (`None` when it does not
    /// decode), for latency statistics. Returns the number received.
    pub fn collect_until(
        &mut self,
        n: usize,
        deadline: Instant,
        mut arrivals: Option<&mut Vec<(Instant, Option<u32>)>>,
    ) -> HwResult<usize> {
        let mut got = 0;
        while got < n {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                break;
            }
            self.socket.set_read_timeout(Some(left))?;
            match self.socket.recv_from(&mut self.buf) {
                Ok((k, _)) => {
                    let d = self.buf[..k].to_vec();
                    if let Some(a) = arrivals.as_deref_mut() {
                        let seq = CommandMessage::decode(&d)
                            .ok()
                            .map(|m| m.header.reflected_sequence_counter);
                        a.push((Instant::now(), seq));
                    }
                    self.emu.deliver(&d);
                    got += 1;
                }
                Err(e)
                    if e.kind() == std::io::ErrorKind::WouldBlock
                        || e.kind() == std::io::ErrorKind::TimedOut =>
                {
                    break
                }
                Err(e) => return Err(e.into()),
            }
        }
        Ok(got)
    }

    /// The emulator's own address.
    pub fn local_addr(&self) -> HwResult<SocketAddr> {
        Ok(self.socket.local_addr()?)
    }

    /// One tick: send this tick's datagrams, then collect replies for up to
    /// `wait` (returning early once every sent datagram was answered).
    /// Returns the number of replies received.
    pub fn cycle(&mut self, wait: Duration) -> HwResult<usize> {
        let out = self.emu.tick();
        for d in &out {
            self.socket.send_to(d, self.client)?;
        }
        let expect = if self.emu.state() == SessionState::Idle {
            0
        } else {
            out.len()
        };
        let deadline = Instant::now() + wait;
        let mut got = 0;
        while got < expect {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                break;
            }
            self.socket.set_read_timeout(Some(left))?;
            match self.socket.recv_from(&mut self.buf) {
                Ok((n, _)) => {
                    let d = self.buf[..n].to_vec();
                    self.emu.deliver(&d);
                    got += 1;
                }
                Err(e)
                    if e.kind() == std::io::ErrorKind::WouldBlock
                        || e.kind() == std::io::ErrorKind::TimedOut =>
                {
                    break
                }
                Err(e) => return Err(e.into()),
            }
        }
        // A reply that came after the previous period's deadline is still
        // queued: take it too (late, so not on time), or every later reply
        // would stay one period behind.
        got += self.drain_queued()?;
        Ok(got)
    }

    /// Deliver every datagram already queued on the socket, without waiting.
    fn drain_queued(&mut self) -> HwResult<usize> {
        self.socket.set_nonblocking(true)?;
        let mut got = 0;
        let r = loop {
            match self.socket.recv_from(&mut self.buf) {
                Ok((k, _)) => {
                    let d = self.buf[..k].to_vec();
                    self.emu.deliver(&d);
                    got += 1;
                }
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => break Ok(got),
                Err(e) => break Err(e.into()),
            }
        };
        self.socket.set_nonblocking(false)?;
        r
    }
}
