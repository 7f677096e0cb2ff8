//! Calibrating `tool.damage_force_n`: the distribution of contact forces
//! the scripted V1 pipeline (Sec. VI-C) produces on the default 9-bar task,
//! per kind of contact and per kind of pipeline step.
//!
//! The world's force probe ([`SimWorld::enable_force_probe`]) records every
//! contact run whose total force exceeds a low floor (`--floor-n`, default
//! 5 N) with its peak; the threshold filters reports only, so the episodes
//! are the ones `tightpack eval --pipeline v1` runs on the same seeds. Each
//! run is labelled with the pipeline step it happened in: the step's
//! outcome, and whether an object fell off the cup in that step. The report
//! gives the quantiles of the peaks per class and, per candidate threshold,
//! the contact runs per episode whose peak exceeds it (a lower bound on the
//! damage events at that threshold: a run can cross it more than once).
//!
//! `cargo run --release -p tightpack-scripted --example damage_forces -- [--episodes 10] [--seed 1000] [--noise none,low,high] [--floor-n 5] [--out bench/results/damage-forces]`
//!
//! Writes `OUT.json` (every peak with its labels) and `OUT.md` (the tables);
//! `python scripts/plot_damage_forces.py OUT.json` draws `OUT.png`.
use rayon::prelude::*;
use serde_json::json;
use std::collections::BTreeMap;
use tightpack_env::config::CellConfig;
use tightpack_env::scenario::{build_scenario, ScenarioConfig};
use tightpack_env::world::{ContactClass, ForcePeak};
use tightpack_scripted::cell::Cell;
use tightpack_scripted::noise::NoiseLevel;
use tightpack_scripted::pipeline::{
    PackingPolicy, PackingTask, PipelineParams, PipelineVersion, ScriptedPipeline, StepOutcome,
};
use tightpack_scripted::sim_cell::{SimCell, SimCellOptions};

/// Candidate thresholds (N).
const THRESHOLDS_N: [f64; 9] = [20.0, 40.0, 60.0, 80.0, 100.0, 150.0, 200.0, 300.0, 500.0];

struct Labelled {
    peak: ForcePeak,
    step: usize,
    outcome: String,
    drop_in_step: bool,
}

struct Episode {
    noise: NoiseLevel,
    seed: u64,
    peaks: Vec<Labelled>,
    drops: u64,
    completed: bool,
}

fn outcome_name(o: &StepOutcome) -> String {
    match o {
        StepOutcome::Transferred { .. } => "transferred".into(),
        StepOutcome::Progress(None) => "progress".into(),
        StepOutcome::Progress(Some(r)) => format!("progress:{}", r.name()),
        StepOutcome::Done => "done".into(),
        StepOutcome::Failed(r) => format!("failed:{}", r.name()),
        StepOutcome::Placing { slot } => format!("placing:{slot}"),
        StepOutcome::Deciding(k) => format!("deciding:{}", k.name()),
    }
}

fn run(
    cell: &CellConfig,
    scenario: &ScenarioConfig,
    noise: NoiseLevel,
    seed: u64,
) -> Result<Episode, String> {
    let sc = build_scenario(cell, scenario, seed).map_err(|e| e.to_string())?;
    let task =
        PackingTask::new(cell, &scenario.object, sc.target.clone()).map_err(|e| e.to_string())?;
    let mut sim = SimCell::new(
        sc.world,
        SimCellOptions {
            noise,
            seed,
            provide_mask: true,
            ..SimCellOptions::default()
        },
    )
    .map_err(|e| e.to_string())?;
    sim.world_mut().enable_force_probe();
    let mut policy = ScriptedPipeline::new(
        PipelineVersion::V1,
        PipelineParams::paper(&task, noise),
        noise,
    );
    policy.reset(&task, seed);
    let mut peaks = Vec::new();
    let mut completed = false;
    for step in 0..6 * task.count.max(1) {
        let before = sim.event_counts().detached;
        let o = policy.step(&mut sim as &mut dyn Cell, &task);
        let drop_in_step = sim.event_counts().detached > before;
        let outcome = outcome_name(&o);
        for peak in sim.world_mut().take_force_peaks(false) {
            peaks.push(Labelled {
                peak,
                step,
                outcome: outcome.clone(),
                drop_in_step,
            });
        }
        match o {
            StepOutcome::Done => {
                completed = true;
                break;
            }
            StepOutcome::Failed(_) => break,
            _ => {}
        }
    }
    for peak in sim.world_mut().take_force_peaks(true) {
        peaks.push(Labelled {
            peak,
            step: usize::MAX,
            outcome: "end".into(),
            drop_in_step: false,
        });
    }
    Ok(Episode {
        noise,
        seed,
        peaks,
        drops: sim.event_counts().detached,
        completed,
    })
}

