//! Evaluation harness: N seeded episodes (seed = base + i) of a pipeline in
//! simulation, in parallel over episodes on an own rayon pool (results do not
//! depend on the thread count), with the paper's metrics (Sec. VI-B) and the
//! counters of Sec. VI-C, as a serde JSON report and a readable table.

use crate::cell::{CameraId, Cell, Waypoint};
use crate::noise::NoiseLevel;
use crate::pipeline::{
    expansion_noise_m, run_policy_observed, target_height_m, AsCell, PackingPolicy, PackingTask,
    PipelineParams, PipelineVersion, RunLog, ScriptedPipeline, StepOutcome,
};

use crate::robot_time::{RobotTime, RobotTimeParams, TimedCell};
use crate::sim_cell::{SegmentationErrors, SimCell, SimCellOptions};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use tightpack_env::config::CellConfig;
use tightpack_env::geom::PointCloud;
use tightpack_env::metrics::{assign_slots, EpisodeMetrics, MetricsParams, PlacedObject};
use tightpack_env::record::replay::ReplayInit;
use tightpack_env::record::{Recorder, RecordingMeta};
use tightpack_env::scenario::{build_scenario, ScenarioConfig};
use tightpack_env::world::SimWorld;
use tightpack_env::{TpError, TpResult};

/// What to evaluate.
#[derive(Debug, Clone)]
pub struct EvalConfig {
    /// Pipeline version.
    pub pipeline: PipelineVersion,
    /// Noise level (perception noise in the pipeline, execution noise in the cell).
    pub noise: NoiseLevel,
    /// Number of episodes.
    pub episodes: usize,
    /// Base seed; episode i uses `seed + i`.
    pub seed: u64,
    /// Worker threads (>= 1).
    pub threads: usize,
    /// The cell.
    pub cell: CellConfig,
    /// The scenario.
    pub scenario: ScenarioConfig,
    /// Step budget per episode (sense-act cycles). Default 6 x objects.
    pub max_steps: Option<usize>,
    /// Deliver the renderer's mask to perception (else the geometric segmenter).
    pub provide_mask: bool,
    /// Optional mask errors.
    pub segmentation_errors: Option<SegmentationErrors>,
    /// Metrics settings.
    pub metrics: MetricsParams,
    /// Real-robot time model.
    pub robot_time: RobotTimeParams,
    /// Write one MCAP recording per episode into this folder
    /// (`episode_<seed>.mcap`, with the `/replay/log` that
    /// `tightpack replay FILE --verify` re-simulates), or none.
    pub record_dir: Option<std::path::PathBuf>,
    /// Ticks between recorded world states and replay state hashes
    /// (default 24: 10 Hz at 1/240 s).
    pub record_every_ticks: u64,
    /// The parameters Sec. VI-E's ablations vary (all `None` by default:
    /// the paper's settings).
    pub ablation: Ablation,
}

/// The parameters of the paper's simulated ablations (Sec. VI-E, Fig. 9),
/// relative to the task so that one setting means the same on every
/// product and noise level. `None` keeps the paper's setting
/// ([`PipelineParams::paper`]).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Ablation {
    /// ADAPTIVEPUSH's expansion `eps` as a multiple of the noise level's
    /// maximum translation (at least 4 mm; Fig. 9 middle). Paper: 1.25.
    /// Range [0, 10].
    pub expansion_x_noise: Option<f64>,
    /// The pre-push raise `h` as a fraction of the object's height (Fig. 9
    /// right). Paper: 0.25. Range [0, 3].
    pub raise_x_height: Option<f64>,
    /// The constant-displacement baseline (Fig. 9 left) instead of
    /// TIGHTPUSHPLACE, with this displacement (m;
    /// [`PipelineParams::constant_push_m`]). Range [0, 0.1].
    pub constant_push_m: Option<f64>,
    /// The cell's execution-noise bounds as a multiple of the noise
    /// level's perception bounds ([`SimCellOptions::execution_noise_x`]).
    /// Ours: 0.2 (the paper lumps every source into perception). Range
    /// [0, 1].
    pub execution_noise_x: Option<f64>,
    /// The fine correction's no-progress rule
    /// ([`crate::correction::CorrectionParams::min_progress_m`]). Paper
    /// (Alg. 4, and our default): 0, off. Range [0, 0.01].
    pub min_progress_m: Option<f64>,
    /// A pull's drag past its end and back
    /// ([`crate::correction::CorrectionParams::pull_overshoot_m`]). Paper
    /// and default: 0. Range [0, 0.01].
    pub pull_overshoot_m: Option<f64>,
    /// A pull's turn past its end and back, as a fraction of the slot's cup
    /// twist lag
    /// ([`crate::correction::CorrectionParams::pull_yaw_overshoot_fraction`];
    /// not in the paper). 0 turns straight to the end (the paper's Alg. 4);
    /// default 1. Range [0, 3].
    pub pull_yaw_overshoot_fraction: Option<f64>,
    /// The re-pick of a part standing too high in the goal bin
    /// ([`crate::correction::CorrectionParams::repick_rise_fraction`]; not
    /// in the paper). 0 turns it off (the paper's Alg. 4); default 0.4.
    /// Range [0, 2].
    pub repick_rise_fraction: Option<f64>,
    /// Presses of a raised part too tilted for the cup to re-pick, per
    /// goal bin and run
    /// ([`crate::correction::CorrectionParams::max_presses`]; not in the
    /// paper). 0 turns them off; default 4. Range [0, 20].
    pub max_presses: Option<usize>,
}

