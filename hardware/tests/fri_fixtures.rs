//! The codec and the client against the golden packets of KUKA's official
//! FRI 1.15 client: the shared fixtures (`shared/fixtures/fri-1.15`) and the
//! reference sessions recorded with the official client in
//! `tests/fixtures/fri-1.15-*` (receiveMultiplier 2, counter wrap, IO on
//! dropped steps, malformed, packed and unknown-field datagrams, a safety
//! stop in COMMANDING_ACTIVE; see the README there), or any recording in
//! that format alone: `TIGHTPACK_FRI_FIXTURES=DIR cargo test -p
//! tightpack-hardware --test fri_fixtures`.
//!
//! Deliberate differences, each checked as this client's own behaviour: a
//! joint array without 7 values is rejected (`official_quirk`: the official
//! client echoes left-over or shifted values); COMMANDING_ACTIVE without
//! ipoData holds (the SDK probe throws and sends nothing); a safety stop in
//! COMMANDING_ACTIVE brakes and holds.
//!
//! A recording may hold datagrams the official client rejected (its
//! `client_step.returned` false, or no `decoded`): the client must reject
//! them too (no reply, nothing counted). Robot datagrams with unknown
//! fields or packed repeated fields need not re-encode to the same bytes
//! (our encoder writes the canonical form); they must decode to the same
//! message again. The one deliberate difference: in COMMANDING_ACTIVE with
//! a safety stop this client brakes and holds where the official one passes
//! the application's command on; there the test checks the hold instead of
//! the reply's joints.
#![allow(clippy::needless_range_loop)]

mod common;

use common::{wide_envelope, Probe};
use serde_json::{json, Value};
use std::cell::RefCell;
use std::path::PathBuf;
use tightpack_hardware::fri::client::{ClientEvent, ClientOptions, FriClient, HoldReason};
use tightpack_hardware::fri::codec::{
    CommandMessage, FriIoValue, MonitoringMessage, SafetyState, SessionState, Transformation,
    COMMAND_MESSAGE_ID, MONITORING_MESSAGE_ID,
};
use tightpack_hardware::safety::{EnvelopeConfig, SafetyEnvelope};

fn values(v: &Option<Vec<f64>>) -> Option<Value> {
    v.as_ref().map(|v| json!({ "value": v }))
}

fn io_json(v: &FriIoValue) -> Value {
    let mut o =
        json!({"name": v.name, "type": v.io_type.as_i32(), "direction": v.direction.as_i32()});
    if let Some(d) = v.digital_value {
        o["digitalValue"] = json!(d);
    }
    if let Some(a) = v.analog_value {
        o["analogValue"] = json!(a);
    }
    o
}

fn tf_json(t: &Transformation) -> Value {
    let mut o = json!({"name": t.name, "matrix": t.matrix});
    if let Some(ts) = t.timestamp {
        o["timestamp"] = json!({"sec": ts.sec, "nanosec": ts.nanosec});
    }
    o
}

fn insert(o: &mut Value, k: &str, v: Option<Value>) {
    if let Some(v) = v {
        o[k] = v;
    }
}

