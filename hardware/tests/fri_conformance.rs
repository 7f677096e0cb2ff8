//! FRI 1.15 conformance on synthetic datagrams, for the cases the shared
//! recording lacks: optional `monitorData`, counter differences modulo
//! 2^32 in both directions, and IO setters on a step whose reply is not
//! sent (receiveMultiplier > 1). The rules are those of the official client
//! as the fixtures' README states them (step counting, reply dropping), and
//! the client's documented additions (holding without joint data).

mod common;

use common::wide_envelope;
use tightpack_hardware::fri::client::{
    ClientEvent, ClientOptions, Command, FriClient, HoldReason, LbrApplication, StepContext,
};
use tightpack_hardware::fri::codec::{
    CommandMessage, ConnectionInfo, ConnectionQuality, DriveState, FriIoValue, IoDirection, IoType,
    IpoData, MessageHeader, MonitorData, MonitoringMessage, RobotInfo, SafetyState, SessionState,
    MONITORING_MESSAGE_ID,
};

const VALVE: &str = "Suction.VacuumOn";

fn q(x: f64) -> Vec<f64> {
    (0..7).map(|i| x + 0.01 * i as f64).collect()
}

/// A monitoring message in `state` with receive multiplier `rm`; joint
/// vectors `joints` (commanded = measured = ipo) or no `monitorData`.
fn msg(state: SessionState, rm: u32, seq: u32, reflected: u32, joints: Option<f64>) -> Vec<u8> {
    MonitoringMessage {
        header: MessageHeader {
            message_identifier: MONITORING_MESSAGE_ID,
            sequence_counter: seq,
            reflected_sequence_counter: reflected,
        },
        robot_info: Some(RobotInfo {
            number_of_joints: Some(7),
            safety_state: Some(SafetyState::NormalOperation),
            drive_state: vec![DriveState::Active; 7],
            ..RobotInfo::default()
        }),
        monitor_data: joints.map(|x| MonitorData {
            measured_joint_position: Some(q(x)),
            commanded_joint_position: Some(q(x)),
            read_io_request: vec![FriIoValue::boolean_output(VALVE, false)],
            ..MonitorData::default()
        }),
        connection_info: Some(ConnectionInfo {
            session_state: state,
            quality: ConnectionQuality::Excellent,
            send_period_ms: Some(5),
            receive_multiplier: Some(rm),
        }),
        ipo_data: joints.map(|x| IpoData {
            joint_position: Some(q(x)),
            ..IpoData::default()
        }),
        ..MonitoringMessage::default()
    }
    .encode()
}

/// Holds still and writes the valve on every COMMANDING_ACTIVE step,
/// recording what the setter returned.
#[derive(Default)]
struct Valve {
    io_results: Vec<Result<(), String>>,
    commands: usize,
}

impl LbrApplication for Valve {
    fn command(&mut self, ctx: &StepContext<'_>, cmd: &mut Command) {
        self.commands += 1;
        cmd.set_joint_position(&ctx.commanded);
        let on = self.commands % 2 == 1;
        self.io_results
            .push(cmd.set_boolean_io(VALVE, on).map_err(|e| e.to_string()));
    }
}

fn client() -> FriClient<Valve> {
    FriClient::new(Valve::default(), wide_envelope(), ClientOptions::default())
}

fn joints_of(reply: &[u8]) -> Vec<f64> {
    CommandMessage::decode(reply)
        .unwrap()
        .command_data
        .unwrap()
        .joint_position
        .unwrap()
}

