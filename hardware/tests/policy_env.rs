//! `PackPlace-v0` on the emulated cell ([`CellPlaceEnv`]): the observation
//! is the cell's camera resampled into the training camera, one step runs
//! the pipeline step through the hardware stack, and the episode is a pure
//! function of the seed and the actions.

use tightpack_env::camera::{DepthCamera, RenderOptions};
use tightpack_env::config::CellConfig;
use tightpack_env::geom::MASK_TOOL;
use tightpack_env::scenario::{build_scenario, ScenarioConfig};
use tightpack_hardware::deploy::{DeployConfig, DeployPolicy};
use tightpack_hardware::policy_env::CellPlaceEnv;
use tightpack_scripted::gym::batch::OwnedBuffers;
use tightpack_scripted::gym::common::{EnvOptions, Sensor};
use tightpack_scripted::gym::place;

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

fn run_episode(seed: u64) -> (Vec<StepLog>, String) {
    let opts = EnvOptions::from_json(r#"{"image_size": 40}"#).unwrap();
    let mut env = CellPlaceEnv::new(place::ID, opts, &config(seed, 2), None).unwrap();
    let spec = env.spec().clone();
    assert_eq!(spec.id, place::ID);
    let mut buf = OwnedBuffers::new(&spec, 1);
    let mut info = vec![0.0; spec.info_keys.len()];
    let mut log = Vec::new();
    // bad actions are refused before anything moves
    assert!(env.step(&[0.0; 5]).is_err());
    assert!(env.step(&[f32::NAN, 0.0, 0.0, 0.0, 0.0, 0.0]).is_err());
    while !env.ended() {
        env.write_obs(&mut buf.obs_views(&spec));
        // the goal camera sees the bin: most pixels have a return
        let depth = &buf.u8_fields[0];
        assert!(
            depth.iter().filter(|v| **v > 0).count() > depth.len() / 2,
            "depth image mostly empty"
        );
        assert!(buf.f32_fields[1].iter().all(|v| v.is_finite()));
        let mut a = vec![0.0f32; spec.action_dim()];
        assert!(env.baseline_action(&mut a));
        let r = env.step(&a).unwrap();
        env.write_info(&mut info);
        log.push((r.reward, r.terminated, r.truncated, info.clone()));
        assert!(log.len() <= spec.max_episode_steps as usize);
    }
    let rep = env.finish().unwrap();
    (log, serde_json::to_string(&rep.final_metrics).unwrap())
}

/// The scripted baseline of this action space (ADAPTIVEPUSH from the
/// cell's capture) through the emulated cell fills slots, every placement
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
