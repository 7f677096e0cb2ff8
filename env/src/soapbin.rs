//! The soap-bin reference benchmark (`shared/scenes/soap-bin.md`), built
//! exactly to its specification on [`SimWorld`], printing the figures S, A,
//! B, C, D as JSON with the specification's key names.
//!
//! `cargo run --release -p tightpack-env --bin soapbin [-- --quick]` prints
//! [`figures_json`]; `tightpack bench` calls it through the Python module.
//! This module times code with the wall clock: it is a benchmark, never
//! called by simulation code.
//!
//! Settings used where rapier's defaults differ from the specification:
//! - bin walls are STATIC (fixed bodies): the peers build static walls;
//!   the cell's compliant walls are not part of this scene;
//! - friction: every collider 0.5 with rapier's Average combine rule, so
//!   every pair is 0.5; restitution 0;
//! - the extra cuboid is held by the project's suction tool (a kinematic
//!   body) through the compliant cup (400 N/m): it sags by m g / k;
//! - rapier: 4 solver iterations (substeps), `length_unit` 0.1, CCD off;
//! - figures are reported with sleeping OFF (top level) and ON (`sleeping_on`);
//! - C renders the world's boxes after 1 s of settling with the project's
//!   fast box renderer (`fast`, noise and quantization off, one thread),
//!   camera per the specification (eye (0, 0, 0.6), straight down, image up
//!   = +y, vertical FOV 55°, square pixels, range 0.05-2.0 m); the tool
//!   (the kinematic holder) is not drawn, as in the specification.
//!
//! Each figure is the median of `reps` repetitions after one warm-up
//! repetition, with min and max under `<key>_min` / `<key>_max`.

use crate::batch::{par_each, thread_pool};
use crate::camera::{DepthCamera, RenderOptions};
use crate::config::{BinConfig, CameraConfig, CellConfig, ObjectConfig, PoseConfig};
use crate::geom::{pose_xyz_rpy, BoxKind, Pose, SceneBox};
use crate::world::{SimWorld, WorldLayout};
use crate::TpResult;
use nalgebra::Vector3;
use rand_chacha::rand_core::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde_json::{json, Map, Value};
use std::time::Instant;

const CUBOID: &str = "soapbin-cuboid";
const HALF: [f64; 3] = [0.0475, 0.0325, 0.015];

/// The scene's cell: the soap-bin bin as the goal bin at the origin (its
/// walls are exactly the specification's boxes, see `wall_rest_poses`), the
/// 0.095 × 0.065 × 0.030 m cuboid, dt 1/240 s.
fn cell(sleeping: bool) -> CellConfig {
    let mut c = CellConfig::default();
    c.physics.dt_s = 1.0 / 240.0;
    c.physics.gravity_z_mps2 = -9.81;
    c.physics.solver_iterations = 4;
    c.physics.sleeping = sleeping;
    c.goal_bin = BinConfig {
        inner_size_m: [0.33, 0.21],
        wall_height_m: 0.10,
        wall_thickness_m: 0.01,
        pose: PoseConfig {
            xyz_m: [0.0, 0.0, 0.0],
            rpy_rad: [0.0; 3],
        },
        friction: 0.5,
        ..BinConfig::default()
    };
    c.objects.push(ObjectConfig {
        name: CUBOID.into(),
        size_m: [0.095, 0.065, 0.030],
        mass_kg: 0.1,
        friction: 0.5,
    });
    // The goal camera above the moved bin (the figures use the
    // specification's camera, `camera` below; the cell's must see its bin).
    c.goal_camera = CameraConfig::above(c.goal_bin.pose.xyz_m);
    // The tool starts on the extra cuboid's top face.
    c.robot.home_xyz_m = [0.0, 0.0, 0.095 + HALF[2]];
    c
}

/// The scene: 3×3 grid, the extra cuboid held 5 cm above the grid top.
fn scene(sleeping: bool) -> TpResult<SimWorld> {
    let layout = WorldLayout {
        init_bin: false,
        goal_bin: true,
        static_walls: true,
    };
    let mut w = SimWorld::with_layout(&cell(sleeping), layout)?;
    for x in [-0.100, 0.0, 0.100] {
        for y in [-0.070, 0.0, 0.070] {
            w.add_object(CUBOID, pose_xyz_rpy([x, y, HALF[2]], [0.0; 3]))?;
        }
    }
    w.add_object(CUBOID, pose_xyz_rpy([0.0, 0.0, 0.095], [0.0; 3]))?;
    if !w.suction_on() {
        return Err(crate::TpError::Scenario(
            "the tool could not attach the extra cuboid".into(),
        ));
    }
    Ok(w)
}

fn median_min_max(mut v: Vec<f64>) -> (f64, f64, f64) {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    let med = if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    };
    (med, v[0], v[n - 1])
}

