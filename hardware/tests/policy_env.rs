//! The primitive-level ids on the emulated cell ([`CellEnv`]): the
//! observation is the cell's cameras resampled into the training cameras,
//! one step runs the id's step through the hardware stack, and the episode
//! is a pure function of the seed and the actions. PackResidual's zero
//! residual is `--policy scripted-v1` on the same cell.

use tightpack_env::camera::{DepthCamera, RenderOptions};
use tightpack_env::config::CellConfig;
use tightpack_env::geom::MASK_TOOL;
use tightpack_env::scenario::{build_scenario, ScenarioConfig};
use tightpack_hardware::deploy::{deploy, DeployConfig, DeployPolicy};
use tightpack_hardware::policy_env::{CellEnv, PolicyDeployReport};
use tightpack_scripted::gym::batch::OwnedBuffers;
use tightpack_scripted::gym::observe::Sensor;
use tightpack_scripted::gym::options::EnvOptions;
use tightpack_scripted::gym::{motion, place, primitive, residual};
use tightpack_scripted::pipeline::PipelineVersion;

fn config(seed: u64, count: usize) -> DeployConfig {
    let mut cfg = DeployConfig::new(DeployPolicy::Sb3("test.zip".into()), seed);
    cfg.scenario = ScenarioConfig {
        count,
        ..ScenarioConfig::default()
    };
    cfg.emulate = true;
    cfg
}

/// A capture of the full-resolution camera resampled into the observation
/// sensor gives the image the sensor renders itself (no noise): the same
/// depth at most pixels, within two depth quanta at almost all (edges may
/// pick the neighbour surface).
#[test]
fn resampled_capture_matches_the_sensor_render() {
    let cell = CellConfig::default();
    let sc = build_scenario(&cell, &ScenarioConfig::default(), 2).unwrap();
    let mut boxes = Vec::new();
    sc.world.scene_boxes_into(&mut boxes);
    boxes.retain(|b| b.mask_id != MASK_TOOL);
    let cam = DepthCamera::new(&cell.goal_camera).unwrap();
    let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(0);
    // the sensor's own options: quantized depth, no noise
    let mut ro = RenderOptions::from_config(&cell.goal_camera);
    ro.noise = false;
    let frame = cam.render(&boxes, &ro, &mut rng, 0.0);
    let cloud = cam.point_cloud(&frame);
    let mut own = Sensor::new(&cell.goal_camera, 64, false).unwrap();
    own.capture(&boxes, &mut rng, 0.0);
    let mut from_cap = own.clone();
    from_cap.set_from_points(&cloud.points_m, 0.0);
    let (a, b) = (&own.frame().depth_m, &from_cap.frame().depth_m);
    let n = a.len();
    let within = |tol: f32| {
        a.iter()
            .zip(b)
            .filter(|(x, y)| (**x - **y).abs() <= tol)
            .count()
    };
    let (exact, close) = (within(1e-6), within(3.5e-3));
    eprintln!("{exact}/{n} pixels equal, {close}/{n} within 3.5 mm");
    // the capture's ray nearest to a sensor pixel's is up to half a source
    // pixel off it: on the tilted view of the floor that flips the depth
    // quantization by a step or two (about 1 mm each); object edges differ
    assert!(exact as f64 >= 0.65 * n as f64, "{exact}/{n}"); // measured 73 %
    assert!(close as f64 >= 0.98 * n as f64, "{close}/{n}"); // measured 99.8 %
    assert!(b.iter().all(|d| d.is_finite() && *d >= 0.0));
}

/// One step: reward, terminated, truncated, the info vector.
type StepLog = (f64, bool, bool, Vec<f64>);

