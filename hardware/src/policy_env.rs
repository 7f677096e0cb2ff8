//! A learned policy on the cell: `tightpack deploy --policy PATH.zip --env
//! ID` for every gym id ([`DEPLOYABLE_IDS`]). [`CellEnv`] is the id over the
//! hardware cell instead of the simulator, on the same episode core
//! ([`tightpack_scripted::gym::episode::Episode`]). One step is the id's own
//! step function, the one its simulated env runs, on the cell (through the
//! whole hardware stack: IK, envelope, FRI):
//!
//! | id | step |
//! |---|---|
//! | `PackPlace-v0` | [`PlaceAgent::step`]: the pending placement decision by the action (TIGHTPUSHPLACE's two push stages), then V2's sensing, pick, TOPPLE and held-pose check from the cell's sensors up to its next placement decision, whose snapshot of B_goal is the observation |
//! | `PackResidual-v0` | [`residual_step`]: one V1 step with the action's bounded residual on its primitives' waypoints (the zero residual is `--policy scripted-v1` on the same cell, tested) |
//! | `PackPrimitive-v1` | [`PrimitiveAgent::step`]: the pending decision of V1 (pick, topple, placement or correction) by the action, then V1 from the cell's sensors up to its next decision, whose capture is the observation |
//! | `PackMotion-v0` | [`VelocityCommander::step`]: the velocity action integrated into a tool target, one motion planned and checked by the envelope (a refused step holds) |
//!
//! Observation (the id's spec, field for field), written by the episode
//! core: `depth` has one channel per camera of the id, each the cell's
//! camera (the emulated SR300's render, or the real SR300) resampled into
//! the configured camera at the observation resolution, the same path as in
//! training; captured after the arm moved home out of view for the
//! primitive-level ids, as the cameras see it (arm in view) for
//! `PackMotion-v0`. `proprio` is the cell's tool pose, suction valve and
//! vacuum sensor, with velocity 0 (at rest) or `PackMotion-v0`'s commanded
//! velocity; `object_dims`, `target_slot` and `task` come from the task and
//! the policy's own record of placements. Simulator ground truth never
//! enters an observation. Moving home to observe is the motion every
//! primitive-level step starts with (the pipelines' and the primitives' own
//! move out of view), so the step's own move home, finding the tool there,
//! is not commanded again ([`AfterObservation`]): the cell receives the same
//! commands as when the pipeline runs alone. The observation captures do
//! draw from the emulated cameras' noise stream, so with `camera_noise` the
//! pipeline's own captures differ from a scripted run's (equivalent, not
//! identical).
//!
//! Rewards and the episode statistics need the objects' true poses: the
//! emulated cell has them (the simulator behind the emulator), so they are
//! computed exactly as in simulation there. On the real cell the
//! ground-truth terms read 0, `success` is never set, and the episode ends
//! when the policy is done or gives up, at a fault, or at the step limit.
//!
//! The policy itself runs in Python (stable-baselines3, `tightpack deploy`);
//! this type is driven through `tightpack._core.CellPolicyEnv`.

use crate::cell::depth::DepthSource;
use crate::cell::HardwareCell;
use crate::deploy::{
    build_emulated, build_real, build_realtime, end_of_episode, DeployConfig, DeployInfo,
    DeployLink, EMULATED_NOTE, REALTIME_MODE, REAL_NOTE,
};
use crate::emulated::SharedWorld;
use crate::velocity::VelocityCommander;
use serde::{Deserialize, Serialize};
use tightpack_cell::{CameraId, Capture, Cell, CellError, CellFault, Waypoint};
use tightpack_env::geom::Pose;
use tightpack_env::metrics::EpisodeMetrics;
use tightpack_env::record::Recorder;
use tightpack_env::{TpError, TpResult};
use tightpack_scripted::eval::{world_metrics, EvalConfig};
use tightpack_scripted::gym::episode::{Episode, Truth};
use tightpack_scripted::gym::motion;
use tightpack_scripted::gym::options::EnvOptions;
use tightpack_scripted::gym::place::{self, PlaceAgent};
use tightpack_scripted::gym::primitive::{self, PrimitiveAgent};
use tightpack_scripted::gym::residual::{self, residual_step};
use tightpack_scripted::gym::sim_env::TIME_PENALTY;
use tightpack_scripted::gym::{EnvSpec, FieldBuf, StepResult};
use tightpack_scripted::pipeline::{
    PackingPolicy, PackingTask, PipelineVersion, ScriptedPipeline, StepOutcome,
};
use tightpack_scripted::sim_cell::CellEventCounts;

