//! The client and adapter against the emulator through every session state;
//! no command outside COMMANDING_ACTIVE; lifecycle rules; UDP on loopback.
#![allow(clippy::needless_range_loop)]

mod common;

use common::{home_q, td, Rig};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;
use tightpack_hardware::emulator::{EmulatorConfig, Faults, FriEmulator, UdpFriEmulator, IO_VALVE};
use tightpack_hardware::fri::client::{
    ClientEvent, ClientOptions, Command, FriClient, FriUdpClient, LbrApplication, StepContext,
};
use tightpack_hardware::fri::codec::SessionState as S;
use tightpack_hardware::kinematics::{pose_error, IiwaModel};
use tightpack_hardware::lifecycle::{Adapter, AdapterConfig, Lifecycle};
use tightpack_hardware::safety::{EnvelopeConfig, SafetyEnvelope};
use tightpack_hardware::HwError;

fn state_changes(r: &Rig) -> Vec<(S, S)> {
    r.events
        .iter()
        .filter_map(|(_, e)| match e {
            ClientEvent::StateChange(a, b) => Some((*a, *b)),
            _ => None,
        })
        .collect()
}

#[test]
fn every_state_in_order_and_commands_only_in_commanding_active() {
    let mut r = Rig::new(Faults::default(), 1, AdapterConfig::default());
    assert_eq!(r.adapter.lifecycle(), Lifecycle::Inactive);
    // IDLE: the robot sends, the client never answers.
    for _ in 0..5 {
        r.cycle();
    }
    assert!(r.sent.is_empty() && r.emu.replies().is_empty());
    r.bring_up();
    assert_eq!(r.adapter.lifecycle(), Lifecycle::Active);
    let target = td(0.45, 0.2, 0.15);
    let ctl = r.adapter.controller_mut().unwrap();
    let dur = ctl.move_cartesian(&[target]).unwrap();
    assert!(dur > 0.5);
    assert!(r.run_until(2000, |r| r.adapter.controller().unwrap().motion_done()));
    for _ in 0..5 {
        r.cycle();
    }
    let m = IiwaModel::iiwa14();
    let (dp, dr) = pose_error(&m.fk_tool(&r.emu.joints()), &target);
    assert!(
        dp < 1e-9 && dr < 1e-9,
        "arm reached the target: {dp} m {dr} rad"
    );
    r.adapter.disarm().unwrap();
    r.emu.end_motion();
    r.run_until(20, |_| false);
    r.emu.close_session();
    r.run_until(10, |_| false);
    assert_eq!(
        state_changes(&r),
        vec![
            (S::Idle, S::MonitoringWait),
            (S::MonitoringWait, S::MonitoringReady),
            (S::MonitoringReady, S::CommandingWait),
            (S::CommandingWait, S::CommandingActive),
            (S::CommandingActive, S::MonitoringReady),
            (S::MonitoringReady, S::Idle),
        ]
    );
    // Outside COMMANDING_ACTIVE every reply is the echo the state asks for.
    let mut in_ca_moving = 0;
    for rep in r.emu.replies() {
        match rep.answered_state {
            Some(S::CommandingActive) => in_ca_moving += usize::from(!rep.is_echo),
            Some(_) => assert!(rep.is_echo, "non-echo outside COMMANDING_ACTIVE: {rep:?}"),
            None => panic!("reply to an unknown message"),
        }
    }
    assert!(in_ca_moving > 100);
    assert!(r.adapter.controller().unwrap().stop().is_none());
    // The recording holds one record per answered message.
    assert_eq!(r.adapter.controller().unwrap().log().len(), r.sent.len());
}

