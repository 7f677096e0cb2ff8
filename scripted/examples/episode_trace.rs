//! Trace one scripted episode step by step: each step's outcome and stats,
//! and after it every object's face, bin and offset from its nearest slot
//! (ground truth, for debugging the pipeline; the policy never sees it).
//!
//! `cargo run -p tightpack-scripted --example episode_trace -- [--pipeline v1] [--seed 0] [--noise low] [--init] [--scenario FILE] [--cell FILE] [--no-mask]`
//! (`--init`: the source bin's objects too; `--no-mask`: geometric segmentation)
use std::str::FromStr;
use tightpack_env::config::CellConfig;
use tightpack_env::scenario::{build_scenario, ScenarioConfig};
use tightpack_scripted::noise::NoiseLevel;
use tightpack_scripted::perception::face_up;
use tightpack_scripted::pipeline::{
    PackingPolicy, PackingTask, PipelineParams, PipelineVersion, ScriptedPipeline, StepOutcome,
};
use tightpack_scripted::sim_cell::{SimCell, SimCellOptions};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let get = |k: &str| {
        args.iter()
            .position(|a| a == k)
            .and_then(|i| args.get(i + 1).cloned())
    };
    let version = PipelineVersion::from_str(&get("--pipeline").unwrap_or("v1".into())).unwrap();
    let seed: u64 = get("--seed").map_or(0, |s| s.parse().unwrap());
    let noise = NoiseLevel::from_str(&get("--noise").unwrap_or("low".into())).unwrap();
    let cfg = get("--cell").map_or_else(CellConfig::default, |p| {
        CellConfig::from_file(&p).unwrap_or_else(|e| panic!("{p}: {e}"))
    });
    let scfg = get("--scenario").map_or_else(ScenarioConfig::default, |p| {
        let s = std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("{p}: {e}"));
        ScenarioConfig::from_toml_str(&s).unwrap_or_else(|e| panic!("{p}: {e}"))
    });
    let sc = build_scenario(&cfg, &scfg, seed).unwrap();
    if !sc.redropped.is_empty() {
        println!(
            "start: objects dropped again into B_init: {:?}",
            sc.redropped
        );
    }
    let task = PackingTask::for_target(sc.world.config(), sc.target.clone()).unwrap();
    let mut cell = SimCell::new(
        sc.world,
        SimCellOptions {
            noise,
            seed,
            provide_mask: !args.iter().any(|a| a == "--no-mask"),
            ..SimCellOptions::default()
        },
    )
    .unwrap();
    let mut policy = ScriptedPipeline::new(version, PipelineParams::paper(&task, noise), noise);
    policy.reset(&task, seed);
    {
        let w = cell.world();
        let ib = &cfg.init_bin;
        for i in 0..w.num_objects() {
            let t = w.object_pose(i).translation.vector;
            if (t.x - ib.pose.xyz_m[0]).abs() > ib.inner_size_m[0] / 2.0
                || (t.y - ib.pose.xyz_m[1]).abs() > ib.inner_size_m[1] / 2.0
            {
                println!(
                    "start: obj {i} OUTSIDE the init bin at {:.3?}",
                    t.as_slice()
                );
            }
        }
    }
    for step in 0..6 * task.count {
        let out = policy.step(&mut cell, &task);
        let st = policy.stats();
        println!(
            "step {step}: {out:?}  transfers {} picks {} topples {} corrections {} failures {:?}",
            st.transfers, st.picks, st.topples, st.corrections, st.failures
        );
        let w = cell.world();
        for i in 0..w.num_objects() {
            let p = w.object_pose(i);
            let (face, tilt) = face_up(&w.object_info(i).size_m, &p);
            let t = p.translation.vector;
            let in_goal = (0..cfg.num_goal_bins()).any(|k| {
                let b = cfg.goal_bin_at(k).expect("k < num_goal_bins");
                let gb = b.pose.xyz_m;
                (t.x - gb[0]).abs() < b.inner_size_m[0] / 2.0
                    && (t.y - gb[1]).abs() < b.inner_size_m[1] / 2.0
            });
            let ib = cfg.init_bin.pose.xyz_m;
            let in_init = (t.x - ib[0]).abs() < cfg.init_bin.inner_size_m[0] / 2.0
                && (t.y - ib[1]).abs() < cfg.init_bin.inner_size_m[1] / 2.0;
            if !in_goal && !in_init {
                println!("   obj {i}: OUTSIDE every bin at {:.3?}", t.as_slice());
            }
            if in_init && args.iter().any(|a| a == "--init") {
                println!(
                    "   init obj {i} ({:.3?} m): {face:?} tilt {:.1} deg at {:.3?}",
                    w.object_info(i).size_m.as_slice(),
                    tilt.to_degrees(),
                    t.as_slice()
                );
            }
            if !in_goal {
                continue;
            }
            let (k, d) = task
                .target
                .slots
                .iter()
                .enumerate()
                .map(|(k, s)| (k, (s.pose.translation.vector - t).norm()))
                .min_by(|a, b| a.1.total_cmp(&b.1))
                .unwrap();
            println!(
                "   obj {i}: {face:?} tilt {:.1} deg at [{:.4}, {:.4}, {:.3}] yaw {:.1} deg, nearest slot {k} at {:.1} mm",
                tilt.to_degrees(),
                t.x,
                t.y,
                t.z,
                p.rotation.euler_angles().2.to_degrees(),
                d * 1e3
            );
        }
        if matches!(out, StepOutcome::Done | StepOutcome::Failed(_)) {
            for i in 0..w.num_objects() {
                let p = w.object_pose(i);
                println!(
                    "   final obj {i}: {:?} at {:.3?}",
                    face_up(&w.object_info(i).size_m, &p).0,
                    p.translation.vector.as_slice()
                );
            }
            break;
        }
    }
}