/// The env ids a learned policy can be deployed with.
pub const DEPLOYABLE_IDS: [&str; 4] = [place::ID, residual::ID, primitive::ID, motion::ID];

/// What a deployed env needs of a hardware cell beyond the [`Cell`]
/// contract (the emulated and the real cell implement it).
pub trait DeployCell: Cell {
    /// The cell as a plain [`Cell`].
    fn as_cell(&mut self) -> &mut dyn Cell;
    /// The fault that stopped the cell.
    fn fault(&self) -> Option<CellFault>;
    /// Every fault seen.
    fn faults(&self) -> Vec<CellFault>;
    /// Motion segments commanded.
    fn motions(&self) -> u64;
    /// Whether the suction valve is open (as last written).
    fn valve_open(&self) -> bool;
    /// The FRI cycle log (JSON lines) and the faults fired in emulation.
    fn extract(&self) -> (Option<String>, Vec<(u64, String)>);
    /// Detach the recorder.
    fn take_recorder(&mut self) -> Option<(Recorder, Option<TpError>)>;
    /// The simulator's event tally behind an emulated cell (ground truth,
    /// for rewards only); `None` on the real cell.
    fn sim_events(&self) -> Option<CellEventCounts>;
    /// The realtime rehearsal's timing figures; `None` on other cells.
    fn realtime(&self) -> Option<crate::realtime::RealtimeStats> {
        None
    }
}

impl<L: DeployLink, D: DepthSource> DeployCell for HardwareCell<L, D> {
    fn as_cell(&mut self) -> &mut dyn Cell {
        self
    }
    fn fault(&self) -> Option<CellFault> {
        HardwareCell::fault(self).cloned()
    }
    fn faults(&self) -> Vec<CellFault> {
        HardwareCell::faults(self).to_vec()
    }
    fn motions(&self) -> u64 {
        HardwareCell::motions(self)
    }
    fn valve_open(&self) -> bool {
        self.link()
            .read_adapter(|a| a.controller().map(|ctl| ctl.valve_open()).unwrap_or(false))
    }
    fn extract(&self) -> (Option<String>, Vec<(u64, String)>) {
        let (log, fired, _) = self.link().extract();
        (log, fired)
    }
    fn take_recorder(&mut self) -> Option<(Recorder, Option<TpError>)> {
        HardwareCell::take_recorder(self)
    }
    fn sim_events(&self) -> Option<CellEventCounts> {
        self.link().sim_events()
    }
    fn realtime(&self) -> Option<crate::realtime::RealtimeStats> {
        self.link().realtime()
    }
}

/// The end of a deployed episode: the deploy information (as `tightpack
/// deploy` reports it for scripted policies) and the paper's metrics of the
/// final goal capture (pose metrics from ground truth in emulation only).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct PolicyDeployReport {
    /// What the hardware did.
    pub deploy: DeployInfo,
    /// The paper's metrics of the final state.
    pub final_metrics: EpisodeMetrics,
    /// The pipeline's counters inside the steps (failures by name, picks,
    /// topples, ...).
    pub pipeline: tightpack_scripted::pipeline::PolicyStats,
    /// Steps taken.
    pub steps: u32,
}

/// The id-specific part of a deployed env: the policy state its step runs.
enum Agent {
    /// `PackPlace-v0`: the V2 pipeline stopped at its placement decisions.
    Place(PlaceAgent),
    /// `PackResidual-v0`: the V1 pipeline inside the step.
    Residual(ScriptedPipeline),
    /// `PackPrimitive-v1`: the V1 pipeline stopped at every decision.
    Primitive(PrimitiveAgent),
    /// `PackMotion-v0`: the velocity action integrated into tool targets.
    Motion(MotionAgent),
}

