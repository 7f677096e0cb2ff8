//! `tightpack deploy`: run a policy on the cell (the real one, or the
//! emulated one on loopback) and report the same metrics JSON as
//! `tightpack eval`, plus what the hardware did.
//!
//! The policy loop is the evaluation harness's own
//! ([`tightpack_scripted::eval::run_scripted`], the final observation
//! [`tightpack_scripted::eval::return_home`], the aggregation
//! [`tightpack_scripted::eval::aggregate`]); only the cell differs. Pose
//! metrics (slots filled, ADI, recall, transfer success) need the objects'
//! true poses: the emulated cell has them (the simulator), the real cell
//! does not, so there only the volumetric error (from the sensed cloud, as
//! the paper measures it on the robot) is meaningful, and the report says so.

use crate::cell::depth::{DepthImage, DepthSource};
use crate::cell::link::{RealtimeLink, RobotLink};
use crate::cell::{adapter_log_jsonl, HardwareCell};
use crate::config::{to_tp, HardwareConfig};
use crate::emulated::{emulated_cell, EmulationOptions, ScheduledFault, SharedWorld};
use crate::emulator::Faults;
use crate::lifecycle::Adapter;
use crate::realtime::{
    realtime_emulated_cell, RealtimeEmulatedCell, RealtimeEmulatedLink, RealtimeOptions,
};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::str::FromStr;
use std::time::Duration;
use tightpack_cell::{CameraId, Cell, CellError, CellFault, Waypoint};
use tightpack_env::config::CellConfig;
use tightpack_env::metrics::EpisodeMetrics;
use tightpack_env::record::world_log::log_world_state;
use tightpack_env::record::{Recorder, RecordingMeta, RecordingSource};
use tightpack_env::scenario::{build_scenario, ScenarioConfig};
use tightpack_env::{TpError, TpResult};
use tightpack_scripted::eval::{
    aggregate, return_home, run_scripted, world_metrics, EpisodeResult, EvalConfig, EvalReport,
};
use tightpack_scripted::noise::NoiseLevel;
use tightpack_scripted::pick::at_height;
use tightpack_scripted::pipeline::{PackingTask, PipelineVersion, RunLog};
use tightpack_scripted::robot_time::TimedCell;

/// The policy to deploy.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum DeployPolicy {
    /// A scripted pipeline (`scripted-v1` .. `scripted-v5`).
    Scripted(PipelineVersion),
    /// A trained SB3 policy (`PATH.zip`): deployed in its env's action space
    /// through [`crate::policy_env::CellEnv`] (the policy runs in
    /// Python); [`deploy`] itself runs scripted pipelines only.
    Sb3(PathBuf),
}

impl DeployPolicy {
    /// The name used in reports and recordings.
    pub fn name(&self) -> String {
        match self {
            DeployPolicy::Scripted(v) => format!("scripted-{}", v.name()),
            DeployPolicy::Sb3(p) => p.display().to_string(),
        }
    }
}

impl FromStr for DeployPolicy {
    type Err = TpError;
    fn from_str(s: &str) -> TpResult<Self> {
        if let Some(v) = s.strip_prefix("scripted-") {
            return Ok(DeployPolicy::Scripted(v.parse().map_err(|_| {
                TpError::config("policy", s, "scripted-v1 .. scripted-v5, or PATH.zip")
            })?));
        }
        if s.ends_with(".zip") {
            return Ok(DeployPolicy::Sb3(PathBuf::from(s)));
        }
        Err(TpError::config(
            "policy",
            s,
            "scripted-v1 .. scripted-v5, or PATH.zip",
        ))
    }
}