fn put_stat(m: &mut Map<String, Value>, key: &str, samples: Vec<f64>) {
    let (med, lo, hi) = median_min_max(samples);
    m.insert(key.into(), json!(med));
    m.insert(format!("{key}_min"), json!(lo));
    m.insert(format!("{key}_max"), json!(hi));
}

/// Time `reps` runs of `f` (after one warm-up run); `f` returns a rate.
fn repeat(reps: usize, mut f: impl FnMut() -> TpResult<f64>) -> TpResult<Vec<f64>> {
    f()?;
    (0..reps).map(|_| f()).collect()
}

fn figure_s(sleeping: bool, m: &mut Map<String, Value>) -> TpResult<()> {
    let mut w = scene(sleeping)?;
    let start = w.object_poses();
    w.step_n(240);
    let now = w.object_poses();
    let drift = (0..9)
        .map(|i| (now[i].translation.vector - start[i].translation.vector).norm())
        .fold(0.0, f64::max);
    let stats = w.contact_stats();
    m.insert("S.contact_points".into(), json!(stats.contact_points));
    m.insert("S.max_penetration_m".into(), json!(stats.max_penetration_m));
    m.insert("S.max_grid_drift_m".into(), json!(drift));
    m.insert(
        "S.held_sag_m".into(),
        json!(start[9].translation.z - now[9].translation.z),
    );
    Ok(())
}

fn figure_a(sleeping: bool, reps: usize, m: &mut Map<String, Value>) -> TpResult<()> {
    let v = repeat(reps, || {
        let mut w = scene(sleeping)?;
        let t = Instant::now();
        w.step_n(2400);
        Ok(2400.0 / t.elapsed().as_secs_f64())
    })?;
    put_stat(m, "A.steps_per_s", v);
    Ok(())
}

fn figure_b(sleeping: bool, reps: usize, steps: u64, m: &mut Map<String, Value>) -> TpResult<()> {
    for threads in [1usize, 2] {
        let pool = thread_pool(threads)?;
        let v = repeat(reps, || {
            let mut worlds = (0..16)
                .map(|_| scene(sleeping))
                .collect::<TpResult<Vec<_>>>()?;
            let t = Instant::now();
            for _ in 0..steps {
                par_each(&pool, &mut worlds, |_, w| w.step());
            }
            Ok(16.0 * steps as f64 / t.elapsed().as_secs_f64())
        })?;
        put_stat(m, &format!("B.{threads}thread_world_steps_per_s"), v);
    }
    Ok(())
}

/// The specification's camera at `w` × `h` pixels.
fn camera(w: usize, h: usize) -> TpResult<DepthCamera> {
    let f = (h as f64 / 2.0) / 27.5f64.to_radians().tan();
    DepthCamera::new(&CameraConfig {
        eye_m: [0.0, 0.0, 0.6],
        look_at_m: [0.0, 0.0, 0.0],
        up: [0.0, 1.0, 0.0],
        width: w,
        height: h,
        fx: f,
        fy: f,
        cx: (w as f64 - 1.0) / 2.0,
        cy: (h as f64 - 1.0) / 2.0,
        min_range_m: 0.05,
        max_range_m: 2.0,
        ..CameraConfig::default()
    })
}

fn figure_c(sleeping: bool, reps: usize, m: &mut Map<String, Value>) -> TpResult<()> {
    let mut w = scene(sleeping)?;
    w.step_n(240);
    let boxes: Vec<SceneBox> = w
        .scene_boxes()
        .into_iter()
        .filter(|b| b.kind != BoxKind::Tool)
        .collect();
    for (wd, ht) in [(64usize, 64usize), (320, 240), (640, 480)] {
        let cam = camera(wd, ht)?;
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let opts = RenderOptions::exact();
        let mut frame = cam.render(&boxes, &opts, &mut rng, 0.0);
        let v = repeat(reps, || {
            let t = Instant::now();
            let mut n = 0u64;
            while n == 0 || t.elapsed().as_secs_f64() < 0.1 {
                cam.render_into(&boxes, &opts, &mut rng, 0.0, &mut frame);
                std::hint::black_box(&frame.depth_m);
                n += 1;
            }
            Ok(n as f64 / t.elapsed().as_secs_f64())
        })?;
        put_stat(m, &format!("C.{wd}x{ht}.fast_fps"), v);
    }
    // The SR300 noise model on (axial noise, edge dropout, 1/8 mm
    // quantization), 640x480, one thread.
    let cam = camera(640, 480)?;
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let opts = RenderOptions {
        noise: true,
        quantize: true,
    };
    let mut frame = cam.render(&boxes, &opts, &mut rng, 0.0);
    let v = repeat(reps, || {
        let t = Instant::now();
        let mut n = 0u64;
        while n == 0 || t.elapsed().as_secs_f64() < 0.1 {
            cam.render_into(&boxes, &opts, &mut rng, 0.0, &mut frame);
            std::hint::black_box(&frame.depth_m);
            n += 1;
        }
        Ok(n as f64 / t.elapsed().as_secs_f64())
    })?;
    put_stat(m, "C.640x480.noisy_fps", v);
    Ok(())
}