/// `PackMotion-v0` on the cell: the velocity commander, the commanded tool
/// velocity (what `proprio` reports) and the reach term's last distance.
struct MotionAgent {
    cmd: VelocityCommander,
    velocity_mps: [f64; 3],
    reach_m: f64,
}

/// A primitive-level env id ([`DEPLOYABLE_IDS`]) on a hardware cell (one
/// episode: the cell is built for the seed of the deploy config). See the
/// module docs.
pub struct CellEnv {
    cfg: DeployConfig,
    cell: Box<dyn DeployCell>,
    world: Option<SharedWorld>,
    episode: Episode,
    agent: Agent,
    observed: bool,
    stats: Vec<f64>,
    ended: bool,
    recording: Option<String>,
    terminal: Option<String>,
}

impl CellEnv {
    /// The env `env_id` (one of [`DEPLOYABLE_IDS`]) with the observation
    /// options `opts` (the training's `env_kwargs`: image size and dtype,
    /// step limit, success tolerance; the cell, the scenario and the noise
    /// level come from `cfg`) on the cell `cfg` describes: the emulated cell
    /// (`cfg.emulate`), else the real one with `depth` as its cameras.
    pub fn new(
        env_id: &str,
        mut opts: EnvOptions,
        cfg: &DeployConfig,
        depth: Option<Box<dyn DepthSource + Send>>,
    ) -> TpResult<Self> {
        opts.scenario = cfg.scenario.clone();
        opts.noise = cfg.noise;
        opts.cell = None;
        let (spec, cams) = match env_id {
            place::ID => (place::spec(&opts, &cfg.cell), vec![CameraId::Goal]),
            residual::ID => (
                residual::spec(&opts, &cfg.cell),
                vec![CameraId::Init, CameraId::Goal],
            ),
            primitive::ID => (
                primitive::spec(&opts, &cfg.cell),
                vec![CameraId::Init, CameraId::Goal],
            ),
            motion::ID => (
                motion::spec(&opts, &cfg.cell),
                vec![CameraId::Init, CameraId::Goal],
            ),
            other => return Err(TpError::config("env", other, DEPLOYABLE_IDS.join(", "))),
        };
        let (cell, world, task, recording): (Box<dyn DeployCell>, _, _, _) =
            if cfg.emulate && cfg.hardware.emulator.realtime {
                let (c, w, t, r) = build_realtime(cfg)?;
                (Box::new(c), Some(w), t, r)
            } else if cfg.emulate {
                let (c, w, t, r) = build_emulated(cfg)?;
                (Box::new(c), Some(w), t, r)
            } else {
                let Some(d) = depth else {
                    return Err(TpError::config(
                        "camera",
                        "none",
                        "a depth source for the real cell (the SR300 from Python), or emulate",
                    ));
                };
                let (c, t, r) = build_real(cfg, d)?;
                (Box::new(c), None, t, r)
            };
        let agent = match env_id {
            place::ID => Agent::Place(PlaceAgent::new(
                &task,
                cfg.noise,
                cfg.seed,
                opts.pipeline_steps_per_object,
            )),
            residual::ID => Agent::Residual(residual::pipeline_for(&task, cfg.noise, cfg.seed)),
            motion::ID => {
                let reach_m = world.as_ref().map_or(0.0, |w| {
                    motion::reach_distance(&w.lock().unwrap_or_else(|p| p.into_inner()))
                });
                Agent::Motion(MotionAgent {
                    cmd: VelocityCommander::new(&*cell, &cfg.cell, opts.control_hz)?,
                    velocity_mps: [0.0; 3],
                    reach_m,
                })
            }
            _ => Agent::Primitive(PrimitiveAgent::new(
                &task,
                cfg.noise,
                cfg.seed,
                opts.pipeline_steps_per_object,
            )),
        };
        let time_penalty = match agent {
            Agent::Motion(_) => motion::TIME_PENALTY,
            _ => TIME_PENALTY,
        };
        let episode = {
            let guard = world
                .as_ref()
                .map(|w| w.lock().unwrap_or_else(|p| p.into_inner()));
            let truth = match (&guard, cell.sim_events()) {
                (Some(w), Some(events)) => Some(Truth { world: w, events }),
                _ => None,
            };
            Episode::new(spec, &opts, &cfg.cell, &cams, task, truth, time_penalty)?
                .keep_captures(true)
        };
        let stats = vec![0.0; episode.stats_len()];
        let mut env = CellEnv {
            stats,
            cfg: cfg.clone(),
            cell,
            world,
            episode,
            agent,
            observed: false,
            ended: false,
            recording,
            terminal: None,
        };
        let started = match &mut env.agent {
            // PackPlace-v0's episode starts at the pipeline's first
            // placement decision, PackPrimitive-v1's at its first decision;
            // the rewards count from there
            Agent::Place(agent) => {
                agent.start(env.cell.as_cell(), env.episode.task());
                true
            }
            Agent::Primitive(agent) => {
                // both channels first (the arm home, out of view), then the
                // first decision's capture over its camera's channel
                // (the pipeline's own move home then is not commanded again)
                let observed = env.episode.observe(env.cell.as_cell());
                let mut cell = AfterObservation::new(env.cell.as_cell(), observed);
                agent.start(&mut cell, env.episode.task());
                true
            }
            _ => false,
        };
        if started {
            let guard = env
                .world
                .as_ref()
                .map(|w| w.lock().unwrap_or_else(|p| p.into_inner()));
            if let (Some(w), Some(events)) = (&guard, env.cell.sim_events()) {
                env.episode.rebase(Truth { world: w, events });
            }
        }
        env.observe();
        Ok(env)
    }

