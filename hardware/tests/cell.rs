//! The HardwareCell over the emulated cell: bring-up, motions through IK and
//! the envelope driving the simulator's tool, suction through the FRI IO,
//! captures, lifecycle refusals, faults as typed errors.

use tightpack_cell::{CameraId, Cell, Waypoint};
use tightpack_env::config::CellConfig;
use tightpack_env::geom::pose_xyz_rpy;
use tightpack_env::scenario::{build_scenario, ScenarioConfig};
use tightpack_hardware::cell::HardwareCellOptions;
use tightpack_hardware::emulated::{emulated_cell, EmulationOptions};
use tightpack_hardware::lifecycle::AdapterConfig;

#[test]
fn emulated_cell_moves_the_simulator_tool() {
    let cell_cfg = CellConfig::default();
    let sc = build_scenario(&cell_cfg, &ScenarioConfig::default(), 3).unwrap();
    let t0 = std::time::Instant::now();
    let (mut cell, world) = emulated_cell(
        sc.world,
        AdapterConfig::default(),
        HardwareCellOptions::default(),
        &EmulationOptions::default(),
    )
    .unwrap();
    eprintln!(
        "bring-up {} cycles, {:?}",
        cell.elapsed_ticks(),
        t0.elapsed()
    );
    let home = cell.tool_pose();
    let wt = world.lock().unwrap().tool_pose();
    assert!((home.translation.vector - wt.translation.vector).norm() < 1e-6);
    let goal = pose_xyz_rpy([0.5, 0.25, 0.25], [0.0, 0.0, 0.3]);
    let out = cell.move_through(&[Waypoint::new(goal, 0.2)]).unwrap();
    eprintln!("{out:?} {:?}", t0.elapsed());
    assert!(out.reached);
    let wt = world.lock().unwrap().tool_pose();
    assert!(
        (wt.translation.vector - goal.translation.vector).norm() < 1e-6,
        "{wt:?}"
    );
    assert!(wt.rotation.angle_to(&goal.rotation) < 1e-6);
    let cap = cell.capture(CameraId::Init).unwrap();
    assert!(cap.cloud().points_m.len() > 1000);
}

use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;
use tightpack_cell::{CellError, FaultKind};
use tightpack_env::geom::Pose;
use tightpack_hardware::cell::depth::{DepthImage, DepthSource};
use tightpack_hardware::cell::link::{RealtimeLink, RobotLink};
use tightpack_hardware::cell::{fault_of, HardwareCell};
use tightpack_hardware::emulated::EmulatedCell;
use tightpack_hardware::emulator::{EmulatorConfig, FriEmulator, UdpFriEmulator};
use tightpack_hardware::fri::codec::SessionState;
use tightpack_hardware::lifecycle::{Adapter, StopReason, StopRecord};

fn cell_with(adapter: AdapterConfig) -> (EmulatedCell, tightpack_hardware::emulated::SharedWorld) {
    let sc = build_scenario(&CellConfig::default(), &ScenarioConfig::default(), 3).unwrap();
    emulated_cell(
        sc.world,
        adapter,
        HardwareCellOptions::default(),
        &EmulationOptions::default(),
    )
    .unwrap()
}

#[test]
fn dry_run_plans_and_records_but_nothing_moves_and_the_valve_stays_shut() {
    let cfg = AdapterConfig {
        dry_run: true,
        ..AdapterConfig::default()
    };
    let (mut cell, world) = cell_with(cfg);
    let home = cell.tool_pose();
    let goal = pose_xyz_rpy([0.5, 0.25, 0.25], [0.0, 0.0, 0.3]);
    let out = cell.move_through(&[Waypoint::new(goal, 0.2)]).unwrap();
    assert!(!out.reached);
    assert!(out.ticks > 100, "the planned duration passes");
    assert_eq!(cell.tool_pose(), home);
    assert_eq!(world.lock().unwrap().tool_pose(), home);
    assert!(!cell.suction(true).unwrap());
    let (planned, valve) = (
        cell.link()
            .read_adapter(|a| a.controller().unwrap().planned().len()),
        cell.link().robot().emulator().valve_open(),
    );
    assert_eq!(planned, 1);
    assert!(!valve);
}

