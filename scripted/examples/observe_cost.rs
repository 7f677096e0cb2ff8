//! What the observation costs a primitive-level step: the median time of
//! the episode core's observation through the simulated cell (two
//! native-resolution captures without the arm, resampled into the id's
//! cameras) against the median time of a whole `PackResidual-v0` step, on
//! the default 9-bar task.
//!
//! `cargo run --release -p tightpack-scripted --example observe_cost -- [--cell config/cell.toml] [--steps 12] [--seed 0]`
use std::time::Instant;
use tightpack_scripted::cell::CameraId;
use tightpack_scripted::gym::episode::{Episode, Truth};
use tightpack_scripted::gym::options::EnvOptions;
use tightpack_scripted::gym::registry::make_env;
use tightpack_scripted::gym::residual;
use tightpack_scripted::gym::sim_env::TIME_PENALTY;
use tightpack_scripted::pipeline::PackingTask;
use tightpack_scripted::sim_cell::{SimCell, SimCellOptions};

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let arg = |k: &str, d: &str| -> String {
        args.iter()
            .position(|a| a == k)
            .and_then(|i| args.get(i + 1).cloned())
            .unwrap_or_else(|| d.to_string())
    };
    let steps: usize = arg("--steps", "12").parse()?;
    let seed: u64 = arg("--seed", "0").parse()?;
    let cell_path = arg("--cell", "");
    let json = if cell_path.is_empty() {
        r#"{"noise": "low"}"#.to_string()
    } else {
        format!(r#"{{"noise": "low", "cell": "{cell_path}"}}"#)
    };
    let opts = EnvOptions::from_json(&json)?;
    let cell = opts.cell_config()?;
    // the observation alone, on the episode's first state
    let sc = tightpack_env::scenario::build_scenario(&cell, &opts.scenario, seed)?;
    let task = PackingTask::for_target(sc.world.config(), sc.target)?;
    let mut sim = SimCell::new(
        sc.world,
        SimCellOptions {
            noise: opts.noise,
            seed,
            provide_mask: true,
            camera_noise: opts.camera_noise,
            ..SimCellOptions::default()
        },
    )?;
    let spec = residual::spec(&opts, &cell);
    let truth = Truth {
        world: sim.world(),
        events: sim.event_counts(),
    };
    let mut ep = Episode::new(
        spec,
        &opts,
        &cell,
        &[CameraId::Init, CameraId::Goal],
        task,
        Some(truth),
        TIME_PENALTY,
    )?;
    let mut obs = Vec::new();
    for _ in 0..steps {
        let t = Instant::now();
        ep.observe(&mut sim);
        obs.push(t.elapsed().as_secs_f64());
    }
    // whole steps of the id (zero residual = V1), observation included
    let mut env = make_env(residual::ID, &json)?;
    env.reset(seed)?;
    let mut step = Vec::new();
    for _ in 0..steps {
        let t = Instant::now();
        let r = env.step(&[0.0; 8])?;
        step.push(t.elapsed().as_secs_f64());
        if r.terminated {
            env.reset(seed + 1)?;
        }
    }
    let (o, s) = (median(obs), median(step));
    println!(
        "{{\"cameras\": [{}, {}], \"observe_ms_median\": {:.2}, \"step_ms_median\": {:.1}, \"observe_share\": {:.4}}}",
        cell.init_camera.width,
        cell.init_camera.height,
        1e3 * o,
        1e3 * s,
        o / s
    );
    Ok(())
}
