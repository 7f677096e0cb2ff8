//! Our own protobuf codec for the KUKA FRI 1.15 messages, written from the
//! protocol's field table (restated by the types below) and the standard
//! protobuf wire format; no KUKA SDK code is used.
//!
//! Why not prost (generated from the protocol definition), measured in
//! `tests/prost_codec.rs` on every datagram of the golden recordings: prost
//! encodes all 387 official replies byte for byte, but its decoder accepts
//! datagrams the official client rejects (no `header`, no
//! `header.sequenceCounter`: a missing proto2 required field decodes as its
//! default; a zero-length datagram: all defaults), and it has no place for
//! the FRI limits below. A prost codec would need optional-everywhere
//! structs for decoding plus a validation pass restating every required
//! field and limit, next to required-field structs for encoding; this
//! module does both in one place.
//!
//! Wire types: 0 varint (uint32, uint64, int32, enums), 1 little-endian
//! 8-byte double, 2 length-delimited (strings, sub-messages, packed
//! repeated), 5 4-byte (skipped if unknown). Proto2 semantics:
//!
//! * encoding writes fields in ascending number order, required fields
//!   always (also when zero), optional ones only when set, repeated doubles
//!   and repeated enums NON-packed (one key per element), as KUKA's client;
//! * decoding accepts packed and unpacked repeated fields, skips unknown
//!   fields, treats an unknown enum value as an absent field (as protobuf
//!   does), and fails when a required field is missing, a length runs past
//!   the buffer, a string is longer than 63 bytes or not UTF-8, or a
//!   repeated field has more entries than the FRI limit (10 IO values, 5
//!   transformations). A singular sub-message that occurs twice: the last
//!   occurrence wins.

use crate::error::{HwError, HwResult};

/// `header.messageIdentifier` of a monitoring message (robot -> client).
pub const MONITORING_MESSAGE_ID: u32 = 0x245142;
/// `header.messageIdentifier` of a command message (client -> robot).
pub const COMMAND_MESSAGE_ID: u32 = 0x34001;
/// Longest IO or transformation name (bytes).
pub const MAX_NAME_BYTES: usize = 63;
/// Most IO values in one message.
pub const MAX_IO_VALUES: usize = 10;
/// Most transformations in one message.
pub const MAX_TRANSFORMATIONS: usize = 5;

