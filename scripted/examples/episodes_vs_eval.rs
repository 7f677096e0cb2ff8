//! Do the primitive-level ids' episodes match the pipeline they wrap? On
//! the same seeds, each id under its scripted action (PackResidual-v0: the
//! zero residual; PackPlace-v0: V2's own TIGHTPUSHPLACE plan;
//! PackPrimitive-v1: V1's own decision at each decision point) against `tightpack eval --pipeline v1` (and v2,
//! PackPlace-v0's pipeline: V2 with the placement as the action), scored
//! the same way (the paper's metrics of the final state, Sec. VI-B).
//!
//! `cargo run --release -p tightpack-scripted --example episodes_vs_eval -- [--episodes 50] [--seed 2000] [--noise low,high] [--jobs v1,residual,primitive,v2,place] [--out bench/results/episodes-vs-eval]`
//!
//! Writes `OUT.json` (every episode) and `OUT.md` (means, 95 % intervals
//! over episodes, and the difference to V1).
use rayon::prelude::*;
use serde_json::json;
use tightpack_scripted::eval::{run_episode, EvalConfig};
use tightpack_scripted::gym::rollout::{self, RolloutPolicy};
use tightpack_scripted::gym::{place, primitive, residual};
use tightpack_scripted::noise::NoiseLevel;
use tightpack_scripted::pipeline::PipelineVersion;

const KEYS: [&str; 5] = [
    "slots_filled_rate",
    "transfer_success_rate",
    "volumetric_error_pct",
    "recall_5mm",
    "recall_10mm",
];

