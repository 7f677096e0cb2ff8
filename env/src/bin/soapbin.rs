//! The soap-bin reference benchmark (`shared/scenes/soap-bin.md`), built
//! exactly to its specification on [`SimWorld`], printing the figures S, A,
//! B, D as JSON with the specification's key names (C, the depth-camera
//! figure, is left out: see the `notes` key).
//!
//! `cargo run --release -p tightpack-env --bin soapbin [-- --quick]`
//!
//! Settings used where rapier's defaults differ from the specification:
//! - bin walls are STATIC (fixed bodies): the peers build static walls;
//!   the cell's compliant walls are not part of this scene;
//! - friction: every collider 0.5 with rapier's Average combine rule, so
//!   every pair is 0.5; restitution 0;
//! - the extra cuboid is held by the project's suction tool (a kinematic
//!   body) through the compliant cup (400 N/m): it sags by m g / k;
//! - rapier: 4 solver iterations (substeps), `length_unit` 0.1, CCD off;
//! - figures are reported with sleeping OFF (top level) and ON (`sleeping_on`).
//!
//! Each figure is the median of `reps` repetitions after one warm-up
//! repetition, with min and max under `<key>_min` / `<key>_max`.

use nalgebra::Vector3;
use serde_json::{json, Map, Value};
use std::time::Instant;
use tightpack_env::batch::{par_each, thread_pool};
use tightpack_env::config::{BinConfig, CellConfig, ObjectConfig, PoseConfig};
use tightpack_env::geom::{pose_xyz_rpy, Pose};
use tightpack_env::world::{SimWorld, WorldLayout};
use tightpack_env::TpResult;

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
        return Err(tightpack_env::TpError::Scenario(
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

/// Move the tool to `target` and step until it arrives (bounded).
fn move_tool(w: &mut SimWorld, target: Pose) -> TpResult<()> {
    w.set_tool_target(target)?;
    for _ in 0..10_000 {
        if w.tool_at_target() {
            return Ok(());
        }
        w.step();
    }
    Err(tightpack_env::TpError::Scenario(
        "tool did not arrive".into(),
    ))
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
    figure_d(sleeping, reps, &mut m)?;
    Ok(m)
}

fn main() {
    let quick = std::env::args().any(|a| a == "--quick");
    let run = || -> TpResult<Value> {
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
                "notes": "C (depth fps) not measured by this binary",
            }),
        );
        Ok(Value::Object(top))
    };
    match run() {
        Ok(v) => println!("{}", serde_json::to_string_pretty(&v).unwrap_or_default()),
        Err(e) => {
            eprintln!("soapbin: {e}");
            std::process::exit(1);
        }
    }
}
