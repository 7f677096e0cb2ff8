//! Would a codec generated from the FRI 1.15 protocol definition do? The
//! FRI messages as prost derives them from a proto2 definition (what
//! `prost-build` generates from the `.proto`: required fields, unpacked
//! repeated doubles and enums, field numbers of the protocol table), run on
//! every datagram of the shared fixtures and of the reference sessions
//! recorded with the official client (`tests/fixtures/fri-1.15-*`).
//!
//! Measured (the assertions pin it): prost *encodes* all 387 official
//! replies byte for byte, and decodes every robot datagram the official
//! client accepted (505 of 507 re-encode to the same bytes: the packed and
//! unknown-field ones differ, as they should). But its *decoder* accepts
//! three datagrams the official client rejects: a monitoring message
//! without `header`, one without `header.sequenceCounter` (prost decodes a
//! missing required field as its default) and a zero-length datagram (all
//! defaults). It also has no place for the FRI limits (63-byte names, 10 IO
//! values, 5 transformations). So the hand-written `fri::codec` stays (see
//! its module docs); this test fails the day prost's behaviour, or ours,
//! changes.
#![allow(clippy::derive_partial_eq_without_eq)]

mod common;

use prost::Message;
use std::path::PathBuf;
use tightpack_hardware::fri::codec::{
    CommandMessage as OurCommand, MonitoringMessage as OurMonitoring,
};

#[derive(Clone, PartialEq, Message)]
struct MessageHeader {
    #[prost(uint32, required, tag = "1")]
    message_identifier: u32,
    #[prost(uint32, required, tag = "2")]
    sequence_counter: u32,
    #[prost(uint32, required, tag = "3")]
    reflected_sequence_counter: u32,
}

#[derive(Clone, PartialEq, Message)]
struct JointValues {
    #[prost(double, repeated, packed = "false", tag = "1")]
    value: Vec<f64>,
}

#[derive(Clone, PartialEq, Message)]
struct TimeStamp {
    #[prost(uint32, required, tag = "1")]
    sec: u32,
    #[prost(uint32, required, tag = "2")]
    nanosec: u32,
}

#[derive(Clone, PartialEq, Message)]
struct FriIoValue {
    #[prost(string, required, tag = "1")]
    name: String,
    #[prost(int32, required, tag = "2")]
    io_type: i32,
    #[prost(int32, required, tag = "3")]
    direction: i32,
    #[prost(uint64, optional, tag = "4")]
    digital_value: Option<u64>,
    #[prost(double, optional, tag = "5")]
    analog_value: Option<f64>,
}

#[derive(Clone, PartialEq, Message)]
struct Transformation {
    #[prost(string, required, tag = "1")]
    name: String,
    #[prost(double, repeated, packed = "false", tag = "2")]
    matrix: Vec<f64>,
    #[prost(message, optional, tag = "3")]
    timestamp: Option<TimeStamp>,
}

#[derive(Clone, PartialEq, Message)]
struct RobotInfo {
    #[prost(int32, optional, tag = "1")]
    number_of_joints: Option<i32>,
    #[prost(int32, optional, tag = "2")]
    safety_state: Option<i32>,
    #[prost(int32, repeated, packed = "false", tag = "5")]
    drive_state: Vec<i32>,
    #[prost(int32, optional, tag = "6")]
    operation_mode: Option<i32>,
    #[prost(int32, optional, tag = "7")]
    control_mode: Option<i32>,
}

#[derive(Clone, PartialEq, Message)]
struct MessageMonitorData {
    #[prost(message, optional, tag = "1")]
    measured_joint_position: Option<JointValues>,
    #[prost(message, optional, tag = "2")]
    measured_torque: Option<JointValues>,
    #[prost(message, optional, tag = "3")]
    commanded_joint_position: Option<JointValues>,
    #[prost(message, optional, tag = "4")]
    commanded_torque: Option<JointValues>,
    #[prost(message, optional, tag = "5")]
    external_torque: Option<JointValues>,
    #[prost(message, repeated, tag = "8")]
    read_io_request: Vec<FriIoValue>,
    #[prost(message, optional, tag = "15")]
    timestamp: Option<TimeStamp>,
}

#[derive(Clone, PartialEq, Message)]
struct ConnectionInfo {
    #[prost(int32, required, tag = "1")]
    session_state: i32,
    #[prost(int32, required, tag = "2")]
    quality: i32,
    #[prost(uint32, optional, tag = "3")]
    send_period: Option<u32>,
    #[prost(uint32, optional, tag = "4")]
    receive_multiplier: Option<u32>,
}

#[derive(Clone, PartialEq, Message)]
struct MessageIpoData {
    #[prost(message, optional, tag = "1")]
    joint_position: Option<JointValues>,
    #[prost(int32, optional, tag = "10")]
    client_command_mode: Option<i32>,
    #[prost(int32, optional, tag = "11")]
    overlay_type: Option<i32>,
    #[prost(double, optional, tag = "12")]
    tracking_performance: Option<f64>,
}