#[test]
fn lifecycle_rules() {
    let mut a = Adapter::new();
    assert_eq!(a.lifecycle(), Lifecycle::Unconfigured);
    assert!(matches!(a.step(&[]), Err(HwError::Lifecycle { .. })));
    assert!(a.arm().is_err());
    let mut r = Rig::new(Faults::default(), 2, AdapterConfig::default());
    // Inactive: no motion, no valve, no arming outside COMMANDING_ACTIVE.
    assert!(matches!(
        r.adapter.controller_mut().unwrap().move_joints(&home_q()),
        Err(HwError::Lifecycle { .. })
    ));
    assert!(r
        .adapter
        .controller_mut()
        .unwrap()
        .set_suction(true)
        .is_err());
    r.emu.open_session();
    r.run_until(400, |r| r.emu.state() == S::MonitoringReady);
    assert!(r.adapter.arm().is_err(), "arming needs COMMANDING_ACTIVE");
    r.emu.start_motion();
    r.run_until(200, |r| r.emu.state() == S::CommandingActive);
    r.cycle();
    // Inactive in COMMANDING_ACTIVE stands still.
    let before = r.emu.joints();
    r.run_until(20, |_| false);
    assert_eq!(before, r.emu.joints());
    r.adapter.arm().unwrap();
    // A goal outside the envelope is refused before anything moves.
    let mut bad = home_q();
    bad[1] = 2.2;
    assert!(r
        .adapter
        .controller_mut()
        .unwrap()
        .move_joints(&bad)
        .is_err());
    // Suction valve through the registered boolean output.
    r.adapter
        .controller_mut()
        .unwrap()
        .set_suction(true)
        .unwrap();
    r.run_until(3, |_| false);
    assert_eq!(r.emu.digital_io(IO_VALVE), Some(1));
    // An operator stop latches; arming again needs clearing it first.
    r.adapter.stop("test").unwrap();
    assert_eq!(r.adapter.lifecycle(), Lifecycle::Inactive);
    assert!(r.adapter.arm().is_err());
    assert!(r.adapter.clear_stop().unwrap().is_some());
    r.adapter.arm().unwrap();
    assert!(Adapter::new()
        .configure(AdapterConfig {
            watchdog_cycles: 0,
            ..AdapterConfig::default()
        })
        .is_err());
}

#[test]
fn dry_run_plans_and_records_without_moving() {
    let mut r = Rig::new(
        Faults::default(),
        3,
        AdapterConfig {
            dry_run: true,
            ..AdapterConfig::default()
        },
    );
    r.bring_up();
    let start = r.emu.joints();
    r.adapter
        .controller_mut()
        .unwrap()
        .move_cartesian(&[td(0.55, -0.15, 0.2)])
        .unwrap();
    r.adapter
        .controller_mut()
        .unwrap()
        .set_suction(true)
        .unwrap();
    assert!(r.run_until(2000, |r| r.adapter.controller().unwrap().motion_done()));
    assert_eq!(r.emu.joints(), start);
    assert_eq!(r.emu.digital_io(IO_VALVE), Some(0));
    let ctl = r.adapter.controller().unwrap();
    assert_eq!(ctl.planned().len(), 1);
    assert!(ctl.planned()[0].len() > 100);
}

#[test]
fn watchdog_holds_when_setpoints_stop_arriving() {
    let cfg = AdapterConfig {
        watchdog_cycles: 8,
        ..AdapterConfig::default()
    };
    let mut r = Rig::new(Faults::default(), 4, cfg);
    r.bring_up();
    let ctl = r.adapter.controller_mut().unwrap();
    ctl.start_stream().unwrap();
    let mut q = home_q();
    for k in 1..=20 {
        q[0] += (f64::from(k) * 0.005 * 1.0) * 0.005; // 1 rad/s² ramp at 5 ms
        r.adapter
            .controller_mut()
            .unwrap()
            .push_setpoint(q)
            .unwrap();
        r.cycle();
    }
    let moved = r.emu.joints();
    // The robot applies a reply at its next tick: one setpoint behind.
    assert!(moved[0] - home_q()[0] > 0.0045 && moved[0] < q[0]);
    // The stream starves: the client brakes from the next cycle on, the
    // watchdog latches after 8 cycles.
    r.run_until(12, |_| false);
    let stop = r
        .adapter
        .controller()
        .unwrap()
        .stop()
        .expect("watchdog stop")
        .clone();
    assert_eq!(
        stop.reason,
        tightpack_hardware::lifecycle::StopReason::Watchdog { cycles: 8 }
    );
    // Braking from 0.1 rad/s at 90 % of 2.97 rad/s² takes under 0.4 mrad.
    assert!((r.emu.joints()[0] - moved[0]).abs() < 0.003, "braked");
    assert!(r.adapter.controller().unwrap().stop().is_some());
}

struct Ramp {
    k: u32,
}

impl LbrApplication for Ramp {
    fn command(&mut self, ctx: &StepContext<'_>, cmd: &mut Command) {
        let mut q = ctx.commanded;
        self.k += 1;
        // Accelerate gently to 0.1 rad/s on joint 7.
        let v = (f64::from(self.k) * 0.005 * 1.0).min(0.1);
        q[6] += v * ctx.command_period_s;
        cmd.set_joint_position(&q);
    }
}

