//! Recording overhead and size per episode (issue 6 benchmark figure).
//!
//! `cargo run --release -p tightpack-env --example record_bench [-- STEPS] [--json FILE]`
//!
//! With `--json FILE` the table is also written as JSON (one row per
//! configuration, plus the load average before and after the run).
//!
//! The episode is STEPS policy steps (default 40) of a real simulated cell:
//! nine soaps dropped into B_init; each step moves the tool with a velocity
//! command, runs `TICKS_PER_STEP` physics ticks and renders both depth
//! cameras (SR300 noise and quantization) at the benchmark resolution. That
//! is the step time. The recording of a step logs what the env logs: both
//! depth frames with masks, calibrations and camera transforms, the body
//! transforms (tool, objects, bins), the scene cubes, the action, the
//! reward, and the world commands and state hashes of the replay log. The
//! overhead is recorder time / step time, single thread.

use std::collections::BTreeMap;
use std::time::Instant;

use nalgebra::Vector3;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use tightpack_env::camera::{DepthCamera, RenderOptions};
use tightpack_env::config::CellConfig;
use tightpack_env::geom::{pose_xyz_rpy, DepthFrame, SceneBox};
use tightpack_env::record::replay::{ReplayInit, ReplayLogger};
use tightpack_env::record::{
    ActionRecord, DepthEncoding, FlushPolicy, PinholeIntrinsics, RecordOptions, Recorder,
    RecordingMeta, RewardRecord,
};
use tightpack_env::world::{SimWorld, WorldLayout};
use tightpack_env::{Pose, TpResult};

/// Physics ticks per policy step (0.25 s at the default 240 Hz).
const TICKS_PER_STEP: u64 = 60;

struct Timing {
    sim_s: f64,
    render_s: f64,
    record_s: f64,
    bytes: u64,
}

fn world(cell: &CellConfig) -> TpResult<SimWorld> {
    let mut w = SimWorld::with_layout(cell, WorldLayout::default())?;
    let c = cell.init_bin.pose.xyz_m;
    for i in 0..9 {
        let (gx, gy) = ((i % 3) as f64 - 1.0, (i / 3) as f64 - 1.0);
        w.add_object(
            "soap",
            pose_xyz_rpy(
                [c[0] + 0.08 * gx, c[1] + 0.11 * gy, 0.03 + 0.01 * i as f64],
                [0.0, 0.0, 0.2 * i as f64],
            ),
        )?;
    }
    w.settle(480);
    Ok(w)
}

/// Runs one episode; with `opts = None` nothing is recorded.
fn episode(
    cell: &CellConfig,
    cams: &[(&str, DepthCamera)],
    steps: usize,
    opts: Option<RecordOptions>,
    per_step_flush: bool,
    path: &std::path::Path,
) -> TpResult<Timing> {
    let mut w = world(cell)?;
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let ropts = RenderOptions::from_config(&cell.init_camera);
    let mut t = Timing {
        sim_s: 0.0,
        render_s: 0.0,
        record_s: 0.0,
        bytes: 0,
    };
    let t0 = Instant::now();
    let mut rec = match opts {
        Some(o) => {
            let meta = RecordingMeta::sim(cell, None, "bench", 11, "bench");
            Some(Recorder::create_with_options(path, &meta, o)?)
        }
        None => None,
    };
    let layout = WorldLayout::default();
    let mut log = match rec.as_mut() {
        Some(r) => Some(ReplayLogger::start(&w, r, ReplayInit::World(layout), 240)?),
        None => None,
    };
    t.record_s += t0.elapsed().as_secs_f64();
    let mut boxes: Vec<SceneBox> = Vec::new();
    let mut frames: Vec<DepthFrame> = Vec::new();
    for s in 0..steps {
        let vel = Vector3::new(0.02 * ((s % 4) as f64 - 1.5), 0.01, 0.0);
        let a = Instant::now();
        match (log.as_mut(), rec.as_mut()) {
            (Some(l), Some(r)) => l.set_tool_velocity(&mut w, r, vel, 0.05)?,
            _ => w.set_tool_velocity(vel, 0.05)?,
        }
        let b = Instant::now();
        w.step_n(TICKS_PER_STEP);
        w.scene_boxes_into(&mut boxes);
        let c = Instant::now();
        frames.clear();
        for (_, cam) in cams {
            frames.push(cam.render(&boxes, &ropts, &mut rng, w.time_s()));
        }
        let d = Instant::now();
        t.sim_s += (c - b).as_secs_f64();
        t.render_s += (d - c).as_secs_f64();
        t.record_s += (b - a).as_secs_f64();
        if let Some(r) = rec.as_mut() {
            let e = Instant::now();
            let t_s = w.time_s();
            for ((name, cam), f) in cams.iter().zip(&frames) {
                let k = PinholeIntrinsics::from(cam.intrinsics());
                r.log_depth(name, f, &cam.world_from_camera(), &k)?;
            }
            let mut tf: Vec<(String, Pose)> = vec![("tool".into(), w.tool_pose())];
            for (i, p) in w.object_poses().iter().enumerate() {
                tf.push((format!("object_{i}"), *p));
            }
            tf.push(("bin_init".into(), cell.init_bin.pose.pose()));
            tf.push(("bin_goal".into(), cell.goal_bin.pose.pose()));
            let refs: Vec<(&str, Pose)> = tf.iter().map(|(n, p)| (n.as_str(), *p)).collect();
            r.log_transforms(t_s, &refs)?;
            r.log_scene(t_s, &boxes)?;
            r.log_action(
                t_s,
                &ActionRecord {
                    step: s as u64,
                    abstraction: "velocity".into(),
                    vector: vec![vel.x, vel.y, vel.z, 0.05],
                    params: serde_json::Value::Null,
                },
            )?;
            let mut terms = BTreeMap::new();
            terms.insert("time".to_string(), -0.01);
            r.log_reward(
                t_s,
                &RewardRecord {
                    step: s as u64,
                    reward: -0.01,
                    terms,
                    terminated: false,
                    truncated: s + 1 == steps,
                },
            )?;
            if per_step_flush {
                r.flush()?;
            }
            t.record_s += e.elapsed().as_secs_f64();
        }
    }
    if let (Some(mut r), Some(l)) = (rec, log) {
        let e = Instant::now();
        l.finish(&w, &mut r)?;
        t.bytes = r.finish()?.bytes;
        t.record_s += e.elapsed().as_secs_f64();
    }
    Ok(t)
}

