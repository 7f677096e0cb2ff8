//! Deploy parity (issue 16 item 2): the emulated V1 deploy on the deploy
//! cell against the simulation of the same piles, seed by seed.
//!
//! `cargo run --release -p tightpack-hardware --example deploy_parity --
//! [--seeds 20] [--seed 0] [--noise low] [--vacuum-lost by_phase|stop|report]`
//!
//! Prints one line per seed (slots filled in deploy and in simulation, the
//! deploy's failure reason, its vacuum losses with the phase each was judged
//! in; where the two differ, both runs' counters) and the means.

use std::str::FromStr;
use tightpack_env::config::CellConfig;
use tightpack_hardware::cell::VacuumLostPolicy;
use tightpack_hardware::deploy::{deploy_emulated, DeployConfig, DeployPolicy};
use tightpack_scripted::eval::{run_episode, EvalConfig};
use tightpack_scripted::noise::NoiseLevel;
use tightpack_scripted::pipeline::PipelineVersion;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let get = |k: &str| {
        args.iter()
            .position(|a| a == k)
            .and_then(|i| args.get(i + 1).cloned())
    };
    let seeds: u64 = get("--seeds").map_or(20, |s| s.parse().expect("--seeds"));
    let seed0: u64 = get("--seed").map_or(0, |s| s.parse().expect("--seed"));
    let noise = NoiseLevel::from_str(&get("--noise").unwrap_or("low".into())).expect("--noise");
    let policy = match get("--vacuum-lost").as_deref() {
        None | Some("by_phase") => VacuumLostPolicy::ByPhase,
        Some("stop") => VacuumLostPolicy::Stop,
        Some("report") => VacuumLostPolicy::Report,
        Some(o) => panic!("--vacuum-lost {o}: by_phase, stop or report"),
    };
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../config/cell-deploy.toml");
    let cell = CellConfig::from_toml_str(&std::fs::read_to_string(path).expect("cell-deploy.toml"))
        .expect("cell-deploy.toml parses");
    let (mut dep_sum, mut sim_sum) = (0.0, 0.0);
    for seed in seed0..seed0 + seeds {
        let mut cfg = DeployConfig::new(DeployPolicy::Scripted(PipelineVersion::V1), seed);
        cfg.cell = cell.clone();
        cfg.noise = noise;
        cfg.emulate = true;
        cfg.hardware.vacuum_lost = policy;
        let rep = deploy_emulated(&cfg).expect("deploy");
        let mut ev = EvalConfig::new(PipelineVersion::V1, noise, 1, seed);
        ev.cell = cell.clone();
        let sim = run_episode(&ev, seed).expect("sim");
        let d = rep.metrics.slots_filled_rate;
        let s = sim.metrics.slots_filled as f64 / sim.metrics.slot_success.len().max(1) as f64;
        dep_sum += d;
        sim_sum += s;
        let losses: Vec<String> = rep
            .deploy
            .faults
            .iter()
            .filter(|f| format!("{:?}", f.kind) == "VacuumLost")
            .map(|f| f.detail.clone())
            .collect();
        println!(
            "seed {seed}: deploy {d:.3} sim {s:.3} failure {:?} vacuum losses {losses:?}",
            rep.deploy.failure_reason
        );
        if d != s {
            // where the runs part: their counters side by side
            let (a, b) = (&rep.metrics.per_episode[0].log, &sim.log);
            println!(
                "  deploy: {} steps, picks {}, topples {}, corrections {}, failures {:?}",
                a.steps, a.stats.picks, a.stats.topples, a.stats.corrections, a.stats.failures
            );
            println!(
                "  sim:    {} steps, picks {}, topples {}, corrections {}, failures {:?}",
                b.steps, b.stats.picks, b.stats.topples, b.stats.corrections, b.stats.failures
            );
        }
    }
    let n = seeds as f64;
    println!(
        "mean slots filled: deploy {:.3}, simulation {:.3} ({seeds} seeds, noise {}, vacuum_lost {policy:?})",
        dep_sum / n,
        sim_sum / n,
        noise.name()
    );
}