#[test]
fn udp_loopback_session_through_every_state() {
    let env = SafetyEnvelope::new(EnvelopeConfig::default_cell()).unwrap();
    let client = FriClient::new(Ramp { k: 0 }, env, ClientOptions::default());
    let mut udp = FriUdpClient::bind("127.0.0.1:0".parse().unwrap(), client).unwrap();
    let client_addr = udp.local_addr().unwrap();
    let stop = Arc::new(AtomicBool::new(false));
    let stop2 = stop.clone();
    let th = std::thread::spawn(move || {
        let mut changes = Vec::new();
        while !stop2.load(Ordering::Relaxed) {
            if let Ok(Some(out)) = udp.poll(Duration::from_millis(5)) {
                for e in out.events {
                    if let ClientEvent::StateChange(a, b) = e {
                        changes.push((a, b));
                    }
                }
            }
        }
        changes
    });
    let emu = FriEmulator::new(EmulatorConfig {
        initial_q: home_q(),
        ..EmulatorConfig::default()
    })
    .unwrap();
    let mut robot = UdpFriEmulator::bind(emu, "127.0.0.1:0".parse().unwrap(), client_addr).unwrap();
    assert!(UdpFriEmulator::bind(
        FriEmulator::new(EmulatorConfig::default()).unwrap(),
        "0.0.0.0:0".parse().unwrap(),
        client_addr
    )
    .is_err());
    let wait = Duration::from_millis(200);
    robot.emulator_mut().open_session();
    for _ in 0..300 {
        robot.cycle(wait).unwrap();
        if robot.emulator().state() == S::MonitoringReady {
            break;
        }
    }
    assert_eq!(robot.emulator().state(), S::MonitoringReady);
    robot.emulator_mut().start_motion();
    for _ in 0..100 {
        robot.cycle(wait).unwrap();
    }
    assert_eq!(robot.emulator().state(), S::CommandingActive);
    let q7 = robot.emulator().joints()[6];
    assert!(q7 - home_q()[6] > 0.02, "the arm followed the ramp");
    robot.emulator_mut().end_motion();
    for _ in 0..5 {
        robot.cycle(wait).unwrap();
    }
    robot.emulator_mut().close_session();
    for _ in 0..5 {
        robot.cycle(wait).unwrap();
    }
    // IDLE messages get no reply: give the client thread time to read them.
    std::thread::sleep(Duration::from_millis(200));
    stop.store(true, Ordering::Relaxed);
    let changes = th.join().unwrap();
    assert_eq!(
        changes,
        vec![
            (S::Idle, S::MonitoringWait),
            (S::MonitoringWait, S::MonitoringReady),
            (S::MonitoringReady, S::CommandingWait),
            (S::CommandingWait, S::CommandingActive),
            (S::CommandingActive, S::MonitoringReady),
            (S::MonitoringReady, S::Idle),
        ]
    );
    for rep in robot.emulator().replies() {
        if rep.answered_state != Some(S::CommandingActive) {
            assert!(rep.is_echo, "non-echo outside COMMANDING_ACTIVE");
        }
    }
}

#[test]
fn udp_loopback_adapter_arms_and_moves() {
    let mut adapter = Adapter::new();
    adapter.configure(AdapterConfig::default()).unwrap();
    let mut udp = FriUdpClient::bind("127.0.0.1:0".parse().unwrap(), adapter).unwrap();
    let client_addr = udp.local_addr().unwrap();
    let stop = Arc::new(AtomicBool::new(false));
    let stop2 = stop.clone();
    let mut goal = home_q();
    goal[0] += 0.05;
    goal[6] -= 0.1;
    let th = std::thread::spawn(move || {
        let mut moved = false;
        while !stop2.load(Ordering::Relaxed) {
            udp.poll(Duration::from_millis(5)).unwrap();
            let a = udp.endpoint_mut();
            if !moved && a.fri().unwrap().state() == S::CommandingActive && a.arm().is_ok() {
                a.controller_mut().unwrap().move_joints(&goal).unwrap();
                moved = true;
            }
        }
        udp
    });
    let emu = FriEmulator::new(EmulatorConfig {
        initial_q: home_q(),
        ..EmulatorConfig::default()
    })
    .unwrap();
    let mut robot = UdpFriEmulator::bind(emu, "127.0.0.1:0".parse().unwrap(), client_addr).unwrap();
    robot.emulator_mut().open_session();
    robot.emulator_mut().start_motion();
    // Lock-step (each tick waits for its reply): robust on a loaded machine.
    for _ in 0..400 {
        robot.cycle(Duration::from_millis(200)).unwrap();
    }
    stop.store(true, Ordering::Relaxed);
    let udp = th.join().unwrap();
    let ctl = udp.endpoint().controller().unwrap();
    assert!(ctl.stop().is_none(), "{:?}", ctl.stop());
    assert!(ctl.motion_done());
    let q = robot.emulator().joints();
    for i in 0..7 {
        assert!((q[i] - goal[i]).abs() < 1e-12, "joint {i}");
    }
}