/// Our decoded monitoring message, with the fixture's field names.
fn mon_json(m: &MonitoringMessage) -> Value {
    let h = &m.header;
    let mut o = json!({"header": {"messageIdentifier": h.message_identifier,
        "sequenceCounter": h.sequence_counter, "reflectedSequenceCounter": h.reflected_sequence_counter}});
    if let Some(r) = &m.robot_info {
        let mut ro = json!({});
        insert(
            &mut ro,
            "numberOfJoints",
            r.number_of_joints.map(|v| json!(v)),
        );
        insert(
            &mut ro,
            "safetyState",
            r.safety_state.map(|v| json!(v.as_i32())),
        );
        if !r.drive_state.is_empty() {
            ro["driveState"] = json!(r.drive_state.iter().map(|d| d.as_i32()).collect::<Vec<_>>());
        }
        insert(
            &mut ro,
            "operationMode",
            r.operation_mode.map(|v| json!(v.as_i32())),
        );
        insert(
            &mut ro,
            "controlMode",
            r.control_mode.map(|v| json!(v.as_i32())),
        );
        o["robotInfo"] = ro;
    }
    if let Some(md) = &m.monitor_data {
        let mut mo = json!({});
        insert(
            &mut mo,
            "measuredJointPosition",
            values(&md.measured_joint_position),
        );
        insert(&mut mo, "measuredTorque", values(&md.measured_torque));
        insert(
            &mut mo,
            "commandedJointPosition",
            values(&md.commanded_joint_position),
        );
        insert(&mut mo, "commandedTorque", values(&md.commanded_torque));
        insert(&mut mo, "externalTorque", values(&md.external_torque));
        if !md.read_io_request.is_empty() {
            mo["readIORequest"] = Value::Array(md.read_io_request.iter().map(io_json).collect());
        }
        insert(
            &mut mo,
            "timestamp",
            md.timestamp
                .map(|t| json!({"sec": t.sec, "nanosec": t.nanosec})),
        );
        o["monitorData"] = mo;
    }
    if let Some(c) = &m.connection_info {
        let mut co =
            json!({"sessionState": c.session_state.as_i32(), "quality": c.quality.as_i32()});
        insert(&mut co, "sendPeriod", c.send_period_ms.map(|v| json!(v)));
        insert(
            &mut co,
            "receiveMultiplier",
            c.receive_multiplier.map(|v| json!(v)),
        );
        o["connectionInfo"] = co;
    }
    if let Some(i) = &m.ipo_data {
        let mut io = json!({});
        insert(&mut io, "jointPosition", values(&i.joint_position));
        insert(
            &mut io,
            "clientCommandMode",
            i.client_command_mode.map(|v| json!(v.as_i32())),
        );
        insert(
            &mut io,
            "overlayType",
            i.overlay_type.map(|v| json!(v.as_i32())),
        );
        insert(
            &mut io,
            "trackingPerformance",
            i.tracking_performance.map(|v| json!(v)),
        );
        o["ipoData"] = io;
    }
    if !m.requested_transformations.is_empty() {
        o["requestedTransformations"] =
            Value::Array(m.requested_transformations.iter().map(tf_json).collect());
    }
    if let Some(e) = &m.end_of_message_data {
        let mut eo = json!({});
        insert(&mut eo, "messageLength", e.message_length.map(|v| json!(v)));
        if let Some(c) = e.checksum {
            let mut cs = json!({});
            insert(&mut cs, "crc32", c.map(|v| json!(v)));
            eo["messageChecksum"] = cs;
        }
        o["endOfMessageData"] = eo;
    }
    o
}

fn cmd_json(m: &CommandMessage) -> Value {
    let h = &m.header;
    let mut o = json!({"header": {"messageIdentifier": h.message_identifier,
        "sequenceCounter": h.sequence_counter, "reflectedSequenceCounter": h.reflected_sequence_counter}});
    if let Some(c) = &m.command_data {
        let mut co = json!({});
        insert(&mut co, "jointPosition", values(&c.joint_position));
        insert(
            &mut co,
            "cartesianWrenchFeedForward",
            c.cartesian_wrench_feed_forward
                .as_ref()
                .map(|v| json!({"element": v})),
        );
        insert(&mut co, "jointTorque", values(&c.joint_torque));
        if !c.commanded_transformations.is_empty() {
            co["commandedTransformations"] =
                Value::Array(c.commanded_transformations.iter().map(tf_json).collect());
        }
        if !c.write_io_request.is_empty() {
            co["writeIORequest"] = Value::Array(c.write_io_request.iter().map(io_json).collect());
        }
        o["commandData"] = co;
    }
    o
}