/// What to deploy, where.
#[derive(Debug, Clone)]
pub struct DeployConfig {
    /// The cell.
    pub cell: CellConfig,
    /// The hardware settings.
    pub hardware: HardwareConfig,
    /// The scenario: the object, count and target arrangement; in
    /// emulation also the seeded pile.
    pub scenario: ScenarioConfig,
    /// The policy.
    pub policy: DeployPolicy,
    /// Perception noise of the pipeline (Sec. VI-E). Default none: the
    /// real cell's own noise is real.
    pub noise: NoiseLevel,
    /// Seed (the pile in emulation; the pipeline's own noise).
    pub seed: u64,
    /// Plan and record, never move.
    pub dry_run: bool,
    /// Folder for the recording (`deploy_<seed>.mcap`) and the FRI cycle
    /// log (`fri_cycles_<seed>.jsonl`).
    pub record_dir: Option<PathBuf>,
    /// Run against the emulated cell instead of the robot.
    pub emulate: bool,
    /// Robot-side faults injected in emulation.
    pub faults: Vec<ScheduledFault>,
    /// Step budget (sense-act cycles); default 6 x objects.
    pub max_steps: Option<usize>,
    /// Recorded states per second of cell time. Default 10.
    pub record_hz: f64,
    /// Write the FRI cycle log one full record per cycle (the format before
    /// [`crate::cycle_log`], about 20 times larger) instead of the compact
    /// one. Default false.
    pub fri_log_full: bool,
}

impl DeployConfig {
    /// Defaults: the default cell, hardware settings and scenario, no noise.
    pub fn new(policy: DeployPolicy, seed: u64) -> Self {
        DeployConfig {
            cell: CellConfig::default(),
            hardware: HardwareConfig::default(),
            scenario: ScenarioConfig::default(),
            policy,
            noise: NoiseLevel::None,
            seed,
            dry_run: false,
            record_dir: None,
            emulate: false,
            faults: Vec::new(),
            max_steps: None,
            record_hz: 10.0,
            fri_log_full: false,
        }
    }

    fn eval_config(&self, version: PipelineVersion) -> EvalConfig {
        let mut e = EvalConfig::new(version, self.noise, 1, self.seed);
        e.cell = self.cell.clone();
        e.scenario = self.scenario.clone();
        e.max_steps = self.max_steps;
        e.provide_mask = self.hardware.emulator.provide_mask;
        e
    }
}

/// What the hardware did in a deploy run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DeployInfo {
    /// `emulated` (lockstep), `emulated-realtime` (the realtime rehearsal)
    /// or `real`.
    pub mode: String,
    /// The policy.
    pub policy: String,
    /// Dry run (planned and recorded, nothing moved).
    pub dry_run: bool,
    /// Whether the pose metrics come from ground truth (emulation only).
    pub ground_truth_metrics: bool,
    /// How to read the metrics.
    pub note: String,
    /// Every slot was filled according to the policy.
    pub completed: bool,
    /// Why the run ended without completing: a fault kind
    /// (`fault:safety_stop`, ...) or the pipeline's failure name.
    pub failure_reason: Option<String>,
    /// The fault that stopped the cell.
    pub fault: Option<CellFault>,
    /// Every fault seen (vacuum losses reported as lost objects included).
    pub faults: Vec<CellFault>,
    /// Robot cycles the run took.
    pub cycles: u64,
    /// Robot time (s): cycles times the command period.
    pub robot_time_s: f64,
    /// Motion segments commanded.
    pub motions: u64,
    /// The MCAP recording.
    pub recording: Option<String>,
    /// The FRI cycle log (JSON lines).
    pub fri_log: Option<String>,
    /// Robot-side faults fired in emulation `(cycle, fault)`.
    pub injected: Vec<(u64, String)>,
    /// The realtime rehearsal's timing figures (`hardware.emulator.realtime`;
    /// `None` otherwise).
    #[serde(default)]
    pub realtime: Option<crate::realtime::RealtimeStats>,
}

/// The report of `tightpack deploy --json`: the keys of `tightpack eval`
/// plus `deploy`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct DeployReport {
    /// The metrics, as `tightpack eval` reports them (one episode).
    #[serde(flatten)]
    pub metrics: EvalReport,
    /// What the hardware did.
    pub deploy: DeployInfo,
}

impl DepthSource for Box<dyn DepthSource + Send> {
    fn grab(&mut self, camera: CameraId, stamp_s: f64) -> Result<DepthImage, CellError> {
        (**self).grab(camera, stamp_s)
    }
}

