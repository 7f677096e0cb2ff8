//! Writes a small deterministic recording with every channel, plus a JSON
//! sidecar holding the values that were logged, for the Python reader tests
//! (`tests/test_record_*.py`).
//!
//! `cargo run -p tightpack-env --example record_demo -- OUT_DIR [--steps N] [--crash]`
//!
//! With `--crash` the process aborts after the last step without finishing
//! the file (a crashed recording); `demo.mcap` then has no summary. With
//! `--u16` depth is stored as 16UC1. With `--world` the recording is of a
//! real simulated cell instead (`world.mcap`: soaps dropped into B_init,
//! tool commands through the replay logger, rendered depth of both cameras,
//! ground-truth transforms) and the sidecar `world_expected.json` holds the
//! world's poses, depth sums and state hashes.

use std::collections::BTreeMap;
use std::path::PathBuf;

use nalgebra::{Point3, Vector3};
use serde_json::json;
use tightpack_env::config::CellConfig;
use tightpack_env::geom::{
    pose_xyz_rpy, BoxKind, DepthFrame, PointCloud, SceneBox, MASK_BIN, MASK_TOOL,
};
use tightpack_env::record::{
    ActionRecord, DepthEncoding, PinholeIntrinsics, PrimitiveEvent, PrimitiveKind, RecordOptions,
    Recorder, RecordingMeta, RewardRecord,
};
use tightpack_env::{Pose, TpResult};

const W: usize = 32;
const H: usize = 24;

fn intrinsics() -> PinholeIntrinsics {
    PinholeIntrinsics {
        fx: 30.0,
        fy: 30.0,
        cx: (W as f64 - 1.0) / 2.0,
        cy: (H as f64 - 1.0) / 2.0,
    }
}

/// A depth frame of a floor at `base` m with a box-shaped bump whose
/// position depends on the step, and its instance mask.
fn frame(step: usize, cam: usize, t_s: f64) -> DepthFrame {
    let mut depth_m = vec![0.0f32; W * H];
    let mut mask = vec![0u16; W * H];
    let base = 0.6 + 0.05 * cam as f32;
    for v in 0..H {
        for u in 0..W {
            let i = v * W + u;
            let in_box = u >= step % W && u < step % W + 6 && (8..16).contains(&v);
            if v == 0 && u == 0 {
                continue; // no return
            }
            if in_box {
                depth_m[i] = base - 0.033;
                mask[i] = 1 + (step % 3) as u16;
            } else if u == W - 1 {
                depth_m[i] = base - 0.11;
                mask[i] = MASK_BIN;
            } else {
                depth_m[i] = base + 0.0001 * u as f32;
            }
        }
    }
    DepthFrame {
        width: W,
        height: H,
        depth_m,
        mask,
        stamp_s: t_s,
    }
}

fn pose_json(p: &Pose) -> serde_json::Value {
    let t = p.translation.vector;
    let q = p.rotation.coords;
    json!([t.x, t.y, t.z, q.x, q.y, q.z, q.w])
}