impl Ablation {
    /// An error naming the field if a value is not finite or out of range.
    pub fn validate(&self) -> TpResult<()> {
        let fields = [
            (
                "ablation.expansion_x_noise",
                self.expansion_x_noise,
                10.0,
                "[0, 10]",
            ),
            (
                "ablation.raise_x_height",
                self.raise_x_height,
                3.0,
                "[0, 3]",
            ),
            (
                "ablation.constant_push_m",
                self.constant_push_m,
                0.1,
                "[0, 0.1]",
            ),
            (
                "ablation.execution_noise_x",
                self.execution_noise_x,
                1.0,
                "[0, 1]",
            ),
            (
                "ablation.min_progress_m",
                self.min_progress_m,
                0.01,
                "[0, 0.01]",
            ),
            (
                "ablation.pull_overshoot_m",
                self.pull_overshoot_m,
                0.01,
                "[0, 0.01]",
            ),
            (
                "ablation.pull_yaw_overshoot_fraction",
                self.pull_yaw_overshoot_fraction,
                3.0,
                "[0, 3]",
            ),
            (
                "ablation.repick_rise_fraction",
                self.repick_rise_fraction,
                2.0,
                "[0, 2]",
            ),
        ];
        for (name, v, hi, range) in fields {
            if let Some(v) = v {
                if !(v.is_finite() && (0.0..=hi).contains(&v)) {
                    return Err(TpError::config(name, v, range));
                }
            }
        }
        if let Some(n) = self.max_presses {
            if n > 20 {
                return Err(TpError::config("ablation.max_presses", n, "[0, 20]"));
            }
        }
        Ok(())
    }

    /// `params` (the paper's for `task` under `noise`) with these settings.
    pub fn apply(
        &self,
        mut params: PipelineParams,
        task: &PackingTask,
        noise: NoiseLevel,
    ) -> PipelineParams {
        if let Some(k) = self.expansion_x_noise {
            params.push.expansion_m = k * expansion_noise_m(noise);
        }
        if let Some(f) = self.raise_x_height {
            params.push.raise_m = f * target_height_m(task);
        }
        params.constant_push_m = self.constant_push_m;
        if let Some(m) = self.min_progress_m {
            params.correction.min_progress_m = m;
        }
        if let Some(m) = self.pull_overshoot_m {
            params.correction.pull_overshoot_m = m;
        }
        if let Some(f) = self.pull_yaw_overshoot_fraction {
            params.correction.pull_yaw_overshoot_fraction = f;
        }
        if let Some(f) = self.repick_rise_fraction {
            params.correction.repick_rise_fraction = f;
        }
        if let Some(n) = self.max_presses {
            params.correction.max_presses = n;
        }
        params
    }
}

/// The state after one placement of an episode (Fig. 10), from the ground
/// truth: written after every step that released an object into B_goal
/// and finished its fine corrections.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlacementTrace {
    /// The step (1-based) that ended with this placement.
    pub step: usize,
    /// The slot the object went to.
    pub slot: usize,
    /// Objects released into B_goal so far (this one included).
    pub transfers: usize,
    /// Fine corrections so far in the episode.
    pub corrections: usize,
    /// ADI (mm) of each slot filled so far ([`assign_slots`] over every
    /// object), in slot order; `None` for slots not filled yet or without
    /// an object of their product.
    pub adi_mm_per_slot: Vec<Option<f64>>,
}