/// One episode of `id` on the emulated cell of `cfg` with the id's
/// scripted baseline (from the cell's captures) as the policy.
fn run_id(id: &str, cfg: &DeployConfig) -> (Vec<StepLog>, PolicyDeployReport) {
    let opts = EnvOptions::from_json(r#"{"image_size": 40}"#).unwrap();
    let mut env = CellEnv::new(id, opts, cfg, None).unwrap();
    let spec = env.spec().clone();
    assert_eq!(spec.id, id);
    let channels = spec.obs[0].shape[0];
    let mut buf = OwnedBuffers::new(&spec, 1);
    let mut info = vec![0.0; spec.info_keys.len()];
    let mut log = Vec::new();
    // bad actions are refused before anything moves
    let n = spec.action_dim();
    assert!(env.step(&vec![0.0; n - 1]).is_err());
    let mut nan = vec![0.0f32; n];
    nan[0] = f32::NAN;
    assert!(env.step(&nan).is_err());
    while !env.ended() {
        env.write_obs(&mut buf.obs_views(&spec));
        // every camera sees its bin: most pixels of each channel have a return
        let depth = &buf.u8_fields[0];
        let px = depth.len() / channels;
        for c in depth.chunks(px) {
            assert!(
                c.iter().filter(|v| **v > 0).count() > px / 2,
                "{id}: a depth channel is mostly empty"
            );
        }
        assert!(buf.f32_fields[1].iter().all(|v| v.is_finite()));
        let mut a = vec![0.0f32; n];
        assert!(env.baseline_action(&mut a));
        let r = env.step(&a).unwrap();
        env.write_info(&mut info);
        log.push((r.reward, r.terminated, r.truncated, info.clone()));
        assert!(log.len() <= spec.max_episode_steps as usize);
    }
    assert!(env.step(&vec![0.0; n]).is_err(), "a step after the end");
    (log, env.finish().unwrap())
}

fn run_episode(seed: u64) -> (Vec<StepLog>, String) {
    let (log, rep) = run_id(place::ID, &config(seed, 2));
    (log, serde_json::to_string(&rep.final_metrics).unwrap())
}

/// The scripted baseline of this action space (the pipeline's own
/// placement decision) through the emulated cell fills slots, every placement
/// is the action's, and the same seed gives the same episode.
#[test]
fn place_env_on_the_emulated_cell_is_deterministic_and_places() {
    let (a, ma) = run_episode(0);
    let keys = place::spec(&EnvOptions::default(), &CellConfig::default()).info_keys;
    let at = |k: &str| keys.iter().position(|x| x == k).unwrap();
    let placed: f64 = a.iter().map(|s| s.3[at("placed")]).sum();
    let by_action: f64 = a.iter().map(|s| s.3[at("placed_by_action")]).sum();
    let last = &a.last().unwrap().3;
    eprintln!("{} steps, placed {placed}, last info {last:?}", a.len());
    assert!(placed >= 1.0, "nothing placed");
    assert_eq!(placed, by_action, "every placement is the action's");
    assert!(last[at("slots_filled")] >= 1.0);
    let (b, mb) = run_episode(0);
    assert_eq!(a, b, "same seed, same episode");
    assert_eq!(ma, mb);
}

/// One episode of `id`'s scripted action on the emulated cell of `cfg`, and
/// `tightpack deploy --policy <version>` on the same cell and seed: the same
/// commands reach the robot (cycles, motion segments), the same final state
/// (metrics, bit for bit) and the same pipeline counters. Returns the env's
/// step count, the pipeline's and whether the run completed.
fn assert_scripted_is_the_pipeline(
    id: &str,
    cfg: &DeployConfig,
    version: PipelineVersion,
) -> (usize, usize, bool) {
    let (log, rep) = run_id(id, cfg);
    let mut scripted = cfg.clone();
    scripted.policy = DeployPolicy::Scripted(version);
    let d = deploy(&scripted, None).unwrap();
    let ep = &d.metrics.per_episode[0];
    eprintln!(
        "{id}: {} steps; env: {:?}; scripted: {:?}, {} cycles",
        log.len(),
        rep.pipeline,
        ep.log.stats,
        d.deploy.cycles
    );
    assert!(ep.metrics.slots_filled >= 1, "{version:?} filled nothing");
    assert_eq!(
        serde_json::to_string(&rep.final_metrics).unwrap(),
        serde_json::to_string(&ep.metrics).unwrap()
    );
    let (a, b) = (&rep.pipeline, &ep.log.stats);
    assert_eq!(
        (a.transfers, a.picks, a.topples, a.corrections, a.drops),
        (b.transfers, b.picks, b.topples, b.corrections, b.drops)
    );
    assert_eq!(rep.deploy.cycles, d.deploy.cycles);
    assert_eq!(rep.deploy.motions, d.deploy.motions);
    assert_eq!(rep.deploy.completed, d.deploy.completed);
    assert_eq!(rep.deploy.failure_reason, d.deploy.failure_reason);
    (rep.steps as usize, ep.log.steps, d.deploy.completed)
}

/// `PackResidual-v0`'s zero residual on the emulated cell is `tightpack
/// deploy --policy scripted-v1` on the same cell and seed. Exact camera
/// depth (`camera_noise = false`): with the SR300 noise model the
/// observation captures draw from the emulated cameras' noise stream.
#[test]
fn zero_residual_on_the_emulated_cell_is_scripted_v1() {
    let mut cfg = config(0, 2);
    cfg.hardware.emulator.camera_noise = false;
    let (steps, pipeline_steps, completed) =
        assert_scripted_is_the_pipeline(residual::ID, &cfg, PipelineVersion::V1);
    // a completed scripted run takes one more step: the one that finds
    // every slot filled (the env ends as the last bar is placed)
    assert_eq!(steps + completed as usize, pipeline_steps);
}

/// `PackPlace-v0`'s scripted action on the emulated cell is `tightpack
/// deploy --policy v2` on the same cell and seed: its step boundary is V2's
/// placement decision and the scripted action is that decision. Observing
/// at the decision takes no capture of its own (the observation is the
/// pipeline's snapshot), so this holds with the SR300 noise model too.
#[test]
fn scripted_place_on_the_emulated_cell_is_scripted_v2() {
    let cfg = config(3, 3);
    let (steps, _, _) = assert_scripted_is_the_pipeline(place::ID, &cfg, PipelineVersion::V2);
    // one step per placement decision (three bars, none refused)
    assert_eq!(steps, 3);
}

/// `PackPrimitive-v1`'s scripted action on the emulated cell is `tightpack
/// deploy --policy v1` on the same cell and seed: its steps are V1's
/// decisions and the scripted action is each decision. Exact camera depth
/// (`camera_noise = false`): the reset's observation of both bins draws
/// from the emulated cameras' noise stream (the decisions' observations are
/// the pipeline's own captures).
#[test]
fn scripted_primitive_on_the_emulated_cell_is_scripted_v1() {
    let mut cfg = config(3, 3);
    cfg.hardware.emulator.camera_noise = false;
    let (steps, pipeline_steps, _) =
        assert_scripted_is_the_pipeline(primitive::ID, &cfg, PipelineVersion::V1);
    // a pick and a placement decision per bar at least
    assert!(
        steps >= 6 && steps >= pipeline_steps,
        "{steps} {pipeline_steps}"
    );
}

/// `PackPrimitive-v1` on the emulated cell with actions that are not the
/// pipeline's (the last candidate, ε at its largest, placements decoded
/// from the action): bars are still placed through the primitives, and the
/// same seed and actions give the same episode.
#[test]
fn primitive_env_on_the_emulated_cell_is_deterministic_and_places() {
    let cfg = config(0, 2);
    let keys = primitive::spec(&EnvOptions::default(), &CellConfig::default()).info_keys;
    let at = |k: &str| keys.iter().position(|x| x == k).unwrap();
    let run = || {
        let opts = EnvOptions::from_json(r#"{"image_size": 40}"#).unwrap();
        let mut env = CellEnv::new(primitive::ID, opts, &cfg, None).unwrap();
        let mut log = Vec::new();
        let mut info = vec![0.0; keys.len()];
        while !env.ended() {
            let mut a = [0.0f32; primitive::ACTION_LEN];
            assert!(env.baseline_action(&mut a));
            a[primitive::CANDIDATE] = 1.0;
            a[primitive::TOPPLE_EPS] = 1.0;
            a[primitive::PLACE_RANGE.start] += 0.01;
            let r = env.step(&a).unwrap();
            env.write_info(&mut info);
            log.push((r.reward, r.terminated, r.truncated, info.clone()));
        }
        (log, env.finish().unwrap())
    };
    let (a, ra) = run();
    let placed: f64 = a.iter().map(|s| s.3[at("placed")]).sum();
    eprintln!("{} steps, placed {placed}", a.len());
    assert!(placed >= 1.0, "nothing placed");
    assert!(a.iter().any(|s| s.3[at("own_decision")] == 0.0));
    assert_eq!(ra.pipeline.transfers as f64, placed);
    assert!(ra.final_metrics.slots_filled >= 1);
    assert!(ra.deploy.motions > 0 && ra.deploy.fault.is_none());
    let (b, rb) = run();
    assert_eq!(a, b, "same seed, same episode");
    assert_eq!(
        serde_json::to_string(&ra.final_metrics).unwrap(),
        serde_json::to_string(&rb.final_metrics).unwrap()
    );
    assert_eq!(ra.deploy.cycles, rb.deploy.cycles);
}

/// An id that cannot run on the cell is refused, naming the ones that can.
#[test]
fn an_unknown_env_is_refused_naming_the_deployable_ids() {
    let opts = EnvOptions::default();
    let err = CellEnv::new("tightpack/Nope-v0", opts, &config(0, 1), None)
        .err()
        .expect("refused")
        .to_string();
    for id in tightpack_hardware::policy_env::DEPLOYABLE_IDS {
        assert!(err.contains(id), "{err}");
    }
}

/// One `PackMotion-v0` episode on the emulated cell with a scripted velocity
/// sequence: down over B_init, then up and out until the cell refuses.
fn run_motion(seed: u64) -> Vec<StepLog> {
    let opts = EnvOptions::from_json(r#"{"image_size": 32, "max_episode_steps": 40}"#).unwrap();
    let mut env = CellEnv::new(motion::ID, opts, &config(seed, 2), None).unwrap();
    let spec = env.spec().clone();
    assert_eq!(spec.info_keys, motion::INFO_KEYS.map(String::from).to_vec());
    let at = |k: &str| spec.info_keys.iter().position(|x| x == k).unwrap();
    let mut buf = OwnedBuffers::new(&spec, 1);
    let mut info = vec![0.0; spec.info_keys.len()];
    assert!(env.step(&[0.0; 4]).is_err(), "a short action is refused");
    assert!(env.step(&[0.0, 0.0, f32::NAN, 0.0, 0.0]).is_err());
    let max_v = CellConfig::default().tool.max_speed_mps;
    let mut log = Vec::new();
    let mut reach = 0.0;
    let mut held = 0;
    for k in 0..40 {
        // down for 8 steps, then up and towards the base (out of the
        // arm's comfortable reach: the envelope / planner refuse)
        let a = if k < 8 {
            [0.0, 0.0, -0.5, 0.0, -1.0]
        } else {
            [-1.0, 0.0, 1.0, 0.0, -1.0]
        };
        env.write_obs(&mut buf.obs_views(&spec));
        let before = buf.f32_fields[1].clone();
        let r = env.step(&a).unwrap();
        env.write_info(&mut info);
        env.write_obs(&mut buf.obs_views(&spec));
        let p = &buf.f32_fields[1];
        assert!(p.iter().all(|v| v.is_finite()));
        if k < 8 {
            // proprio: the commanded velocity, and the tool moved by it
            assert!((p[7] as f64 + 0.5 * max_v).abs() < 1e-4, "vz {}", p[7]);
            assert!((p[2] - before[2]) as f64 + 0.05 * max_v < 2e-3);
            reach += info[at("reward/reach")];
        } else if p[5..8].iter().all(|v| *v == 0.0) {
            held += 1; // a refused step: held where it was
            assert!((p[2] - before[2]).abs() < 1e-3);
        }
        assert_eq!(info[at("reward/time")], motion::TIME_PENALTY);
        log.push((r.reward, r.terminated, r.truncated, info.clone()));
        if env.ended() {
            break;
        }
    }
    // the depth channels see the bins (the arm in view)
    let depth = &buf.u8_fields[0];
    for c in depth.chunks(depth.len() / 2) {
        assert!(c.iter().filter(|v| **v > 0).count() > c.len() / 2);
    }
    assert!(
        reach > 0.0,
        "going down towards the pile earns reach: {reach}"
    );
    assert!(held > 0, "the envelope refused nothing");
    let rep = env.finish().unwrap();
    assert!(rep.deploy.fault.is_none(), "{:?}", rep.deploy.fault);
    assert!(rep.deploy.motions > 8);
    log
}

/// `PackMotion-v0` deploys on the emulated cell: every velocity step is a
/// motion planned and checked through the cell's safety envelope, refused
/// steps hold, the observation is the cell's cameras (arm in view) and the
/// commanded velocity, and the episode is a pure function of the seed.
#[test]
fn motion_env_on_the_emulated_cell_runs_through_the_envelope() {
    let a = run_motion(4);
    let b = run_motion(4);
    assert_eq!(a, b, "same seed, same episode");
}

/// One sensor path: the first observation of a primitive-level id in
/// training (the simulated cell's `observe`, arm left out of the render) and
/// on the emulated cell (the arm moved home, the emulated SR300s) is the
/// same image with exact depth (pixel for pixel where the scene is the
/// same); both are the cell's capture resampled by the same `Sensor`.
#[test]
fn training_and_deployment_observe_the_same_image() {
    use tightpack_scripted::gym::registry::make_env;
    for (id, seed) in [(residual::ID, 5), (place::ID, 6)] {
        let mut cfg = config(seed, 3);
        cfg.hardware.emulator.camera_noise = false;
        let json = r#"{"image_size": 40, "camera_noise": false, "scenario": {"count": 3}}"#;
        let opts = EnvOptions::from_json(json).unwrap();
        let deployed = CellEnv::new(id, opts, &cfg, None).unwrap();
        let mut sim = make_env(id, json).unwrap();
        sim.reset(seed).unwrap();
        let spec = deployed.spec().clone();
        assert_eq!(&spec, sim.spec());
        let (mut a, mut b) = (OwnedBuffers::new(&spec, 1), OwnedBuffers::new(&spec, 1));
        deployed.write_obs(&mut a.obs_views(&spec));
        sim.write_obs(&mut b.obs_views(&spec));
        let (da, db) = (&a.u8_fields[0], &b.u8_fields[0]);
        assert!(da.iter().filter(|v| **v > 0).count() > da.len() / 2);
        // per channel (camera); the last is B_goal's
        let px = 40 * 40;
        let channels = da.len() / px;
        for c in 0..channels {
            let (ca, cb) = (&da[c * px..(c + 1) * px], &db[c * px..(c + 1) * px]);
            let differ = ca.iter().zip(cb).filter(|(x, y)| x != y).count();
            eprintln!("{id}: channel {c}: {differ} of {px} pixels differ");
            if c + 1 == channels {
                // the empty B_goal: nothing can move there
                assert_eq!(differ, 0, "{id}: B_goal's image differs");
            } else {
                // the emulated world runs physics while the arm goes home:
                // a bar of the pile may settle by a pixel's worth (measured:
                // 14 of 1600 pixels on seed 5, all on one bar's edge)
                assert!(
                    differ * 50 <= px,
                    "{id}: channel {c}: {differ} pixels differ"
                );
            }
        }
        // the task fields agree too (the same slots, nothing placed yet)
        for f in ["object_dims", "target_slot", "task"] {
            let i = spec.obs.iter().position(|x| x.name == f).unwrap();
            assert_eq!(a.f32_fields[i], b.f32_fields[i], "{id}: {f}");
        }
    }
}