macro_rules! fri_enum {
    ($(#[$m:meta])* $name:ident { $($(#[$vm:meta])* $var:ident = $val:expr),+ $(,)? }) => {
        $(#[$m])*
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize)]
        pub enum $name { $($(#[$vm])* $var = $val),+ }
        impl $name {
            /// The enum value of a wire integer, `None` if unknown.
            pub fn from_i32(v: i32) -> Option<Self> {
                match v { $($val => Some($name::$var),)+ _ => None }
            }
            /// The wire integer.
            pub fn as_i32(self) -> i32 { self as i32 }
        }
    };
}

fri_enum!(
    /// `FRISessionState`.
    SessionState {
        /// No FRI session.
        Idle = 0,
        /// Session opened, waiting for the connection quality to be good enough.
        MonitoringWait = 1,
        /// Monitoring with sufficient quality.
        MonitoringReady = 2,
        /// The robot application started a motion with FRI overlay; the client
        /// must echo the interpolator position.
        CommandingWait = 3,
        /// Commands of the client are applied.
        CommandingActive = 4,
    }
);

fri_enum!(
    /// `FRIConnectionQuality`.
    ConnectionQuality {
        /// Poor.
        Poor = 0,
        /// Fair.
        Fair = 1,
        /// Good.
        Good = 2,
        /// Excellent.
        Excellent = 3,
    }
);

fri_enum!(
    /// `SafetyState`.
    SafetyState {
        /// No safety stop.
        NormalOperation = 0,
        /// Safety stop 0 (brakes).
        SafetyStopLevel0 = 1,
        /// Safety stop 1.
        SafetyStopLevel1 = 2,
        /// Safety stop 2.
        SafetyStopLevel2 = 3,
    }
);

fri_enum!(
    /// `OperationMode`.
    OperationMode {
        /// T1.
        TestMode1 = 0,
        /// T2.
        TestMode2 = 1,
        /// AUT.
        AutomaticMode = 2,
    }
);

fri_enum!(
    /// `DriveState`.
    DriveState {
        /// Off.
        Off = 0,
        /// Switching.
        Transitioning = 1,
        /// Active.
        Active = 2,
    }
);

fri_enum!(
    /// `ControlMode`.
    ControlMode {
        /// Position control.
        PositionControlMode = 0,
        /// Cartesian impedance.
        CartesianImpedanceControlMode = 1,
        /// Joint impedance.
        JointImpedanceControlMode = 2,
        /// None.
        NoControlMode = 3,
    }
);

fri_enum!(
    /// `ClientCommandMode`.
    ClientCommandMode {
        /// No command.
        NoCommandMode = 0,
        /// Joint positions.
        Position = 1,
        /// Wrench.
        Wrench = 2,
        /// Torque.
        Torque = 3,
    }
);

fri_enum!(
    /// `OverlayType`.
    OverlayType {
        /// No overlay.
        NoOverlay = 0,
        /// Joint overlay.
        Joint = 1,
        /// Cartesian overlay.
        Cartesian = 2,
    }
);

fri_enum!(
    /// `FriIOType`.
    IoType {
        /// Boolean IO (digitalValue 0/1).
        Boolean = 0,
        /// Digital IO (digitalValue, uint64).
        Digital = 1,
        /// Analog IO (analogValue, double).
        Analog = 2,
    }
);

fri_enum!(
    /// `FriIODirection`.
    IoDirection {
        /// Input.
        Input = 0,
        /// Output.
        Output = 1,
    }
);

// ---------------------------------------------------------------- wire level

fn put_varint(buf: &mut Vec<u8>, mut v: u64) {
    while v >= 0x80 {
        buf.push((v as u8) | 0x80);
        v >>= 7;
    }
    buf.push(v as u8);
}

fn put_key(buf: &mut Vec<u8>, field: u32, wire: u8) {
    put_varint(buf, (u64::from(field) << 3) | u64::from(wire));
}

fn put_u64(buf: &mut Vec<u8>, field: u32, v: u64) {
    put_key(buf, field, 0);
    put_varint(buf, v);
}

fn put_i32(buf: &mut Vec<u8>, field: u32, v: i32) {
    // Negative int32 values are sign-extended to 10 bytes (protobuf rule).
    put_u64(buf, field, i64::from(v) as u64);
}

fn put_f64(buf: &mut Vec<u8>, field: u32, v: f64) {
    put_key(buf, field, 1);
    buf.extend_from_slice(&v.to_le_bytes());
}

fn put_bytes(buf: &mut Vec<u8>, field: u32, b: &[u8]) {
    put_key(buf, field, 2);
    put_varint(buf, b.len() as u64);
    buf.extend_from_slice(b);
}

fn put_msg(buf: &mut Vec<u8>, field: u32, f: impl FnOnce(&mut Vec<u8>)) {
    let mut inner = Vec::with_capacity(96);
    f(&mut inner);
    put_bytes(buf, field, &inner);
}

fn put_doubles(buf: &mut Vec<u8>, field: u32, v: &[f64]) {
    for &x in v {
        put_f64(buf, field, x);
    }
}

/// One field value as it appears on the wire.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Wire<'a> {
    Varint(u64),
    Fixed64([u8; 8]),
    Bytes(&'a [u8]),
    Fixed32,
}

struct Reader<'a> {
    buf: &'a [u8],
    pos: usize,
}

fn derr(msg: impl Into<String>) -> HwError {
    HwError::Decode(msg.into())
}

impl<'a> Reader<'a> {
    fn new(buf: &'a [u8]) -> Self {
        Reader { buf, pos: 0 }
    }

    fn varint(&mut self) -> HwResult<u64> {
        let mut v: u64 = 0;
        for i in 0..10 {
            let b = *self
                .buf
                .get(self.pos)
                .ok_or_else(|| derr("truncated varint"))?;
            self.pos += 1;
            v |= u64::from(b & 0x7f) << (7 * i);
            if b & 0x80 == 0 {
                return Ok(v);
            }
        }
        Err(derr("varint longer than 10 bytes"))
    }

    fn take(&mut self, n: usize) -> HwResult<&'a [u8]> {
        let end = self
            .pos
            .checked_add(n)
            .filter(|&e| e <= self.buf.len())
            .ok_or_else(|| derr("length past the end of the buffer"))?;
        let s = &self.buf[self.pos..end];
        self.pos = end;
        Ok(s)
    }

    fn next(&mut self) -> HwResult<Option<(u32, Wire<'a>)>> {
        if self.pos >= self.buf.len() {
            return Ok(None);
        }
        let key = self.varint()?;
        let field = u32::try_from(key >> 3).map_err(|_| derr("field number too large"))?;
        if field == 0 {
            return Err(derr("field number 0"));
        }
        let w = match key & 7 {
            0 => Wire::Varint(self.varint()?),
            1 => {
                let b = self.take(8)?;
                let mut a = [0u8; 8];
                a.copy_from_slice(b);
                Wire::Fixed64(a)
            }
            2 => {
                let n = usize::try_from(self.varint()?).map_err(|_| derr("length too large"))?;
                Wire::Bytes(self.take(n)?)
            }
            5 => {
                self.take(4)?;
                Wire::Fixed32
            }
            t => return Err(derr(format!("unsupported wire type {t} (field {field})"))),
        };
        Ok(Some((field, w)))
    }
}

fn as_varint(field: &str, w: Wire<'_>) -> HwResult<u64> {
    match w {
        Wire::Varint(v) => Ok(v),
        _ => Err(derr(format!("{field}: expected a varint"))),
    }
}

fn as_u32(field: &str, w: Wire<'_>) -> HwResult<u32> {
    as_varint(field, w).map(|v| v as u32)
}

fn as_i32(field: &str, w: Wire<'_>) -> HwResult<i32> {
    as_varint(field, w).map(|v| v as i32)
}

fn as_f64(field: &str, w: Wire<'_>) -> HwResult<f64> {
    match w {
        Wire::Fixed64(b) => Ok(f64::from_le_bytes(b)),
        _ => Err(derr(format!("{field}: expected a double"))),
    }
}

fn as_bytes<'a>(field: &str, w: Wire<'a>) -> HwResult<&'a [u8]> {
    match w {
        Wire::Bytes(b) => Ok(b),
        _ => Err(derr(format!("{field}: expected a length-delimited field"))),
    }
}

