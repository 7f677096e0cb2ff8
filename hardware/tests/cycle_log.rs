//! The compact FRI cycle log: it decodes to every cycle of the controller's
//! recording, state changes and stops exactly, joints and pressure to the
//! quantum, in a fraction of the full log's size; bad input is an error.

use tightpack_cell::{Cell, Waypoint};
use tightpack_env::config::CellConfig;
use tightpack_env::geom::pose_xyz_rpy;
use tightpack_env::scenario::{build_scenario, ScenarioConfig};
use tightpack_hardware::cell::link::RobotLink;
use tightpack_hardware::cell::HardwareCellOptions;
use tightpack_hardware::cycle_log::{
    decode, encode, JOINT_QUANTUM_RAD, PRESSURE_DEADBAND_BAR, PRESSURE_QUANTUM_BAR,
};
use tightpack_hardware::emulated::{emulated_cell, EmulationOptions};
use tightpack_hardware::fri::codec::SafetyState;
use tightpack_hardware::lifecycle::{AdapterConfig, CycleRecord};

/// A recording with motion, standing still, the valve, and a safety stop.
fn recording() -> Vec<CycleRecord> {
    let sc = build_scenario(&CellConfig::default(), &ScenarioConfig::default(), 3).unwrap();
    let (mut cell, _world) = emulated_cell(
        sc.world,
        AdapterConfig::default(),
        HardwareCellOptions::default(),
        &EmulationOptions::default(),
    )
    .unwrap();
    for p in [
        pose_xyz_rpy([0.5, 0.25, 0.25], [0.0, 0.0, 0.3]),
        pose_xyz_rpy([0.55, -0.2, 0.2], [0.0, 0.0, -0.4]),
    ] {
        cell.move_through(&[Waypoint::new(p, 0.2)]).unwrap();
        cell.hold(0.3).unwrap();
    }
    cell.suction(true).unwrap();
    cell.suction(false).unwrap();
    cell.link_mut()
        .robot_mut()
        .emulator_mut()
        .inject_safety_stop(SafetyState::SafetyStopLevel1);
    let p = pose_xyz_rpy([0.5, 0.0, 0.3], [0.0; 3]);
    assert!(cell.move_through(&[Waypoint::new(p, 0.2)]).is_err());
    cell.link()
        .read_adapter(|a| a.controller().unwrap().log().to_vec())
}

#[test]
fn compact_log_decodes_to_every_cycle() {
    let log = recording();
    let text = encode(&log).unwrap();
    let full: usize = log
        .iter()
        .map(|r| serde_json::to_string(r).unwrap().len() + 1)
        .sum();
    eprintln!(
        "{} records: compact {} bytes, full {full} bytes ({:.1}x)",
        log.len(),
        text.len(),
        full as f64 / text.len() as f64
    );
    assert!(log.len() > 500);
    assert!(text.len() * 8 <= full, "{} vs {full}", text.len());
    let dec = decode(&text).unwrap();
    assert_eq!(dec.len(), log.len());
    let jq = JOINT_QUANTUM_RAD / 2.0 + 1e-12;
    let pq = PRESSURE_DEADBAND_BAR + PRESSURE_QUANTUM_BAR / 2.0 + 1e-12;
    let mut stops = 0;
    for (r, d) in log.iter().zip(&dec) {
        assert_eq!(d.cycle, r.cycle);
        assert_eq!(d.robot_sequence, u64::from(r.robot_sequence));
        assert_eq!(d.state, serde_json::to_value(r.state).unwrap());
        assert_eq!(d.lifecycle, serde_json::to_value(r.lifecycle).unwrap());
        assert_eq!(d.stop, serde_json::to_value(&r.stop).unwrap());
        stops += r.stop.is_some() as usize;
        let tol = if d.keyframe { 0.0 } else { jq };
        for i in 0..7 {
            assert!(
                (d.measured[i] - r.measured[i]).abs() <= tol,
                "cycle {}",
                r.cycle
            );
        }
        assert_eq!(
            d.proposed.is_some(),
            r.proposed.is_some(),
            "cycle {}",
            r.cycle
        );
        if let (Some(a), Some(b)) = (d.proposed, r.proposed) {
            for i in 0..7 {
                assert!((a[i] - b[i]).abs() <= tol, "cycle {}", r.cycle);
            }
        }
        assert_eq!(d.pressure.is_some(), r.pressure.is_some());
        if let (Some(a), Some(b)) = (d.pressure, r.pressure) {
            assert!((a - b).abs() <= if d.keyframe { 0.0 } else { pq });
        }
    }
    assert_eq!(stops, 1, "the safety stop is in the log");
    // every state change is a keyframe with exact values
    for w in dec.windows(2) {
        if w[0].state != w[1].state || w[0].lifecycle != w[1].lifecycle {
            assert!(w[1].keyframe);
        }
    }
}

#[test]
fn bad_logs_are_errors_not_panics() {
    let log = recording();
    let text = encode(&log).unwrap();
    let mut lines: Vec<&str> = text.lines().collect();
    assert!(decode("").is_err());
    assert!(decode("{\"format\": \"other\"}\n").is_err());
    // a record dropped: the count no longer matches
    let last = lines.pop().unwrap();
    assert!(decode(&lines.join("\n")).is_err());
    lines.push(last);
    // a delta line before any keyframe
    let mut no_key = vec![lines[0]];
    no_key.extend(lines.iter().skip(1).filter(|l| !l.starts_with("{\"key\"")));
    assert!(decode(&no_key.join("\n")).is_err());
    let short = format!("{}\n{}\n[1,2,3]\n", lines[0], lines[1]);
    assert!(decode(&short).is_err());
    assert!(decode(&format!("{}\nnot json\n", lines[0])).is_err());
}
