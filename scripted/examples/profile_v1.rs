//! Where the wall time of a scripted episode goes: the cell calls (physics
//! while moving/holding, rendering while capturing) against the pipeline's
//! own computation (perception, planning), timed by a wrapping cell.
//!
//! `cargo run --release -p tightpack-scripted --example profile_v1 -- [--pipeline v1] [--seed 0] [--noise low] [--no-sleeping]`
/// The allocator of the Python extension (see python/src/lib.rs).
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;
use std::str::FromStr;
use std::time::{Duration, Instant};
use tightpack_env::config::CellConfig;
use tightpack_env::scenario::{build_scenario, ScenarioConfig};
use tightpack_env::Pose;
use tightpack_scripted::cell::{CameraId, Capture, Cell, CellError, MotionOutcome, Waypoint};
use tightpack_scripted::noise::NoiseLevel;
use tightpack_scripted::pipeline::{
    run_policy, PackingTask, PipelineParams, PipelineVersion, ScriptedPipeline,
};
use tightpack_scripted::sim_cell::{SimCell, SimCellOptions};

/// Times every call into the wrapped cell.
struct Timed<C: Cell> {
    inner: C,
    motion: Duration,
    capture: Duration,
    hold: Duration,
    other: Duration,
    captures: usize,
    /// Per commanded speed (m/s, the motion's fastest waypoint): motions,
    /// ticks and wall time.
    by_speed: std::collections::BTreeMap<u64, (usize, u64, Duration)>,
}

impl<C: Cell> Timed<C> {
    fn time<T>(acc: &mut Duration, f: impl FnOnce() -> T) -> T {
        let t = Instant::now();
        let r = f();
        *acc += t.elapsed();
        r
    }
}

impl<C: Cell> Cell for Timed<C> {
    fn move_through(&mut self, w: &[Waypoint]) -> Result<MotionOutcome, CellError> {
        let inner = &mut self.inner;
        let (t0, ticks0) = (Instant::now(), inner.elapsed_ticks());
        let r = Self::time(&mut self.motion, || inner.move_through(w));
        let v = w.iter().map(|p| p.speed_mps).fold(0.0, f64::max);
        let e = self
            .by_speed
            .entry((v * 1000.0).round() as u64)
            .or_default();
        e.0 += 1;
        e.1 += self.inner.elapsed_ticks() - ticks0;
        e.2 += t0.elapsed();
        r
    }
    fn suction(&mut self, on: bool) -> Result<bool, CellError> {
        let inner = &mut self.inner;
        Self::time(&mut self.other, || inner.suction(on))
    }
    fn vacuum_ok(&self) -> bool {
        self.inner.vacuum_ok()
    }
    fn capture(&mut self, camera: CameraId) -> Result<Capture, CellError> {
        self.captures += 1;
        let inner = &mut self.inner;
        Self::time(&mut self.capture, || inner.capture(camera))
    }
    fn hold(&mut self, d: f64) -> Result<(), CellError> {
        let inner = &mut self.inner;
        Self::time(&mut self.hold, || inner.hold(d))
    }
    fn stop(&mut self) {
        self.inner.stop()
    }
    fn tool_pose(&self) -> Pose {
        self.inner.tool_pose()
    }
    fn elapsed_ticks(&self) -> u64 {
        self.inner.elapsed_ticks()
    }
    fn tick_s(&self) -> f64 {
        self.inner.tick_s()
    }
}

fn main() {
    tightpack_scripted::alloc::retain_freed_memory();
    let args: Vec<String> = std::env::args().collect();
    let get = |k: &str| {
        args.iter()
            .position(|a| a == k)
            .and_then(|i| args.get(i + 1).cloned())
    };
    let version = PipelineVersion::from_str(&get("--pipeline").unwrap_or("v1".into())).unwrap();
    let seed: u64 = get("--seed").map_or(0, |s| s.parse().unwrap());
    let noise = NoiseLevel::from_str(&get("--noise").unwrap_or("low".into())).unwrap();
    let mut cfg = CellConfig::default();
    cfg.physics.sleeping = !args.iter().any(|a| a == "--no-sleeping");
    let scfg = ScenarioConfig::default();
    let t0 = Instant::now();
    let sc = build_scenario(&cfg, &scfg, seed).unwrap();
    let t_scene = t0.elapsed();
    let task = PackingTask::for_target(sc.world.config(), sc.target.clone()).unwrap();
    let sim = SimCell::new(
        sc.world,
        SimCellOptions {
            noise,
            seed,
            ..SimCellOptions::default()
        },
    )
    .unwrap();
    let mut cell = Timed {
        inner: sim,
        motion: Duration::ZERO,
        capture: Duration::ZERO,
        hold: Duration::ZERO,
        other: Duration::ZERO,
        captures: 0,
        by_speed: Default::default(),
    };
    let mut policy = ScriptedPipeline::new(version, PipelineParams::paper(&task, noise), noise);
    let t1 = Instant::now();
    let log = run_policy(&mut policy, &mut cell, &task, seed, 6 * task.count);
    let total = t1.elapsed();
    let ticks = cell.inner.elapsed_ticks();
    let cell_s = (cell.motion + cell.capture + cell.hold + cell.other).as_secs_f64();
    println!(
        "{} seed {seed} noise {noise}: completed {}",
        version.name(),
        log.completed
    );
    println!(
        "scenario build (settling the pile): {:.3} s",
        t_scene.as_secs_f64()
    );
    println!(
        "episode wall time:                  {:.3} s",
        total.as_secs_f64()
    );
    println!(
        "  physics while moving: {:.3} s, holding: {:.3} s, suction: {:.3} s ({ticks} ticks, {:.0} ticks/s)",
        cell.motion.as_secs_f64(),
        cell.hold.as_secs_f64(),
        cell.other.as_secs_f64(),
        ticks as f64 / (cell.motion + cell.hold + cell.other).as_secs_f64()
    );
    println!(
        "  captures: {:.3} s ({} frames, {:.1} ms each)",
        cell.capture.as_secs_f64(),
        cell.captures,
        cell.capture.as_secs_f64() * 1e3 / cell.captures.max(1) as f64
    );
    println!(
        "  pipeline computation (perception, planning): {:.3} s",
        total.as_secs_f64() - cell_s
    );
    println!("  motions by commanded speed (fastest waypoint):");
    for (mmps, (n, t, d)) in &cell.by_speed {
        println!(
            "    {:>5.3} m/s: {n:>3} motions, {t:>6} ticks, {:.3} s",
            *mmps as f64 / 1000.0,
            d.as_secs_f64()
        );
    }
}