fn as_name(field: &str, w: Wire<'_>) -> HwResult<String> {
    let b = as_bytes(field, w)?;
    if b.len() > MAX_NAME_BYTES {
        return Err(derr(format!(
            "{field}: {} bytes > {MAX_NAME_BYTES}",
            b.len()
        )));
    }
    String::from_utf8(b.to_vec()).map_err(|_| derr(format!("{field}: not UTF-8")))
}

/// Append a repeated double, packed or not.
fn push_doubles(field: &str, w: Wire<'_>, out: &mut Vec<f64>) -> HwResult<()> {
    match w {
        Wire::Fixed64(b) => out.push(f64::from_le_bytes(b)),
        Wire::Bytes(b) => {
            if b.len() % 8 != 0 {
                return Err(derr(format!(
                    "{field}: packed doubles of {} bytes",
                    b.len()
                )));
            }
            for c in b.chunks_exact(8) {
                let mut a = [0u8; 8];
                a.copy_from_slice(c);
                out.push(f64::from_le_bytes(a));
            }
        }
        _ => return Err(derr(format!("{field}: expected doubles"))),
    }
    Ok(())
}

/// Append a repeated enum, packed or not (unknown values are dropped).
fn push_enums<T>(
    field: &str,
    w: Wire<'_>,
    out: &mut Vec<T>,
    conv: fn(i32) -> Option<T>,
) -> HwResult<()> {
    match w {
        Wire::Varint(v) => out.extend(conv(v as i32)),
        Wire::Bytes(b) => {
            let mut r = Reader::new(b);
            while r.pos < b.len() {
                out.extend(conv(r.varint()? as i32));
            }
        }
        _ => return Err(derr(format!("{field}: expected enums"))),
    }
    Ok(())
}

fn required<T>(v: Option<T>, what: &str) -> HwResult<T> {
    v.ok_or_else(|| derr(format!("required field {what} missing")))
}

/// A repeated `double value = 1` wrapper (`JointValues`, `CartesianVector`).
fn decode_values(buf: &[u8], what: &str) -> HwResult<Vec<f64>> {
    let mut r = Reader::new(buf);
    let mut out = Vec::with_capacity(7);
    while let Some((f, w)) = r.next()? {
        if f == 1 {
            push_doubles(what, w, &mut out)?;
        }
    }
    Ok(out)
}