impl EvalConfig {
    /// Defaults: the default cell and scenario, 1 thread, mask on.
    pub fn new(pipeline: PipelineVersion, noise: NoiseLevel, episodes: usize, seed: u64) -> Self {
        Self {
            pipeline,
            noise,
            episodes,
            seed,
            threads: 1,
            cell: CellConfig::default(),
            scenario: ScenarioConfig::default(),
            max_steps: None,
            provide_mask: true,
            segmentation_errors: None,
            metrics: MetricsParams::default(),
            robot_time: RobotTimeParams::default(),
            record_dir: None,
            record_every_ticks: 24,
            ablation: Ablation::default(),
        }
    }
}

/// The result of one episode.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct EpisodeResult {
    /// Episode seed.
    pub seed: u64,
    /// Metrics of the final state.
    pub metrics: EpisodeMetrics,
    /// The policy's log.
    pub log: RunLog,
    /// Estimated real-robot time.
    pub robot_time: RobotTime,
    /// Simulated time (s).
    pub sim_time_s: f64,
    /// Wall-clock time of the episode (s; a measurement, not used in simulation).
    pub wall_time_s: f64,
    /// Contacts above `tool.damage_force_n` in the episode (ground truth).
    #[serde(default)]
    pub damage_contacts: u64,
    /// Objects that fell off the cup in the episode (ground truth).
    #[serde(default)]
    pub drops: u64,
    /// The ground-truth state after each placement (Fig. 10).
    #[serde(default)]
    pub placements: Vec<PlacementTrace>,
    /// Every suction drag along the support (the fine correction's pulls),
    /// from the ground truth: how far the tool and the object moved.
    #[serde(default)]
    pub drags: Vec<DragTrace>,
}

/// One suction drag ([`crate::sim_cell::GripRecord::is_drag`]), from the
/// ground truth: diagnostics of the fine correction (issue 14), never seen
/// by a policy.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DragTrace {
    /// Planar tool travel while the vacuum held the object (mm).
    pub tool_mm: f64,
    /// Planar travel of the object (mm).
    pub object_mm: f64,
}

/// The aggregated report (the keys of `tightpack eval --json`).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct EvalReport {
    /// Pipeline name (`v1`..`v5`).
    pub pipeline: String,
    /// Noise level name.
    pub noise: String,
    /// Episodes run.
    pub episodes: usize,
    /// Base seed.
    pub seed: u64,
    /// Fraction of objects that ended inside the goal bin.
    pub transfer_success_rate: f64,
    /// Fraction of slots satisfying Eq. 1.
    pub slots_filled_rate: f64,
    /// Fraction of episodes in which every slot is filled.
    pub all_slots_filled_rate: f64,
    /// Mean volumetric error (%).
    pub volumetric_error_pct: f64,
    /// Mean ADI over assigned slots (mm).
    pub adi_mm_mean: f64,
    /// Mean pose recall by threshold (mm).
    pub pose_recall: BTreeMap<String, f64>,
    /// Topples per bin.
    pub topples_per_bin: f64,
    /// Fine corrections per bin.
    pub corrections_per_bin: f64,
    /// Pick attempts per transferred object.
    pub picks_per_transfer: f64,
    /// Planar push length the placements commanded per object placed (mm;
    /// Fig. 9's push displacement, [`PlacementPlan::push_distance_m`](crate::primitives::PlacementPlan::push_distance_m)).
    #[serde(default)]
    pub push_mm_per_placement: f64,
    /// Estimated real-robot time per bin (s).
    pub robot_time_s_per_bin: f64,
    /// Wall-clock time per bin (s).
    pub wall_time_s_per_bin: f64,
    /// Simulated time per bin (s).
    pub sim_time_s_per_bin: f64,
    /// Contacts above `tool.damage_force_n` per bin (ground truth).
    #[serde(default)]
    pub damage_contacts_per_bin: f64,
    /// Objects falling off the cup per bin (ground truth).
    #[serde(default)]
    pub drops_per_bin: f64,
    /// Failures by reason (summed over episodes).
    pub failures: BTreeMap<String, usize>,
    /// Per-episode results.
    pub per_episode: Vec<EpisodeResult>,
}

/// Run the scripted pipeline of `cfg` (version, noise, step budget) on any
/// [`Cell`] for `task`: the one policy loop shared by simulation
/// ([`run_episode`]) and the hardware adapter's deploy command.
pub fn run_scripted(
    cfg: &EvalConfig,
    cell: &mut dyn Cell,
    task: &PackingTask,
    seed: u64,
) -> RunLog {
    run_scripted_observed(cfg, cell, task, seed, &mut |_, _, _| {})
}

