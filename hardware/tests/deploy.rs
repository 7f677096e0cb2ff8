//! `deploy` against the emulated cell: the scripted pipeline through the
//! whole hardware stack (IK, trajectories, envelope, FRI client on loopback
//! UDP, emulator arm driving the simulator, emulated cameras) packs the bin
//! like the pure simulation of the same seed; faults mid-transfer end the
//! run with a typed reason and a complete recording.

use tightpack_env::config::CellConfig;
use tightpack_env::record::read::read_file;
use tightpack_env::scenario::ScenarioConfig;
use tightpack_hardware::cell::VacuumLostPolicy;
use tightpack_hardware::deploy::{deploy_emulated, DeployConfig, DeployPolicy, DeployReport};
use tightpack_hardware::emulated::{FaultTrigger, InjectedFault, ScheduledFault};
use tightpack_scripted::eval::{run_episode, EvalConfig};
use tightpack_scripted::noise::NoiseLevel;
use tightpack_scripted::pipeline::PipelineVersion;

fn scenario(count: usize) -> ScenarioConfig {
    ScenarioConfig {
        count,
        ..ScenarioConfig::default()
    }
}

/// `config/cell-deploy.toml`: the default cell with both bins (and their
/// cameras) 6 cm further from the base. In the default cell the goal grid's
/// slot nearest to the base lies 0.425 m from the base axis and piles in
/// B_init reach to 0.39 m, inside the iiwa's top-down inner reach with the
/// joint margins (about 0.44 m), which the simulator's free-floating tool
/// ignores.
fn reachable_cell() -> CellConfig {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../config/cell-deploy.toml");
    let text = std::fs::read_to_string(path).expect("config/cell-deploy.toml");
    let (cell, hw) = tightpack_hardware::config::split_cell_toml(&text).expect("parses");
    assert_eq!(hw, tightpack_hardware::config::HardwareConfig::default());
    let mut d = CellConfig::default();
    d.init_bin.pose.xyz_m[0] = 0.56;
    d.init_camera.eye_m[0] = 0.61;
    d.init_camera.look_at_m[0] = 0.56;
    d.goal_bin.pose.xyz_m[0] = 0.56;
    d.goal_camera.eye_m[0] = 0.61;
    d.goal_camera.look_at_m[0] = 0.56;
    assert_eq!(cell, d, "only the bins and their cameras moved");
    cell
}

fn deploy(count: usize, seed: u64, version: PipelineVersion) -> DeployReport {
    let mut cfg = DeployConfig::new(DeployPolicy::Scripted(version), seed);
    cfg.cell = reachable_cell();
    cfg.scenario = scenario(count);
    cfg.emulate = true;
    deploy_emulated(&cfg).expect("deploy")
}

fn sim(
    count: usize,
    seed: u64,
    version: PipelineVersion,
) -> tightpack_scripted::eval::EpisodeResult {
    let mut cfg = EvalConfig::new(version, NoiseLevel::None, 1, seed);
    cfg.cell = reachable_cell();
    cfg.scenario = scenario(count);
    run_episode(&cfg, seed).expect("sim episode")
}

fn compare(count: usize, seed: u64) {
    let t0 = std::time::Instant::now();
    let s = sim(count, seed, PipelineVersion::V1);
    let t1 = t0.elapsed();
    let d = deploy(count, seed, PipelineVersion::V1);
    eprintln!(
        "sim: {:.1}s filled {}/{} vol {:.2}% transfers {} log {:?}",
        t1.as_secs_f64(),
        s.metrics.slots_filled,
        s.metrics.num_slots,
        s.metrics.volumetric_error_pct,
        s.metrics.objects_transferred,
        s.log
    );
    let e = &d.metrics.per_episode[0];
    eprintln!(
        "deploy: {:.1}s filled {}/{} vol {:.2}% transfers {} log {:?} info {:?}",
        (t0.elapsed() - t1).as_secs_f64(),
        e.metrics.slots_filled,
        e.metrics.num_slots,
        e.metrics.volumetric_error_pct,
        e.metrics.objects_transferred,
        e.log,
        d.deploy
    );
    assert!(d.deploy.fault.is_none(), "{:?}", d.deploy.fault);
    assert!(d.deploy.ground_truth_metrics);
    assert!(e.metrics.slots_filled + 1 >= s.metrics.slots_filled);
    assert!(e.metrics.objects_transferred + 1 >= s.metrics.objects_transferred);
    assert!(
        (e.metrics.volumetric_error_pct - s.metrics.volumetric_error_pct).abs() <= 12.0,
        "volumetric error {} vs {}",
        e.metrics.volumetric_error_pct,
        s.metrics.volumetric_error_pct
    );
}

/// Fast variant: two soap bars, seed 0 (a few seconds in the dev profile).
#[test]
fn deploy_v1_two_objects_matches_simulation() {
    compare(2, 0);
}

