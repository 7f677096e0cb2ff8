//! The FRI 1.15 client: one step per received monitoring datagram, with the
//! behaviour of KUKA's official client (as recorded in the golden fixtures,
//! `shared/fixtures/fri-1.15/README.md`) plus our own safety layer:
//!
//! 1. Decode; a datagram that does not decode, lacks a required field, or
//!    carries another identifier than 0x245142 is dropped (no callback, no
//!    reply, nothing counted).
//! 2. Report a session-state change (a message without `connectionInfo`
//!    counts as IDLE).
//! 3. IDLE: nothing more. MONITORING_*: the reply echoes
//!    `monitorData.commandedJointPosition`. COMMANDING_WAIT: it echoes
//!    `ipoData.jointPosition`. COMMANDING_ACTIVE: the application commands
//!    joints and IO writes, which pass the [`SafetyEnvelope`]; only here do
//!    commands reach the wire.
//! 4. A step counter is incremented; the reply is sent only when it reaches
//!    `receiveMultiplier` (then reset); otherwise the step's command and IO
//!    writes are dropped.
//!
//! Counters: `header.sequenceCounter` is our own, 0 in the first reply ever
//! sent and +1 per reply sent (never reset); `reflectedSequenceCounter`
//! copies the answered message's `sequenceCounter` verbatim. Counter
//! differences (the link-lag check) are taken modulo 2^32 in both
//! directions: a reflected counter ahead of ours is no lag.
//!
//! Optional fields are optional: `monitorData` (and each of its joint
//! vectors) may be absent, as the protocol allows. The official SDK decodes
//! the joint vectors into buffers that persist from message to message, so a
//! message without them is answered with the last values it received (zeros
//! before the first); this client does the same. A joint vector that is
//! present with another count than 7 is rejected.
//!
//! IO setters behave the same on every COMMANDING_ACTIVE step: the output
//! must be registered in the message's `readIORequest`; on a step whose
//! reply is not sent the write is accepted and dropped with the reply.
//!
//! Our additions (the official client does neither): in COMMANDING_ACTIVE a
//! safety state other than NORMAL_OPERATION, a drive that is not ACTIVE, a
//! connection quality below [`ClientOptions::min_quality`], or a message
//! without fresh measured and commanded joint positions makes the client
//! brake and hold instead of asking the application; every command passes the
//! envelope (a refused one is replaced by a braking step and reported).

use crate::error::{HwError, HwResult};
use crate::fri::codec::{
    CommandData, CommandMessage, ConnectionQuality, DriveState, FriIoValue, IoDirection, IoType,
    MessageHeader, MonitoringMessage, SafetyState, SessionState, COMMAND_MESSAGE_ID, MAX_IO_VALUES,
    MONITORING_MESSAGE_ID,
};
use crate::kinematics::{Joints, NUM_JOINTS};
use crate::safety::{SafetyEnvelope, Violation};
use std::net::{SocketAddr, UdpSocket};
use std::time::Duration;

/// Default UDP port of the FRI client.
pub const DEFAULT_CLIENT_PORT: u16 = 30200;

/// Why the client held instead of commanding.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub enum HoldReason {
    /// The robot reports a safety stop.
    SafetyStop(SafetyState),
    /// A drive is not active.
    DrivesNotActive,
    /// The connection quality is below the minimum.
    Quality(ConnectionQuality),
    /// The robot's reflected counter lags our replies: our commands reach it
    /// late or not at all.
    LinkLatency {
        /// Replies sent but not yet reflected.
        lag: u32,
    },
    /// The message carries no measured or no commanded joint position (the
    /// fields are optional): the envelope cannot check a command against the
    /// robot's state, so the client brakes instead of commanding.
    NoJointData,
    /// The application asked to hold.
    Application(String),
}

/// Something the client noticed during a step.
#[derive(Debug, Clone, PartialEq)]
pub enum ClientEvent {
    /// The datagram was dropped (decode error, wrong identifier, bad joint count).
    Rejected(String),
    /// Session state change `(old, new)`.
    StateChange(SessionState, SessionState),
    /// COMMANDING_ACTIVE step answered with a braking / holding command.
    Held(HoldReason),
    /// A command was refused by the envelope and replaced by a braking step.
    EnvelopeViolation(Violation),
    /// The step's reply was not sent (receive multiplier); its command and
    /// IO writes were dropped.
    ReplySkipped,
    /// No datagram for [`ClientOptions::timeout_cycles`] cycles.
    ConnectionLost,
}