/// [`run_scripted`] with an observer after every step
/// ([`run_policy_observed`]).
pub fn run_scripted_observed<C: AsCell + ?Sized>(
    cfg: &EvalConfig,
    cell: &mut C,
    task: &PackingTask,
    seed: u64,
    observe: &mut dyn FnMut(&C, &dyn PackingPolicy, &StepOutcome),
) -> RunLog {
    let params = cfg
        .ablation
        .apply(PipelineParams::paper(task, cfg.noise), task, cfg.noise);
    let mut policy = ScriptedPipeline::new(cfg.pipeline, params, cfg.noise);
    let max_steps = cfg.max_steps.unwrap_or(6 * task.count.max(1));
    run_policy_observed(&mut policy, cell, task, seed, max_steps, observe)
}

/// The objects of `world` as the metrics see them (ground truth).
pub fn placed_objects(world: &SimWorld) -> Vec<PlacedObject> {
    (0..world.num_objects())
        .map(|i| PlacedObject {
            catalog: world.object_info(i).catalog.clone(),
            size_m: world.object_info(i).size_m,
            pose: world.object_pose(i),
        })
        .collect()
}

/// Move the tool home (out of both cameras' views) and let the bin settle
/// before the final observation of an episode. Errors are ignored: the final
/// capture is taken wherever the tool ended.
pub fn return_home(cell: &mut dyn Cell, task: &PackingTask) {
    let _ = cell.move_through(&[Waypoint::new(task.home, 0.25)]);
    let _ = cell.hold(0.5);
}

/// The paper's metrics of a final goal-camera `cloud`, with the pose metrics
/// from the ground truth of `world` (simulation or an emulated cell only).
pub fn world_metrics(
    world: &SimWorld,
    cloud: &PointCloud,
    task: &PackingTask,
    params: &MetricsParams,
) -> TpResult<EpisodeMetrics> {
    EpisodeMetrics::compute(cloud, &task.target, &placed_objects(world), params)
}

/// [`world_metrics`] of a task over one or several goal bins: `clouds[i]`
/// is the final cloud of the camera above goal bin `task.target.bins()[i]`.
pub fn world_metrics_bins(
    world: &SimWorld,
    clouds: &[&PointCloud],
    task: &PackingTask,
    params: &MetricsParams,
) -> TpResult<EpisodeMetrics> {
    EpisodeMetrics::compute_bins(clouds, &task.target, &placed_objects(world), params)
}