#[test]
fn no_motion_unless_armed() {
    let (mut cell, world) = cell_with(AdapterConfig::default());
    cell.link_mut().with_adapter(|a| a.disarm()).unwrap();
    let home = cell.tool_pose();
    let goal = pose_xyz_rpy([0.5, 0.25, 0.25], [0.0; 3]);
    let e = cell.move_through(&[Waypoint::new(goal, 0.2)]).unwrap_err();
    assert!(
        matches!(e, CellError::Device(ref m) if m.contains("not armed")),
        "{e:?}"
    );
    assert!(matches!(cell.suction(true), Err(CellError::Device(_))));
    cell.hold(0.1).unwrap();
    let w = world.lock().unwrap().tool_pose();
    assert!((w.translation.vector - home.translation.vector).norm() < 1e-9);
    // read-only sensing still works
    assert!(cell.capture(CameraId::Goal).is_ok());
}

#[test]
fn out_of_reach_and_out_of_envelope_targets_are_refused_before_moving() {
    let (mut cell, world) = cell_with(AdapterConfig::default());
    let home = cell.tool_pose();
    for p in [
        pose_xyz_rpy([1.5, 0.0, 0.3], [0.0; 3]), // beyond the arm
        pose_xyz_rpy([0.5, 0.0, 0.9], [0.0; 3]), // above the workspace box
    ] {
        let e = cell.move_through(&[Waypoint::new(p, 0.2)]).unwrap_err();
        assert!(
            matches!(e, CellError::Unreachable(_) | CellError::Fault(_)),
            "{e:?}"
        );
        if let CellError::Fault(f) = &e {
            assert_eq!(f.kind, FaultKind::Envelope);
        }
        let w = world.lock().unwrap().tool_pose();
        assert!((w.translation.vector - home.translation.vector).norm() < 0.02);
        if matches!(e, CellError::Fault(_)) {
            break;
        }
    }
}

/// A motion is planned whole before any of it is commanded: with a
/// reachable first waypoint and an unreachable second one, the cell returns
/// `Unreachable` naming the waypoint, and nothing moved (no segment was
/// started, the tool and the simulator's tool are where they were). The
/// cell is not stopped: the next reachable motion runs.
#[test]
fn an_unreachable_waypoint_refuses_the_whole_motion_before_anything_moves() {
    let (mut cell, world) = cell_with(AdapterConfig::default());
    let home = cell.tool_pose();
    let planned0 = cell
        .link()
        .read_adapter(|a| a.controller().unwrap().planned().len());
    let near = pose_xyz_rpy([0.5, 0.2, 0.25], [0.0; 3]);
    let far = pose_xyz_rpy([1.3, 0.0, 0.25], [0.0; 3]); // beyond the arm
    let e = cell
        .move_through(&[Waypoint::new(near, 0.2), Waypoint::new(far, 0.2)])
        .unwrap_err();
    match &e {
        CellError::Unreachable(m) => assert!(m.contains("waypoint 2 of 2"), "{m}"),
        other => panic!("{other:?}"),
    }
    let planned1 = cell
        .link()
        .read_adapter(|a| a.controller().unwrap().planned().len());
    assert_eq!(planned1, planned0, "no segment was commanded");
    assert_eq!(cell.tool_pose(), home);
    let w = world.lock().unwrap().tool_pose();
    assert!((w.translation.vector - home.translation.vector).norm() < 1e-6);
    assert!(cell.fault().is_none());
    let out = cell.move_through(&[Waypoint::new(near, 0.2)]).unwrap();
    assert!(out.reached);
}