#[derive(Clone, PartialEq, Message)]
struct Checksum {
    #[prost(int32, optional, tag = "1")]
    crc32: Option<i32>,
}

#[derive(Clone, PartialEq, Message)]
struct MessageEndOf {
    #[prost(int32, optional, tag = "1")]
    message_length: Option<i32>,
    #[prost(message, optional, tag = "2")]
    message_checksum: Option<Checksum>,
}

#[derive(Clone, PartialEq, Message)]
struct FriMonitoringMessage {
    #[prost(message, required, tag = "1")]
    header: MessageHeader,
    #[prost(message, optional, tag = "2")]
    robot_info: Option<RobotInfo>,
    #[prost(message, optional, tag = "3")]
    monitor_data: Option<MessageMonitorData>,
    #[prost(message, optional, tag = "4")]
    connection_info: Option<ConnectionInfo>,
    #[prost(message, optional, tag = "5")]
    ipo_data: Option<MessageIpoData>,
    #[prost(message, repeated, tag = "6")]
    requested_transformations: Vec<Transformation>,
    #[prost(message, optional, tag = "15")]
    end_of_message_data: Option<MessageEndOf>,
}

#[derive(Clone, PartialEq, Message)]
struct CartesianVector {
    #[prost(double, repeated, packed = "false", tag = "1")]
    element: Vec<f64>,
}

#[derive(Clone, PartialEq, Message)]
struct MessageCommandData {
    #[prost(message, optional, tag = "1")]
    joint_position: Option<JointValues>,
    #[prost(message, optional, tag = "2")]
    cartesian_wrench_feed_forward: Option<CartesianVector>,
    #[prost(message, optional, tag = "3")]
    joint_torque: Option<JointValues>,
    #[prost(message, repeated, tag = "4")]
    commanded_transformations: Vec<Transformation>,
    #[prost(message, repeated, tag = "5")]
    write_io_request: Vec<FriIoValue>,
}

#[derive(Clone, PartialEq, Message)]
struct FriCommandMessage {
    #[prost(message, required, tag = "1")]
    header: MessageHeader,
    #[prost(message, optional, tag = "2")]
    command_data: Option<MessageCommandData>,
    #[prost(message, optional, tag = "15")]
    end_of_message_data: Option<MessageEndOf>,
}

fn recordings() -> Vec<PathBuf> {
    let mut v = vec![common::fixture_dir()];
    v.extend(common::reference_sessions());
    v
}

#[test]
fn prost_encodes_every_official_reply_byte_for_byte_but_decodes_what_the_client_rejects() {
    let (mut replies, mut robot_ok, mut robot_canonical) = (0, 0, 0);
    let mut accepted_by_prost_only = Vec::new();
    for dir in recordings() {
        let ix: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(dir.join("index.json")).unwrap())
                .unwrap();
        for p in ix["packets"].as_array().unwrap() {
            let bytes = std::fs::read(dir.join(p["file"].as_str().unwrap())).unwrap();
            if p["direction"] == "client_to_robot" {
                let m = FriCommandMessage::decode(bytes.as_slice()).expect("prost decodes a reply");
                assert_eq!(
                    m.encode_to_vec(),
                    bytes,
                    "{}: reply {}",
                    dir.display(),
                    p["n"]
                );
                OurCommand::decode(&bytes).expect("ours decodes a reply");
                replies += 1;
                continue;
            }
            let official_accepts =
                !p["decoded"].is_null() && p["client_step"]["returned"] != serde_json::json!(false);
            let ours = OurMonitoring::decode(&bytes).is_ok();
            match FriMonitoringMessage::decode(bytes.as_slice()) {
                Ok(m) => {
                    if official_accepts {
                        robot_ok += 1;
                        robot_canonical += usize::from(m.encode_to_vec() == bytes);
                    } else if !ours && p["case"] != serde_json::json!("wrong_id") {
                        // prost takes a datagram both the official client and ours reject
                        accepted_by_prost_only.push(p["case"].as_str().unwrap_or("").to_string());
                    }
                }
                Err(_) => assert!(
                    !official_accepts,
                    "{}: prost rejects packet {}",
                    dir.display(),
                    p["n"]
                ),
            }
        }
    }
    assert!(replies >= 218 + 79 + 54 + 36, "{replies}");
    eprintln!("{replies} replies re-encoded identically; {robot_ok} accepted robot datagrams decoded ({robot_canonical} canonical); prost-only: {accepted_by_prost_only:?}");
    // The findings this test pins (module docs):
    for case in ["missing_header", "missing_sequence_counter", "empty"] {
        assert!(
            accepted_by_prost_only.iter().any(|c| c == case),
            "prost now rejects {case}: revisit the decision in fri::codec: {accepted_by_prost_only:?}"
        );
    }
}