struct Outcome {
    log: RunLog,
    robot_time: tightpack_scripted::robot_time::RobotTime,
    cloud: Option<tightpack_env::geom::PointCloud>,
    fault: Option<CellFault>,
    faults: Vec<CellFault>,
    cycles: u64,
    tick_s: f64,
    motions: u64,
    recorder: Option<(Recorder, Option<TpError>)>,
    fri_log: Option<String>,
    injected: Vec<(u64, String)>,
    realtime: Option<crate::realtime::RealtimeStats>,
}

pub(crate) fn recording_meta(cfg: &DeployConfig, mode: &str) -> RecordingMeta {
    let mut extra = BTreeMap::new();
    extra.insert("deploy_mode".to_string(), mode.to_string());
    extra.insert("dry_run".to_string(), cfg.dry_run.to_string());
    RecordingMeta {
        cell_toml: cfg.cell.to_toml_string(),
        scenario_toml: toml::to_string(&cfg.scenario).ok(),
        scenario_name: cfg.scenario.object.clone(),
        seed: cfg.seed,
        source: RecordingSource::Hardware,
        policy: cfg.policy.name(),
        extra,
    }
}

/// Run the policy on a brought-up cell, then the final observation.
fn run_on<L: DeployLink, D: DepthSource>(
    cfg: &DeployConfig,
    eval: &EvalConfig,
    mut cell: HardwareCell<L, D>,
    task: &PackingTask,
) -> Outcome {
    let mut timed = TimedCell::new(cell, eval.robot_time);
    let log = run_scripted(eval, &mut timed, task, cfg.seed);
    let faulted = timed.inner().fault().is_some();
    end_of_episode(&mut timed, task, faulted);
    let robot_time = timed.robot_time();
    cell = timed.into_inner();
    let cloud = cell.capture(CameraId::Goal).ok().map(|c| c.into_cloud());
    let (mut fri_log, injected, realtime) = cell.link().extract();
    if cfg.fri_log_full {
        fri_log = cell
            .link()
            .read_adapter(|a| a.controller().ok().and_then(|c| c.log_jsonl_full().ok()));
    }
    Outcome {
        log,
        robot_time,
        cloud,
        fault: cell.fault().cloned(),
        faults: cell.faults().to_vec(),
        cycles: cell.elapsed_ticks(),
        tick_s: cell.tick_s(),
        motions: cell.motions(),
        recorder: cell.take_recorder(),
        fri_log,
        injected,
        realtime,
    }
}

/// What [`run_on`] takes from the link at the end: the FRI cycle log, the
/// faults fired in emulation, the realtime figures.
pub type Extracted = (
    Option<String>,
    Vec<(u64, String)>,
    Option<crate::realtime::RealtimeStats>,
);

/// The end of a deployed episode before its final observation: the valve
/// closed and, when the cell still moves (`faulted` false), the tool up to
/// the transit height and home, out of both cameras' views (scripted
/// pipelines and learned policies end alike).
pub(crate) fn end_of_episode(cell: &mut dyn Cell, task: &PackingTask, faulted: bool) {
    let _ = cell.suction(false);
    if !faulted {
        let up = at_height(
            &cell.tool_pose(),
            task.transit_z_m().max(cell.tool_pose().translation.z),
        );
        let _ = cell.move_through(&[Waypoint::new(up, 0.1)]);
        return_home(cell, task);
    }
}