/// Structural equality; numbers equal as f64 within 1e-15 relative (the
/// JSON holds shortest round-trip decimals; the byte checks are exact).
fn same(a: &Value, b: &Value, path: &str) -> Result<(), String> {
    match (a, b) {
        (Value::Object(x), Value::Object(y)) => {
            let mut kx: Vec<_> = x.keys().collect();
            let mut ky: Vec<_> = y.keys().collect();
            kx.sort();
            ky.sort();
            if kx != ky {
                return Err(format!("{path}: keys {kx:?} vs {ky:?}"));
            }
            for k in kx {
                same(&x[k], &y[k], &format!("{path}.{k}"))?;
            }
            Ok(())
        }
        (Value::Array(x), Value::Array(y)) => {
            if x.len() != y.len() {
                return Err(format!("{path}: length {} vs {}", x.len(), y.len()));
            }
            for (i, (p, q)) in x.iter().zip(y).enumerate() {
                same(p, q, &format!("{path}[{i}]"))?;
            }
            Ok(())
        }
        (Value::Number(x), Value::Number(y)) => {
            let (p, q) = (x.as_f64().unwrap(), y.as_f64().unwrap());
            if (p - q).abs() <= 1e-15 * p.abs().max(1.0) {
                Ok(())
            } else {
                Err(format!("{path}: {p} vs {q}"))
            }
        }
        _ if a == b => Ok(()),
        _ => Err(format!("{path}: {a} vs {b}")),
    }
}

thread_local! {
    /// The recording the current test body runs on, and whether it is the
    /// shared one.
    static CURRENT: RefCell<Option<(PathBuf, bool)>> = const { RefCell::new(None) };
}

/// The recordings to check: `$TIGHTPACK_FRI_FIXTURES` alone when set, else
/// the shared fixtures and the reference sessions recorded with the
/// official client in `tests/fixtures/fri-1.15-*` (see the README there).
fn recordings() -> Vec<(PathBuf, bool)> {
    if let Ok(p) = std::env::var("TIGHTPACK_FRI_FIXTURES") {
        return vec![(PathBuf::from(p), false)];
    }
    let mut out = vec![(common::fixture_dir(), true)];
    out.extend(common::reference_sessions().into_iter().map(|p| (p, false)));
    out
}

/// Run `f` once per recording.
fn each_recording(f: impl Fn()) {
    for (dir, shared) in recordings() {
        eprintln!("recording {}", dir.display());
        CURRENT.with(|c| *c.borrow_mut() = Some((dir, shared)));
        f();
    }
}

fn current() -> (PathBuf, bool) {
    CURRENT.with(|c| c.borrow().clone().expect("inside each_recording"))
}

fn index() -> Value {
    let text = std::fs::read_to_string(current().0.join("index.json")).expect("index.json");
    serde_json::from_str(&text).expect("index.json parses")
}

fn packet_bytes(file: &str) -> Vec<u8> {
    std::fs::read(current().0.join(file)).expect("fixture file")
}

fn packets() -> Vec<Value> {
    index()["packets"].as_array().expect("packets").clone()
}

/// The shared recording: its exact counts are asserted too.
fn shared_recording() -> bool {
    current().1
}

/// Whether the official client rejected this robot datagram.
fn rejected(p: &Value) -> bool {
    p["decoded"].is_null() || p["client_step"]["returned"] == json!(false)
}

#[test]
fn codec_decodes_every_fixture_packet_field_by_field() {
    each_recording(codec_decodes_every_fixture_packet_field_by_field_on);
}