fn encode_values(buf: &mut Vec<u8>, field: u32, v: &[f64]) {
    put_msg(buf, field, |b| put_doubles(b, 1, v));
}

// ---------------------------------------------------------------- messages

/// `MessageHeader`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct MessageHeader {
    /// Field 1: `messageIdentifier`.
    pub message_identifier: u32,
    /// Field 2: `sequenceCounter`.
    pub sequence_counter: u32,
    /// Field 3: `reflectedSequenceCounter`.
    pub reflected_sequence_counter: u32,
}

impl MessageHeader {
    fn decode(buf: &[u8]) -> HwResult<Self> {
        let mut r = Reader::new(buf);
        let (mut id, mut seq, mut refl) = (None, None, None);
        while let Some((f, w)) = r.next()? {
            match f {
                1 => id = Some(as_u32("messageIdentifier", w)?),
                2 => seq = Some(as_u32("sequenceCounter", w)?),
                3 => refl = Some(as_u32("reflectedSequenceCounter", w)?),
                _ => {}
            }
        }
        Ok(MessageHeader {
            message_identifier: required(id, "header.messageIdentifier")?,
            sequence_counter: required(seq, "header.sequenceCounter")?,
            reflected_sequence_counter: required(refl, "header.reflectedSequenceCounter")?,
        })
    }

    fn encode(&self, buf: &mut Vec<u8>) {
        put_u64(buf, 1, u64::from(self.message_identifier));
        put_u64(buf, 2, u64::from(self.sequence_counter));
        put_u64(buf, 3, u64::from(self.reflected_sequence_counter));
    }
}

/// `TimeStamp`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct TimeStamp {
    /// Field 1: seconds.
    pub sec: u32,
    /// Field 2: nanoseconds.
    pub nanosec: u32,
}

impl TimeStamp {
    fn decode(buf: &[u8]) -> HwResult<Self> {
        let mut r = Reader::new(buf);
        let (mut s, mut n) = (None, None);
        while let Some((f, w)) = r.next()? {
            match f {
                1 => s = Some(as_u32("sec", w)?),
                2 => n = Some(as_u32("nanosec", w)?),
                _ => {}
            }
        }
        Ok(TimeStamp {
            sec: required(s, "timestamp.sec")?,
            nanosec: required(n, "timestamp.nanosec")?,
        })
    }

    fn encode(&self, buf: &mut Vec<u8>) {
        put_u64(buf, 1, u64::from(self.sec));
        put_u64(buf, 2, u64::from(self.nanosec));
    }
}

/// `RobotInfo`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct RobotInfo {
    /// Field 1.
    pub number_of_joints: Option<i32>,
    /// Field 2.
    pub safety_state: Option<SafetyState>,
    /// Field 5 (one per joint).
    pub drive_state: Vec<DriveState>,
    /// Field 6.
    pub operation_mode: Option<OperationMode>,
    /// Field 7.
    pub control_mode: Option<ControlMode>,
}

impl RobotInfo {
    fn decode(buf: &[u8]) -> HwResult<Self> {
        let mut r = Reader::new(buf);
        let mut m = RobotInfo::default();
        while let Some((f, w)) = r.next()? {
            match f {
                1 => m.number_of_joints = Some(as_i32("numberOfJoints", w)?),
                2 => m.safety_state = SafetyState::from_i32(as_i32("safetyState", w)?),
                5 => push_enums("driveState", w, &mut m.drive_state, DriveState::from_i32)?,
                6 => m.operation_mode = OperationMode::from_i32(as_i32("operationMode", w)?),
                7 => m.control_mode = ControlMode::from_i32(as_i32("controlMode", w)?),
                _ => {}
            }
        }
        Ok(m)
    }

    fn encode(&self, buf: &mut Vec<u8>) {
        if let Some(v) = self.number_of_joints {
            put_i32(buf, 1, v);
        }
        if let Some(v) = self.safety_state {
            put_i32(buf, 2, v.as_i32());
        }
        for d in &self.drive_state {
            put_i32(buf, 5, d.as_i32());
        }
        if let Some(v) = self.operation_mode {
            put_i32(buf, 6, v.as_i32());
        }
        if let Some(v) = self.control_mode {
            put_i32(buf, 7, v.as_i32());
        }
    }
}

