//! The FRI cycle log, compact: what a post-mortem needs of the controller's
//! per-cycle recording ([`CycleRecord`], one per answered message, 200 per
//! second) in a fraction of the space of one JSON object per cycle.
//!
//! JSON lines:
//!
//! * a header `{"format": "tightpack-fri-cycles/2", "joint_quantum_rad":
//!   1e-6, "pressure_quantum_bar": 1e-3, "pressure_deadband_bar": 0.01,
//!   "keyframe_every": 1000, "records": N}`;
//! * `{"key": RECORD}`: a full [`CycleRecord`] with exact values, written
//!   for the first record, every `keyframe_every` records, at every state
//!   change (FRI session state, lifecycle, a stop, a command stream starting
//!   or ending, the pressure input appearing or vanishing) and wherever the
//!   cycle count jumps;
//! * `[dseq, c0..c6, e0..e6, dp]`, trailing zeros left out: one cycle as
//!   integers: the robot sequence counter's step beyond 1, the change of
//!   velocity (second difference) of the commanded (proposed) joints and of
//!   the tracking error (measured joints minus the previous cycle's
//!   command) in units of `joint_quantum_rad`, the change of the held pressure in units
//!   of `pressure_quantum_bar` (the held value follows the input once it
//!   moved more than `pressure_deadband_bar`); velocities count from zero at
//!   each keyframe;
//! * `{"zero": n}`: `n` cycles whose integers are all zero (standing still,
//!   or moving at constant joint velocity).
//!
//! So every state change, fault and stop is kept exactly (a vacuum-loss
//! stop carries the exact pressure), every measured and commanded joint
//! value of every cycle to 1 µrad (well below what the iiwa's joint sensors
//! resolve), every pressure to 10.5 mbar.
//! [`decode`] restores the records.

use crate::error::{HwError, HwResult};
use crate::kinematics::Joints;
use crate::lifecycle::CycleRecord;
use serde::{Deserialize, Serialize};

/// The format tag of the header.
pub const FORMAT: &str = "tightpack-fri-cycles/2";
/// Joint quantum (rad) of the delta lines.
pub const JOINT_QUANTUM_RAD: f64 = 1e-6;
/// Pressure quantum (bar) of the delta lines.
pub const PRESSURE_QUANTUM_BAR: f64 = 1e-3;
/// Between keyframes the pressure is held until it moves more than this
/// (bar) from the held value (the emulated sensor's noise is ±3 mbar; the
/// vacuum threshold is -0.5 bar, a held part reads about -0.8 bar).
pub const PRESSURE_DEADBAND_BAR: f64 = 0.01;
/// A keyframe at least every this many records.
pub const KEYFRAME_EVERY: usize = 1000;

/// The header line.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Header {
    /// [`FORMAT`].
    pub format: String,
    /// [`JOINT_QUANTUM_RAD`].
    pub joint_quantum_rad: f64,
    /// [`PRESSURE_QUANTUM_BAR`].
    pub pressure_quantum_bar: f64,
    /// [`PRESSURE_DEADBAND_BAR`].
    pub pressure_deadband_bar: f64,
    /// [`KEYFRAME_EVERY`].
    pub keyframe_every: usize,
    /// Records in the log.
    pub records: usize,
}

/// One decoded cycle. The state fields are kept as the JSON the keyframe
/// carried (`state`, `lifecycle`, `stop` of [`CycleRecord`]).
#[derive(Debug, Clone, PartialEq)]
pub struct DecodedCycle {
    /// Cycle index.
    pub cycle: u64,
    /// Robot sequence counter.
    pub robot_sequence: u64,
    /// FRI session state (as serialized).
    pub state: serde_json::Value,
    /// Lifecycle (as serialized).
    pub lifecycle: serde_json::Value,
    /// Measured joints (exact at keyframes, else to the quantum).
    pub measured: Joints,
    /// The commanded joints, if any.
    pub proposed: Option<Joints>,
    /// Vacuum pressure (bar), if read.
    pub pressure: Option<f64>,
    /// The stop detected in this cycle (as serialized), or null.
    pub stop: serde_json::Value,
    /// Whether this cycle was a keyframe (exact values).
    pub keyframe: bool,
}

fn q(x: f64, quantum: f64) -> i64 {
    (x / quantum).round() as i64
}

/// Integer state of the delta coder: quantized values and velocities.
#[derive(Clone, Copy)]
struct Chan {
    val: i64,
    vel: i64,
}

impl Chan {
    fn anchor(v: i64) -> Self {
        Chan { val: v, vel: 0 }
    }
    /// Encode the next value: its change of velocity.
    fn push(&mut self, v: i64) -> i64 {
        let vel = v - self.val;
        let d2 = vel - self.vel;
        self.val = v;
        self.vel = vel;
        d2
    }
    /// Decode the next value from a change of velocity.
    fn pull(&mut self, d2: i64) -> i64 {
        self.vel += d2;
        self.val += self.vel;
        self.val
    }
}