fn codec_decodes_every_fixture_packet_field_by_field_on() {
    let mut robot = 0;
    let mut client = 0;
    for p in packets() {
        let bytes = packet_bytes(p["file"].as_str().unwrap());
        assert_eq!(bytes.len() as u64, p["size"].as_u64().unwrap());
        let dir = p["direction"].as_str().unwrap();
        if dir == "robot_to_client" && rejected(&p) {
            // malformed, wrong identifier or a required field missing
            let ok = MonitoringMessage::decode(&bytes)
                .map(|m| m.header.message_identifier == MONITORING_MESSAGE_ID)
                .unwrap_or(false);
            if ok && !p["decoded"].is_null() {
                // decodes, but the client rejects it (e.g. a bad joint count)
                robot += 1;
            }
            continue;
        }
        let ours = if dir == "robot_to_client" {
            let m = MonitoringMessage::decode(&bytes).unwrap_or_else(|e| panic!("{}: {e}", p["n"]));
            assert_eq!(m.header.message_identifier, MONITORING_MESSAGE_ID);
            robot += 1;
            mon_json(&m)
        } else {
            let m = CommandMessage::decode(&bytes).unwrap_or_else(|e| panic!("{}: {e}", p["n"]));
            assert_eq!(m.header.message_identifier, COMMAND_MESSAGE_ID);
            client += 1;
            cmd_json(&m)
        };
        same(&ours, &p["decoded"], "decoded").unwrap_or_else(|e| panic!("packet {}: {e}", p["n"]));
    }
    if shared_recording() {
        assert_eq!((robot, client), (244, 218));
    }
}

#[test]
fn codec_reencodes_every_fixture_packet_byte_for_byte() {
    each_recording(codec_reencodes_every_fixture_packet_byte_for_byte_on);
}

fn codec_reencodes_every_fixture_packet_byte_for_byte_on() {
    let mut canonical = 0;
    for p in packets() {
        let bytes = packet_bytes(p["file"].as_str().unwrap());
        if p["direction"] == "robot_to_client" {
            if rejected(&p) {
                continue;
            }
            let m = MonitoringMessage::decode(&bytes).unwrap();
            let re = m.encode();
            // the canonical form decodes to the same message
            assert_eq!(
                MonitoringMessage::decode(&re).unwrap(),
                m,
                "packet {}",
                p["n"]
            );
            if re == bytes {
                canonical += 1;
            } else {
                assert!(!shared_recording(), "packet {}", p["n"]);
            }
        } else {
            // every reply of the official client is canonical
            let re = CommandMessage::decode(&bytes).unwrap().encode();
            assert_eq!(re, bytes, "packet {}", p["n"]);
        }
    }
    println!("{canonical} robot datagrams re-encode to the same bytes");
}

