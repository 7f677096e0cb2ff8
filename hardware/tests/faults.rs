//! Faults: packet loss, delay spikes, disconnect, safety stop, vacuum lost.
//! Each stop must be detected, brake in the reply to the very message in
//! which it is detected, be reported with its reason, and be in the
//! recording.
#![allow(clippy::needless_range_loop)]

mod common;

use common::{td, Rig};
use tightpack_hardware::emulator::{Faults, RobotEvent, IO_VALVE};
use tightpack_hardware::fri::client::{ClientEvent, HoldReason};
use tightpack_hardware::fri::codec::{SafetyState, SessionState as S};
use tightpack_hardware::kinematics::{pose_error, IiwaModel};
use tightpack_hardware::lifecycle::{AdapterConfig, Lifecycle, StopReason, StopRecord};

fn loss(p: f64) -> Faults {
    Faults {
        loss_to_client: p,
        loss_to_robot: p,
        stalls: Vec::new(),
    }
}

/// Start a long transfer (about 2.4 s) from home.
fn start_transfer(r: &mut Rig) {
    r.adapter
        .controller_mut()
        .unwrap()
        .move_cartesian(&[td(0.45, 0.3, 0.12), td(0.55, -0.2, 0.12)])
        .unwrap();
}

fn no_robot_refusals(r: &Rig) {
    for (t, e) in r.emu.events() {
        assert!(
            !matches!(e, RobotEvent::CommandRefused(_)),
            "tick {t}: {e:?}"
        );
    }
}

/// From the first reply at or after `tick` on, the commands the client sent
/// in COMMANDING_ACTIVE decelerate to rest: the joint speed never grows.
fn brakes_from(r: &Rig, tick: u64) {
    let ca: Vec<&(u64, S, Vec<f64>)> = r
        .sent
        .iter()
        .filter(|(t, s, _)| *t + 1 >= tick && *s == S::CommandingActive)
        .collect();
    let mut prev_speed = f64::INFINITY;
    for w in ca.windows(2) {
        let speed: f64 = (0..7)
            .map(|i| (w[1].2[i] - w[0].2[i]).powi(2))
            .sum::<f64>()
            .sqrt();
        assert!(
            speed <= prev_speed + 1e-12,
            "speed grew after the stop at tick {}",
            w[1].0
        );
        prev_speed = speed;
    }
}

fn stop_of(r: &Rig) -> StopRecord {
    let s = r
        .adapter
        .controller()
        .unwrap()
        .stop()
        .cloned()
        .expect("a stop was reported");
    eprintln!("stop at tick {}: {s:?}", r.emu.tick_count());
    s
}

/// The stop is in the recording, in the record of the message that
/// revealed it.
fn recorded(r: &Rig, stop: &StopRecord) {
    let log = r.adapter.controller().unwrap().log();
    let rec = log
        .iter()
        .find(|c| c.stop.is_some())
        .expect("stop recorded");
    assert_eq!(rec.stop.as_ref(), Some(&stop.reason));
    assert_eq!(Some(rec.robot_sequence), stop.robot_sequence);
    assert_eq!(rec.cycle, stop.cycle);
}

#[test]
fn five_percent_loss_completes_the_transfer() {
    let mut r = Rig::new(loss(0.05), 21, AdapterConfig::default());
    r.bring_up();
    start_transfer(&mut r);
    assert!(r.run_until(3000, |r| r.adapter.controller().unwrap().motion_done()));
    for _ in 0..5 {
        r.cycle();
    }
    assert!(
        r.adapter.controller().unwrap().stop().is_none(),
        "{:?}",
        r.adapter.controller().unwrap().stop()
    );
    let m = IiwaModel::iiwa14();
    let (dp, _) = pose_error(&m.fk_tool(&r.emu.joints()), &td(0.55, -0.2, 0.12));
    assert!(dp < 1e-6, "reached the goal ({dp} m)");
    no_robot_refusals(&r);
    let lost = r
        .events
        .iter()
        .filter(|(_, e)| matches!(e, ClientEvent::ConnectionLost))
        .count();
    assert_eq!(lost, 0);
}

#[test]
fn twenty_percent_loss_stops_with_a_reason() {
    let mut r = Rig::new(Faults::default(), 22, AdapterConfig::default());
    r.bring_up();
    start_transfer(&mut r);
    r.run_until(100, |_| false);
    r.emu.set_faults(loss(0.2)).unwrap();
    let t0 = r.emu.tick_count();
    assert!(r.run_until(2000, |r| r.adapter.controller().unwrap().stop().is_some()));
    let stop = stop_of(&r);
    assert!(
        matches!(
            stop.reason,
            StopReason::ClientHold(HoldReason::Quality(_))
                | StopReason::ClientHold(HoldReason::LinkLatency { .. })
                | StopReason::LeftCommanding(_)
        ),
        "{stop:?}"
    );
    assert_eq!(r.adapter.lifecycle(), Lifecycle::Inactive);
    let t_stop = r
        .events
        .iter()
        .find(|(t, e)| {
            *t >= t0
                && matches!(
                    e,
                    ClientEvent::Held(_) | ClientEvent::StateChange(S::CommandingActive, _)
                )
        })
        .map(|(t, _)| *t)
        .unwrap();
    brakes_from(&r, t_stop);
    recorded(&r, &stop);
    no_robot_refusals(&r);
}