/// Run one episode with seed `seed`.
pub fn run_episode(cfg: &EvalConfig, seed: u64) -> TpResult<EpisodeResult> {
    let t0 = std::time::Instant::now();
    let sc = build_scenario(&cfg.cell, &cfg.scenario, seed)?;
    let task = PackingTask::for_target(sc.world.config(), sc.target.clone())?;
    let opts = SimCellOptions {
        noise: cfg.noise,
        seed,
        provide_mask: cfg.provide_mask,
        segmentation_errors: cfg.segmentation_errors,
        execution_noise_x: cfg.ablation.execution_noise_x,
        ..SimCellOptions::default()
    };
    let mut sim = SimCell::new(sc.world, opts)?;
    if let Some(dir) = &cfg.record_dir {
        std::fs::create_dir_all(dir)?;
        let scenario_toml = toml::to_string(&cfg.scenario)
            .map_err(|e| TpError::Io(format!("scenario as TOML: {e}")))?;
        let mut meta = RecordingMeta::sim(
            &cfg.cell,
            Some(scenario_toml),
            &cfg.scenario.object,
            seed,
            &format!("scripted-{}", cfg.pipeline.name()),
        );
        meta.extra
            .insert("pipeline".into(), cfg.pipeline.name().into());
        meta.extra.insert("noise".into(), cfg.noise.name().into());
        let rec = Recorder::create(dir.join(format!("episode_{seed:06}.mcap")), &meta)?;
        // The world is as build_scenario returned it: `replay --verify`
        // rebuilds it from the attachments and this seed.
        sim.attach_replay_recorder(rec, cfg.record_every_ticks, ReplayInit::Scenario { seed })?;
    }
    let mut cell = TimedCell::new(sim, cfg.robot_time);
    let mut placements = Vec::new();
    let mut filled = vec![false; task.target.slots.len()];
    let mut steps = 0;
    let log = run_scripted_observed(cfg, &mut cell, &task, seed, &mut |c, policy, outcome| {
        steps += 1;
        if let StepOutcome::Transferred { slot } = outcome {
            if let Some(f) = filled.get_mut(*slot) {
                *f = true;
            }
            let matches = assign_slots(&task.target, &placed_objects(c.inner().world()));
            let stats = policy.stats();
            placements.push(PlacementTrace {
                step: steps,
                slot: *slot,
                transfers: stats.transfers,
                corrections: stats.corrections,
                adi_mm_per_slot: matches
                    .iter()
                    .zip(&filled)
                    .map(|(m, &f)| m.filter(|_| f).map(|m| m.adi_m * 1e3))
                    .collect(),
            });
        }
    });
    // final observation without the arm in view
    cell.inner_mut().release_suction();
    return_home(&mut cell, &task);
    // one final capture per goal bin of the target (B_goal alone by default)
    let mut caps = Vec::new();
    for k in task.target.bins() {
        caps.push(
            cell.inner_mut()
                .capture(CameraId::goal(k))
                .map_err(|e| TpError::Scenario(format!("final capture of goal bin {k}: {e}")))?,
        );
    }
    let clouds: Vec<&PointCloud> = caps.iter().map(|c| c.cloud()).collect();
    let metrics = world_metrics_bins(cell.inner().world(), &clouds, &task, &cfg.metrics)?;
    if let Some((mut rec, err)) = cell.inner_mut().take_recorder() {
        if let Some(e) = err {
            return Err(e);
        }
        let t_s = cell.inner().world().time_s();
        for (k, cap) in task.target.bins().into_iter().zip(&caps) {
            let name = if k == 0 {
                "goal".to_string()
            } else {
                format!("goal{k}")
            };
            rec.log_point_cloud(&name, t_s, cap.cloud())?;
        }
        rec.log_json(
            "/episode/log",
            t_s,
            &serde_json::to_value(&log).map_err(|e| TpError::Io(e.to_string()))?,
        )?;
        rec.log_metrics(t_s, &metrics)?;
        rec.finish()?;
    }
    let events = cell.inner().event_counts();
    let drags = cell
        .inner()
        .grips()
        .iter()
        .filter(|g| g.is_drag(crate::sim_cell::DRAG_HEIGHT_TOL_M))
        .map(|g| DragTrace {
            tool_mm: g.tool_travel_xy_m() * 1e3,
            object_mm: g.object_travel_xy_m() * 1e3,
        })
        .collect();
    let world = cell.inner().world();
    Ok(EpisodeResult {
        seed,
        metrics,
        log,
        robot_time: cell.robot_time(),
        sim_time_s: world.time_s(),
        wall_time_s: t0.elapsed().as_secs_f64(),
        damage_contacts: events.possible_damage,
        drops: events.detached,
        placements,
        drags,
    })
}

/// Aggregate episode results into a report.
pub fn aggregate(cfg: &EvalConfig, results: Vec<EpisodeResult>) -> EvalReport {
    let n = results.len().max(1) as f64;
    let mean = |f: &dyn Fn(&EpisodeResult) -> f64| results.iter().map(f).sum::<f64>() / n;
    let objs: usize = results.iter().map(|r| r.metrics.num_objects).sum();
    let moved: usize = results.iter().map(|r| r.metrics.objects_transferred).sum();
    let slots: usize = results.iter().map(|r| r.metrics.num_slots).sum();
    let filled: usize = results.iter().map(|r| r.metrics.slots_filled).sum();
    let transfers: usize = results.iter().map(|r| r.log.stats.transfers).sum();
    let picks: usize = results.iter().map(|r| r.log.stats.picks).sum();
    let mut recall: BTreeMap<String, f64> = BTreeMap::new();
    for r in &results {
        for (k, v) in &r.metrics.pose_recall {
            *recall.entry(k.clone()).or_insert(0.0) += v / n;
        }
    }
    let mut failures: BTreeMap<String, usize> = BTreeMap::new();
    for r in &results {
        for (k, v) in &r.log.stats.failures {
            *failures.entry(k.clone()).or_insert(0) += v;
        }
    }
    let adi: Vec<f64> = results
        .iter()
        .filter_map(|r| r.metrics.adi_mm_mean)
        .collect();
    EvalReport {
        pipeline: cfg.pipeline.name().into(),
        noise: cfg.noise.name().into(),
        episodes: results.len(),
        seed: cfg.seed,
        transfer_success_rate: moved as f64 / objs.max(1) as f64,
        slots_filled_rate: filled as f64 / slots.max(1) as f64,
        all_slots_filled_rate: mean(&|r| if r.metrics.success { 1.0 } else { 0.0 }),
        volumetric_error_pct: mean(&|r| r.metrics.volumetric_error_pct),
        adi_mm_mean: if adi.is_empty() {
            0.0
        } else {
            adi.iter().sum::<f64>() / adi.len() as f64
        },
        pose_recall: recall,
        topples_per_bin: mean(&|r| r.log.stats.topples as f64),
        corrections_per_bin: mean(&|r| r.log.stats.corrections as f64),
        picks_per_transfer: picks as f64 / transfers.max(1) as f64,
        push_mm_per_placement: 1000.0
            * results
                .iter()
                .map(|r| r.log.stats.push_distance_m)
                .sum::<f64>()
            / transfers.max(1) as f64,
        robot_time_s_per_bin: mean(&|r| r.robot_time.total_s()),
        wall_time_s_per_bin: mean(&|r| r.wall_time_s),
        sim_time_s_per_bin: mean(&|r| r.sim_time_s),
        damage_contacts_per_bin: mean(&|r| r.damage_contacts as f64),
        drops_per_bin: mean(&|r| r.drops as f64),
        failures,
        per_episode: results,
    }
}