fn run_fixtures(client: &mut FriClient<Probe>, check_probe: bool) -> (usize, usize) {
    let pk = packets();
    let by_n = |n: u64| {
        pk.iter()
            .find(|p| p["n"].as_u64() == Some(n))
            .expect("reply packet")
    };
    let (mut replies, mut silent) = (0, 0);
    // official reply counter minus ours, after the deliberate differences
    let mut seq_offset: i64 = 0;
    for p in pk.iter().filter(|p| p["direction"] == "robot_to_client") {
        let n = p["n"].as_u64().unwrap();
        let step = &p["client_step"];
        let bytes = packet_bytes(p["file"].as_str().unwrap());
        let out = client.step(&bytes);
        if let Some(why) = p.get("official_quirk") {
            // Deliberate difference: the official client answers from state
            // it had left over; this client rejects the datagram.
            assert!(
                out.reply.is_none()
                    && out
                        .events
                        .iter()
                        .any(|e| matches!(e, ClientEvent::Rejected(_))),
                "packet {n} ({why}): {:?}",
                out.events
            );
            if step["replied"].as_bool().unwrap_or(false) {
                seq_offset += 1;
            }
            silent += 1;
            continue;
        }
        if let Some(ex) = step.get("exception") {
            // The SDK application threw inside its callback (the probe reads
            // ipoData, whose getter throws when the message has none): the
            // official client sends nothing. This client has no exceptions:
            // the probe holds instead and the client replies with a
            // braking step.
            assert!(
                out.events
                    .iter()
                    .any(|e| matches!(e, ClientEvent::Held(HoldReason::Application(_)))),
                "packet {n} ({ex}): {:?}",
                out.events
            );
            if out.reply.is_some() {
                seq_offset -= 1;
                replies += 1;
            }
            continue;
        }
        if rejected(p) {
            assert!(
                out.reply.is_none(),
                "packet {n}: reply to a rejected datagram"
            );
            assert!(
                out.events
                    .iter()
                    .any(|e| matches!(e, ClientEvent::Rejected(_))),
                "packet {n}: accepted what the official client rejected: {:?}",
                out.events
            );
            silent += 1;
            continue;
        }
        // the deliberate difference: a safety stop in COMMANDING_ACTIVE
        let safety_stop = MonitoringMessage::decode(&bytes).is_ok_and(|m| {
            m.connection_info.map(|c| c.session_state) == Some(SessionState::CommandingActive)
                && m.robot_info
                    .and_then(|r| r.safety_state)
                    .is_some_and(|s| s != SafetyState::NormalOperation)
        });
        assert!(
            !out.events.iter().any(|e| match e {
                ClientEvent::Rejected(_) | ClientEvent::EnvelopeViolation(_) => true,
                ClientEvent::Held(HoldReason::SafetyStop(_)) => !safety_stop,
                ClientEvent::Held(_) => true,
                _ => false,
            }),
            "packet {n}: {:?}",
            out.events
        );
        let changes: Vec<Value> = out
            .events
            .iter()
            .filter_map(|e| match e {
                ClientEvent::StateChange(a, b) => Some(json!([a.as_i32(), b.as_i32()])),
                _ => None,
            })
            .collect();
        match step.get("state_change") {
            Some(sc) => assert_eq!(changes, vec![sc.clone()], "packet {n}"),
            None => assert!(changes.is_empty(), "packet {n}: {changes:?}"),
        }
        if check_probe {
            if let Some(k) = step.get("probe_k") {
                assert_eq!(client.app().k, k.as_u64().unwrap() + 1, "packet {n}");
            }
        }
        if step["replied"].as_bool().unwrap_or(false) {
            let ours = out.reply.unwrap_or_else(|| panic!("packet {n}: no reply"));
            if safety_stop {
                // the project's own behaviour: a braking reply, reported
                assert!(
                    out.events
                        .iter()
                        .any(|e| matches!(e, ClientEvent::Held(HoldReason::SafetyStop(_)))),
                    "packet {n}: {:?}",
                    out.events
                );
                CommandMessage::decode(&ours).unwrap();
                replies += 1;
                continue;
            }
            let want = by_n(step["reply"].as_u64().unwrap());
            let mut want_bytes = packet_bytes(want["file"].as_str().unwrap());
            if seq_offset != 0 {
                // the official counter moved on by the differences above
                let mut m = CommandMessage::decode(&want_bytes).unwrap();
                m.header.sequence_counter =
                    (i64::from(m.header.sequence_counter) - seq_offset).rem_euclid(1 << 32) as u32;
                want_bytes = m.encode();
            }
            let a = cmd_json(&CommandMessage::decode(&ours).unwrap());
            let b = cmd_json(&CommandMessage::decode(&want_bytes).unwrap());
            same(&a, &b, "reply").unwrap_or_else(|e| panic!("reply to {n}: {e}"));
            // The stricter check: our encoding is byte-identical.
            assert_eq!(ours, want_bytes, "reply to {n} bytes");
            replies += 1;
        } else {
            assert!(out.reply.is_none(), "packet {n}: unexpected reply");
            silent += 1;
        }
    }
    (replies, silent)
}

#[test]
fn client_replies_equal_the_official_client() {
    each_recording(client_replies_equal_the_official_client_on);
}