fn main() -> TpResult<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let steps: usize = args.first().and_then(|s| s.parse().ok()).unwrap_or(40);
    let json_out = args
        .iter()
        .position(|a| a == "--json")
        .and_then(|i| args.get(i + 1))
        .map(std::path::PathBuf::from);
    let load = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
    let mut rows: Vec<serde_json::Value> = Vec::new();
    let cell = CellConfig::default();
    let dir = std::env::temp_dir().join(format!("tp-record-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let path = dir.join("bench.mcap");
    println!(
        "{steps} steps of {TICKS_PER_STEP} ticks, 9 objects, 2 depth cameras; times per step, single thread"
    );
    println!(
        "{:<8} {:<6} {:<5} {:<11} {:>8} {:>9} {:>10} {:>9} {:>10}",
        "depth",
        "enc",
        "zstd",
        "flush",
        "sim ms",
        "render ms",
        "record ms",
        "overhead",
        "MB/episode"
    );
    for (w, h) in [(64usize, 64usize), (640, 480)] {
        let cams = [
            (
                "init",
                DepthCamera::new(&cell.init_camera)?.with_resolution(w, h)?,
            ),
            (
                "goal",
                DepthCamera::new(&cell.goal_camera)?.with_resolution(w, h)?,
            ),
        ];
        let u16 = DepthEncoding::Uint16Units { unit_m: 0.000125 };
        let f32m = DepthEncoding::Float32Metres;
        let per_msg = FlushPolicy::EveryMessage;
        // A chunk larger than a step's data, closed by `flush()` each step.
        let per_step = FlushPolicy::ChunkBytes(64 << 20);
        for (enc, compress, flush) in [
            (f32m, true, per_msg),
            (f32m, false, per_msg),
            (f32m, true, per_step),
            (f32m, false, per_step),
            (u16, true, per_msg),
            (u16, true, per_step),
        ] {
            let opts = RecordOptions {
                compress,
                flush,
                depth_encoding: enc,
            };
            // Best of 2 for the recorder; the step time from the same runs.
            let mut best: Option<Timing> = None;
            for _ in 0..2 {
                let t = episode(&cell, &cams, steps, Some(opts), flush == per_step, &path)?;
                if best.as_ref().is_none_or(|b| t.record_s < b.record_s) {
                    best = Some(t);
                }
            }
            let t = best.expect("two runs");
            let n = steps as f64;
            let step_s = (t.sim_s + t.render_s) / n;
            let flush_name = match flush {
                FlushPolicy::EveryMessage => "every msg",
                FlushPolicy::ChunkBytes(_) => "every step",
            };
            rows.push(serde_json::json!({
                "depth": format!("{w}x{h}"),
                "encoding": enc.image_encoding(),
                "zstd": compress,
                "flush": flush_name,
                "sim_ms_per_step": t.sim_s / n * 1e3,
                "render_ms_per_step": t.render_s / n * 1e3,
                "record_ms_per_step": t.record_s / n * 1e3,
                "overhead_pct": 100.0 * (t.record_s / n) / step_s,
                "mb_per_episode": t.bytes as f64 / 1e6,
                "steps_per_episode": steps,
            }));
            println!(
                "{:<8} {:<6} {:<5} {:<11} {:>8.2} {:>9.2} {:>10.3} {:>8.1}% {:>10.2}",
                format!("{w}x{h}"),
                enc.image_encoding(),
                compress,
                flush_name,
                t.sim_s / n * 1e3,
                t.render_s / n * 1e3,
                t.record_s / n * 1e3,
                100.0 * (t.record_s / n) / step_s,
                t.bytes as f64 / 1e6
            );
        }
        // Reference: the same episode without a recorder.
        let t = episode(&cell, &cams, steps, None, false, &path)?;
        println!(
            "{:<8} (no recording: sim {:.2} ms, render {:.2} ms per step)",
            format!("{w}x{h}"),
            t.sim_s / steps as f64 * 1e3,
            t.render_s / steps as f64 * 1e3
        );
    }
    std::fs::remove_dir_all(&dir)?;
    if let Some(p) = json_out {
        let end = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
        let doc = serde_json::json!({
            "ticks_per_step": TICKS_PER_STEP,
            "cameras": 2,
            "objects": 9,
            "threads": 1,
            "load_avg_start": load.trim(),
            "load_avg_end": end.trim(),
            "results": rows,
        });
        std::fs::write(&p, serde_json::to_string_pretty(&doc).unwrap_or_default())?;
        println!("wrote {}", p.display());
    }
    Ok(())
}
