//! The realtime rehearsal's cell (`hardware::realtime`): the FRI client and
//! the emulated robot on their own threads on the wall clock.
//!
//! These tests run at a 20 ms period (the real cell's is 5 ms) so that a
//! loaded CI machine does not miss deadlines; the committed rehearsal runs
//! at 5 ms (`bench/results/realtime-rehearsal-*`).

use tightpack_env::geom::Pose;
use tightpack_env::scenario::{build_scenario, ScenarioConfig};
use tightpack_hardware::config::HardwareConfig;
use tightpack_hardware::emulated::{EmulationOptions, SharedWorld};
use tightpack_hardware::emulator::Faults;
use tightpack_hardware::realtime::{
    realtime_emulated_cell, RealtimeEmulatedCell, RealtimeOptions, RealtimeStats,
};
use tightpack_scripted::cell::{Cell, Waypoint};

/// The send period (ms): `TIGHTPACK_RT_PERIOD_MS`, default 20.
fn period_ms() -> u32 {
    std::env::var("TIGHTPACK_RT_PERIOD_MS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(20)
}

/// The default cell with one bar, a realtime emulated cell at
/// `period_ms()` with `loss` per direction and `jitter_ms` of send jitter.
fn realtime_cell(loss: f64, jitter_ms: f64) -> (RealtimeEmulatedCell, SharedWorld) {
    let cell_cfg = tightpack_env::config::CellConfig::default();
    let sc = build_scenario(
        &cell_cfg,
        &ScenarioConfig {
            count: 1,
            ..ScenarioConfig::default()
        },
        3,
    )
    .unwrap();
    let hw = HardwareConfig {
        send_period_ms: period_ms(),
        receive_timeout_ms: 2 * period_ms(),
        ..HardwareConfig::default()
    };
    let (adapter, opts) = hw.adapter(sc.world.config(), false).unwrap();
    let emu = EmulationOptions {
        seed: 5,
        send_period_ms: period_ms(),
        faults: Faults {
            loss_to_client: loss,
            loss_to_robot: loss,
            stalls: Vec::new(),
        },
        ..EmulationOptions::default()
    };
    let rt = RealtimeOptions {
        jitter_ms,
        receive_timeout_ms: 2 * period_ms(),
    };
    realtime_emulated_cell(sc.world, adapter, opts, &emu, rt).unwrap()
}

/// A realtime emulated cell ([`realtime_cell`], 2 ms jitter) with `loss`
/// per direction; the tool goes `down_m` down and back up at 0.1 m/s, then
/// holds for `hold_s`. Returns the distance of the world's tool from the
/// bottom target when it got there, and the figures.
fn run(loss: f64, hold_s: f64, down_m: f64) -> (f64, RealtimeStats) {
    let (mut cell, world) = realtime_cell(loss, 2.0);
    let start = cell.tool_pose();
    let mut low: Pose = start;
    low.translation.z -= down_m;
    let out = cell.move_through(&[Waypoint::new(low, 0.1)]).unwrap();
    assert!(out.reached, "{out:?}");
    // the simulator's tool followed the arm (FK of the emulator's joints)
    let w = world.lock().unwrap().tool_pose();
    let err = (w.translation.vector - low.translation.vector).norm();
    cell.move_through(&[Waypoint::new(start, 0.1)]).unwrap();
    cell.hold(hold_s).unwrap();
    let stats = cell.link().stats();
    assert!(cell.fault().is_none(), "{:?}", cell.fault());
    (err, stats)
}

#[test]
fn a_realtime_cell_moves_the_world_and_answers_every_cycle() {
    let (err, s) = run(0.0, 0.5, 0.05);
    eprintln!("{s:?}");
    assert!(err < 5e-3, "the world's tool is {err} m from the target");
    assert_eq!(s.envelope_violations, 0);
    assert_eq!(s.controller_refusals, 0);
    assert_eq!(s.commanding_exits, 0);
    assert!(s.commanding_cycles > 50, "{}", s.commanding_cycles);
    // every datagram is answered; on a machine loaded by other tests a few
    // replies may miss their 20 ms period, never most of them
    assert!(
        s.replies as f64 >= 0.95 * s.cycles as f64 - 5.0,
        "{} replies in {} cycles",
        s.replies,
        s.cycles
    );
    assert!(
        s.missed_replies_commanding as f64 <= 0.05 * s.commanding_cycles as f64,
        "{s:?}"
    );
    let l = s.command_latency_ms;
    assert!(l.p50 > 0.0 && l.p50 <= l.p99 && l.p99 <= l.max, "{l:?}");
    assert!(l.p50 < f64::from(period_ms()), "{l:?}");
    assert!((s.period_ms - f64::from(period_ms())).abs() < 1e-9);
}

/// 5 % loss per direction: the controller misses about 1 - 0.95^2 = 9.75 %
/// of the receive groups (a lost monitoring datagram or a lost reply), the
/// connection stays usable (POOR, which ends commanding, is above 25 %).
#[test]
fn packet_loss_shows_as_missed_replies_and_the_session_goes_on() {
    let (err, s) = run(0.05, 4.0, 0.03);
    eprintln!("{s:?}");
    assert!(err < 5e-3, "the world's tool is {err} m from the target");
    assert_eq!(s.envelope_violations + s.controller_refusals, 0);
    assert_eq!(s.commanding_exits, 0);
    assert!(s.commanding_cycles >= 200, "{}", s.commanding_cycles);
    let frac = s.missed_replies_commanding as f64 / s.commanding_cycles as f64;
    assert!(
        (0.04..=0.18).contains(&frac),
        "missed {frac:.3} of the groups"
    );
    assert!((s.packet_loss - 0.05).abs() < 1e-12);
}

/// Motion after motion with no pause between them (as the pipeline moves):
/// each plan starts at the joints the robot last echoed, which on the wall
/// clock may still change for a cycle after the previous motion ended.
#[test]
fn back_to_back_motions_on_the_wall_clock() {
    let (mut cell, _world) = realtime_cell(0.0, 0.5);
    let start = cell.tool_pose();
    for k in 0..12 {
        let mut p: Pose = start;
        p.translation.x += if k % 2 == 0 { 0.02 } else { 0.0 };
        p.translation.z -= 0.01 * (k % 3) as f64;
        let out = cell
            .move_through(&[Waypoint::new(p, 0.2)])
            .unwrap_or_else(|e| panic!("motion {k}: {e}"));
        assert!(out.reached, "motion {k}: {out:?}");
    }
    let s = cell.link().stats();
    assert_eq!(s.envelope_violations + s.controller_refusals, 0, "{s:?}");
}