struct Coder {
    m: [Chan; 7],
    c: [Chan; 7],
    p: i64,
    seq: u64,
    cycle: u64,
}

impl Coder {
    fn anchor(
        measured: &Joints,
        proposed: Option<&Joints>,
        pressure: Option<f64>,
        seq: u64,
        cycle: u64,
    ) -> Self {
        let c: [i64; 7] =
            std::array::from_fn(|i| proposed.map_or(0, |p| q(p[i], JOINT_QUANTUM_RAD)));
        Coder {
            // the measured joints are coded as their offset from the
            // previous cycle's command (the tracking error)
            m: std::array::from_fn(|i| Chan::anchor(q(measured[i], JOINT_QUANTUM_RAD) - c[i])),
            c: std::array::from_fn(|i| Chan::anchor(c[i])),
            p: pressure.map_or(0, |p| q(p, PRESSURE_QUANTUM_BAR)),
            seq,
            cycle,
        }
    }
}

fn state_key(r: &CycleRecord) -> (String, String, bool, bool, bool) {
    (
        format!("{:?}", r.state),
        format!("{:?}", r.lifecycle),
        r.stop.is_some(),
        r.proposed.is_some(),
        r.pressure.is_some(),
    )
}

fn ser<T: Serialize + ?Sized>(v: &T) -> HwResult<String> {
    serde_json::to_string(v)
        .map_err(|e| HwError::Io(format!("cannot serialize the cycle log: {e}")))
}

/// Encode a recording (see the module docs).
pub fn encode(log: &[CycleRecord]) -> HwResult<String> {
    let mut out = ser(&Header {
        format: FORMAT.into(),
        joint_quantum_rad: JOINT_QUANTUM_RAD,
        pressure_quantum_bar: PRESSURE_QUANTUM_BAR,
        pressure_deadband_bar: PRESSURE_DEADBAND_BAR,
        keyframe_every: KEYFRAME_EVERY,
        records: log.len(),
    })?;
    out.push('\n');
    let mut coder: Option<Coder> = None;
    let mut prev_key = None;
    let mut since_key = 0usize;
    let mut zeros = 0u64;
    let flush = |out: &mut String, zeros: &mut u64| {
        if *zeros > 0 {
            out.push_str(&format!("{{\"zero\":{zeros}}}\n"));
            *zeros = 0;
        }
    };
    for r in log {
        let key = state_key(r);
        let seq = u64::from(r.robot_sequence);
        let need_key = match &coder {
            None => true,
            Some(c) => {
                prev_key.as_ref() != Some(&key)
                    || since_key >= KEYFRAME_EVERY
                    || r.cycle != c.cycle + 1
                    || seq <= c.seq
            }
        };
        if need_key {
            flush(&mut out, &mut zeros);
            out.push_str("{\"key\":");
            out.push_str(&ser(r)?);
            out.push_str("}\n");
            coder = Some(Coder::anchor(
                &r.measured,
                r.proposed.as_ref(),
                r.pressure,
                seq,
                r.cycle,
            ));
            prev_key = Some(key);
            since_key = 0;
            continue;
        }
        let c = coder.as_mut().expect("anchored above");
        let mut row = [0i64; 16];
        row[0] = (seq - c.seq - 1) as i64;
        for i in 0..7 {
            let prev = c.c[i].val;
            row[1 + i] = c.c[i].push(r.proposed.map_or(0, |p| q(p[i], JOINT_QUANTUM_RAD)));
            row[8 + i] = c.m[i].push(q(r.measured[i], JOINT_QUANTUM_RAD) - prev);
        }
        let p = r.pressure.map_or(0, |p| q(p, PRESSURE_QUANTUM_BAR));
        if ((p - c.p).abs() as f64) * PRESSURE_QUANTUM_BAR > PRESSURE_DEADBAND_BAR {
            row[15] = p - c.p;
            c.p = p;
        }
        c.seq = seq;
        c.cycle = r.cycle;
        since_key += 1;
        if row.iter().all(|v| *v == 0) {
            zeros += 1;
        } else {
            flush(&mut out, &mut zeros);
            // trailing zeros are left out
            let len = row.iter().rposition(|v| *v != 0).map_or(1, |i| i + 1);
            out.push_str(&ser(&row[..len])?);
            out.push('\n');
        }
    }
    flush(&mut out, &mut zeros);
    Ok(out)
}

fn bad(line: usize, what: impl std::fmt::Display) -> HwError {
    HwError::Io(format!("cycle log line {}: {what}", line + 1))
}