pub(crate) fn attach(
    cfg: &DeployConfig,
    cell: &mut HardwareCell<impl RobotLink, impl DepthSource>,
    mode: &str,
    world: Option<SharedWorld>,
) -> TpResult<Option<String>> {
    let Some(dir) = &cfg.record_dir else {
        return Ok(None);
    };
    std::fs::create_dir_all(dir)?;
    let path = dir.join(format!("deploy_{:06}.mcap", cfg.seed));
    let rec = Recorder::create(&path, &recording_meta(cfg, mode))?;
    if !(cfg.record_hz.is_finite() && cfg.record_hz > 0.0 && cfg.record_hz <= 1000.0) {
        return Err(TpError::config("record_hz", cfg.record_hz, "(0, 1000]"));
    }
    let every = (1.0 / (cfg.record_hz * cell.tick_s())).round().max(1.0) as u64;
    let extra: Option<crate::cell::StateLogger> = world.map(|w| {
        Box::new(move |rec: &mut Recorder, _t: f64| {
            let w = w.lock().unwrap_or_else(|p| p.into_inner());
            log_world_state(rec, &w)
        }) as crate::cell::StateLogger
    });
    cell.attach_recorder(rec, every, extra);
    Ok(Some(path.display().to_string()))
}

/// Deploy on the emulated cell (`--emulate`): the scenario's seeded pile in
/// the simulator, the FRI emulator on loopback, emulated cameras; in
/// lockstep, or on the wall clock with `hardware.emulator.realtime`
/// ([`crate::realtime`]).
pub fn deploy_emulated(cfg: &DeployConfig) -> TpResult<DeployReport> {
    let version = scripted_version(cfg)?;
    let t0 = std::time::Instant::now();
    let eval = cfg.eval_config(version);
    let (out, world, task, recording, mode) = if cfg.hardware.emulator.realtime {
        let (cell, world, task, recording) = build_realtime(cfg)?;
        let out = run_on(cfg, &eval, cell, &task);
        (out, world, task, recording, REALTIME_MODE)
    } else {
        let (cell, world, task, recording) = build_emulated(cfg)?;
        let out = run_on(cfg, &eval, cell, &task);
        (out, world, task, recording, "emulated")
    };
    let metrics = match &out.cloud {
        Some(c) => {
            let w = world.lock().unwrap_or_else(|p| p.into_inner());
            Some(world_metrics(&w, c, &task, &eval.metrics)?)
        }
        None => None,
    };
    let sim_time_s = world.lock().unwrap_or_else(|p| p.into_inner()).time_s();
    finish(
        cfg,
        &eval,
        &task,
        out,
        metrics,
        sim_time_s,
        t0,
        mode,
        true,
        EMULATED_NOTE,
        recording,
    )
}

/// The deploy report's `mode` of a realtime rehearsal.
pub(crate) const REALTIME_MODE: &str = "emulated-realtime";

/// How to read an emulated deploy's metrics.
pub(crate) const EMULATED_NOTE: &str =
    "emulated cell: pose metrics from the simulator's ground truth";

/// How to read a real deploy's metrics.
pub(crate) const REAL_NOTE: &str =
    "real cell: only volumetric_error_pct (from the sensed goal cloud) is measured; \
     slots, ADI, pose recall and transfer success need ground truth and read 0 here";

/// What a deploy takes from a cell's link beyond [`RobotLink`]: the
/// lockstep emulation, the realtime one and the real robot each answer it.
pub trait DeployLink: RobotLink {
    /// The FRI cycle log, the faults fired in emulation and the realtime
    /// figures (see [`Extracted`]).
    fn extract(&self) -> Extracted;
    /// The simulator's event tally behind an emulated cell (ground truth,
    /// for rewards only); `None` on the real cell.
    fn sim_events(&self) -> Option<tightpack_scripted::sim_cell::CellEventCounts>;
    /// The realtime rehearsal's timing figures; `None` on other links.
    fn realtime(&self) -> Option<crate::realtime::RealtimeStats> {
        None
    }
}

impl DeployLink for crate::cell::link::LockstepLink<crate::emulated::EmulatedRobot> {
    fn extract(&self) -> Extracted {
        let fired = self
            .robot()
            .fired()
            .iter()
            .map(|(t, f)| (*t, format!("{f:?}")))
            .collect();
        (
            self.read_adapter(|a| adapter_log_jsonl(a).ok()),
            fired,
            None,
        )
    }
    fn sim_events(&self) -> Option<tightpack_scripted::sim_cell::CellEventCounts> {
        Some(self.robot().event_counts())
    }
}