#[test]
fn fifty_ms_delay_spike_mid_motion_brakes_and_reports() {
    // A 50 ms link stall (10 periods of 5 ms) in both directions.
    let start = 400;
    let faults = Faults {
        stalls: vec![(start, 10)],
        ..Faults::default()
    };
    let mut r = Rig::new(faults, 23, AdapterConfig::default());
    r.bring_up();
    assert!(r.emu.tick_count() < start - 50);
    start_transfer(&mut r);
    assert!(r.run_until(1000, |r| r.adapter.controller().unwrap().stop().is_some()));
    let stop = stop_of(&r);
    assert!(
        matches!(
            stop.reason,
            StopReason::ConnectionLost | StopReason::ClientHold(HoldReason::LinkLatency { .. })
        ),
        "{stop:?}"
    );
    r.run_until(200, |_| false);
    brakes_from(&r, start);
    no_robot_refusals(&r);
    assert!(!r.adapter.controller().unwrap().log().is_empty());
}

#[test]
fn disconnect_mid_motion_is_detected_after_the_timeout() {
    let mut r = Rig::new(Faults::default(), 24, AdapterConfig::default());
    r.bring_up();
    start_transfer(&mut r);
    r.run_until(150, |_| false);
    r.emu.disconnect();
    let t_cut = r.emu.tick_count();
    assert!(r.run_until(50, |r| r.adapter.controller().unwrap().stop().is_some()));
    let stop = stop_of(&r);
    assert_eq!(stop.reason, StopReason::ConnectionLost);
    // Detected at the 10th silent period (the client's timeout), reported once.
    let lost: Vec<u64> = r
        .events
        .iter()
        .filter(|(_, e)| matches!(e, ClientEvent::ConnectionLost))
        .map(|(t, _)| *t)
        .collect();
    assert_eq!(lost, vec![t_cut + 9]);
    assert_eq!(r.adapter.lifecycle(), Lifecycle::Inactive);
    assert!(r.adapter.arm().is_err(), "a latched stop blocks arming");
}

#[test]
fn safety_stop_mid_transfer_brakes_in_the_same_cycle() {
    let mut r = Rig::new(Faults::default(), 25, AdapterConfig::default());
    r.bring_up();
    r.emu.set_part_present(true);
    r.adapter
        .controller_mut()
        .unwrap()
        .set_suction(true)
        .unwrap();
    r.run_until(10, |_| false);
    assert!(r.adapter.controller().unwrap().vacuum_ok());
    start_transfer(&mut r);
    r.run_until(200, |_| false);
    r.emu.inject_safety_stop(SafetyState::SafetyStopLevel1);
    let t = r.emu.tick_count();
    r.cycle();
    // The very message carrying the safety state is answered with a brake.
    let held: Vec<&ClientEvent> = r
        .events
        .iter()
        .filter(|(tt, _)| *tt == t)
        .map(|(_, e)| e)
        .collect();
    assert!(
        held.contains(&&ClientEvent::Held(HoldReason::SafetyStop(
            SafetyState::SafetyStopLevel1
        ))),
        "{held:?}"
    );
    let stop = stop_of(&r);
    assert_eq!(
        stop.reason,
        StopReason::SafetyStop(SafetyState::SafetyStopLevel1)
    );
    r.run_until(20, |_| false);
    assert_ne!(r.emu.state(), S::CommandingActive);
    brakes_from(&r, t);
    recorded(&r, &stop);
    // The valve stays as it was: the part is not dropped by the stop.
    assert_eq!(r.emu.digital_io(IO_VALVE), Some(1));
}

#[test]
fn vacuum_lost_mid_transfer_brakes_in_the_same_cycle() {
    let mut r = Rig::new(Faults::default(), 26, AdapterConfig::default());
    r.bring_up();
    r.emu.set_part_present(true);
    r.adapter
        .controller_mut()
        .unwrap()
        .set_suction(true)
        .unwrap();
    r.run_until(10, |_| false);
    start_transfer(&mut r);
    r.run_until(200, |_| false);
    assert!(r.adapter.controller().unwrap().stop().is_none());
    r.emu.set_vacuum_lost(true);
    let t = r.emu.tick_count();
    r.cycle();
    let stop = stop_of(&r);
    assert!(
        matches!(stop.reason, StopReason::VacuumLost { pressure } if pressure > -0.5),
        "{stop:?}"
    );
    let held: Vec<&ClientEvent> = r
        .events
        .iter()
        .filter(|(tt, _)| *tt == t)
        .map(|(_, e)| e)
        .collect();
    assert!(
        held.iter()
            .any(|e| matches!(e, ClientEvent::Held(HoldReason::Application(_)))),
        "{held:?}"
    );
    r.run_until(100, |_| false);
    brakes_from(&r, t);
    recorded(&r, &stop);
    no_robot_refusals(&r);
}

#[test]
fn transfer_without_faults_completes() {
    let mut r = Rig::new(Faults::default(), 20, AdapterConfig::default());
    r.bring_up();
    start_transfer(&mut r);
    assert!(r.run_until(3000, |r| r.adapter.controller().unwrap().motion_done()));
    assert!(
        r.adapter.controller().unwrap().stop().is_none(),
        "{:?}",
        r.adapter.controller().unwrap().stop()
    );
}

#[test]
fn faulty_runs_are_deterministic_per_seed() {
    let run = |seed: u64| {
        let mut r = Rig::new(loss(0.05), seed, AdapterConfig::default());
        r.bring_up();
        start_transfer(&mut r);
        r.run_until(400, |_| false);
        (r.sent, r.emu.replies().to_vec())
    };
    let (a, ra) = run(31);
    let (b, rb) = run(31);
    assert_eq!(a, b);
    assert_eq!(ra, rb);
    let (c, _) = run(32);
    assert_ne!(a, c, "another seed loses other packets");
}