/// The `--world` recording: a real SimWorld, rendered cameras, replay log.
fn world_demo(out: &std::path::Path, steps: usize) -> TpResult<()> {
    use rand::SeedableRng;
    use tightpack_env::camera::{DepthCamera, RenderOptions};
    use tightpack_env::record::replay::{log_world_state, ReplayInit, ReplayLogger};
    use tightpack_env::world::{SimWorld, WorldLayout};

    let cell = CellConfig::default();
    let path = out.join("world.mcap");
    let meta = RecordingMeta::sim(&cell, None, "world-demo", 9, "scripted-demo");
    let mut rec = Recorder::create(&path, &meta)?;
    let layout = WorldLayout::default();
    let mut w = SimWorld::with_layout(&cell, layout)?;
    let mut log = ReplayLogger::start(&w, &mut rec, ReplayInit::World(layout), 60)?;
    let c = cell.init_bin.pose.xyz_m;
    for i in 0..3 {
        let p = pose_xyz_rpy(
            [c[0] - 0.08 + 0.08 * i as f64, c[1], 0.03 + 0.02 * i as f64],
            [0.0, 0.0, 0.3 * i as f64],
        );
        log.add_object(&mut w, &mut rec, "soap", p)?;
    }
    let cams = [
        (
            "init",
            DepthCamera::new(&cell.init_camera)?.with_resolution(W, H)?,
        ),
        (
            "goal",
            DepthCamera::new(&cell.goal_camera)?.with_resolution(W, H)?,
        ),
    ];
    let ropts = RenderOptions::from_config(&cell.init_camera);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
    let mut expected_steps = Vec::new();
    for k in 0..steps {
        let vel = Vector3::new(0.02, -0.01 * (k % 3) as f64, 0.0);
        log.set_tool_velocity(&mut w, &mut rec, vel, 0.1)?;
        log.step_n(&mut w, &mut rec, 48)?;
        log_world_state(&mut rec, &w)?;
        let boxes = w.scene_boxes();
        let mut sums = BTreeMap::new();
        for (name, cam) in &cams {
            let f = cam.render(&boxes, &ropts, &mut rng, w.time_s());
            sums.insert(
                name.to_string(),
                f.depth_m.iter().map(|&d| f64::from(d)).sum::<f64>(),
            );
            rec.log_depth(
                name,
                &f,
                &cam.world_from_camera(),
                &PinholeIntrinsics::from(cam.intrinsics()),
            )?;
        }
        rec.log_action(
            w.time_s(),
            &ActionRecord {
                step: k as u64,
                abstraction: "velocity".into(),
                vector: vec![vel.x, vel.y, vel.z, 0.1],
                params: serde_json::Value::Null,
            },
        )?;
        expected_steps.push(json!({
            "t_ns": (w.time_s() * 1e9).round() as u64,
            "tick": w.ticks(),
            "tool": pose_json(&w.tool_pose()),
            "objects": w.object_poses().iter().map(pose_json).collect::<Vec<_>>(),
            "depth_sum": sums,
            "state_hash": format!("{:016x}", w.state_hash()),
        }));
    }
    log.finish(&w, &mut rec)?;
    let s = rec.finish()?;
    let expected =
        json!({"steps": expected_steps, "messages": s.messages, "num_objects": w.num_objects()});
    std::fs::write(
        out.join("world_expected.json"),
        serde_json::to_string_pretty(&expected)
            .map_err(|e| tightpack_env::TpError::Io(e.to_string()))?,
    )?;
    println!(
        "{} messages, {} bytes -> {}",
        s.messages,
        s.bytes,
        s.path.display()
    );
    Ok(())
}