#[test]
fn starved_setpoint_stream_is_a_watchdog_fault() {
    let (mut cell, _) = cell_with(AdapterConfig::default());
    cell.link_mut()
        .with_adapter(|a| a.controller_mut().unwrap().start_stream())
        .unwrap();
    let e = cell.hold(0.5).unwrap_err();
    match e {
        CellError::Fault(f) => assert_eq!(f.kind, FaultKind::Watchdog),
        other => panic!("{other:?}"),
    }
    // latched: every command is refused with the same fault
    assert!(matches!(cell.suction(false), Err(CellError::Fault(_))));
    assert!(matches!(
        cell.move_through(&[Waypoint::new(cell.tool_pose(), 0.1)]),
        Err(CellError::Fault(_))
    ));
}

#[test]
fn every_stop_reason_maps_to_a_fault_kind() {
    use tightpack_hardware::fri::client::HoldReason;
    use tightpack_hardware::fri::codec::{ConnectionQuality, SafetyState};
    let cases = [
        (
            StopReason::SafetyStop(SafetyState::SafetyStopLevel1),
            FaultKind::SafetyStop,
        ),
        (StopReason::ConnectionLost, FaultKind::ConnectionLost),
        (
            StopReason::VacuumLost { pressure: -0.01 },
            FaultKind::VacuumLost,
        ),
        (
            StopReason::LeftCommanding(SessionState::MonitoringReady),
            FaultKind::LinkDegraded,
        ),
        (
            StopReason::ClientHold(HoldReason::Quality(ConnectionQuality::Poor)),
            FaultKind::LinkDegraded,
        ),
        (
            StopReason::ClientHold(HoldReason::SafetyStop(SafetyState::SafetyStopLevel2)),
            FaultKind::SafetyStop,
        ),
        (StopReason::Watchdog { cycles: 20 }, FaultKind::Watchdog),
        (StopReason::Operator("x".into()), FaultKind::Operator),
    ];
    for (r, k) in cases {
        let f = fault_of(&StopRecord {
            reason: r,
            cycle: 7,
            robot_sequence: Some(3),
        });
        assert_eq!(f.kind, k);
        assert_eq!(f.cycle, 7);
    }
}

#[test]
fn stop_latches_and_refuses_further_commands() {
    let (mut cell, _) = cell_with(AdapterConfig::default());
    cell.stop();
    let goal = pose_xyz_rpy([0.5, 0.1, 0.3], [0.0; 3]);
    assert_eq!(
        cell.move_through(&[Waypoint::new(goal, 0.2)]),
        Err(CellError::Stopped)
    );
    assert_eq!(cell.hold(0.1), Err(CellError::Stopped));
}

struct NoCamera;

impl DepthSource for NoCamera {
    fn grab(&mut self, camera: CameraId, _stamp_s: f64) -> Result<DepthImage, CellError> {
        Err(CellError::CameraUnavailable(camera))
    }
}