/// What the application sees in a step.
#[derive(Debug, Clone, Copy)]
pub struct StepContext<'a> {
    /// The monitoring message being answered.
    pub msg: &'a MonitoringMessage,
    /// Its session state.
    pub state: SessionState,
    /// Command period (s): send period times receive multiplier.
    pub command_period_s: f64,
    /// Whether this step's reply will be sent (receive multiplier). A
    /// command computed in a step without reply is dropped, as with KUKA's
    /// client; an application that streams setpoints should only consume
    /// one when this is true.
    pub will_reply: bool,
    /// Measured joint position (the last received when this message has
    /// none: see [`StepContext::fresh_joints`]).
    pub measured: Joints,
    /// The robot's commanded joint position (the last command it applied;
    /// the last received when this message has none).
    pub commanded: Joints,
    /// Whether this message carried both joint vectors itself.
    pub fresh_joints: bool,
}

impl StepContext<'_> {
    /// The robot's interpolator position, when sent.
    pub fn ipo(&self) -> Option<Joints> {
        self.msg
            .ipo_data
            .as_ref()
            .and_then(|i| i.joint_position.as_deref())
            .and_then(to_joints)
    }

    /// The value of a boolean or digital IO in `readIORequest`.
    pub fn digital_io(&self, name: &str) -> Option<u64> {
        self.io(name).and_then(|v| v.digital_value)
    }

    /// The value of an analog IO in `readIORequest`.
    pub fn analog_io(&self, name: &str) -> Option<f64> {
        self.io(name).and_then(|v| v.analog_value)
    }

    fn io(&self, name: &str) -> Option<&FriIoValue> {
        self.msg
            .monitor_data
            .as_ref()?
            .read_io_request
            .iter()
            .find(|v| v.name == name)
    }

    /// Safety state (absent = NORMAL_OPERATION).
    pub fn safety_state(&self) -> SafetyState {
        self.msg
            .robot_info
            .as_ref()
            .and_then(|r| r.safety_state)
            .unwrap_or(SafetyState::NormalOperation)
    }

    /// Connection quality (absent connection info = POOR).
    pub fn quality(&self) -> ConnectionQuality {
        self.msg
            .connection_info
            .map(|c| c.quality)
            .unwrap_or(ConnectionQuality::Poor)
    }
}

/// The command an application fills in COMMANDING_ACTIVE.
#[derive(Debug, Clone, PartialEq)]
pub struct Command {
    joint_position: Vec<f64>,
    io_writes: Vec<FriIoValue>,
    registry: Vec<(String, IoType, IoDirection)>,
    hold: Option<String>,
    quiet: bool,
}

impl Command {
    /// Set the joint command (any values: the envelope decides).
    pub fn set_joint_position(&mut self, q: &[f64]) {
        self.joint_position = q.to_vec();
    }

    /// The joint command so far (pre-set to the interpolator position).
    pub fn joint_position(&self) -> &[f64] {
        &self.joint_position
    }

    /// Ask the client to hold (brake, then stand still) this step; reported
    /// as [`ClientEvent::Held`].
    pub fn hold(&mut self, why: impl Into<String>) {
        self.hold = Some(why.into());
    }

    /// Brake / stand still without reporting an event (an idle step).
    pub fn stand_still(&mut self) {
        self.quiet = true;
    }

    fn push_io(&mut self, name: &str, ty: IoType, v: FriIoValue) -> HwResult<()> {
        let ok = self
            .registry
            .iter()
            .any(|(n, t, d)| n == name && *t == ty && *d == IoDirection::Output);
        if !ok {
            return Err(HwError::Command(format!(
                "IO `{name}` is not a registered {ty:?} output of this FRI session"
            )));
        }
        if self.io_writes.len() >= MAX_IO_VALUES {
            return Err(HwError::Command(
                "more than 10 IO writes in one step".into(),
            ));
        }
        self.io_writes.push(v);
        Ok(())
    }