fn quantile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let i = ((sorted.len() - 1) as f64 * q).round() as usize;
    sorted[i]
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let arg = |k: &str, d: &str| -> String {
        args.iter()
            .position(|a| a == k)
            .and_then(|i| args.get(i + 1).cloned())
            .unwrap_or_else(|| d.to_string())
    };
    let episodes: u64 = arg("--episodes", "10").parse()?;
    let seed0: u64 = arg("--seed", "1000").parse()?;
    let floor_n: f64 = arg("--floor-n", "5").parse()?;
    let out = arg("--out", "bench/results/damage-forces");
    let noises: Vec<NoiseLevel> = arg("--noise", "none,low,high")
        .split(',')
        .map(|s| s.parse::<NoiseLevel>())
        .collect::<Result<_, _>>()?;
    let mut cell = CellConfig::default();
    cell.tool.damage_force_n = floor_n;
    let scenario = ScenarioConfig::default();
    let jobs: Vec<(NoiseLevel, u64)> = noises
        .iter()
        .flat_map(|&n| (0..episodes).map(move |i| (n, seed0 + i)))
        .collect();
    let eps: Vec<Episode> = jobs
        .par_iter()
        .map(|&(n, s)| run(&cell, &scenario, n, s))
        .collect::<Result<_, _>>()?;

    let mut md = String::new();
    md.push_str(&format!(
        "# Contact forces of V1 on the default task\n\n`cargo run --release -p tightpack-scripted --example damage_forces -- --episodes {episodes} --seed {seed0} --noise {} --floor-n {floor_n} --out {out}`\n\n\
         Every contact run above {floor_n} N, by class: its peak total force (N). \"held\": an object of the pair was on the cup.\n\n",
        arg("--noise", "none,low,high")
    ));
    let mut summary = Vec::new();
    for &n in &noises {
        let mine: Vec<&Episode> = eps.iter().filter(|e| e.noise == n).collect();
        let ne = mine.len().max(1) as f64;
        md.push_str(&format!(
            "## noise {} ({} episodes, {} completed, {} drops)\n\n",
            n.name(),
            mine.len(),
            mine.iter().filter(|e| e.completed).count(),
            mine.iter().map(|e| e.drops).sum::<u64>()
        ));
        md.push_str(
            "| class | runs/episode | p50 | p90 | p99 | max |\n|---|---|---|---|---|---|\n",
        );
        let mut by_class: BTreeMap<(ContactClass, bool), Vec<f64>> = BTreeMap::new();
        for e in &mine {
            for l in &e.peaks {
                by_class
                    .entry((l.peak.class, l.peak.held))
                    .or_default()
                    .push(l.peak.peak_n);
            }
        }
        for ((c, held), v) in &mut by_class {
            v.sort_by(f64::total_cmp);
            md.push_str(&format!(
                "| {}{} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} |\n",
                c.name(),
                if *held { " (held)" } else { "" },
                v.len() as f64 / ne,
                quantile(v, 0.5),
                quantile(v, 0.9),
                quantile(v, 0.99),
                v.last().copied().unwrap_or(f64::NAN)
            ));
        }
        md.push_str("\nRuns per episode whose peak exceeds a threshold (all classes), and the steps they fall in:\n\n| threshold (N) | runs/episode | episodes with any | in steps with a drop | by step outcome |\n|---|---|---|---|---|\n");
        let mut rows = Vec::new();
        for &t in &THRESHOLDS_N {
            let over: Vec<&Labelled> = mine
                .iter()
                .flat_map(|e| e.peaks.iter())
                .filter(|l| l.peak.peak_n > t)
                .collect();
            let with_any = mine
                .iter()
                .filter(|e| e.peaks.iter().any(|l| l.peak.peak_n > t))
                .count();
            let mut by_outcome: BTreeMap<String, usize> = BTreeMap::new();
            for l in &over {
                *by_outcome.entry(l.outcome.clone()).or_default() += 1;
            }
            let drops = over.iter().filter(|l| l.drop_in_step).count();
            md.push_str(&format!(
                "| {t:.0} | {:.2} | {with_any}/{} | {drops} | {} |\n",
                over.len() as f64 / ne,
                mine.len(),
                by_outcome
                    .iter()
                    .map(|(k, v)| format!("{k} {v}"))
                    .collect::<Vec<_>>()
                    .join(", ")
            ));
            rows.push(json!({
                "threshold_n": t,
                "runs_per_episode": over.len() as f64 / ne,
                "episodes_with_any": with_any,
                "in_steps_with_drop": drops,
                "by_outcome": by_outcome,
            }));
        }
        md.push('\n');
        summary.push(json!({"noise": n.name(), "episodes": mine.len(), "thresholds": rows}));
    }
    let peaks: Vec<_> = eps
        .iter()
        .flat_map(|e| {
            e.peaks.iter().map(move |l| {
                json!({
                    "noise": e.noise.name(), "seed": e.seed, "class": l.peak.class.name(),
                    "held": l.peak.held, "peak_n": l.peak.peak_n, "start_s": l.peak.start_s,
                    "end_s": l.peak.end_s, "step": if l.step == usize::MAX { None } else { Some(l.step) },
                    "outcome": l.outcome, "drop_in_step": l.drop_in_step,
                })
            })
        })
        .collect();
    let doc = json!({
        "command": format!("cargo run --release -p tightpack-scripted --example damage_forces -- {}", args.join(" ")),
        "floor_n": floor_n, "episodes_per_noise": episodes, "seed": seed0,
        "summary": summary, "peaks": peaks,
    });
    if let Some(dir) = std::path::Path::new(&out).parent() {
        std::fs::create_dir_all(dir)?;
    }
    std::fs::write(format!("{out}.json"), serde_json::to_string_pretty(&doc)?)?;
    std::fs::write(format!("{out}.md"), &md)?;
    print!("{md}");
    Ok(())
}
