//! Evaluate scripted pipelines in simulation and print a table (the Rust side
//! of `tightpack eval`).
//!
//! ```text
//! cargo run -p tightpack-scripted --example eval -- --pipeline v1 --episodes 20 \
//!     --seed 0 --noise low [--threads 2] [--no-mask] [--json out.json]
//! ```
//! `--pipeline all` runs V1..V5 in turn.

use std::str::FromStr;
use tightpack_scripted::eval::{evaluate, format_table, EvalConfig};
use tightpack_scripted::noise::NoiseLevel;
use tightpack_scripted::pipeline::PipelineVersion;

fn main() {
    if let Err(e) = run() {
        eprintln!("error: {e}");
        std::process::exit(2);
    }
}

fn run() -> Result<(), String> {
    let mut pipeline = "v1".to_string();
    let mut episodes = 5usize;
    let mut seed = 0u64;
    let mut noise = "low".to_string();
    let mut threads = 1usize;
    let mut json: Option<String> = None;
    let mut mask = true;
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        let mut val = || args.next().ok_or(format!("{a} needs a value"));
        match a.as_str() {
            "--pipeline" => pipeline = val()?,
            "--episodes" => episodes = val()?.parse().map_err(|e| format!("--episodes: {e}"))?,
            "--seed" => seed = val()?.parse().map_err(|e| format!("--seed: {e}"))?,
            "--noise" => noise = val()?,
            "--threads" => threads = val()?.parse().map_err(|e| format!("--threads: {e}"))?,
            "--json" => json = Some(val()?),
            "--no-mask" => mask = false,
            other => return Err(format!("unknown argument {other}")),
        }
    }
    let noise = NoiseLevel::from_str(&noise).map_err(|e| e.to_string())?;
    let versions: Vec<PipelineVersion> = if pipeline == "all" {
        PipelineVersion::ALL.to_vec()
    } else {
        vec![PipelineVersion::from_str(&pipeline).map_err(|e| e.to_string())?]
    };
    let mut reports = Vec::new();
    for v in versions {
        let mut cfg = EvalConfig::new(v, noise, episodes, seed);
        cfg.threads = threads;
        cfg.provide_mask = mask;
        reports.push(evaluate(&cfg).map_err(|e| e.to_string())?);
    }
    print!("{}", format_table(&reports));
    if let Some(path) = json {
        let body = if reports.len() == 1 {
            serde_json::to_string_pretty(&reports[0])
        } else {
            serde_json::to_string_pretty(&reports)
        }
        .map_err(|e| e.to_string())?;
        std::fs::write(&path, body).map_err(|e| format!("{path}: {e}"))?;
    }
    Ok(())
}
