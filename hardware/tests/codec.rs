//! Codec contracts beyond the fixtures: round trips, packed input, unknown
//! fields, required fields, malformed input; client rules for rejected
//! datagrams and the receive multiplier.

mod common;

use common::wide_envelope;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tightpack_hardware::fri::client::{
    ClientEvent, ClientOptions, Command, FriClient, LbrApplication, StepContext,
};
use tightpack_hardware::fri::codec::*;

fn sample_monitoring(rng: &mut ChaCha8Rng) -> MonitoringMessage {
    let j = |rng: &mut ChaCha8Rng| {
        Some(
            (0..7)
                .map(|_| rng.random_range(-3.0..3.0))
                .collect::<Vec<f64>>(),
        )
    };
    MonitoringMessage {
        header: MessageHeader {
            message_identifier: MONITORING_MESSAGE_ID,
            sequence_counter: rng.random(),
            reflected_sequence_counter: rng.random(),
        },
        robot_info: Some(RobotInfo {
            number_of_joints: Some(7),
            safety_state: Some(SafetyState::SafetyStopLevel2),
            drive_state: vec![
                DriveState::Active,
                DriveState::Off,
                DriveState::Transitioning,
            ],
            operation_mode: Some(OperationMode::TestMode1),
            control_mode: Some(ControlMode::JointImpedanceControlMode),
        }),
        monitor_data: Some(MonitorData {
            measured_joint_position: j(rng),
            measured_torque: j(rng),
            commanded_joint_position: j(rng),
            commanded_torque: None,
            external_torque: j(rng),
            read_io_request: vec![
                FriIoValue::boolean_output("Suction.VacuumOn", true),
                FriIoValue {
                    name: "Vacuum.Pressure".into(),
                    io_type: IoType::Analog,
                    direction: IoDirection::Input,
                    digital_value: None,
                    analog_value: Some(-0.8),
                },
            ],
            timestamp: Some(TimeStamp {
                sec: rng.random(),
                nanosec: rng.random(),
            }),
        }),
        connection_info: Some(ConnectionInfo {
            session_state: SessionState::CommandingActive,
            quality: ConnectionQuality::Fair,
            send_period_ms: Some(4),
            receive_multiplier: None,
        }),
        ipo_data: Some(IpoData {
            joint_position: j(rng),
            client_command_mode: Some(ClientCommandMode::Torque),
            overlay_type: Some(OverlayType::Cartesian),
            tracking_performance: Some(0.5),
        }),
        requested_transformations: vec![Transformation {
            name: "T".into(),
            matrix: (0..12).map(f64::from).collect(),
            timestamp: None,
        }],
        end_of_message_data: Some(MessageEndOf {
            message_length: Some(-5),
            checksum: Some(Some(i32::MIN)),
        }),
    }
}

#[test]
fn round_trip_of_every_field() {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    for _ in 0..200 {
        let m = sample_monitoring(&mut rng);
        assert_eq!(MonitoringMessage::decode(&m.encode()).unwrap(), m);
        let c = CommandMessage {
            header: MessageHeader {
                message_identifier: COMMAND_MESSAGE_ID,
                sequence_counter: rng.random(),
                reflected_sequence_counter: rng.random(),
            },
            command_data: Some(CommandData {
                joint_position: Some(vec![rng.random(); 7]),
                cartesian_wrench_feed_forward: Some(vec![1.0; 6]),
                joint_torque: Some(vec![-2.0; 7]),
                commanded_transformations: vec![],
                write_io_request: vec![FriIoValue::boolean_output("A.B", false)],
            }),
            end_of_message_data: None,
        };
        assert_eq!(CommandMessage::decode(&c.encode()).unwrap(), c);
    }
}