    /// The spec (that of the id under the options).
    pub fn spec(&self) -> &EnvSpec {
        self.episode.spec()
    }

    /// The task.
    pub fn task(&self) -> &PackingTask {
        self.episode.task()
    }

    /// Whether the episode has ended (terminated or at the step limit).
    pub fn ended(&self) -> bool {
        self.ended
    }

    /// The next slot the policy fills: the pipeline's (the first neither
    /// placed nor refused by the cell as out of reach).
    fn next_slot(&self) -> Option<usize> {
        let refused: &[bool] = match &self.agent {
            Agent::Place(a) => a.pipeline().refused_slots(),
            Agent::Residual(p) => p.refused_slots(),
            Agent::Primitive(a) => a.pipeline().refused_slots(),
            // tool-level control places nothing itself: the first slot the
            // ground truth finds empty (the first not placed without it)
            Agent::Motion(_) => return self.episode.next_unfilled(),
        };
        let placed = self.episode.placed();
        (0..placed.len()).find(|&j| !placed[j] && !refused.get(j).copied().unwrap_or(false))
    }

    /// One step: the validated action for the id's step on the cell.
    /// Errors: a bad action, or a step after the episode ended.
    pub fn step(&mut self, action: &[f32]) -> TpResult<StepResult> {
        self.episode.spec().validate_action(action)?;
        if self.ended {
            return Err(TpError::Command(format!(
                "{}: the deployed episode has ended",
                self.episode.spec().id
            )));
        }
        let task = self.episode.task();
        let mut cell = AfterObservation::new(self.cell.as_cell(), self.observed);
        let mut out_of_budget = false;
        let (placed, extra, done, failed) = match &mut self.agent {
            Agent::Place(agent) => {
                let out = agent.step(&mut cell, task, action);
                out_of_budget = out.out_of_budget;
                self.stats.copy_from_slice(&out.stats());
                let failed = match &out.last {
                    Some(StepOutcome::Failed(r)) => Some(r.describe()),
                    _ => None,
                };
                (
                    out.placed,
                    vec![(place::EXTRA_TERMS[0], out.pick_fail_reward())],
                    out.done,
                    failed,
                )
            }
            Agent::Residual(pipe) => {
                let r = residual::residual_from_action(action);
                let out = residual_step(pipe, &mut cell, task, &r);
                self.stats.copy_from_slice(&out.stats);
                let placed = match out.outcome {
                    StepOutcome::Transferred { slot } => Some(slot),
                    _ => None,
                };
                let failed = match &out.outcome {
                    StepOutcome::Failed(r) => Some(r.describe()),
                    _ => None,
                };
                (placed, vec![], out.done(), failed)
            }
            Agent::Primitive(agent) => {
                let out = agent.step(&mut cell, task, action);
                out_of_budget = out.inner.out_of_budget;
                self.stats.copy_from_slice(&out.stats());
                let failed = match &out.inner.last {
                    Some(StepOutcome::Failed(r)) => Some(r.describe()),
                    _ => None,
                };
                (out.inner.placed, vec![], out.inner.done, failed)
            }
            Agent::Motion(m) => {
                let before = m.cmd.target().translation.vector;
                let dt = m.cmd.dt_s();
                match m.cmd.step(&mut cell, action) {
                    Ok(_) => {
                        let v = (m.cmd.target().translation.vector - before) / dt;
                        m.velocity_mps = [v.x, v.y, v.z];
                        (None, vec![], false, None)
                    }
                    Err(e) => {
                        m.velocity_mps = [0.0; 3];
                        let why = match e {
                            CellError::Fault(_) => None,
                            e => Some(format!("cell_error: {e}")),
                        };
                        (None, vec![], true, why)
                    }
                }
            }
        };
        // the pipeline's record where there is one: a placement fills a
        // slot, a re-pick from the goal bin empties one again
        match &self.agent {
            Agent::Place(a) => self.episode.sync_placed(a.pipeline().filled_slots()),
            Agent::Primitive(a) => self.episode.sync_placed(a.pipeline().filled_slots()),
            Agent::Residual(p) => self.episode.sync_placed(p.filled_slots()),
            Agent::Motion(_) => {
                if let Some(j) = placed {
                    self.episode.set_placed(j);
                }
            }
        }
        // a pipeline with no slot left is done: its next step would return
        // without moving (end here rather than move home to observe)
        let mid_step = match &self.agent {
            Agent::Primitive(a) => a.mid_step(),
            _ => false,
        };
        let pipeline_done = matches!(
            self.agent,
            Agent::Place(_) | Agent::Residual(_) | Agent::Primitive(_)
        ) && self.next_slot().is_none()
            && !mid_step;
        self.episode.set_mid_step(mid_step);
        let done = done || pipeline_done;
        let failed = failed.or_else(|| {
            (pipeline_done && self.episode.placed().iter().any(|p| !p))
                .then(|| "unreachable".to_string())
        });
        let faulted = self.cell.fault().is_some();
        let clock_s = self.cell.elapsed_ticks() as f64 * self.cell.tick_s();
        let r = {
            let guard = self
                .world
                .as_ref()
                .map(|w| w.lock().unwrap_or_else(|p| p.into_inner()));
            let truth = match (&guard, self.cell.sim_events()) {
                (Some(w), Some(events)) => Some(Truth { world: w, events }),
                _ => None,
            };
            let mut extra = extra;
            if let (Agent::Motion(m), Some(w)) = (&mut self.agent, &guard) {
                // reach: while nothing is held, the cup's approach to the
                // nearest object not yet in B_goal (as in simulation)
                let reach = if w.attached().is_none() {
                    motion::reach_distance(w)
                } else {
                    m.reach_m
                };
                extra.push(("reward/reach", motion::REACH_WEIGHT * (m.reach_m - reach)));
                m.reach_m = reach;
            }
            self.episode.end_step(truth, clock_s, &extra, done)
        };
        let terminated = r.terminated || faulted;
        let truncated = !terminated
            && (out_of_budget || self.episode.steps() >= self.episode.spec().max_episode_steps);
        if let Some(r) = failed {
            self.terminal = Some(r);
        } else if truncated {
            self.terminal = Some("step_budget".into());
        }
        self.ended = terminated || truncated;
        // the last observation is the final capture of `finish`
        self.observed = false;
        if !self.ended {
            self.observe();
        }
        Ok(StepResult {
            reward: r.reward,
            terminated,
            truncated,
        })
    }