/// `FriIOValue`.
#[derive(Debug, Clone, PartialEq)]
pub struct FriIoValue {
    /// Field 1: the IO name as configured on the robot (`Group.Name`).
    pub name: String,
    /// Field 2.
    pub io_type: IoType,
    /// Field 3.
    pub direction: IoDirection,
    /// Field 4 (BOOLEAN and DIGITAL).
    pub digital_value: Option<u64>,
    /// Field 5 (ANALOG).
    pub analog_value: Option<f64>,
}

impl FriIoValue {
    /// A boolean output write.
    pub fn boolean_output(name: &str, value: bool) -> Self {
        FriIoValue {
            name: name.to_string(),
            io_type: IoType::Boolean,
            direction: IoDirection::Output,
            digital_value: Some(u64::from(value)),
            analog_value: None,
        }
    }

    fn decode(buf: &[u8]) -> HwResult<Self> {
        let mut r = Reader::new(buf);
        let (mut name, mut ty, mut dir, mut dv, mut av) = (None, None, None, None, None);
        while let Some((f, w)) = r.next()? {
            match f {
                1 => name = Some(as_name("io.name", w)?),
                2 => ty = IoType::from_i32(as_i32("io.type", w)?),
                3 => dir = IoDirection::from_i32(as_i32("io.direction", w)?),
                4 => dv = Some(as_varint("io.digitalValue", w)?),
                5 => av = Some(as_f64("io.analogValue", w)?),
                _ => {}
            }
        }
        Ok(FriIoValue {
            name: required(name, "io.name")?,
            io_type: required(ty, "io.type")?,
            direction: required(dir, "io.direction")?,
            digital_value: dv,
            analog_value: av,
        })
    }

    fn encode(&self, buf: &mut Vec<u8>) {
        put_bytes(buf, 1, self.name.as_bytes());
        put_i32(buf, 2, self.io_type.as_i32());
        put_i32(buf, 3, self.direction.as_i32());
        if let Some(v) = self.digital_value {
            put_u64(buf, 4, v);
        }
        if let Some(v) = self.analog_value {
            put_f64(buf, 5, v);
        }
    }
}

/// `MessageMonitorData`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct MonitorData {
    /// Field 1.
    pub measured_joint_position: Option<Vec<f64>>,
    /// Field 2.
    pub measured_torque: Option<Vec<f64>>,
    /// Field 3.
    pub commanded_joint_position: Option<Vec<f64>>,
    /// Field 4.
    pub commanded_torque: Option<Vec<f64>>,
    /// Field 5.
    pub external_torque: Option<Vec<f64>>,
    /// Field 8 (at most 10).
    pub read_io_request: Vec<FriIoValue>,
    /// Field 15.
    pub timestamp: Option<TimeStamp>,
}

impl MonitorData {
    fn decode(buf: &[u8]) -> HwResult<Self> {
        let mut r = Reader::new(buf);
        let mut m = MonitorData::default();
        while let Some((f, w)) = r.next()? {
            match f {
                1 => m.measured_joint_position = Some(decode_values(as_bytes("mjp", w)?, "mjp")?),
                2 => m.measured_torque = Some(decode_values(as_bytes("mt", w)?, "mt")?),
                3 => m.commanded_joint_position = Some(decode_values(as_bytes("cjp", w)?, "cjp")?),
                4 => m.commanded_torque = Some(decode_values(as_bytes("ct", w)?, "ct")?),
                5 => m.external_torque = Some(decode_values(as_bytes("et", w)?, "et")?),
                8 => {
                    if m.read_io_request.len() >= MAX_IO_VALUES {
                        return Err(derr("more than 10 readIORequest entries"));
                    }
                    m.read_io_request
                        .push(FriIoValue::decode(as_bytes("readIORequest", w)?)?);
                }
                15 => m.timestamp = Some(TimeStamp::decode(as_bytes("timestamp", w)?)?),
                _ => {}
            }
        }
        Ok(m)
    }

    fn encode(&self, buf: &mut Vec<u8>) {
        for (field, v) in [
            (1, &self.measured_joint_position),
            (2, &self.measured_torque),
            (3, &self.commanded_joint_position),
            (4, &self.commanded_torque),
            (5, &self.external_torque),
        ] {
            if let Some(v) = v {
                encode_values(buf, field, v);
            }
        }
        for io in &self.read_io_request {
            put_msg(buf, 8, |b| io.encode(b));
        }
        if let Some(t) = &self.timestamp {
            put_msg(buf, 15, |b| t.encode(b));
        }
    }
}

