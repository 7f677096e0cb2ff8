//! The size of the FRI cycle log of one emulated V1 bin (the 3x3 soap
//! grid on `config/cell-deploy.toml`), compact ([`tightpack_hardware::cycle_log`])
//! and one full record per cycle (the old format), and a check that the
//! compact log decodes to every cycle:
//!
//! ```text
//! cargo run --release -p tightpack-hardware --example fri_log_size -- [SEED]
//! ```

use tightpack_env::scenario::ScenarioConfig;
use tightpack_hardware::config::split_cell_toml;
use tightpack_hardware::cycle_log::decode;
use tightpack_hardware::deploy::{deploy_emulated, DeployConfig, DeployPolicy};
use tightpack_scripted::pipeline::PipelineVersion;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let seed: u64 = std::env::args().nth(1).map_or(Ok(1), |s| s.parse())?;
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../config/cell-deploy.toml");
    let (cell, hw) = split_cell_toml(&std::fs::read_to_string(path)?)?;
    let dir = std::env::temp_dir().join(format!("tightpack-fri-log-size-{}", std::process::id()));
    let mut sizes = Vec::new();
    for full in [false, true] {
        let mut cfg = DeployConfig::new(DeployPolicy::Scripted(PipelineVersion::V1), seed);
        cfg.cell = cell.clone();
        cfg.hardware = hw.clone();
        cfg.scenario = ScenarioConfig::default();
        cfg.emulate = true;
        cfg.fri_log_full = full;
        cfg.record_dir = Some(dir.join(if full { "full" } else { "compact" }));
        let r = deploy_emulated(&cfg)?;
        let p = r.deploy.fri_log.expect("a cycle log");
        let text = std::fs::read_to_string(&p)?;
        let filled = r.metrics.per_episode[0].metrics.slots_filled;
        println!(
            "{:7}: {:>12} bytes, {:>8} lines, {} cycles, {filled}/9 slots, {:.0} s robot time",
            if full { "full" } else { "compact" },
            text.len(),
            text.lines().count(),
            r.deploy.cycles,
            r.deploy.robot_time_s
        );
        if !full {
            let n = decode(&text)?.len();
            println!("compact decodes to {n} cycle records");
        }
        sizes.push(text.len());
    }
    println!(
        "compact / full = {:.4} ({:.1}x smaller)",
        sizes[0] as f64 / sizes[1] as f64,
        sizes[1] as f64 / sizes[0] as f64
    );
    let _ = std::fs::remove_dir_all(&dir);
    Ok(())
}