#[test]
fn a_message_without_monitor_data_counts_and_echoes_the_last_joints() {
    use SessionState::MonitoringReady as M;
    // the very first message without monitorData: accepted, zeros echoed
    let mut c = client();
    let out = c.step(&msg(M, 1, 10, 0, None));
    assert!(
        out.events
            .iter()
            .all(|e| !matches!(e, ClientEvent::Rejected(_))),
        "{out:?}"
    );
    assert_eq!(joints_of(&out.reply.unwrap()), vec![0.0; 7]);
    // then one with joints, then one without: the last joints are echoed
    assert_eq!(
        joints_of(&c.step(&msg(M, 1, 11, 0, Some(0.3))).reply.unwrap()),
        q(0.3)
    );
    assert_eq!(
        joints_of(&c.step(&msg(M, 1, 12, 1, None)).reply.unwrap()),
        q(0.3)
    );
    // receiveMultiplier 2: the message without monitorData is a step like
    // any other, so the replies stay on every second message
    let mut c = client();
    let replied: Vec<bool> = [Some(0.1), None, Some(0.2), None, Some(0.4), Some(0.5)]
        .iter()
        .enumerate()
        .map(|(i, j)| c.step(&msg(M, 2, 100 + i as u32, 0, *j)).reply.is_some())
        .collect();
    assert_eq!(replied, [false, true, false, true, false, true]);
    // the official client rejects a joint vector with another count
    let mut bad = MonitoringMessage::decode(&msg(M, 1, 7, 0, Some(0.1))).unwrap();
    bad.monitor_data.as_mut().unwrap().measured_joint_position = Some(vec![0.0; 6]);
    let out = client().step(&bad.encode());
    assert!(out.reply.is_none());
    assert!(matches!(out.events[0], ClientEvent::Rejected(_)), "{out:?}");
}

#[test]
fn commanding_without_joint_data_holds_instead_of_commanding() {
    use SessionState::CommandingActive as A;
    let mut c = client();
    assert!(c.step(&msg(A, 1, 1, 0, Some(0.2))).reply.is_some());
    let out = c.step(&msg(A, 1, 2, 0, None));
    assert!(
        out.events
            .contains(&ClientEvent::Held(HoldReason::NoJointData)),
        "{out:?}"
    );
    // the brake stands still at the last command
    assert_eq!(joints_of(&out.reply.unwrap()), q(0.2));
    assert_eq!(c.app().commands, 1, "the application is not asked");
}

#[test]
fn the_link_lag_is_taken_modulo_2_32_in_both_directions() {
    use SessionState::CommandingActive as A;
    let lag_holds = |c: &mut FriClient<Valve>, seq: u32, reflected: u32| {
        c.step(&msg(A, 1, seq, reflected, Some(0.2)))
            .events
            .iter()
            .find_map(|e| match e {
                ClientEvent::Held(HoldReason::LinkLatency { lag }) => Some(*lag),
                _ => None,
            })
    };
    // a reflected counter one ahead of our last reply is no lag (it read
    // as 2^32 - 1 when the difference was taken unsigned)
    let mut c = client();
    assert_eq!(lag_holds(&mut c, 1, 0), None); // our reply 0 sent
    assert_eq!(lag_holds(&mut c, 2, 1), None); // reflects 1 while we sent 0
                                               // our last reply is 1; the robot reflects a counter from before a wrap
                                               // of its own: 1 - (2^32 - 2) = 3 modulo 2^32, not above the limit of 3
    assert_eq!(lag_holds(&mut c, 3, u32::MAX - 1), None);
    // our last reply is 2: 2 - (2^32 - 2) = 4 > 3 replies behind
    assert_eq!(lag_holds(&mut c, 4, u32::MAX - 1), Some(4));
    // the held step still replied (braking): our last reply is 3; a plain
    // lag of 3 behind reflected 0 is tolerated, 4 is not
    assert_eq!(lag_holds(&mut c, 5, 0), None);
    assert_eq!(lag_holds(&mut c, 6, 0), Some(4));
}

#[test]
fn io_setters_on_a_step_without_reply_are_accepted_and_dropped() {
    use SessionState::CommandingActive as A;
    let mut c = client();
    let mut replies = Vec::new();
    for i in 0..6u32 {
        if let Some(r) = c.step(&msg(A, 2, 50 + i, i / 2, Some(0.2))).reply {
            replies.push(CommandMessage::decode(&r).unwrap());
        }
    }
    assert_eq!(c.app().commands, 6, "every step asks the application");
    assert!(
        c.app().io_results.iter().all(|r| r.is_ok()),
        "{:?}",
        c.app().io_results
    );
    // three replies, each with only its own step's write: on (odd calls)
    // are dropped with the replies that were not sent, off goes out
    assert_eq!(replies.len(), 3);
    for r in &replies {
        let io = &r.command_data.as_ref().unwrap().write_io_request;
        assert_eq!(io.len(), 1, "{r:?}");
        assert_eq!(io[0].name, VALVE);
        assert_eq!(io[0].io_type, IoType::Boolean);
        assert_eq!(io[0].direction, IoDirection::Output);
        assert_eq!(io[0].digital_value, Some(0));
    }
}
