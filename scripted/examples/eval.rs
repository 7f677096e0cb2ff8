//! Evaluate scripted pipelines in simulation and print a table (the Rust side
//! of `tightpack eval`).
//!
//! ```text
//! cargo run -p tightpack-scripted --example eval -- --pipeline v1 --episodes 20 \
//!     --seed 0 --noise low [--threads 2] [--no-mask] [--json out.json] \
//!     [--scenario config/scenarios/cube.toml] [--cell config/cell.toml] \
//!     [--yaw-overshoot 1.0] [--max-presses 4]
//! ```
//! `--yaw-overshoot` sets `ablation.pull_yaw_overshoot_fraction` (0: the
//! paper's straight turn); `--max-presses` sets `ablation.max_presses` (0:
//! no press of a part too tilted to re-pick).
//! `--pipeline all` runs V1..V5 in turn. `--scenario` and `--cell` default to
//! the default task and cell.

use std::str::FromStr;
use tightpack_env::config::CellConfig;
use tightpack_env::scenario::ScenarioConfig;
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
    let mut yaw_overshoot: Option<f64> = None;
    let mut max_presses: Option<usize> = None;
    let mut cell = CellConfig::default();
    let mut scenario = ScenarioConfig::default();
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
            "--max-presses" => {
                let n: usize = val()?.parse().map_err(|e| format!("--max-presses: {e}"))?;
                max_presses = Some(n);
            }
            "--yaw-overshoot" => {
                let f: f64 = val()?
                    .parse()
                    .map_err(|e| format!("--yaw-overshoot: {e}"))?;
                yaw_overshoot = Some(f);
            }
            "--cell" => {
                let p = val()?;
                cell = CellConfig::from_file(&p).map_err(|e| format!("{p}: {e}"))?;
            }
            "--scenario" => {
                let p = val()?;
                let s = std::fs::read_to_string(&p).map_err(|e| format!("{p}: {e}"))?;
                scenario = ScenarioConfig::from_toml_str(&s).map_err(|e| format!("{p}: {e}"))?;
            }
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
        cfg.cell = cell.clone();
        cfg.scenario = scenario.clone();
        cfg.ablation.pull_yaw_overshoot_fraction = yaw_overshoot;
        cfg.ablation.max_presses = max_presses;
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