impl DeployLink for RealtimeEmulatedLink {
    fn extract(&self) -> Extracted {
        (
            self.read_adapter(|a| adapter_log_jsonl(a).ok()),
            self.fired(),
            Some(self.stats()),
        )
    }
    fn sim_events(&self) -> Option<tightpack_scripted::sim_cell::CellEventCounts> {
        Some(self.event_counts())
    }
    fn realtime(&self) -> Option<crate::realtime::RealtimeStats> {
        Some(self.stats())
    }
}

impl DeployLink for RealtimeLink {
    fn extract(&self) -> Extracted {
        (
            self.read_adapter(|a| adapter_log_jsonl(a).ok()),
            Vec::new(),
            None,
        )
    }
    fn sim_events(&self) -> Option<tightpack_scripted::sim_cell::CellEventCounts> {
        None
    }
}

/// The emulated cell of `cfg` (its scenario's pile for `cfg.seed`), brought
/// up and armed, with the recorder attached when `cfg.record_dir` is set:
/// the cell, the shared world (ground truth), the task and the recording's
/// path.
pub(crate) fn build_emulated(
    cfg: &DeployConfig,
) -> TpResult<(
    crate::emulated::EmulatedCell,
    SharedWorld,
    PackingTask,
    Option<String>,
)> {
    let (world, task, adapter, opts, emu) = emulation_parts(cfg)?;
    let (mut cell, world) = emulated_cell(world, adapter, opts, &emu)
        .map_err(|e| TpError::Io(format!("emulated cell: {e}")))?;
    let recording = attach(cfg, &mut cell, "emulated", Some(world.clone()))?;
    Ok((cell, world, task, recording))
}

/// The realtime emulated cell of `cfg` ([`crate::realtime`]), as
/// [`build_emulated`] builds the lockstep one.
pub(crate) fn build_realtime(
    cfg: &DeployConfig,
) -> TpResult<(
    RealtimeEmulatedCell,
    SharedWorld,
    PackingTask,
    Option<String>,
)> {
    let (world, task, adapter, opts, emu) = emulation_parts(cfg)?;
    let rt = RealtimeOptions {
        jitter_ms: cfg.hardware.emulator.jitter_ms,
        receive_timeout_ms: cfg.hardware.receive_timeout_ms,
    };
    let (mut cell, world) = realtime_emulated_cell(world, adapter, opts, &emu, rt)
        .map_err(|e| TpError::Io(format!("realtime emulated cell: {e}")))?;
    let recording = attach(cfg, &mut cell, REALTIME_MODE, Some(world.clone()))?;
    Ok((cell, world, task, recording))
}

/// What both emulations are built from: the scenario's world for
/// `cfg.seed`, the task, the adapter's configuration, the cell's options
/// and the emulation's.
fn emulation_parts(
    cfg: &DeployConfig,
) -> TpResult<(
    tightpack_env::world::SimWorld,
    PackingTask,
    crate::lifecycle::AdapterConfig,
    crate::cell::HardwareCellOptions,
    EmulationOptions,
)> {
    two_camera_cell(cfg)?;
    let sc = build_scenario(&cfg.cell, &cfg.scenario, cfg.seed)?;
    let task = PackingTask::for_target(sc.world.config(), sc.target.clone())?;
    let (adapter, mut opts) = cfg
        .hardware
        .adapter(sc.world.config(), cfg.dry_run)
        .map_err(to_tp)?;
    opts.swing_min_z_m = swing_min_z(&task);
    let em = &cfg.hardware.emulator;
    let emu = EmulationOptions {
        seed: cfg.seed,
        send_period_ms: em.send_period_ms,
        faults: Faults {
            loss_to_client: em.packet_loss,
            loss_to_robot: em.packet_loss,
            stalls: Vec::new(),
        },
        schedule: cfg.faults.clone(),
        provide_mask: em.provide_mask,
        camera_noise: em.camera_noise,
    };
    Ok((sc.world, task, adapter, opts, emu))
}