    /// Write a BOOLEAN output (e.g. the suction valve).
    pub fn set_boolean_io(&mut self, name: &str, value: bool) -> HwResult<()> {
        self.push_io(
            name,
            IoType::Boolean,
            FriIoValue::boolean_output(name, value),
        )
    }

    /// Write a DIGITAL output.
    pub fn set_digital_io(&mut self, name: &str, value: u64) -> HwResult<()> {
        let v = FriIoValue {
            name: name.to_string(),
            io_type: IoType::Digital,
            direction: IoDirection::Output,
            digital_value: Some(value),
            analog_value: None,
        };
        self.push_io(name, IoType::Digital, v)
    }

    /// Write an ANALOG output.
    pub fn set_analog_io(&mut self, name: &str, value: f64) -> HwResult<()> {
        if !value.is_finite() {
            return Err(HwError::Command(format!("analog IO `{name}` not finite")));
        }
        let v = FriIoValue {
            name: name.to_string(),
            io_type: IoType::Analog,
            direction: IoDirection::Output,
            digital_value: None,
            analog_value: Some(value),
        };
        self.push_io(name, IoType::Analog, v)
    }
}

/// The application behind the client (the probe of the fixtures, or the
/// adapter's motion controller).
pub trait LbrApplication {
    /// Session state changed.
    fn on_state_change(&mut self, _old: SessionState, _new: SessionState) {}
    /// A MONITORING_WAIT / MONITORING_READY step (read-only).
    fn monitor(&mut self, _ctx: &StepContext<'_>) {}
    /// A COMMANDING_WAIT step (read-only; the client echoes the interpolator).
    fn wait_for_command(&mut self, _ctx: &StepContext<'_>) {}
    /// A COMMANDING_ACTIVE step: fill `cmd` (pre-set to the interpolator
    /// position).
    fn command(&mut self, ctx: &StepContext<'_>, cmd: &mut Command);
    /// The client held instead of calling [`LbrApplication::command`], or
    /// replaced the command by a braking step.
    fn on_hold(&mut self, _ctx: &StepContext<'_>, _event: &ClientEvent) {}
    /// No datagram arrived for [`ClientOptions::timeout_cycles`] cycles.
    fn on_connection_lost(&mut self) {}
}

/// Options of the client.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClientOptions {
    /// Lowest connection quality at which commands are still sent in
    /// COMMANDING_ACTIVE (below: brake and hold).
    pub min_quality: ConnectionQuality,
    /// Largest tolerated lag (replies sent minus replies the robot reflects)
    /// in COMMANDING_ACTIVE before holding.
    pub max_reply_lag: u32,
    /// Receive timeouts in a row that count as a lost connection.
    pub timeout_cycles: u32,
}

impl Default for ClientOptions {
    /// Hold below FAIR quality, at a lag of more than 3 replies; connection
    /// lost after 10 silent cycles.
    fn default() -> Self {
        ClientOptions {
            min_quality: ConnectionQuality::Fair,
            max_reply_lag: 3,
            timeout_cycles: 10,
        }
    }
}

/// The result of one step.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct StepOutcome {
    /// The reply datagram, if one is to be sent.
    pub reply: Option<Vec<u8>>,
    /// What happened.
    pub events: Vec<ClientEvent>,
    /// The session state of the answered message (None if rejected).
    pub state: Option<SessionState>,
}

/// The protocol client (no socket: [`FriClient::step`] takes one datagram).
pub struct FriClient<A: LbrApplication> {
    app: A,
    envelope: SafetyEnvelope,
    options: ClientOptions,
    state: SessionState,
    sequence: u32,
    step_counter: u32,
    replies_sent: u64,
    silent_cycles: u32,
    /// The last measured / commanded joint positions received (the SDK's
    /// persistent decode buffers).
    last_measured: Joints,
    last_commanded: Joints,
}

fn to_joints(v: &[f64]) -> Option<Joints> {
    (v.len() == NUM_JOINTS).then(|| {
        let mut q = [0.0; NUM_JOINTS];
        q.copy_from_slice(v);
        q
    })
}

impl<A: LbrApplication> FriClient<A> {
    /// A client in IDLE with its envelope; there is no way to send a command
    /// around the envelope.
    pub fn new(app: A, envelope: SafetyEnvelope, options: ClientOptions) -> Self {
        FriClient {
            app,
            envelope,
            options,
            state: SessionState::Idle,
            sequence: 0,
            step_counter: 0,
            replies_sent: 0,
            silent_cycles: 0,
            last_measured: [0.0; NUM_JOINTS],
            last_commanded: [0.0; NUM_JOINTS],
        }
    }

    /// A cycle passed without a datagram (the socket layer's receive
    /// timeout). After [`ClientOptions::timeout_cycles`] in a row the
    /// connection counts as lost: reported once, to the application too.
    pub fn on_receive_timeout(&mut self) -> Option<ClientEvent> {
        self.silent_cycles = self.silent_cycles.saturating_add(1);
        if self.silent_cycles == self.options.timeout_cycles.max(1) {
            self.app.on_connection_lost();
            Some(ClientEvent::ConnectionLost)
        } else {
            None
        }
    }

    /// The application.
    pub fn app(&self) -> &A {
        &self.app
    }

    /// The application, mutably.
    pub fn app_mut(&mut self) -> &mut A {
        &mut self.app
    }

    /// The envelope.
    pub fn envelope(&self) -> &SafetyEnvelope {
        &self.envelope
    }

    /// Session state of the last accepted message.
    pub fn state(&self) -> SessionState {
        self.state
    }

    /// Replies sent so far.
    pub fn replies_sent(&self) -> u64 {
        self.replies_sent
    }

    /// Handle one received datagram.
    pub fn step(&mut self, datagram: &[u8]) -> StepOutcome {
        self.silent_cycles = 0;
        let mut out = StepOutcome::default();
        let msg = match MonitoringMessage::decode(datagram) {
            Ok(m) => m,
            Err(e) => {
                out.events.push(ClientEvent::Rejected(e.to_string()));
                return out;
            }
        };
        if msg.header.message_identifier != MONITORING_MESSAGE_ID {
            out.events.push(ClientEvent::Rejected(format!(
                "message identifier {:#x}",
                msg.header.message_identifier
            )));
            return out;
        }
        let new_state = msg
            .connection_info
            .map(|c| c.session_state)
            .unwrap_or(SessionState::Idle);
        // each joint vector: absent (the last received), 7 values, or
        // rejected
        let field = |f: fn(&crate::fri::codec::MonitorData) -> &Option<Vec<f64>>| match msg
            .monitor_data
            .as_ref()
            .and_then(|m| f(m).as_deref())
        {
            None => Ok(None),
            Some(v) => to_joints(v).map(Some).ok_or(v.len()),
        };
        let (commanded, measured) = match (
            field(|m| &m.commanded_joint_position),
            field(|m| &m.measured_joint_position),
        ) {
            (Ok(c), Ok(m)) => (c, m),
            (Err(n), _) | (_, Err(n)) => {
                out.events.push(ClientEvent::Rejected(format!(
                    "monitorData joint position with {n} values (7 expected)"
                )));
                return out;
            }
        };
        let fresh_joints = commanded.is_some() && measured.is_some();
        let commanded = commanded.unwrap_or(self.last_commanded);
        let measured = measured.unwrap_or(self.last_measured);
        self.last_commanded = commanded;
        self.last_measured = measured;
        out.state = Some(new_state);
        if new_state != self.state {
            out.events
                .push(ClientEvent::StateChange(self.state, new_state));
            self.app.on_state_change(self.state, new_state);
            if new_state == SessionState::CommandingActive {
                self.envelope.reset(&commanded);
            }
            self.state = new_state;
        }
        let ci = msg.connection_info;
        let rm = ci.and_then(|c| c.receive_multiplier).unwrap_or(0);
        let period_ms = ci.and_then(|c| c.send_period_ms).unwrap_or(0);
        let ctx = StepContext {
            msg: &msg,
            state: new_state,
            command_period_s: f64::from(period_ms) * f64::from(rm.max(1)) * 1e-3,
            will_reply: self.step_counter.saturating_add(1) >= rm,
            measured,
            commanded,
            fresh_joints,
        };
        let (joint_position, io) = match new_state {
            SessionState::Idle => return out,
            SessionState::MonitoringWait | SessionState::MonitoringReady => {
                self.app.monitor(&ctx);
                (commanded.to_vec(), Vec::new())
            }
            SessionState::CommandingWait => {
                self.app.wait_for_command(&ctx);
                let ipo = msg
                    .ipo_data
                    .as_ref()
                    .and_then(|i| i.joint_position.clone())
                    .unwrap_or_else(|| commanded.to_vec());
                (ipo, Vec::new())
            }
            SessionState::CommandingActive => self.command_step(&ctx, &mut out),
        };
        self.step_counter = self.step_counter.saturating_add(1);
        if self.step_counter < rm {
            out.events.push(ClientEvent::ReplySkipped);
            return out;
        }
        self.step_counter = 0;
        let reply = CommandMessage {
            header: MessageHeader {
                message_identifier: COMMAND_MESSAGE_ID,
                sequence_counter: self.sequence,
                reflected_sequence_counter: msg.header.sequence_counter,
            },
            command_data: Some(CommandData {
                joint_position: Some(joint_position),
                write_io_request: io,
                ..CommandData::default()
            }),
            end_of_message_data: None,
        };
        self.sequence = self.sequence.wrapping_add(1);
        self.replies_sent += 1;
        out.reply = Some(reply.encode());
        out
    }

    /// Replies sent but not yet reflected by the robot, when more than
    /// [`ClientOptions::max_reply_lag`]: the difference of the last counter
    /// sent and the reflected one modulo 2^32, read as signed, so a counter
    /// wrap is no lag and a reflected counter ahead of ours (a robot that
    /// counts from elsewhere) is none either.
    fn reply_lag(&self, reflected: u32) -> Option<u32> {
        if self.replies_sent == 0 {
            return None;
        }
        let d = self.sequence.wrapping_sub(1).wrapping_sub(reflected) as i32;
        (d > 0 && d as u32 > self.options.max_reply_lag).then_some(d as u32)
    }

    fn command_step(
        &mut self,
        ctx: &StepContext<'_>,
        out: &mut StepOutcome,
    ) -> (Vec<f64>, Vec<FriIoValue>) {
        let dt = ctx.command_period_s;
        let registry: Vec<(String, IoType, IoDirection)> = ctx
            .msg
            .monitor_data
            .as_ref()
            .map(|m| {
                m.read_io_request
                    .iter()
                    .map(|v| (v.name.clone(), v.io_type, v.direction))
                    .collect()
            })
            .unwrap_or_default();
        if !ctx.will_reply {
            // The application is still called (its step counts, and its IO
            // setters accept what they would accept on any step), but
            // nothing of this step reaches the wire, so the envelope is not
            // advanced.
            let mut cmd = Command {
                joint_position: ctx.ipo().unwrap_or(ctx.commanded).to_vec(),
                io_writes: Vec::new(),
                registry,
                hold: None,
                quiet: false,
            };
            self.app.command(ctx, &mut cmd);
            return (Vec::new(), Vec::new());
        }
        let hold = if ctx.safety_state() != SafetyState::NormalOperation {
            Some(HoldReason::SafetyStop(ctx.safety_state()))
        } else if ctx
            .msg
            .robot_info
            .as_ref()
            .is_some_and(|r| r.drive_state.iter().any(|d| *d != DriveState::Active))
        {
            Some(HoldReason::DrivesNotActive)
        } else if ctx.quality() < self.options.min_quality {
            Some(HoldReason::Quality(ctx.quality()))
        } else if !ctx.fresh_joints {
            Some(HoldReason::NoJointData)
        } else {
            self.reply_lag(ctx.msg.header.reflected_sequence_counter)
                .map(|lag| HoldReason::LinkLatency { lag })
        };
        let mut cmd = Command {
            joint_position: ctx.ipo().unwrap_or(ctx.commanded).to_vec(),
            io_writes: Vec::new(),
            registry,
            hold: None,
            quiet: false,
        };
        let hold = match hold {
            Some(h) => Some(h),
            None => {
                self.app.command(ctx, &mut cmd);
                cmd.hold.take().map(HoldReason::Application)
            }
        };
        if hold.is_none() && cmd.quiet {
            let q = self.envelope.brake(dt).unwrap_or(ctx.commanded);
            return (q.to_vec(), cmd.io_writes);
        }
        if let Some(h) = hold {
            let ev = ClientEvent::Held(h);
            self.app.on_hold(ctx, &ev);
            out.events.push(ev);
            let q = self.envelope.brake(dt).unwrap_or(ctx.commanded);
            // IO writes requested with a hold still go out: they are how the
            // application closes the suction valve on a stop.
            return (q.to_vec(), cmd.io_writes);
        }
        let (q, violation) = self.envelope.filter(&cmd.joint_position, dt);
        if let Some(v) = violation {
            let ev = ClientEvent::EnvelopeViolation(v);
            self.app.on_hold(ctx, &ev);
            out.events.push(ev);
        }
        (q.unwrap_or(ctx.commanded).to_vec(), cmd.io_writes)
    }
}

/// Something that answers FRI monitoring datagrams: the bare
/// [`FriClient`] or the lifecycle `Adapter` around it.
pub trait FriEndpoint {
    /// Handle one received datagram.
    fn handle_datagram(&mut self, datagram: &[u8]) -> StepOutcome;
    /// A receive period passed without a datagram.
    fn handle_timeout(&mut self) -> Option<ClientEvent>;
}

impl<A: LbrApplication> FriEndpoint for FriClient<A> {
    fn handle_datagram(&mut self, datagram: &[u8]) -> StepOutcome {
        self.step(datagram)
    }

    fn handle_timeout(&mut self) -> Option<ClientEvent> {
        self.on_receive_timeout()
    }
}

/// A FRI endpoint on a UDP socket: each received datagram is stepped and the
/// reply goes back to its source address.
pub struct FriUdpClient<H: FriEndpoint> {
    socket: UdpSocket,
    client: H,
    buf: Vec<u8>,
    missed: u32,
}

impl<H: FriEndpoint> FriUdpClient<H> {
    /// Bind to `addr` (the robot sends to this port; 30200 on a real cell).
    pub fn bind(addr: SocketAddr, client: H) -> HwResult<Self> {
        let socket = UdpSocket::bind(addr)?;
        Ok(FriUdpClient {
            socket,
            client,
            buf: vec![0u8; 65536],
            missed: 0,
        })
    }

    /// The bound address.
    pub fn local_addr(&self) -> HwResult<SocketAddr> {
        Ok(self.socket.local_addr()?)
    }

    /// The endpoint (client or adapter).
    pub fn endpoint(&self) -> &H {
        &self.client
    }

    /// The endpoint, mutably.
    pub fn endpoint_mut(&mut self) -> &mut H {
        &mut self.client
    }

    /// Consecutive receive timeouts so far (reset by every datagram).
    pub fn missed_cycles(&self) -> u32 {
        self.missed
    }

    /// Wait up to `timeout` for one datagram and answer it. `Ok(None)` on
    /// timeout (counted in [`FriUdpClient::missed_cycles`]), or an outcome
    /// carrying only [`ClientEvent::ConnectionLost`] when that timeout makes
    /// the connection count as lost.
    pub fn poll(&mut self, timeout: Duration) -> HwResult<Option<StepOutcome>> {
        self.socket
            .set_read_timeout(Some(timeout.max(Duration::from_micros(1))))?;
        match self.socket.recv_from(&mut self.buf) {
            Ok((n, src)) => {
                self.missed = 0;
                let out = self.client.handle_datagram(&self.buf[..n]);
                if let Some(r) = &out.reply {
                    self.socket.send_to(r, src)?;
                }
                Ok(Some(out))
            }
            Err(e)
                if e.kind() == std::io::ErrorKind::WouldBlock
                    || e.kind() == std::io::ErrorKind::TimedOut =>
            {
                self.missed = self.missed.saturating_add(1);
                let ev = self.client.handle_timeout();
                Ok(ev.map(|e| StepOutcome {
                    events: vec![e],
                    ..StepOutcome::default()
                }))
            }
            Err(e) => Err(e.into()),
        }
    }
}