/// `ConnectionInfo`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ConnectionInfo {
    /// Field 1.
    pub session_state: SessionState,
    /// Field 2.
    pub quality: ConnectionQuality,
    /// Field 3 (ms).
    pub send_period_ms: Option<u32>,
    /// Field 4.
    pub receive_multiplier: Option<u32>,
}

impl ConnectionInfo {
    fn decode(buf: &[u8]) -> HwResult<Self> {
        let mut r = Reader::new(buf);
        let (mut st, mut q, mut sp, mut rm) = (None, None, None, None);
        while let Some((f, w)) = r.next()? {
            match f {
                1 => st = SessionState::from_i32(as_i32("sessionState", w)?),
                2 => q = ConnectionQuality::from_i32(as_i32("quality", w)?),
                3 => sp = Some(as_u32("sendPeriod", w)?),
                4 => rm = Some(as_u32("receiveMultiplier", w)?),
                _ => {}
            }
        }
        Ok(ConnectionInfo {
            session_state: required(st, "connectionInfo.sessionState")?,
            quality: required(q, "connectionInfo.quality")?,
            send_period_ms: sp,
            receive_multiplier: rm,
        })
    }

    fn encode(&self, buf: &mut Vec<u8>) {
        put_i32(buf, 1, self.session_state.as_i32());
        put_i32(buf, 2, self.quality.as_i32());
        if let Some(v) = self.send_period_ms {
            put_u64(buf, 3, u64::from(v));
        }
        if let Some(v) = self.receive_multiplier {
            put_u64(buf, 4, u64::from(v));
        }
    }
}

/// `MessageIpoData`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct IpoData {
    /// Field 1: the robot interpolator's joint position.
    pub joint_position: Option<Vec<f64>>,
    /// Field 10.
    pub client_command_mode: Option<ClientCommandMode>,
    /// Field 11.
    pub overlay_type: Option<OverlayType>,
    /// Field 12.
    pub tracking_performance: Option<f64>,
}

impl IpoData {
    fn decode(buf: &[u8]) -> HwResult<Self> {
        let mut r = Reader::new(buf);
        let mut m = IpoData::default();
        while let Some((f, w)) = r.next()? {
            match f {
                1 => m.joint_position = Some(decode_values(as_bytes("ipo.jp", w)?, "ipo.jp")?),
                10 => {
                    m.client_command_mode =
                        ClientCommandMode::from_i32(as_i32("clientCommandMode", w)?)
                }
                11 => m.overlay_type = OverlayType::from_i32(as_i32("overlayType", w)?),
                12 => m.tracking_performance = Some(as_f64("trackingPerformance", w)?),
                _ => {}
            }
        }
        Ok(m)
    }

    fn encode(&self, buf: &mut Vec<u8>) {
        if let Some(v) = &self.joint_position {
            encode_values(buf, 1, v);
        }
        if let Some(v) = self.client_command_mode {
            put_i32(buf, 10, v.as_i32());
        }
        if let Some(v) = self.overlay_type {
            put_i32(buf, 11, v.as_i32());
        }
        if let Some(v) = self.tracking_performance {
            put_f64(buf, 12, v);
        }
    }
}

/// `Transformation`.
#[derive(Debug, Clone, PartialEq)]
pub struct Transformation {
    /// Field 1.
    pub name: String,
    /// Field 2: 3x4 row-major.
    pub matrix: Vec<f64>,
    /// Field 3.
    pub timestamp: Option<TimeStamp>,
}

impl Transformation {
    fn decode(buf: &[u8]) -> HwResult<Self> {
        let mut r = Reader::new(buf);
        let (mut name, mut matrix, mut ts) = (None, Vec::new(), None);
        while let Some((f, w)) = r.next()? {
            match f {
                1 => name = Some(as_name("transformation.name", w)?),
                2 => push_doubles("transformation.matrix", w, &mut matrix)?,
                3 => ts = Some(TimeStamp::decode(as_bytes("transformation.timestamp", w)?)?),
                _ => {}
            }
        }
        Ok(Transformation {
            name: required(name, "transformation.name")?,
            matrix,
            timestamp: ts,
        })
    }