/// The real cell: the cell with the FRI client on `hardware.fri_bind` (its
/// own thread) and `depth`, brought up and armed, the recorder attached
/// when `cfg.record_dir` is set; the task (the target of the scenario; the
/// pile is the real one) and the recording's path.
pub(crate) fn build_real(
    cfg: &DeployConfig,
    depth: Box<dyn DepthSource + Send>,
) -> TpResult<(RealCell, PackingTask, Option<String>)> {
    // the target arrangement (the pile itself is the real one)
    two_camera_cell(cfg)?;
    let sc = build_scenario(&cfg.cell, &cfg.scenario, cfg.seed)?;
    let task = PackingTask::for_target(sc.world.config(), sc.target.clone())?;
    let (adapter_cfg, mut opts) = cfg
        .hardware
        .adapter(sc.world.config(), cfg.dry_run)
        .map_err(to_tp)?;
    opts.swing_min_z_m = swing_min_z(&task);
    let mut adapter = Adapter::new();
    adapter.configure(adapter_cfg).map_err(to_tp)?;
    let addr = cfg
        .hardware
        .fri_bind
        .parse()
        .map_err(|_| TpError::config("hardware.fri_bind", &cfg.hardware.fri_bind, "IP:PORT"))?;
    let link = RealtimeLink::start(
        addr,
        adapter,
        Duration::from_millis(u64::from(cfg.hardware.receive_timeout_ms)),
        Duration::from_secs(2),
    )
    .map_err(to_tp)?;
    let mut cell = HardwareCell::new(link, depth, opts)
        .map_err(|e| TpError::Io(format!("hardware cell: {e}")))?;
    cell.bring_up()
        .map_err(|e| TpError::Io(format!("bring-up: {e}")))?;
    let recording = attach(cfg, &mut cell, "real", None)?;
    Ok((cell, task, recording))
}

/// The real cell's type: the realtime FRI link and a boxed depth source.
pub type RealCell = HardwareCell<RealtimeLink, Box<dyn DepthSource + Send>>;

/// Deploy on the real cell: the FRI client on `hardware.fri_bind` answering
/// the robot controller on its own thread, cameras from `depth` (the SR300
/// through the Python bindings). The robot application must be running.
pub fn deploy_real(
    cfg: &DeployConfig,
    depth: Box<dyn DepthSource + Send>,
) -> TpResult<DeployReport> {
    let version = scripted_version(cfg)?;
    let t0 = std::time::Instant::now();
    let eval = cfg.eval_config(version);
    let (cell, task, recording) = build_real(cfg, depth)?;
    let out = run_on(cfg, &eval, cell, &task);
    let metrics = match &out.cloud {
        Some(c) => Some(EpisodeMetrics::compute(
            c,
            &task.target,
            &[],
            &eval.metrics,
        )?),
        None => None,
    };
    let robot_s = out.cycles as f64 * out.tick_s;
    finish(
        cfg, &eval, &task, out, metrics, robot_s, t0, "real", false, REAL_NOTE, recording,
    )
}

/// A held object may be swung round above the bins' walls plus the object's
/// largest dimension plus 2 cm (the pipeline's transit height is 1 cm higher).
pub(crate) fn swing_min_z(task: &PackingTask) -> f64 {
    task.transit_z_m() - 0.01
}

fn scripted_version(cfg: &DeployConfig) -> TpResult<PipelineVersion> {
    match &cfg.policy {
        DeployPolicy::Scripted(v) => Ok(*v),
        DeployPolicy::Sb3(p) => Err(TpError::config(
            "policy",
            p.display(),
            "scripted-v1 .. scripted-v5 (an SB3 PATH.zip policy runs in its env's action space: \
             `tightpack deploy --env ID` with PackPlace-v0, PackResidual-v0 or \
             PackPrimitive-v1, policy_env::CellEnv)",
        )),
    }
}