#[test]
fn receive_multiplier_three_commands_every_third_message() {
    let emu_cfg = EmulatorConfig {
        initial_q: home_q(),
        send_period_ms: 4,
        receive_multiplier: 3,
        ..EmulatorConfig::default()
    };
    let mut r = Rig::with_emulator(emu_cfg, AdapterConfig::default());
    r.bring_up();
    let mut goal = home_q();
    goal[1] += 0.1;
    goal[4] -= 0.2;
    let dur = r
        .adapter
        .controller_mut()
        .unwrap()
        .move_joints(&goal)
        .unwrap();
    let t0 = r.emu.tick_count();
    assert!(r.run_until(3000, |r| r.adapter.controller().unwrap().motion_done()));
    r.run_until(6, |_| false);
    assert!(
        r.adapter.controller().unwrap().stop().is_none(),
        "{:?}",
        r.adapter.controller().unwrap().stop()
    );
    let q = r.emu.joints();
    for i in 0..7 {
        assert!((q[i] - goal[i]).abs() < 1e-12, "joint {i}");
    }
    // The motion took its planned time at 12 ms per command, not a third of it.
    let ticks = (r.emu.tick_count() - t0) as f64;
    assert!(
        ticks * 0.004 >= dur,
        "{} s for a {dur} s plan",
        ticks * 0.004
    );
    // One reply per three messages.
    let replies = r.sent.len() as f64;
    let messages = r.adapter.controller().unwrap().log().len() as f64;
    assert!(
        (replies / messages - 1.0 / 3.0).abs() < 0.01,
        "{replies} / {messages}"
    );
}

struct Jumper;
impl LbrApplication for Jumper {
    fn command(&mut self, ctx: &StepContext<'_>, cmd: &mut Command) {
        let mut q = ctx.commanded;
        q[0] += 0.05; // 10 rad/s at 5 ms
        cmd.set_joint_position(&q);
    }
}

#[test]
fn emulator_refuses_commands_beyond_the_data_sheet() {
    // Without a realistic envelope (the fixtures' wide one), the robot side
    // catches the jump: the checks the fault tests rely on are live.
    let mut emu = FriEmulator::new(EmulatorConfig {
        initial_q: home_q(),
        ..EmulatorConfig::default()
    })
    .unwrap();
    let mut c = FriClient::new(Jumper, common::wide_envelope(), ClientOptions::default());
    emu.open_session();
    emu.start_motion();
    for _ in 0..200 {
        for d in emu.tick() {
            if let Some(r) = c.step(&d).reply {
                emu.deliver(&r);
            }
        }
    }
    assert!(emu.events().iter().any(|(_, e)| matches!(
        e,
        tightpack_hardware::emulator::RobotEvent::CommandRefused(_)
    )));
    assert_ne!(
        emu.safety_state(),
        tightpack_hardware::fri::codec::SafetyState::NormalOperation
    );
    assert_ne!(emu.state(), S::CommandingActive);
    let m = IiwaModel::iiwa14();
    let p = emu.tool_pose(&m).translation.vector;
    assert!(
        (p - td(0.5, 0.0, 0.35).translation.vector).norm() < 1e-9,
        "the refused jump did not move the arm"
    );
}

#[test]
fn realtime_pacing_keeps_the_send_period() {
    let client = FriClient::new(
        Ramp { k: 0 },
        SafetyEnvelope::new(EnvelopeConfig::default_cell()).unwrap(),
        ClientOptions::default(),
    );
    let mut udp = FriUdpClient::bind("127.0.0.1:0".parse().unwrap(), client).unwrap();
    let client_addr = udp.local_addr().unwrap();
    let stop = Arc::new(AtomicBool::new(false));
    let stop2 = stop.clone();
    let th = std::thread::spawn(move || {
        while !stop2.load(Ordering::Relaxed) {
            let _ = udp.poll(Duration::from_millis(5));
        }
    });
    let emu = FriEmulator::new(EmulatorConfig {
        initial_q: home_q(),
        ..EmulatorConfig::default()
    })
    .unwrap();
    let mut robot = UdpFriEmulator::bind(emu, "127.0.0.1:0".parse().unwrap(), client_addr).unwrap();
    robot.emulator_mut().open_session();
    let t0 = std::time::Instant::now();
    let mut replies = 0;
    for _ in 0..100 {
        replies += robot.cycle_realtime().unwrap();
    }
    let elapsed = t0.elapsed().as_secs_f64();
    stop.store(true, Ordering::Relaxed);
    th.join().unwrap();
    // 100 periods of 5 ms: never faster than real time; replies arrive
    // (some may be late on a loaded machine, so the bound is loose).
    assert!(elapsed >= 0.495, "{elapsed} s");
    assert!(replies > 30, "{replies} replies");
}