    /// Observe through the cell: with the arm moved home out of view for the
    /// primitive-level ids, as the cameras see it now (the arm in view) for
    /// tool-level control; at `PackPlace-v0`'s pending placement decision,
    /// the pipeline's own snapshot of B_goal (no motion: the object is held).
    fn observe(&mut self) {
        match &self.agent {
            Agent::Motion(m) => {
                let v = m.velocity_mps;
                self.episode.observe_in_view(self.cell.as_cell(), v);
            }
            Agent::Place(a) if a.pending_snapshot().is_some() => {
                if let Some(snap) = a.pending_snapshot() {
                    self.episode
                        .observe_capture(self.cell.as_cell(), CameraId::Goal, snap);
                }
                self.observed = false;
            }
            Agent::Primitive(a) if a.pending_capture().is_some() => {
                if let Some((cam, cap)) = a.pending_capture() {
                    self.episode.observe_capture(self.cell.as_cell(), cam, cap);
                }
                self.observed = false;
            }
            _ => self.observed = self.episode.observe(self.cell.as_cell()),
        }
    }

    /// Write the observation (the field order of the spec).
    pub fn write_obs(&self, out: &mut [FieldBuf<'_>]) {
        self.episode.write_obs(out, self.next_slot());
        if let Agent::Primitive(a) = &self.agent {
            a.write_decision_fields(self.episode.task(), out);
        }
    }

    /// Write the info vector (the spec's `info_keys`): the last step's
    /// reward terms, `slots_filled`, `slot_error_m`, `success`,
    /// `sim_time_s` (the simulator's time in emulation, the robot's on the
    /// real cell), then the id's statistics.
    pub fn write_info(&self, out: &mut [f64]) {
        self.episode.write_info(out, &self.stats);
    }

    /// The id's scripted baseline (`tightpack deploy --env ID --policy
    /// scripted-v1`): the pipeline's own decision at the pending placement
    /// (`PackPlace-v0`), the zero residual
    /// (`PackResidual-v0`), V1's pending decision (`PackPrimitive-v1`).
    /// False for `PackMotion-v0`.
    pub fn baseline_action(&self, out: &mut [f32]) -> bool {
        out.iter_mut().for_each(|a| *a = 0.0);
        match &self.agent {
            Agent::Residual(_) => true,
            // no scripted policy acts in tool velocities
            Agent::Motion(_) => false,
            Agent::Place(a) => a.scripted_action(out),
            Agent::Primitive(a) => a.scripted_action(out),
        }
    }

    /// End the episode: release the valve, move home, capture B_goal, the
    /// paper's metrics (pose metrics from ground truth in emulation only),
    /// finish the recording.
    pub fn finish(mut self) -> TpResult<PolicyDeployReport> {
        let faulted = self.cell.fault().is_some();
        end_of_episode(self.cell.as_cell(), self.episode.task(), faulted);
        let cap = self.cell.capture(CameraId::Goal).ok();
        let eval = EvalConfig::new(PipelineVersion::V2, self.cfg.noise, 1, self.cfg.seed);
        let metrics = match (&cap, &self.world) {
            (None, _) => return Err(TpError::Io("the final goal capture failed".into())),
            (Some(c), Some(w)) => {
                let w = w.lock().unwrap_or_else(|p| p.into_inner());
                world_metrics(&w, c.cloud(), self.episode.task(), &eval.metrics)?
            }
            (Some(c), None) => {
                EpisodeMetrics::compute(c.cloud(), &self.episode.task().target, &[], &eval.metrics)?
            }
        };
        let (fri_log_text, injected) = self.cell.extract();
        let fault = self.cell.fault();
        let cycles = self.cell.elapsed_ticks();
        let tick_s = self.cell.tick_s();
        let mut fri_log = None;
        if let (Some(dir), Some(text)) = (&self.cfg.record_dir, &fri_log_text) {
            let p = dir.join(format!("fri_cycles_{:06}.jsonl", self.cfg.seed));
            std::fs::write(&p, text)?;
            fri_log = Some(p.display().to_string());
        }
        let stats = match &self.agent {
            Agent::Place(a) => PackingPolicy::stats(a.pipeline()),
            Agent::Residual(p) => PackingPolicy::stats(p),
            Agent::Primitive(a) => PackingPolicy::stats(a.pipeline()),
            Agent::Motion(_) => tightpack_scripted::pipeline::PolicyStats::default(),
        };
        let emulated = self.world.is_some();
        let realtime = self.cell.realtime();
        let info = DeployInfo {
            mode: match (emulated, realtime.is_some()) {
                (true, true) => REALTIME_MODE,
                (true, false) => "emulated",
                _ => "real",
            }
            .into(),
            policy: self.cfg.policy.name(),
            dry_run: self.cfg.dry_run,
            ground_truth_metrics: emulated,
            note: format!(
                "{}; {} observations from the cell's cameras (arm home), rewards {}",
                if emulated { EMULATED_NOTE } else { REAL_NOTE },
                self.episode.spec().id,
                if emulated {
                    "from the simulator's ground truth"
                } else {
                    "only the terms without ground truth (time, pick_fail)"
                }
            ),
            completed: self.episode.placed().iter().all(|p| *p),
            failure_reason: match &fault {
                Some(f) => Some(format!("fault:{}", f.kind.name())),
                None if self.episode.placed().iter().all(|p| *p) => None,
                None => Some(self.terminal.clone().unwrap_or_else(|| "incomplete".into())),
            },
            fault,
            faults: self.cell.faults(),
            cycles,
            robot_time_s: cycles as f64 * tick_s,
            motions: self.cell.motions(),
            recording: self.recording.clone(),
            fri_log,
            injected,
            realtime,
        };
        if let Some((mut rec, err)) = self.cell.take_recorder() {
            if let Some(e) = err {
                return Err(e);
            }
            let t = cycles as f64 * tick_s;
            if let Some(c) = &cap {
                rec.log_point_cloud("goal", t, c.cloud())?;
            }
            rec.log_json(
                "/deploy/info",
                t,
                &serde_json::to_value(&info).map_err(|e| TpError::Io(e.to_string()))?,
            )?;
            rec.log_metrics(t, &metrics)?;
            rec.finish()?;
        }
        Ok(PolicyDeployReport {
            deploy: info,
            final_metrics: metrics,
            pipeline: stats,
            steps: self.episode.steps(),
        })
    }
}

/// The cell of the step right after an observation moved the arm home: the
/// first command, when it is a motion whose every waypoint is where the tool
/// already is (0.1 mm, 1 mrad; the step's own move home), is answered as
/// reached without commanding it again, so the cell receives the commands
/// it would without the observation. Everything else passes through.
pub struct AfterObservation<'a> {
    inner: &'a mut dyn Cell,
    fresh: bool,
}