#[test]
fn wire_details() {
    // Required zero fields are written; negative int32 is a 10-byte varint;
    // repeated doubles are one key per value.
    let c = CommandMessage {
        header: MessageHeader {
            message_identifier: COMMAND_MESSAGE_ID,
            sequence_counter: 0,
            reflected_sequence_counter: 4,
        },
        command_data: Some(CommandData {
            joint_position: Some(vec![0.1, 0.6]),
            ..CommandData::default()
        }),
        end_of_message_data: None,
    };
    let b = c.encode();
    assert_eq!(
        &b[..10],
        &[0x0a, 0x08, 0x08, 0x81, 0x80, 0x0d, 0x10, 0x00, 0x18, 0x04]
    );
    assert_eq!(&b[10..14], &[0x12, 0x14, 0x0a, 0x12]);
    assert_eq!(b[14], 0x09);
    assert_eq!(&b[15..23], &0.1f64.to_le_bytes());
    assert_eq!(b[23], 0x09);
    let e = MessageEndOf {
        message_length: Some(-1),
        checksum: None,
    };
    let m = CommandMessage {
        end_of_message_data: Some(e),
        ..c.clone()
    };
    let b = m.encode();
    let tail = &b[b.len() - 13..];
    assert_eq!(
        tail,
        &[0x7a, 0x0b, 0x08, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0x01]
    );
    assert_eq!(CommandMessage::decode(&b).unwrap(), m);
}

#[test]
fn packed_values_and_unknown_fields_are_accepted() {
    // header, then commandData { jointPosition (packed: 0a 10 <2 doubles>) }
    // followed by an unknown varint field 9 and an unknown fixed32 field 10.
    let mut b = vec![0x0a, 0x08, 0x08, 0x81, 0x80, 0x0d, 0x10, 0x01, 0x18, 0x02];
    let mut jp = vec![0x0a, 0x10];
    jp.extend_from_slice(&1.5f64.to_le_bytes());
    jp.extend_from_slice(&(-2.5f64).to_le_bytes());
    let mut cd = vec![0x0a, jp.len() as u8];
    cd.extend_from_slice(&jp);
    b.push(0x12);
    b.push(cd.len() as u8);
    b.extend_from_slice(&cd);
    b.extend_from_slice(&[0x48, 0x96, 0x01, 0x55, 1, 2, 3, 4]);
    let m = CommandMessage::decode(&b).unwrap();
    assert_eq!(
        m.command_data.unwrap().joint_position.unwrap(),
        vec![1.5, -2.5]
    );
    assert_eq!(m.header.sequence_counter, 1);
}

#[test]
fn malformed_input_is_an_error_never_a_panic() {
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let good = sample_monitoring(&mut rng).encode();
    // Every truncation fails or decodes; none panics. Truncating inside the
    // header always fails (it is required).
    for n in 0..good.len() {
        let r = MonitoringMessage::decode(&good[..n]);
        if n < 12 {
            assert!(r.is_err(), "prefix {n}");
        }
    }
    // Random garbage and bit flips.
    for _ in 0..20_000 {
        let mut b = good.clone();
        for _ in 0..rng.random_range(1..6) {
            let i = rng.random_range(0..b.len());
            b[i] = rng.random();
        }
        let _ = MonitoringMessage::decode(&b);
        let g: Vec<u8> = (0..rng.random_range(0..64)).map(|_| rng.random()).collect();
        let _ = CommandMessage::decode(&g);
    }
    // Missing required fields.
    assert!(MonitoringMessage::decode(&[]).is_err(), "no header");
    assert!(
        MonitoringMessage::decode(&[0x0a, 0x02, 0x08, 0x01]).is_err(),
        "header without counters"
    );
    let no_quality = [
        0x0a, 0x06, 0x08, 0x01, 0x10, 0x00, 0x18, 0x00, 0x22, 0x02, 0x08, 0x02,
    ];
    assert!(
        MonitoringMessage::decode(&no_quality).is_err(),
        "connectionInfo without quality"
    );
    // A name over 63 bytes.
    let mut m = sample_monitoring(&mut rng);
    m.monitor_data.as_mut().unwrap().read_io_request[0].name = "x".repeat(64);
    assert!(MonitoringMessage::decode(&m.encode()).is_err());
    // Too many IO values.
    let mut m = sample_monitoring(&mut rng);
    m.monitor_data.as_mut().unwrap().read_io_request =
        vec![FriIoValue::boolean_output("a", true); 11];
    assert!(MonitoringMessage::decode(&m.encode()).is_err());
    // An unknown enum value for a required field counts as absent.
    let bad_state = [
        0x0a, 0x06, 0x08, 0x01, 0x10, 0x00, 0x18, 0x00, 0x22, 0x04, 0x08, 0x07, 0x10, 0x02,
    ];
    assert!(MonitoringMessage::decode(&bad_state).is_err());
}