/// Run all episodes on an own thread pool and aggregate. Episode results are
/// collected in seed order, so the report (except wall times) does not
/// depend on the thread count.
pub fn evaluate(cfg: &EvalConfig) -> TpResult<EvalReport> {
    if cfg.episodes == 0 {
        return Err(TpError::config("episodes", 0, ">= 1"));
    }
    if cfg.threads == 0 {
        return Err(TpError::config("threads", 0, ">= 1"));
    }
    cfg.cell.validate()?;
    cfg.ablation.validate()?;
    // bad scenarios fail before anything runs
    let probe = build_scenario(&cfg.cell, &cfg.scenario, cfg.seed)?;
    PackingTask::for_target(probe.world.config(), probe.target)?;
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(cfg.threads)
        .build()
        .map_err(|e| TpError::Io(format!("thread pool: {e}")))?;
    let results: Vec<TpResult<EpisodeResult>> = pool.install(|| {
        use rayon::prelude::*;
        (0..cfg.episodes as u64)
            .into_par_iter()
            .map(|i| run_episode(cfg, cfg.seed + i))
            .collect()
    });
    let results: TpResult<Vec<EpisodeResult>> = results.into_iter().collect();
    Ok(aggregate(cfg, results?))
}

/// A readable table of reports, one row per report.
pub fn format_table(reports: &[EvalReport]) -> String {
    let mut s = String::new();
    s.push_str(&format!(
        "{:<4} {:<5} {:>4} {:>8} {:>7} {:>7} {:>7} {:>6} {:>6} {:>6} {:>7} {:>7} {:>6} {:>8} {:>7}\n",
        "pipe", "noise", "eps", "transfer", "filled", "vol%", "ADImm", "R@5", "R@10", "R@20", "topple", "correct", "pick/t", "robot_s", "wall_s"
    ));
    for r in reports {
        let g = |k: &str| r.pose_recall.get(k).copied().unwrap_or(0.0);
        s.push_str(&format!(
            "{:<4} {:<5} {:>4} {:>8.3} {:>7.3} {:>7.2} {:>7.2} {:>6.3} {:>6.3} {:>6.3} {:>7.2} {:>7.2} {:>6.2} {:>8.0} {:>7.1}\n",
            r.pipeline,
            r.noise,
            r.episodes,
            r.transfer_success_rate,
            r.slots_filled_rate,
            r.volumetric_error_pct,
            r.adi_mm_mean,
            g("5"),
            g("10"),
            g("20"),
            r.topples_per_bin,
            r.corrections_per_bin,
            r.picks_per_transfer,
            r.robot_time_s_per_bin,
            r.wall_time_s_per_bin
        ));
    }
    for r in reports {
        if !r.failures.is_empty() {
            s.push_str(&format!("{} failures: ", r.pipeline));
            let parts: Vec<String> = r.failures.iter().map(|(k, v)| format!("{k}={v}")).collect();
            s.push_str(&parts.join(", "));
            s.push('\n');
        }
    }
    s
}