/// Move the tool to `target` and step until it arrives (bounded).
fn move_tool(w: &mut SimWorld, target: Pose) -> TpResult<()> {
    w.set_tool_target(target)?;
    for _ in 0..10_000 {
        if w.tool_at_target() {
            return Ok(());
        }
        w.step();
    }
    Err(crate::TpError::Scenario("tool did not arrive".into()))
}

fn figure_d(sleeping: bool, reps: usize, m: &mut Map<String, Value>) -> TpResult<()> {
    let mut disp = Vec::new();
    let v = repeat(reps, || {
        let mut w = scene(sleeping)?;
        w.set_tool_speed_limit(0.2)?;
        let x = 9; // the extra cuboid
                   // Cup sag: tip height above the cuboid centre minus the half height.
        let sag =
            |w: &SimWorld| w.tool_pose().translation.z - w.object_pose(x).translation.z - HALF[2];
        let s = sag(&w);
        move_tool(
            &mut w,
            pose_xyz_rpy([0.0, 0.0, 0.16 + HALF[2] + s], [0.0; 3]),
        )?;
        move_tool(
            &mut w,
            pose_xyz_rpy([0.30, 0.0, 0.16 + HALF[2] + s], [0.0; 3]),
        )?;
        let s = sag(&w);
        move_tool(
            &mut w,
            pose_xyz_rpy([0.30, 0.0, 0.001 + 2.0 * HALF[2] + s], [0.0; 3]),
        )?;
        w.suction_off();
        w.set_tool_target(pose_xyz_rpy([0.30, 0.0, 0.30], [0.0; 3]))?;
        w.step_n(72);
        let p0 = w.object_pose(x).translation.vector;
        let px = p0.x + HALF[0] + 0.01 + 0.01;
        let pusher = w.add_pusher(
            Vector3::new(0.01, 0.04, 0.02),
            pose_xyz_rpy([px, p0.y, 0.025], [0.0; 3]),
        )?;
        w.set_pusher_velocity(pusher, Vector3::new(-0.05, 0.0, 0.0))?;
        w.step_n(48);
        let t = Instant::now();
        w.step_n(240);
        let rate = 240.0 / t.elapsed().as_secs_f64();
        let p1 = w.object_pose(x).translation.vector;
        disp.push((p1 - p0).norm());
        Ok(rate)
    })?;
    put_stat(m, "D.steps_per_s", v);
    // The displacement is deterministic: every repetition gives the same.
    m.insert("D.displacement_m".into(), json!(disp[disp.len() - 1]));
    Ok(())
}

fn figures(sleeping: bool, quick: bool) -> TpResult<Map<String, Value>> {
    let reps = if quick { 2 } else { 7 };
    let b_steps = if quick { 120 } else { 600 };
    let mut m = Map::new();
    figure_s(sleeping, &mut m)?;
    figure_a(sleeping, reps, &mut m)?;
    figure_b(sleeping, reps, b_steps, &mut m)?;
    figure_c(sleeping, reps, &mut m)?;
    figure_d(sleeping, reps, &mut m)?;
    Ok(m)
}

/// Every figure of the scene (S, A, B, C, D) with sleeping off at the top
/// level and with sleeping on under `sleeping_on`, plus `meta`. `quick`: 2
/// repetitions instead of 7 and a shorter B run (for CI; a few seconds).
pub fn figures_json(quick: bool) -> TpResult<Value> {
    let mut top = figures(false, quick)?;
    top.insert("sleeping_on".into(), Value::Object(figures(true, quick)?));
    top.insert(
        "meta".into(),
        json!({
            "engine": "rapier3d 0.36.1 (f32)",
            "cores": std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1),
            "reps": if quick { 2 } else { 7 },
            "quick": quick,
            "profile": if cfg!(debug_assertions) { "debug" } else { "release" },
            "walls": "static (fixed bodies)",
            "friction": "0.5 per collider, Average combine: 0.5 per pair",
            "holder": "suction tool, compliant cup 400 N/m (sag = m g / k)",
            "solver_iterations": 4,
            "length_unit": 0.1,
            "camera": "fast box renderer, noise off (C.640x480.noisy_fps: SR300 noise model on), 1 thread, tool not drawn",
        }),
    );
    Ok(Value::Object(top))
}