#[allow(clippy::too_many_arguments)]
fn finish(
    cfg: &DeployConfig,
    eval: &EvalConfig,
    task: &PackingTask,
    out: Outcome,
    metrics: Option<EpisodeMetrics>,
    sim_time_s: f64,
    t0: std::time::Instant,
    mode: &str,
    ground_truth: bool,
    note: &str,
    recording: Option<String>,
) -> TpResult<DeployReport> {
    let metrics = match metrics {
        Some(m) => m,
        None => return Err(TpError::Io("the final goal capture failed".into())),
    };
    let failure_reason = match (&out.fault, &out.log.terminal_failure) {
        (Some(f), _) => Some(format!("fault:{}", f.kind.name())),
        (None, Some(r)) => Some(r.describe()),
        (None, None) => None,
    };
    let mut fri_log = None;
    if let Some(dir) = &cfg.record_dir {
        if let Some(text) = &out.fri_log {
            let p = dir.join(format!("fri_cycles_{:06}.jsonl", cfg.seed));
            std::fs::write(&p, text)?;
            fri_log = Some(p.display().to_string());
        }
    }
    let info = DeployInfo {
        mode: mode.into(),
        policy: cfg.policy.name(),
        dry_run: cfg.dry_run,
        ground_truth_metrics: ground_truth,
        note: note.into(),
        completed: out.log.completed,
        failure_reason,
        fault: out.fault.clone(),
        faults: out.faults.clone(),
        cycles: out.cycles,
        robot_time_s: out.cycles as f64 * out.tick_s,
        motions: out.motions,
        recording,
        fri_log,
        injected: out.injected.clone(),
        realtime: out.realtime.clone(),
    };
    if let Some((mut rec, err)) = out.recorder {
        if let Some(e) = err {
            return Err(e);
        }
        let t = out.cycles as f64 * out.tick_s;
        if let Some(c) = &out.cloud {
            rec.log_point_cloud("goal", t, c)?;
        }
        rec.log_json(
            "/episode/log",
            t,
            &serde_json::to_value(&out.log).map_err(|e| TpError::Io(e.to_string()))?,
        )?;
        rec.log_json(
            "/deploy/info",
            t,
            &serde_json::to_value(&info).map_err(|e| TpError::Io(e.to_string()))?,
        )?;
        rec.log_metrics(t, &metrics)?;
        rec.finish()?;
    }
    let _ = task;
    let result = EpisodeResult {
        seed: cfg.seed,
        metrics,
        log: out.log,
        robot_time: out.robot_time,
        sim_time_s,
        wall_time_s: t0.elapsed().as_secs_f64(),
        // ground-truth event counts are not carried through a deployment
        // (the real cell has none; see the `deploy` info for what it saw)
        damage_contacts: 0,
        drops: 0,
        // no ground truth per placement or drag on the cell
        placements: Vec::new(),
        drags: Vec::new(),
    };
    Ok(DeployReport {
        metrics: aggregate(eval, vec![result]),
        deploy: info,
    })
}

/// The hardware cell (real and emulated) has the paper's two SR300s: a
/// cell with extra goal bins is refused, naming the field.
fn two_camera_cell(cfg: &DeployConfig) -> TpResult<()> {
    if !cfg.cell.extra_goal_bins.is_empty() {
        Err(TpError::config(
            "extra_goal_bins",
            format!("{} extra goal bin(s)", cfg.cell.extra_goal_bins.len()),
            "none for deploy: the hardware cell has one camera over B_init and one over \
             B_goal; a cell with several goal bins runs in simulation (`tightpack eval --cell`)",
        ))
    } else {
        Ok(())
    }
}

/// Deploy per `cfg.emulate`; the real cell needs a depth source.
pub fn deploy(
    cfg: &DeployConfig,
    depth: Option<Box<dyn DepthSource + Send>>,
) -> TpResult<DeployReport> {
    if cfg.emulate {
        return deploy_emulated(cfg);
    }
    match depth {
        Some(d) => deploy_real(cfg, d),
        None => Err(TpError::config(
            "camera",
            "none",
            "a depth source for the real cell (the SR300 from Python), or --emulate",
        )),
    }
}