/// The acceptance run: the 3x3 soap grid (9 bars), seeds 1 to 4 (seed 0's
/// pile puts a bar out of the arm's reach: the deploy goes on past it and
/// fills 8 of 9 slots, the free simulated tool all 9).
#[test]
#[ignore = "slow: four full V1 bins through the emulated cell and in simulation (about two minutes in the dev profile)"]
fn deploy_v1_soap_grid_matches_simulation() {
    for seed in 1..=4 {
        compare(9, seed);
    }
}

fn temp_dir(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("tightpack-deploy-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// A fault injected 0.5 s after the first pick (the part is being lifted
/// towards the goal bin) ends the run with its typed reason, detected
/// within `max_delay` robot cycles of the injection, and a complete
/// recording that holds it.
fn fault_run(fault: InjectedFault, name: &str, kind: &str, max_delay: u64) {
    fault_run_with(fault, name, kind, max_delay, VacuumLostPolicy::ByPhase);
}

/// [`fault_run`] under the vacuum-loss rule `vacuum_lost`.
fn fault_run_with(
    fault: InjectedFault,
    name: &str,
    kind: &str,
    max_delay: u64,
    vacuum_lost: VacuumLostPolicy,
) {
    let dir = temp_dir(name);
    let mut cfg = DeployConfig::new(DeployPolicy::Scripted(PipelineVersion::V2), 1);
    cfg.scenario = scenario(1);
    cfg.emulate = true;
    cfg.record_dir = Some(dir.clone());
    cfg.hardware.vacuum_lost = vacuum_lost;
    cfg.faults = vec![ScheduledFault {
        fault,
        trigger: FaultTrigger::HeldFor(100),
    }];
    let r = deploy_emulated(&cfg).expect("deploy");
    let info = &r.deploy;
    eprintln!("{info:?}");
    assert_eq!(
        info.failure_reason.as_deref(),
        Some(&*format!("fault:{kind}"))
    );
    let f = info.fault.as_ref().expect("fault");
    assert_eq!(f.kind.name(), kind);
    let (t_inj, _) = info.injected[0];
    assert!(
        f.cycle >= t_inj && f.cycle <= t_inj + max_delay,
        "detected at {} after injection at {t_inj}",
        f.cycle
    );
    assert!(!info.completed);
    if kind == "vacuum_lost" {
        assert!(f.detail.contains("[carrying"), "{}", f.detail);
    }
    assert_eq!(r.metrics.per_episode[0].metrics.objects_transferred, 0);
    // the recording is complete and holds the fault, the log and the metrics
    let rec = read_file(info.recording.as_ref().expect("recording")).expect("readable");
    assert!(rec.finished, "recording finished");
    let faults = rec.json("/hardware/fault").unwrap();
    assert_eq!(faults.len(), 1);
    assert_eq!(faults[0].1["kind"], kind);
    assert_eq!(rec.json("/metrics").unwrap().len(), 1);
    assert_eq!(rec.json("/deploy/info").unwrap().len(), 1);
    assert!(rec.json("/hardware/state").unwrap().len() > 10);
    assert!(rec.topic("/tf").count() > 10);
    // the FRI cycle log ends after the fault: the arm was braked to rest
    let text = std::fs::read_to_string(info.fri_log.as_ref().unwrap()).unwrap();
    let stops = text
        .lines()
        .filter(|l| l.contains("\"stop\":") && !l.contains("\"stop\":null"))
        .count();
    assert_eq!(stops, 1, "one latched stop in the cycle log");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn safety_stop_mid_transfer_is_a_typed_failure_with_a_complete_recording() {
    // reported in the next message, braked in the reply to it
    fault_run(InjectedFault::SafetyStop, "safety", "safety_stop", 2);
}

#[test]
fn vacuum_lost_mid_transfer_is_a_typed_failure_with_a_complete_recording() {
    // the pressure rises in the next message; braked in the reply to it.
    // Under `vacuum_lost = "stop"`: 0.5 s after the pick the part is still
    // being lifted out of the init bin, where the default `"by_phase"` rule
    // leaves the loss to the pipeline (tested in
    // `a_vacuum_loss_inside_the_goal_bin_is_a_placement_outcome`)
    fault_run_with(
        InjectedFault::VacuumLost,
        "vacuum",
        "vacuum_lost",
        2,
        VacuumLostPolicy::Stop,
    );
}

#[test]
fn disconnect_mid_transfer_is_a_typed_failure_with_a_complete_recording() {
    // detected after the client's 10 silent cycles
    fault_run(
        InjectedFault::Disconnect,
        "disconnect",
        "connection_lost",
        12,
    );
}

/// With `vacuum_lost = "report"` a vacuum loss mid-transfer brakes the arm
/// (the fault is recorded) but the run goes on: the motion ends with
/// `lost_object`, the adapter re-arms, the pipeline picks the bar again.
#[test]
fn vacuum_loss_reported_as_lost_object_lets_the_run_go_on() {
    let mut cfg = DeployConfig::new(DeployPolicy::Scripted(PipelineVersion::V2), 1);
    cfg.scenario = scenario(1);
    cfg.emulate = true;
    cfg.hardware.vacuum_lost = tightpack_hardware::cell::VacuumLostPolicy::Report;
    cfg.faults = vec![ScheduledFault {
        fault: InjectedFault::VacuumLost,
        trigger: FaultTrigger::HeldFor(100),
    }];
    let r = deploy_emulated(&cfg).expect("deploy");
    let d = &r.deploy;
    eprintln!("{d:?} {:?}", r.metrics.per_episode[0].log);
    assert!(d.fault.is_none(), "{:?}", d.fault);
    assert_eq!(d.faults.len(), 1);
    assert_eq!(d.faults[0].kind.name(), "vacuum_lost");
    let log = &r.metrics.per_episode[0].log;
    assert!(log.stats.picks >= 2, "picked again: {log:?}");
    assert!(log.completed, "{log:?}");
    assert_eq!(r.metrics.per_episode[0].metrics.objects_transferred, 1);
}

/// The real-cell path end to end on loopback: `deploy_real` binds the FRI
/// client (its own thread), brings the robot up and arms, runs the policy
/// (no step budget here: the real-time motions would take minutes) and the
/// final observation, and reports the real cell's metrics (volumetric
/// error only, no ground truth). The robot is the emulator in real time.
#[test]
fn deploy_real_against_a_realtime_emulator() {
    use std::sync::atomic::{AtomicBool, Ordering};
    use std::sync::Arc;
    use tightpack_env::scenario::build_scenario;
    use tightpack_hardware::emulated::{home_joints, SimDepthSource};
    use tightpack_hardware::emulator::{EmulatorConfig, FriEmulator, UdpFriEmulator};
    use tightpack_hardware::fri::codec::SessionState;
    use tightpack_hardware::kinematics::IiwaModel;

    let port = 20_000 + (std::process::id() % 20_000) as u16;
    let client: std::net::SocketAddr = format!("127.0.0.1:{port}").parse().unwrap();
    let mut cfg = DeployConfig::new(DeployPolicy::Scripted(PipelineVersion::V1), 0);
    cfg.scenario = scenario(2);
    cfg.hardware.fri_bind = client.to_string();
    cfg.max_steps = Some(0);
    // A 20 ms period (the real cell's is 5 ms): the client thread shares the
    // machine with whatever else runs, and a few missed 5 ms deadlines on a
    // loaded machine make the emulator leave COMMANDING_ACTIVE, as the
    // controller would (a fresh-clone CI run beside a soak failed so).
    let period_ms = 20;
    cfg.hardware.send_period_ms = period_ms;
    cfg.hardware.receive_timeout_ms = 2 * period_ms;
    // the cameras see a simulated pile (nothing moves it: the robot is only
    // the emulator here)
    let sc = build_scenario(&cfg.cell, &cfg.scenario, 0).unwrap();
    let world = Arc::new(std::sync::Mutex::new(sc.world));
    let depth = SimDepthSource::new(world, 0, false, true).unwrap();
    let q0 = home_joints(
        &IiwaModel::iiwa14(),
        &tightpack_env::geom::Pose::identity(),
        &tightpack_env::geom::pose_xyz_rpy(cfg.cell.robot.home_xyz_m, [0.0; 3]),
    )
    .unwrap();
    let emu = FriEmulator::new(EmulatorConfig {
        initial_q: q0,
        send_period_ms: period_ms,
        ..EmulatorConfig::default()
    })
    .unwrap();
    let mut udp = UdpFriEmulator::bind(emu, "127.0.0.1:0".parse().unwrap(), client).unwrap();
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
    });
    let r = tightpack_hardware::deploy::deploy_real(&cfg, Box::new(depth));
    quit.store(true, Ordering::Relaxed);
    robot.join().unwrap();
    let r = r.expect("deploy_real");
    let d = &r.deploy;
    eprintln!("{d:?}");
    assert_eq!(d.mode, "real");
    assert!(!d.ground_truth_metrics);
    assert!(d.fault.is_none(), "{:?}", d.fault);
    assert_eq!(d.failure_reason.as_deref(), Some("step_budget"));
    assert!(d.motions >= 1, "the final move home ran");
    // the pile is still in the source bin: the goal bin is empty
    assert!(r.metrics.volumetric_error_pct > 95.0);
}

/// The default cell (`config/cell.toml`): the goal grid's slot nearest to
/// the base and part of B_init lie inside the arm's inner top-down reach.
/// The cell refuses those motions before anything moves
/// (`CellError::Unreachable`) and the pipeline goes on with the next
/// candidate or slot (counted as `unreachable`) instead of ending the run.
/// Measured, V1, 3x3 soap grid, seeds 0/1/2: 8, 6 and 8 of 9 slots (before:
/// 7, 3 and 2, each run ending at its second refusal as `cell_error`).
#[test]
fn default_cell_deploy_goes_on_past_unreachable_targets() {
    let mut total = 0;
    for (seed, min_filled) in [(0, 7), (1, 5), (2, 7)] {
        let mut cfg = DeployConfig::new(DeployPolicy::Scripted(PipelineVersion::V1), seed);
        cfg.scenario = scenario(9);
        cfg.emulate = true;
        let r = deploy_emulated(&cfg).expect("deploy");
        let e = &r.metrics.per_episode[0];
        eprintln!(
            "seed {seed}: filled {}/{} transfers {} log {:?} reason {:?}",
            e.metrics.slots_filled,
            e.metrics.num_slots,
            e.metrics.objects_transferred,
            e.log.stats.failures,
            r.deploy.failure_reason
        );
        assert!(r.deploy.fault.is_none(), "{:?}", r.deploy.fault);
        let f = &e.log.stats.failures;
        assert!(f.get("unreachable").copied().unwrap_or(0) >= 1, "{f:?}");
        assert!(!f.contains_key("cell_error"), "{f:?}");
        // the run ends because no reachable slot or object is left
        // (`unreachable`, `objects_out_of_reach`) or at the step budget,
        // never at a refusal
        assert!(
            matches!(
                r.deploy.failure_reason.as_deref(),
                Some("unreachable") | Some("objects_out_of_reach") | Some("step_budget")
            ),
            "{:?}",
            r.deploy.failure_reason
        );
        assert!(
            e.metrics.slots_filled >= min_filled,
            "seed {seed}: {} slots",
            e.metrics.slots_filled
        );
        total += e.metrics.slots_filled;
    }
    assert!(total >= 20, "{total} of 27 slots");
}

/// A vacuum loss is judged by phase (`vacuum_lost = "by_phase"`, the
/// default): on the deploy cell at low noise, seed 1's V1 run loses a bar
/// off the cup during a placement push inside the goal bin. That is a
/// placement outcome the pipeline handles, as in simulation: the run goes
/// on and fills every slot (under `"stop"` it ended with
/// `fault:vacuum_lost`). A loss while carrying over free space still stops
/// the cell (`vacuum_lost_mid_transfer_is_a_typed_failure_...` above, under
/// the same default).
#[test]
fn a_vacuum_loss_inside_the_goal_bin_is_a_placement_outcome() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../config/cell-deploy.toml");
    let cell = CellConfig::from_toml_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    let run = |policy| {
        let mut cfg = DeployConfig::new(DeployPolicy::Scripted(PipelineVersion::V1), 1);
        cfg.cell = cell.clone();
        cfg.noise = NoiseLevel::Low;
        cfg.emulate = true;
        cfg.hardware.vacuum_lost = policy;
        deploy_emulated(&cfg).expect("deploy")
    };
    use tightpack_hardware::cell::VacuumLostPolicy;
    assert_eq!(
        tightpack_hardware::config::HardwareConfig::default().vacuum_lost,
        VacuumLostPolicy::ByPhase
    );
    let r = run(VacuumLostPolicy::ByPhase);
    let d = &r.deploy;
    assert!(d.fault.is_none(), "{:?}", d.fault);
    let losses: Vec<_> = d
        .faults
        .iter()
        .filter(|f| f.kind.name() == "vacuum_lost")
        .collect();
    assert!(!losses.is_empty(), "{d:?}");
    assert!(
        losses.iter().all(|f| f.detail.contains("[in the goal bin")),
        "{losses:?}"
    );
    assert_eq!(r.metrics.slots_filled_rate, 1.0, "{d:?}");
    let stopped = run(VacuumLostPolicy::Stop);
    assert_eq!(
        stopped.deploy.failure_reason.as_deref(),
        Some("fault:vacuum_lost")
    );
}

/// The hardware cell has the paper's two cameras: a cell with an extra goal
/// bin is refused before anything is built, with the field named.
#[test]
fn deploy_refuses_a_cell_with_extra_goal_bins() {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../config/cell-two-goal-bins.toml"
    );
    let mut cfg = DeployConfig::new(DeployPolicy::Scripted(PipelineVersion::V1), 0);
    cfg.cell = CellConfig::from_file(path).expect("config/cell-two-goal-bins.toml");
    cfg.emulate = true;
    let Err(e) = deploy_emulated(&cfg) else {
        panic!("a cell with an extra goal bin was deployed")
    };
    assert!(e.to_string().contains("extra_goal_bins"), "{e}");
}