impl<'a> AfterObservation<'a> {
    /// Wrap `inner`; `observed`: the arm was moved home to observe.
    pub fn new(inner: &'a mut dyn Cell, observed: bool) -> Self {
        Self {
            inner,
            fresh: observed,
        }
    }

    /// The outcome of a motion to where the tool already is, if `w` is one.
    fn already_there(&self, w: &[Waypoint]) -> Option<tightpack_cell::MotionOutcome> {
        let here = self.inner.tool_pose();
        let there = |w: &Waypoint| {
            (w.pose.translation.vector - here.translation.vector).norm() <= 1e-4
                && w.pose.rotation.angle_to(&here.rotation) <= 1e-3
        };
        (!w.is_empty() && w.iter().all(there)).then_some(tightpack_cell::MotionOutcome {
            reached: true,
            ticks: 0,
            final_pose: here,
            path_length_m: 0.0,
            lost_object: false,
        })
    }
}

impl Cell for AfterObservation<'_> {
    fn move_through(
        &mut self,
        waypoints: &[Waypoint],
    ) -> Result<tightpack_cell::MotionOutcome, CellError> {
        if std::mem::take(&mut self.fresh) {
            if let Some(out) = self.already_there(waypoints) {
                return Ok(out);
            }
        }
        self.inner.move_through(waypoints)
    }

    fn suction(&mut self, on: bool) -> Result<bool, CellError> {
        self.fresh = false;
        self.inner.suction(on)
    }

    fn vacuum_ok(&self) -> bool {
        self.inner.vacuum_ok()
    }

    fn capture(&mut self, camera: CameraId) -> Result<Capture, CellError> {
        self.inner.capture(camera)
    }

    fn hold(&mut self, duration_s: f64) -> Result<(), CellError> {
        self.fresh = false;
        self.inner.hold(duration_s)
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

    fn can_reach(&self, poses: &[Pose]) -> bool {
        self.inner.can_reach(poses)
    }
}