    fn encode(&self, buf: &mut Vec<u8>) {
        put_bytes(buf, 1, self.name.as_bytes());
        put_doubles(buf, 2, &self.matrix);
        if let Some(t) = &self.timestamp {
            put_msg(buf, 3, |b| t.encode(b));
        }
    }
}

/// `MessageEndOf` (with its `Checksum`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct MessageEndOf {
    /// Field 1.
    pub message_length: Option<i32>,
    /// Field 2 (`Checksum`), present when `Some`; its field 1 `crc32` inside.
    pub checksum: Option<Option<i32>>,
}

impl MessageEndOf {
    fn decode(buf: &[u8]) -> HwResult<Self> {
        let mut r = Reader::new(buf);
        let mut m = MessageEndOf::default();
        while let Some((f, w)) = r.next()? {
            match f {
                1 => m.message_length = Some(as_i32("messageLength", w)?),
                2 => {
                    let mut rr = Reader::new(as_bytes("messageChecksum", w)?);
                    let mut crc = None;
                    while let Some((ff, ww)) = rr.next()? {
                        if ff == 1 {
                            crc = Some(as_i32("crc32", ww)?);
                        }
                    }
                    m.checksum = Some(crc);
                }
                _ => {}
            }
        }
        Ok(m)
    }

    fn encode(&self, buf: &mut Vec<u8>) {
        if let Some(v) = self.message_length {
            put_i32(buf, 1, v);
        }
        if let Some(c) = self.checksum {
            put_msg(buf, 2, |b| {
                if let Some(v) = c {
                    put_i32(b, 1, v);
                }
            });
        }
    }
}

/// `FRIMonitoringMessage` (robot -> client).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct MonitoringMessage {
    /// Field 1.
    pub header: MessageHeader,
    /// Field 2.
    pub robot_info: Option<RobotInfo>,
    /// Field 3.
    pub monitor_data: Option<MonitorData>,
    /// Field 4.
    pub connection_info: Option<ConnectionInfo>,
    /// Field 5.
    pub ipo_data: Option<IpoData>,
    /// Field 6 (at most 5).
    pub requested_transformations: Vec<Transformation>,
    /// Field 15.
    pub end_of_message_data: Option<MessageEndOf>,
}

impl MonitoringMessage {
    /// Decode a datagram (any message identifier; the client checks it).
    pub fn decode(buf: &[u8]) -> HwResult<Self> {
        let mut r = Reader::new(buf);
        let mut header = None;
        let mut m = MonitoringMessage::default();
        while let Some((f, w)) = r.next()? {
            match f {
                1 => header = Some(MessageHeader::decode(as_bytes("header", w)?)?),
                2 => m.robot_info = Some(RobotInfo::decode(as_bytes("robotInfo", w)?)?),
                3 => m.monitor_data = Some(MonitorData::decode(as_bytes("monitorData", w)?)?),
                4 => {
                    m.connection_info =
                        Some(ConnectionInfo::decode(as_bytes("connectionInfo", w)?)?)
                }
                5 => m.ipo_data = Some(IpoData::decode(as_bytes("ipoData", w)?)?),
                6 => {
                    if m.requested_transformations.len() >= MAX_TRANSFORMATIONS {
                        return Err(derr("more than 5 requestedTransformations"));
                    }
                    m.requested_transformations
                        .push(Transformation::decode(as_bytes(
                            "requestedTransformations",
                            w,
                        )?)?);
                }
                15 => {
                    m.end_of_message_data =
                        Some(MessageEndOf::decode(as_bytes("endOfMessageData", w)?)?)
                }
                _ => {}
            }
        }
        m.header = required(header, "header")?;
        Ok(m)
    }

    /// Encode (fields in ascending order, repeated doubles unpacked).
    pub fn encode(&self) -> Vec<u8> {
        let mut buf = Vec::with_capacity(640);
        put_msg(&mut buf, 1, |b| self.header.encode(b));
        if let Some(v) = &self.robot_info {
            put_msg(&mut buf, 2, |b| v.encode(b));
        }
        if let Some(v) = &self.monitor_data {
            put_msg(&mut buf, 3, |b| v.encode(b));
        }
        if let Some(v) = &self.connection_info {
            put_msg(&mut buf, 4, |b| v.encode(b));
        }
        if let Some(v) = &self.ipo_data {
            put_msg(&mut buf, 5, |b| v.encode(b));
        }
        for t in &self.requested_transformations {
            put_msg(&mut buf, 6, |b| t.encode(b));
        }
        if let Some(v) = &self.end_of_message_data {
            put_msg(&mut buf, 15, |b| v.encode(b));
        }
        buf
    }
}

