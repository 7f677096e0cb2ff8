//! The HardwareCell over the emulated cell: bring-up, motions through IK and
//! the envelope driving the simulator's tool, suction through the FRI IO,
//! captures, lifecycle refusals, faults as typed errors.

use tightpack_env::config::CellConfig;
use tightpack_env::geom::pose_xyz_rpy;
use tightpack_env::scenario::{build_scenario, ScenarioConfig};
use tightpack_hardware::cell::HardwareCellOptions;
use tightpack_hardware::emulated::{emulated_cell, EmulationOptions};
use tightpack_hardware::lifecycle::AdapterConfig;
use tightpack_scripted::cell::{CameraId, Cell, Waypoint};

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
    assert!(cap.cloud.points_m.len() > 1000);
}
