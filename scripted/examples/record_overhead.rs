//! What recording costs where it is used (issue 6 benchmark, companion of
//! `env/examples/record_bench.rs`, which measures the recorder itself at
//! 64x64 and 640x480):
//!
//! * **rollouts**: `tightpack/PackMotion-v0`, one env on one thread, one
//!   episode of STEPS steps with fixed pseudo-random actions, with and
//!   without `GymBatch::record_to` (what `record_dir=` does), at the env's
//!   64x64 default and its 256x256 maximum image size: ms per step,
//!   overhead in % of the step, MB per episode;
//! * **pipelines**: one `eval --record` episode of V5 and V1 on the default
//!   9-bar scene (seed 0), with and without the recorder (world state at
//!   10 Hz, every depth frame, the replay log): wall time, overhead, MB.
//!
//! `cargo run --release -p tightpack-scripted --example record_overhead -- [--steps N] [--reps R] [--json FILE] [--no-pipelines]`
//!
//! Rollout figures are the best of R (5) interleaved runs each; pipeline
//! figures are one run each.

use std::path::{Path, PathBuf};
use std::time::Instant;

use tightpack_env::TpResult;
use tightpack_scripted::eval::{run_episode, EvalConfig};
use tightpack_scripted::gym::batch::{GymBatch, OwnedBuffers};
use tightpack_scripted::gym::record::RolloutConfig;
use tightpack_scripted::gym::registry;
use tightpack_scripted::noise::NoiseLevel;
use tightpack_scripted::pipeline::PipelineVersion;

fn dir_bytes(dir: &Path) -> u64 {
    std::fs::read_dir(dir)
        .map(|it| {
            it.filter_map(|e| e.ok())
                .filter_map(|e| e.metadata().ok())
                .map(|m| m.len())
                .sum()
        })
        .unwrap_or(0)
}

/// Seconds per step of one episode of at most `steps` steps (reset
/// excluded) and the bytes written.
fn rollout(image_size: usize, steps: u32, record: Option<&Path>) -> TpResult<(f64, u64)> {
    let opts = format!(r#"{{"image_size": {image_size}, "max_episode_steps": {steps}}}"#);
    let id = "tightpack/PackMotion-v0";
    let mut b = GymBatch::new(vec![registry::make_env(id, &opts)?], 1)?;
    if let Some(d) = record {
        let _ = std::fs::remove_dir_all(d);
        b.record_to(RolloutConfig::new(d, b.spec(), &opts)?)?;
    }
    let mut buf = OwnedBuffers::new(b.spec(), 1);
    buf.reset(&mut b, &[Some(0)])?;
    let t0 = Instant::now();
    let mut done = 0u32;
    for t in 0..steps {
        done += 1;
        let a: Vec<f32> = (0..5)
            .map(|j| ((t * 5 + j) as f32 * 0.61).sin() * 0.8)
            .collect();
        buf.step(&mut b, &a, false)?;
        if buf.terminated[0] || buf.truncated[0] {
            break;
        }
    }
    b.stop_recording()?;
    let s = t0.elapsed().as_secs_f64() / f64::from(done);
    Ok((s, record.map_or(0, dir_bytes)))
}

fn main() -> TpResult<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let arg = |k: &str| {
        args.iter()
            .position(|a| a == k)
            .and_then(|i| args.get(i + 1))
            .cloned()
    };
    let steps: u32 = arg("--steps").and_then(|s| s.parse().ok()).unwrap_or(300);
    let reps: usize = arg("--reps").and_then(|s| s.parse().ok()).unwrap_or(5);
    let json_out = arg("--json").map(PathBuf::from);
    let pipelines = !args.iter().any(|a| a == "--no-pipelines");
    let tmp = std::env::temp_dir().join(format!("tp-record-overhead-{}", std::process::id()));
    std::fs::create_dir_all(&tmp)?;
    let load = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
    println!("load average at start: {}", load.trim());
    let mut rows = Vec::new();
    println!(
        "{:<22} {:>10} {:>12} {:>9} {:>11}",
        "rollouts (1 env)", "plain ms", "recorded ms", "overhead", "MB/episode"
    );
    for size in [64usize, 256] {
        // best of `reps` for each, interleaved
        let (mut plain, mut rec, mut bytes) = (f64::INFINITY, f64::INFINITY, 0);
        for _ in 0..reps {
            plain = plain.min(rollout(size, steps, None)?.0);
            let (s, b) = rollout(size, steps, Some(&tmp.join("rollout")))?;
            rec = rec.min(s);
            bytes = b;
        }
        let n = 1.0;
        let over = 100.0 * (rec - plain) / plain;
        println!(
            "{:<22} {:>10.3} {:>12.3} {:>8.1}% {:>11.2}",
            format!("PackMotion {size}x{size}"),
            plain / n * 1e3,
            rec / n * 1e3,
            over,
            bytes as f64 / 1e6
        );
        rows.push(serde_json::json!({
            "what": "rollout", "env": "tightpack/PackMotion-v0", "image_size": size,
            "steps_per_episode": steps, "plain_ms_per_step": plain / n * 1e3,
            "recorded_ms_per_step": rec / n * 1e3, "overhead_pct": over,
            "mb_per_episode": bytes as f64 / 1e6,
        }));
    }
    if pipelines {
        println!(
            "{:<22} {:>10} {:>12} {:>9} {:>11}",
            "pipeline episode", "plain s", "recorded s", "overhead", "MB/episode"
        );
        for v in [PipelineVersion::V5, PipelineVersion::V1] {
            let mut cfg = EvalConfig::new(v, NoiseLevel::Low, 1, 0);
            let plain = run_episode(&cfg, 0)?.wall_time_s;
            let d = tmp.join(v.name());
            cfg.record_dir = Some(d.clone());
            let r = run_episode(&cfg, 0)?;
            let bytes = dir_bytes(&d);
            let over = 100.0 * (r.wall_time_s - plain) / plain;
            println!(
                "{:<22} {:>10.2} {:>12.2} {:>8.1}% {:>11.2}",
                format!("{} 9 bars", v.name()),
                plain,
                r.wall_time_s,
                over,
                bytes as f64 / 1e6
            );
            rows.push(serde_json::json!({
                "what": "pipeline", "pipeline": v.name(), "objects": 9, "seed": 0,
                "plain_wall_s": plain, "recorded_wall_s": r.wall_time_s,
                "overhead_pct": over, "mb_per_episode": bytes as f64 / 1e6,
                "sim_time_s": r.sim_time_s,
            }));
        }
    }
    let load_end = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
    println!("load average at end: {}", load_end.trim());
    if let Some(p) = json_out {
        let doc = serde_json::json!({
            "load_avg_start": load.trim(), "load_avg_end": load_end.trim(),
            "threads": 1, "rollout_reps": reps, "results": rows,
        });
        std::fs::write(&p, serde_json::to_string_pretty(&doc).unwrap_or_default())?;
        println!("wrote {}", p.display());
    }
    std::fs::remove_dir_all(&tmp)?;
    Ok(())
}