fn main() -> TpResult<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let out = PathBuf::from(
        args.first()
            .map(String::as_str)
            .unwrap_or("record_demo_out"),
    );
    let steps: usize = args
        .iter()
        .position(|a| a == "--steps")
        .and_then(|i| args.get(i + 1))
        .and_then(|s| s.parse().ok())
        .unwrap_or(12);
    let crash = args.iter().any(|a| a == "--crash");
    if args.iter().any(|a| a == "--world") {
        std::fs::create_dir_all(&out)?;
        return world_demo(&out, steps);
    }
    let u16_depth = args.iter().any(|a| a == "--u16");
    std::fs::create_dir_all(&out)?;
    let path = out.join("demo.mcap");
    let cell = CellConfig::default();
    let meta = RecordingMeta::sim(
        &cell,
        Some("object = \"soap\"\ncount = 3\n".into()),
        "demo",
        42,
        "V1",
    );
    let unit_m = 0.000125;
    let opts = RecordOptions {
        depth_encoding: if u16_depth {
            DepthEncoding::Uint16Units { unit_m }
        } else {
            DepthEncoding::Float32Metres
        },
        ..Default::default()
    };
    let mut rec = Recorder::create_with_options(&path, &meta, opts)?;
    let cams = ["init", "goal"];
    let cam_poses = [
        pose_xyz_rpy([0.55, 0.27, 0.65], [std::f64::consts::PI, 0.0, 1.5]),
        pose_xyz_rpy([0.55, -0.2, 0.65], [std::f64::consts::PI, 0.0, 1.5]),
    ];
    let dt = 1.0 / 240.0;
    let mut expected_steps = Vec::new();
    for k in 0..steps {
        // Observation first (at tick 24 k), then the action at the same time,
        // the reward once the action has run (12 ticks later).
        let t_obs = (24 * k) as f64 * dt;
        let mut depth_sums = BTreeMap::new();
        for (c, cam) in cams.iter().enumerate() {
            let f = frame(k, c, t_obs);
            depth_sums.insert(
                cam.to_string(),
                f.depth_m.iter().map(|&d| f64::from(d)).sum::<f64>(),
            );
            rec.log_depth(cam, &f, &cam_poses[c], &intrinsics())?;
        }
        let tool = pose_xyz_rpy(
            [0.4 + 0.01 * k as f64, 0.1, 0.3],
            [0.0, 0.0, 0.1 * k as f64],
        );
        let objects: Vec<Pose> = (0..3)
            .map(|i| {
                pose_xyz_rpy(
                    [0.5 + 0.1 * i as f64, 0.27 - 0.005 * k as f64, 0.0165],
                    [0.0, 0.0, 0.2 * i as f64],
                )
            })
            .collect();
        let mut tfs: Vec<(String, Pose)> = vec![("tool".into(), tool)];
        for (i, p) in objects.iter().enumerate() {
            tfs.push((format!("object_{i}"), *p));
        }
        tfs.push(("bin_init".into(), cell.init_bin.pose.pose()));
        tfs.push(("bin_goal".into(), cell.goal_bin.pose.pose()));
        let tf_refs: Vec<(&str, Pose)> = tfs.iter().map(|(n, p)| (n.as_str(), *p)).collect();
        rec.log_transforms(t_obs, &tf_refs)?;
        let mut boxes: Vec<SceneBox> = objects
            .iter()
            .enumerate()
            .map(|(i, p)| SceneBox {
                pose: *p,
                half_extents_m: Vector3::new(0.0475, 0.034, 0.0165),
                mask_id: i as u16 + 1,
                kind: BoxKind::Object,
            })
            .collect();
        boxes.push(SceneBox {
            pose: pose_xyz_rpy([0.5, 0.12, 0.055], [0.0; 3]),
            half_extents_m: Vector3::new(0.16, 0.005, 0.055),
            mask_id: MASK_BIN,
            kind: BoxKind::Bin,
        });
        boxes.push(SceneBox {
            pose: tool,
            half_extents_m: Vector3::new(0.01, 0.01, 0.05),
            mask_id: MASK_TOOL,
            kind: BoxKind::Tool,
        });
        rec.log_scene(t_obs, &boxes)?;
        let cloud = PointCloud {
            points_m: (0..10)
                .map(|i| Point3::new(0.5 + 0.01 * i as f64, 0.27, 0.001 * k as f64))
                .collect(),
            mask: (0..10).map(|i| (i % 4) as u16).collect(),
        };
        rec.log_point_cloud("init", t_obs, &cloud)?;
        let vector = vec![0.01 * k as f64, -0.5 + 0.1 * k as f64, (k % 3) as f64];
        rec.log_action(
            t_obs,
            &ActionRecord {
                step: k as u64,
                abstraction: "primitive".into(),
                vector: vector.clone(),
                params: json!({"object": k % 3}),
            },
        )?;
        let t_rew = (24 * k + 12) as f64 * dt;
        let last = k + 1 == steps;
        let mut terms = BTreeMap::new();
        terms.insert("transfer".to_string(), if k % 4 == 3 { 1.0 } else { 0.0 });
        terms.insert("time".to_string(), -0.01);
        let reward: f64 = terms.values().sum();
        rec.log_reward(
            t_rew,
            &RewardRecord {
                step: k as u64,
                reward,
                terms: terms.clone(),
                terminated: last,
                truncated: false,
            },
        )?;
        rec.log_primitive(&PrimitiveEvent {
            kind: PrimitiveKind::Pick,
            start_s: t_obs,
            end_s: t_rew,
            object: Some(k % 3),
            params: json!({"approach_m": 0.05}),
            success: k % 2 == 0,
            outcome: if k % 2 == 0 {
                "attached".into()
            } else {
                "refused: misaligned".into()
            },
        })?;
        expected_steps.push(json!({
            "step": k,
            "t_obs_ns": (t_obs * 1e9).round() as u64,
            "t_rew_ns": (t_rew * 1e9).round() as u64,
            "action": vector,
            "reward": reward,
            "terms": terms,
            "done": last,
            "depth_sum": depth_sums,
            "tool": pose_json(&tool),
            "objects": objects.iter().map(pose_json).collect::<Vec<_>>(),
            "cloud_z": 0.001 * k as f64,
        }));
    }
    let t_end = (24 * steps) as f64 * dt;
    let metrics = json!({"transfer_success": 1.0, "volumetric_error_pct": 2.5, "steps": steps});
    rec.log_metrics(t_end, &metrics)?;
    let expected = json!({
        "width": W, "height": H,
        "intrinsics": {"fx": intrinsics().fx, "fy": intrinsics().fy, "cx": intrinsics().cx, "cy": intrinsics().cy},
        "cameras": cams,
        "camera_poses": cam_poses.iter().map(pose_json).collect::<Vec<_>>(),
        "seed": 42, "scenario": "demo", "policy": "V1",
        "depth_encoding": if u16_depth { "16UC1" } else { "32FC1" },
        "depth_unit_m": unit_m,
        "steps": expected_steps,
        "metrics": metrics,
        "messages": rec.messages(),
        "crashed": crash,
    });
    std::fs::write(
        out.join("expected.json"),
        serde_json::to_string_pretty(&expected)
            .map_err(|e| tightpack_env::TpError::Io(e.to_string()))?,
    )?;
    if crash {
        // Die without finishing: no summary, no footer.
        std::process::abort();
    }
    let s = rec.finish()?;
    println!(
        "{} messages, {} bytes -> {}",
        s.messages,
        s.bytes,
        s.path.display()
    );
    Ok(())
}