struct Echo;
impl LbrApplication for Echo {
    fn command(&mut self, _ctx: &StepContext<'_>, _cmd: &mut Command) {}
}

fn monitoring(state: SessionState, seq: u32, rm: Option<u32>, id: u32) -> Vec<u8> {
    MonitoringMessage {
        header: MessageHeader {
            message_identifier: id,
            sequence_counter: seq,
            reflected_sequence_counter: 0,
        },
        monitor_data: Some(MonitorData {
            measured_joint_position: Some(vec![0.1; 7]),
            commanded_joint_position: Some(vec![0.2; 7]),
            ..MonitorData::default()
        }),
        connection_info: Some(ConnectionInfo {
            session_state: state,
            quality: ConnectionQuality::Good,
            send_period_ms: Some(5),
            receive_multiplier: rm,
        }),
        ..MonitoringMessage::default()
    }
    .encode()
}

#[test]
fn client_drops_bad_datagrams_and_honours_the_receive_multiplier() {
    let mut c = FriClient::new(Echo, wide_envelope(), ClientOptions::default());
    // Wrong identifier and garbage: no reply, no state change, not counted.
    let out = c.step(&monitoring(
        SessionState::MonitoringWait,
        1,
        Some(1),
        COMMAND_MESSAGE_ID,
    ));
    assert!(out.reply.is_none() && matches!(out.events[..], [ClientEvent::Rejected(_)]));
    let out = c.step(&[0xff, 0xff]);
    assert!(out.reply.is_none() && matches!(out.events[..], [ClientEvent::Rejected(_)]));
    assert_eq!(c.state(), SessionState::Idle);
    // receiveMultiplier 3: replies at every third step, counters continue.
    let mut replied = Vec::new();
    for seq in 10..19 {
        let out = c.step(&monitoring(
            SessionState::MonitoringReady,
            seq,
            Some(3),
            MONITORING_MESSAGE_ID,
        ));
        if let Some(r) = out.reply {
            let m = CommandMessage::decode(&r).unwrap();
            assert_eq!(
                m.command_data.unwrap().joint_position.unwrap(),
                vec![0.2; 7]
            );
            replied.push((
                m.header.sequence_counter,
                m.header.reflected_sequence_counter,
            ));
        }
    }
    assert_eq!(replied, vec![(0, 12), (1, 15), (2, 18)]);
    // No receiveMultiplier counts as 0: every step replies.
    let out = c.step(&monitoring(
        SessionState::MonitoringReady,
        19,
        None,
        MONITORING_MESSAGE_ID,
    ));
    assert!(out.reply.is_some());
    // A message without connectionInfo counts as IDLE.
    let mut m = MonitoringMessage::decode(&monitoring(
        SessionState::MonitoringReady,
        20,
        None,
        MONITORING_MESSAGE_ID,
    ))
    .unwrap();
    m.connection_info = None;
    let out = c.step(&m.encode());
    assert!(out.reply.is_none());
    assert_eq!(
        out.events,
        vec![ClientEvent::StateChange(
            SessionState::MonitoringReady,
            SessionState::Idle
        )]
    );
}

/// Mutation fuzzing of the decoders and the client (issue 16's property
/// test): datagrams made from valid monitoring messages of every session
/// state by byte flips, insertions, deletions, truncation and splicing, plus
/// pure noise, go through `MonitoringMessage::decode`,
/// `CommandMessage::decode` and a `FriClient` that writes IO on every
/// step. None may panic; whatever decodes re-encodes to a canonical form
/// that decodes and re-encodes to the same bytes. `TIGHTPACK_FUZZ_CASES` sets the count (default 20,000 in
/// the suite; the committed long run used 1,000,000, NOTES.md).
#[test]
fn mutated_datagrams_never_panic_the_codec_or_the_client() {
    let cases: usize = std::env::var("TIGHTPACK_FUZZ_CASES")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(20_000);
    struct Writer;
    impl LbrApplication for Writer {
        fn command(&mut self, ctx: &StepContext<'_>, cmd: &mut Command) {
            cmd.set_joint_position(&ctx.commanded);
            let _ = cmd.set_boolean_io("Suction.VacuumOn", true);
            let _ = cmd.set_analog_io("Vacuum.Pressure", f64::NAN);
        }
    }
    let mut rng = ChaCha8Rng::seed_from_u64(2026);
    let mut client = FriClient::new(Writer, wide_envelope(), ClientOptions::default());
    let states = [
        SessionState::Idle,
        SessionState::MonitoringWait,
        SessionState::MonitoringReady,
        SessionState::CommandingWait,
        SessionState::CommandingActive,
    ];
    let seeds: Vec<Vec<u8>> = (0..32)
        .map(|i| {
            let mut m = sample_monitoring(&mut rng);
            if let Some(c) = m.connection_info.as_mut() {
                c.session_state = states[i % states.len()];
            }
            m.encode()
        })
        .collect();
    let (mut decoded, mut replies) = (0usize, 0usize);
    for k in 0..cases {
        let base = &seeds[rng.random_range(0..seeds.len())];
        let mut b = base.clone();
        match k % 6 {
            0 => {
                for _ in 0..rng.random_range(1..8) {
                    let i = rng.random_range(0..b.len());
                    b[i] ^= 1 << rng.random_range(0..8);
                }
            }
            1 => {
                let i = rng.random_range(0..=b.len());
                let extra: Vec<u8> = (0..rng.random_range(1..12)).map(|_| rng.random()).collect();
                b.splice(i..i, extra);
            }
            2 => {
                let i = rng.random_range(0..b.len());
                let j = (i + rng.random_range(1..16)).min(b.len());
                b.drain(i..j);
            }
            3 => b.truncate(rng.random_range(0..b.len())),
            4 => {
                let other = &seeds[rng.random_range(0..seeds.len())];
                let (i, j) = (
                    rng.random_range(0..b.len()),
                    rng.random_range(0..other.len()),
                );
                b.truncate(i);
                b.extend_from_slice(&other[j..]);
            }
            _ => {
                b = (0..rng.random_range(0..200))
                    .map(|_| rng.random())
                    .collect();
            }
        }
        // (compared as canonical bytes: a flipped bit may make a NaN)
        if let Ok(m) = MonitoringMessage::decode(&b) {
            decoded += 1;
            let e = m.encode();
            assert_eq!(
                MonitoringMessage::decode(&e).unwrap().encode(),
                e,
                "case {k}"
            );
        }
        if let Ok(c) = CommandMessage::decode(&b) {
            let e = c.encode();
            assert_eq!(CommandMessage::decode(&e).unwrap().encode(), e, "case {k}");
        }
        if client.step(&b).reply.is_some() {
            replies += 1;
        }
    }
    eprintln!("{cases} mutated datagrams: {decoded} decoded, {replies} replies, no panic");
    // about 9 % still decode (the client paths run on them)
    assert!(decoded > cases / 20, "{decoded} of {cases}");
    assert!(replies > 0);
}