/// The real-robot path: the FRI client on its own thread (RealtimeLink)
/// against the emulator running in real time on loopback UDP.
#[test]
fn realtime_link_against_a_realtime_emulator() {
    use tightpack_hardware::kinematics::{pose_error, IiwaModel};
    let model = IiwaModel::iiwa14();
    let home = tightpack_hardware::emulated::home_joints(
        &model,
        &Pose::identity(),
        &pose_xyz_rpy([0.5, 0.0, 0.35], [0.0; 3]),
    )
    .unwrap();
    let mut adapter = Adapter::new();
    adapter.configure(AdapterConfig::default()).unwrap();
    let lo: SocketAddr = "127.0.0.1:0".parse().unwrap();
    // A 20 ms period (the real cell's is 5 ms): the two threads here share
    // the machine with whatever else runs, and a client thread that misses
    // a few 5 ms deadlines on a loaded machine makes the emulator drop
    // COMMANDING_ACTIVE, as the real controller would. The link's contract
    // does not depend on the period.
    let period_ms = 20;
    let link = RealtimeLink::start(
        lo,
        adapter,
        Duration::from_millis(2 * period_ms),
        Duration::from_secs(2),
    )
    .unwrap();
    let client = link.local_addr();
    let emu = FriEmulator::new(EmulatorConfig {
        initial_q: home,
        send_period_ms: period_ms as u32,
        ..EmulatorConfig::default()
    })
    .unwrap();
    let mut udp = UdpFriEmulator::bind(emu, lo, client).unwrap();
    let quit = Arc::new(AtomicBool::new(false));
    let q2 = quit.clone();
    let robot = std::thread::spawn(move || {
        let mut started = false;
        while !q2.load(Ordering::Relaxed) {
            let e = udp.emulator_mut();
            match e.state() {
                SessionState::Idle => e.open_session(),
                SessionState::MonitoringReady if !started => {
                    e.start_motion();
                    started = true;
                }
                _ => {}
            }
            udp.cycle_realtime().unwrap();
        }
        udp.emulator().joints()
    });
    let opts = HardwareCellOptions {
        tick_s: period_ms as f64 * 1e-3,
        ..HardwareCellOptions::default()
    };
    let mut cell = HardwareCell::new(link, NoCamera, opts).unwrap();
    cell.bring_up().unwrap();
    let goal = pose_xyz_rpy([0.5, 0.05, 0.3], [0.0, 0.0, 0.2]);
    let out = cell.move_through(&[Waypoint::new(goal, 0.2)]).unwrap();
    assert!(out.reached, "{out:?}");
    cell.hold(0.05).unwrap();
    assert!(cell.fault().is_none(), "{:?}", cell.fault());
    quit.store(true, Ordering::Relaxed);
    let q = robot.join().unwrap();
    let (dp, dr) = pose_error(&model.fk_tool(&q), &goal);
    assert!(dp < 1e-6 && dr < 1e-6, "{dp} m, {dr} rad");
    assert_eq!(
        cell.capture(CameraId::Init),
        Err(CellError::CameraUnavailable(CameraId::Init))
    );
}

/// `can_reach` plans without moving: a soap bar toppled towards the base
/// (the tool tilted 0.6 rad that way, tip 7 cm above the floor, 0.57 m out:
/// V1 deploy seed 1) needs the elbow within 3° of its limit and is refused;
/// the same topple away from the base, or a top-down pose, is reachable. A
/// list fails when one of its poses does.
#[test]
fn can_reach_refuses_a_tool_tilted_towards_the_base_near_the_inner_reach() {
    use nalgebra::{Unit, UnitQuaternion, Vector3};
    let (cell, _world) = cell_with(AdapterConfig::default());
    let (ticks, pose0) = (cell.elapsed_ticks(), cell.tool_pose());
    let tip = Vector3::new(0.4948, 0.2723, 0.0667);
    let radial = Vector3::new(tip.x, tip.y, 0.0).normalize();
    // turning about z x radial by +angle tilts the tool's z axis outwards
    let axis = Unit::new_normalize(Vector3::z().cross(&radial));
    let tilted =
        |angle: f64| Pose::from_parts(tip.into(), UnitQuaternion::from_axis_angle(&axis, angle));
    let top_down = pose_xyz_rpy([tip.x, tip.y, 0.15], [0.0; 3]);
    assert!(cell.can_reach(&[top_down]));
    assert!(cell.can_reach(&[top_down, tilted(0.6)]));
    assert!(!cell.can_reach(&[tilted(-0.6)]));
    assert!(!cell.can_reach(&[top_down, tilted(-0.6)]));
    assert!(cell.can_reach(&[]));
    // nothing moved
    assert_eq!(cell.elapsed_ticks(), ticks);
    assert_eq!(cell.tool_pose(), pose0);
}