#[derive(Clone, Copy)]
enum Job {
    Eval(PipelineVersion),
    Env(&'static str),
}

impl Job {
    fn name(self) -> String {
        match self {
            Job::Eval(v) => format!("eval {}", v.name()),
            Job::Env(id) => format!("{} scripted", id.trim_start_matches("tightpack/")),
        }
    }
}

fn run(job: Job, noise: NoiseLevel, seed: u64) -> Result<Vec<f64>, String> {
    match job {
        Job::Eval(v) => {
            let cfg = EvalConfig::new(v, noise, 1, seed);
            let r = run_episode(&cfg, seed).map_err(|e| e.to_string())?;
            let m = &r.metrics;
            let rec = |k: &str| m.pose_recall.get(k).copied().unwrap_or(0.0);
            Ok(vec![
                m.slots_filled as f64 / m.num_slots.max(1) as f64,
                m.objects_transferred as f64 / m.num_objects.max(1) as f64,
                m.volumetric_error_pct,
                rec("5"),
                rec("10"),
            ])
        }
        Job::Env(id) => {
            let json = format!(r#"{{"noise": "{}", "image_size": 16}}"#, noise.name());
            let e = rollout::run_episode(id, &json, seed, RolloutPolicy::Scripted)
                .map_err(|e| e.to_string())?;
            Ok(KEYS.iter().map(|k| e.metric(k)).collect())
        }
    }
}

fn mean_ci(v: &[f64]) -> (f64, f64) {
    let n = v.len() as f64;
    let m = v.iter().sum::<f64>() / n;
    if v.len() < 2 {
        return (m, 0.0);
    }
    let var = v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0);
    (m, 1.96 * (var / n).sqrt())
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let arg = |k: &str, d: &str| -> String {
        args.iter()
            .position(|a| a == k)
            .and_then(|i| args.get(i + 1).cloned())
            .unwrap_or_else(|| d.to_string())
    };
    let episodes: u64 = arg("--episodes", "50").parse()?;
    let seed0: u64 = arg("--seed", "2000").parse()?;
    let out = arg("--out", "bench/results/episodes-vs-eval");
    let noises: Vec<NoiseLevel> = arg("--noise", "low,high")
        .split(',')
        .map(|s| s.parse::<NoiseLevel>())
        .collect::<Result<_, _>>()?;
    // --jobs: a subset of v1,residual,primitive,v2,place (each env row needs
    // its reference: v1 for residual and primitive, v2 for place)
    let all = [
        ("v1", Job::Eval(PipelineVersion::V1)),
        ("residual", Job::Env(residual::ID)),
        ("primitive", Job::Env(primitive::ID)),
        ("v2", Job::Eval(PipelineVersion::V2)),
        ("place", Job::Env(place::ID)),
    ];
    let wanted = arg("--jobs", "v1,residual,primitive,v2,place");
    let wanted: Vec<&str> = wanted.split(',').collect();
    if let Some(bad) = wanted.iter().find(|w| !all.iter().any(|(n, _)| n == *w)) {
        return Err(format!("--jobs: unknown {bad:?} (v1, residual, primitive, v2, place)").into());
    }
    let jobs: Vec<Job> = all
        .iter()
        .filter(|(n, _)| wanted.contains(n))
        .map(|(_, j)| *j)
        .collect();
    let position = |j: Job| jobs.iter().position(|x| x.name() == j.name());
    let work: Vec<(usize, NoiseLevel, u64)> = noises
        .iter()
        .flat_map(|&n| {
            let nj = jobs.len();
            (0..episodes).flat_map(move |i| (0..nj).map(move |j| (j, n, seed0 + i)))
        })
        .collect();
    let t0 = std::time::Instant::now();
    let res: Vec<Result<Vec<f64>, String>> = work
        .par_iter()
        .map(|&(j, n, s)| run(jobs[j], n, s))
        .collect();
    let mut md = format!(
        "# Primitive-level episodes against the pipeline, same seeds\n\n\
         `cargo run --release -p tightpack-scripted --example episodes_vs_eval -- --episodes {episodes} --seed {seed0} --noise {} --jobs {} --out {out}` ({:.0} s wall)\n\n\
         Mean over episodes ± 95 % interval (1.96 standard errors); Δ: the difference of the means to the row it is compared with (eval v1 for PackResidual and PackPrimitive, eval v2 for PackPlace), relative for the rates and the recall, in points for the volumetric error.\n\n",
        arg("--noise", "low,high"),
        wanted.join(","),
        t0.elapsed().as_secs_f64()
    );
    let mut per = Vec::new();
    let mut summary = Vec::new();
    for &n in &noises {
        md.push_str(&format!("## noise {}\n\n| run | ", n.name()));
        md.push_str(&KEYS.join(" | "));
        md.push_str(" | identical episodes |\n|---|");
        md.push_str(&"---|".repeat(KEYS.len() + 1));
        md.push('\n');
        let mut means: Vec<Vec<f64>> = Vec::new();
        let mut all_rows: Vec<Vec<Vec<f64>>> = Vec::new();
        for (j, job) in jobs.iter().enumerate() {
            let rows: Vec<Vec<f64>> = work
                .iter()
                .zip(&res)
                .filter(|((jj, nn, _), _)| *jj == j && *nn == n)
                .map(|((_, _, s), r)| {
                    let v = r.clone().unwrap_or_else(|e| {
                        eprintln!("{} seed {s}: {e}", job.name());
                        vec![f64::NAN; KEYS.len()]
                    });
                    per.push(json!({"run": job.name(), "noise": n.name(), "seed": s, "metrics": KEYS.iter().zip(&v).map(|(k, x)| (k.to_string(), json!(x))).collect::<serde_json::Map<_, _>>()}));
                    v
                })
                .collect();
            let reference = match job {
                Job::Env(id) if *id == place::ID => position(Job::Eval(PipelineVersion::V2)),
                Job::Env(_) => position(Job::Eval(PipelineVersion::V1)),
                Job::Eval(_) => None,
            };
            let mut cells = Vec::new();
            let mut m_row = Vec::new();
            let mut keyed = serde_json::Map::new();
            for (k, key) in KEYS.iter().enumerate() {
                let col: Vec<f64> = rows
                    .iter()
                    .map(|r| r[k])
                    .filter(|x| x.is_finite())
                    .collect();
                let (m, h) = mean_ci(&col);
                m_row.push(m);
                let delta = reference.map(|r: usize| {
                    let base: f64 = means[r][k];
                    if *key == "volumetric_error_pct" {
                        format!(" (Δ {:+.2})", m - base)
                    } else if base.abs() > 1e-12 {
                        format!(" (Δ {:+.1} %)", 100.0 * (m - base) / base)
                    } else {
                        String::new()
                    }
                });
                cells.push(format!("{m:.3} ± {h:.3}{}", delta.unwrap_or_default()));
                keyed.insert(
                    key.to_string(),
                    json!({"mean": m, "ci95": h, "n": col.len()}),
                );
            }
            means.push(m_row);
            // episodes whose every metric equals the reference run's on the
            // same seed, bit for bit
            let identical = reference.map(|r| {
                rows.iter()
                    .zip(&all_rows[r])
                    .filter(|(a, b)| {
                        a.iter()
                            .zip(b.iter())
                            .all(|(x, y)| x.to_bits() == y.to_bits())
                    })
                    .count()
            });
            let ident_cell =
                identical.map_or("—".to_string(), |c| format!("{c} of {}", rows.len()));
            md.push_str(&format!(
                "| {} | {} | {ident_cell} |\n",
                job.name(),
                cells.join(" | ")
            ));
            summary.push(json!({"run": job.name(), "noise": n.name(), "metrics": keyed, "identical_to_reference": identical}));
            all_rows.push(rows);
        }
        md.push('\n');
    }
    let doc = json!({
        "command": format!("cargo run --release -p tightpack-scripted --example episodes_vs_eval -- {}", args.join(" ")),
        "episodes": episodes, "seed": seed0, "summary": summary, "per_episode": per,
    });
    if let Some(dir) = std::path::Path::new(&out).parent() {
        std::fs::create_dir_all(dir)?;
    }
    std::fs::write(format!("{out}.json"), serde_json::to_string_pretty(&doc)?)?;
    std::fs::write(format!("{out}.md"), &md)?;
    print!("{md}");
    Ok(())
}