fn client_replies_equal_the_official_client_on() {
    let ix = index();
    let mut client = FriClient::new(
        Probe::from_index(&ix),
        wide_envelope(),
        ClientOptions::default(),
    );
    let (replies, silent) = run_fixtures(&mut client, true);
    let pk = packets();
    let replies_recorded = pk
        .iter()
        .filter(|p| p["direction"] == "client_to_robot")
        .count();
    // replies the official client sent and this one deliberately does not,
    // and the other way round
    let quirk_replies = pk
        .iter()
        .filter(|p| p.get("official_quirk").is_some() && p["client_step"]["replied"] == json!(true))
        .count();
    let extra = pk
        .iter()
        .filter(|p| p["client_step"].get("exception").is_some())
        .count();
    assert_eq!(replies, replies_recorded - quirk_replies + extra);
    assert_eq!(client.replies_sent(), replies as u64);
    if shared_recording() {
        assert_eq!((replies, silent), (218, 26));
        assert_eq!(client.app().command_calls, 110);
        assert_eq!(client.state(), SessionState::Idle);
    }
}

#[test]
fn probe_commands_match_the_trajectory_formula() {
    each_recording(probe_commands_match_the_trajectory_formula_on);
}

fn probe_commands_match_the_trajectory_formula_on() {
    // The COMMANDING_ACTIVE replies of the fixture equal the formula
    // evaluated here (the contract's 1e-12 rad), independently of the client.
    let ix = index();
    let probe = Probe::from_index(&ix);
    let pk = packets();
    let mut checked = 0;
    for p in pk.iter().filter(|p| p["direction"] == "robot_to_client") {
        let Some(k) = p["client_step"].get("probe_k") else {
            continue;
        };
        let m = MonitoringMessage::decode(&packet_bytes(p["file"].as_str().unwrap())).unwrap();
        let ipo: [f64; 7] = m
            .ipo_data
            .unwrap()
            .joint_position
            .unwrap()
            .try_into()
            .unwrap();
        let q = probe.trajectory(
            &ipo,
            k.as_u64().unwrap(),
            m.connection_info.unwrap().send_period_ms.unwrap(),
        );
        let Some(reply_n) = p["client_step"]["reply"].as_u64() else {
            continue; // the reply was dropped (receive multiplier)
        };
        let r = pk
            .iter()
            .find(|x| x["n"].as_u64() == Some(reply_n))
            .unwrap();
        let c = CommandMessage::decode(&packet_bytes(r["file"].as_str().unwrap())).unwrap();
        let got = c.command_data.unwrap().joint_position.unwrap();
        for i in 0..7 {
            assert!(
                (got[i] - q[i]).abs() <= 1e-12,
                "packet {}: joint {i}",
                p["n"]
            );
        }
        checked += 1;
    }
    if shared_recording() {
        assert_eq!(checked, 110);
    }
}

#[test]
fn default_envelope_refuses_the_probe_velocity_step() {
    each_recording(default_envelope_refuses_the_probe_velocity_step_on);
}

fn default_envelope_refuses_the_probe_velocity_step_on() {
    // The probe's sinusoid starts with a velocity step (0.39 rad/s on joint 1
    // within one 5 ms cycle = 78 rad/s²): the realistic envelope brakes
    // instead, so the reply to the second COMMANDING_ACTIVE packet differs.
    let ix = index();
    let env = SafetyEnvelope::new(EnvelopeConfig {
        workspace_min_m: [-5.0; 3],
        workspace_max_m: [5.0; 3],
        cartesian_speed_mps: 100.0,
        ..EnvelopeConfig::default_cell()
    })
    .unwrap();
    let mut client = FriClient::new(Probe::from_index(&ix), env, ClientOptions::default());
    let mut violations = 0;
    for p in packets()
        .iter()
        .filter(|p| p["direction"] == "robot_to_client")
    {
        let out = client.step(&packet_bytes(p["file"].as_str().unwrap()));
        violations += out
            .events
            .iter()
            .filter(|e| matches!(e, ClientEvent::EnvelopeViolation(_)))
            .count();
    }
    assert!(
        violations > 0,
        "the envelope must refuse the acceleration step"
    );
}