fn joints_of(v: &serde_json::Value, line: usize, what: &str) -> HwResult<Option<Joints>> {
    if v.is_null() {
        return Ok(None);
    }
    let a: Vec<f64> =
        serde_json::from_value(v.clone()).map_err(|e| bad(line, format!("{what}: {e}")))?;
    if a.len() != 7 {
        return Err(bad(line, format!("{what}: {} values, expected 7", a.len())));
    }
    Ok(Some(std::array::from_fn(|i| a[i])))
}

/// Decode a log written by [`encode`] into one [`DecodedCycle`] per record.
pub fn decode(text: &str) -> HwResult<Vec<DecodedCycle>> {
    let mut lines = text.lines().enumerate();
    let (_, head) = lines.next().ok_or_else(|| bad(0, "empty log"))?;
    let header: Header = serde_json::from_str(head).map_err(|e| bad(0, format!("header: {e}")))?;
    if header.format != FORMAT {
        return Err(bad(
            0,
            format!("format `{}`, expected `{FORMAT}`", header.format),
        ));
    }
    if header.joint_quantum_rad != JOINT_QUANTUM_RAD
        || header.pressure_quantum_bar != PRESSURE_QUANTUM_BAR
    {
        return Err(bad(0, "quanta other than this version's"));
    }
    let (jq, pq) = (JOINT_QUANTUM_RAD, PRESSURE_QUANTUM_BAR);
    let mut out: Vec<DecodedCycle> = Vec::with_capacity(header.records);
    let mut coder: Option<Coder> = None;
    let step = |out: &mut Vec<DecodedCycle>, coder: &mut Coder, row: &[i64; 16]| {
        let last = out.last().expect("a keyframe comes first").clone();
        coder.seq += 1 + row[0] as u64;
        coder.cycle += 1;
        let mut measured = [0.0; 7];
        let mut commanded = [0.0; 7];
        for i in 0..7 {
            let prev = coder.c[i].val;
            commanded[i] = coder.c[i].pull(row[1 + i]) as f64 * jq;
            measured[i] = (coder.m[i].pull(row[8 + i]) + prev) as f64 * jq;
        }
        coder.p += row[15];
        out.push(DecodedCycle {
            cycle: coder.cycle,
            robot_sequence: coder.seq,
            measured,
            proposed: last.proposed.map(|_| commanded),
            pressure: last.pressure.map(|_| coder.p as f64 * pq),
            stop: serde_json::Value::Null,
            keyframe: false,
            ..last
        });
    };
    for (n, line) in lines {
        let v: serde_json::Value = serde_json::from_str(line).map_err(|e| bad(n, e))?;
        if let Some(k) = v.get("key") {
            let measured = joints_of(&k["measured"], n, "measured")?
                .ok_or_else(|| bad(n, "keyframe without measured joints"))?;
            let proposed = joints_of(&k["proposed"], n, "proposed")?;
            let pressure = k["pressure"].as_f64();
            let cycle = k["cycle"]
                .as_u64()
                .ok_or_else(|| bad(n, "keyframe without cycle"))?;
            let seq = k["robot_sequence"]
                .as_u64()
                .ok_or_else(|| bad(n, "keyframe without robot_sequence"))?;
            coder = Some(Coder::anchor(
                &measured,
                proposed.as_ref(),
                pressure,
                seq,
                cycle,
            ));
            out.push(DecodedCycle {
                cycle,
                robot_sequence: seq,
                state: k["state"].clone(),
                lifecycle: k["lifecycle"].clone(),
                measured,
                proposed,
                pressure,
                stop: k["stop"].clone(),
                keyframe: true,
            });
        } else if let Some(z) = v.get("zero") {
            let z = z
                .as_u64()
                .ok_or_else(|| bad(n, "zero run without a count"))?;
            let c = coder
                .as_mut()
                .ok_or_else(|| bad(n, "delta before a keyframe"))?;
            for _ in 0..z {
                step(&mut out, c, &[0; 16]);
            }
        } else {
            let ints: Vec<i64> = serde_json::from_value(v).map_err(|e| bad(n, e))?;
            if ints.is_empty() || ints.len() > 16 {
                return Err(bad(n, format!("{} integers, expected 1 to 16", ints.len())));
            }
            let mut row = [0i64; 16];
            row[..ints.len()].copy_from_slice(&ints);
            let c = coder
                .as_mut()
                .ok_or_else(|| bad(n, "delta before a keyframe"))?;
            step(&mut out, c, &row);
        }
    }
    if out.len() != header.records {
        return Err(bad(
            0,
            format!(
                "{} records decoded, the header says {}",
                out.len(),
                header.records
            ),
        ));
    }
    Ok(out)
}