/// `MessageCommandData`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct CommandData {
    /// Field 1.
    pub joint_position: Option<Vec<f64>>,
    /// Field 2 (6 values).
    pub cartesian_wrench_feed_forward: Option<Vec<f64>>,
    /// Field 3.
    pub joint_torque: Option<Vec<f64>>,
    /// Field 4 (at most 5).
    pub commanded_transformations: Vec<Transformation>,
    /// Field 5 (at most 10).
    pub write_io_request: Vec<FriIoValue>,
}

impl CommandData {
    fn decode(buf: &[u8]) -> HwResult<Self> {
        let mut r = Reader::new(buf);
        let mut m = CommandData::default();
        while let Some((f, w)) = r.next()? {
            match f {
                1 => m.joint_position = Some(decode_values(as_bytes("cmd.jp", w)?, "cmd.jp")?),
                2 => {
                    m.cartesian_wrench_feed_forward =
                        Some(decode_values(as_bytes("cmd.wrench", w)?, "cmd.wrench")?)
                }
                3 => m.joint_torque = Some(decode_values(as_bytes("cmd.tau", w)?, "cmd.tau")?),
                4 => {
                    if m.commanded_transformations.len() >= MAX_TRANSFORMATIONS {
                        return Err(derr("more than 5 commandedTransformations"));
                    }
                    m.commanded_transformations
                        .push(Transformation::decode(as_bytes(
                            "commandedTransformations",
                            w,
                        )?)?);
                }
                5 => {
                    if m.write_io_request.len() >= MAX_IO_VALUES {
                        return Err(derr("more than 10 writeIORequest entries"));
                    }
                    m.write_io_request
                        .push(FriIoValue::decode(as_bytes("writeIORequest", w)?)?);
                }
                _ => {}
            }
        }
        Ok(m)
    }

    fn encode(&self, buf: &mut Vec<u8>) {
        if let Some(v) = &self.joint_position {
            encode_values(buf, 1, v);
        }
        if let Some(v) = &self.cartesian_wrench_feed_forward {
            encode_values(buf, 2, v);
        }
        if let Some(v) = &self.joint_torque {
            encode_values(buf, 3, v);
        }
        for t in &self.commanded_transformations {
            put_msg(buf, 4, |b| t.encode(b));
        }
        for io in &self.write_io_request {
            put_msg(buf, 5, |b| io.encode(b));
        }
    }
}

/// `FRICommandMessage` (client -> robot).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct CommandMessage {
    /// Field 1.
    pub header: MessageHeader,
    /// Field 2.
    pub command_data: Option<CommandData>,
    /// Field 15.
    pub end_of_message_data: Option<MessageEndOf>,
}

impl CommandMessage {
    /// Decode a datagram.
    pub fn decode(buf: &[u8]) -> HwResult<Self> {
        let mut r = Reader::new(buf);
        let mut header = None;
        let mut m = CommandMessage::default();
        while let Some((f, w)) = r.next()? {
            match f {
                1 => header = Some(MessageHeader::decode(as_bytes("header", w)?)?),
                2 => m.command_data = Some(CommandData::decode(as_bytes("commandData", w)?)?),
                15 => {
                    m.end_of_message_data =
                        Some(MessageEndOf::decode(as_bytes("endOfMessageData", w)?)?)
                }
                _ => {}
            }
        }
        m.header = required(header, "header")?;
        Ok(m)
    }

    /// Encode the way KUKA's client does (ascending fields, unpacked doubles).
    pub fn encode(&self) -> Vec<u8> {
        let mut buf = Vec::with_capacity(160);
        put_msg(&mut buf, 1, |b| self.header.encode(b));
        if let Some(v) = &self.command_data {
            put_msg(&mut buf, 2, |b| v.encode(b));
        }
        if let Some(v) = &self.end_of_message_data {
            put_msg(&mut buf, 15, |b| v.encode(b));
        }
        buf
    }
}
