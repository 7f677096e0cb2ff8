//! `tightpack/PackResidual-v0`: the scripted plan plus a learned bounded
//! residual on its waypoints.
//!
//! One step is one step of the full scripted pipeline (V1 of Sec. VI-C:
//! sense, pick, TOPPLE or TIGHTPUSHPLACE placement, FINECORRECTION;
//! [`crate::pipeline::ScriptedPipeline`]) on the
//! [`SimCell`](crate::sim_cell::SimCell), from sensor data only. The action
//! is the step's residual ([`Residual`], the pipeline's
//! [`StepDecisions::residual`]); each primitive adds the components that
//! name its waypoints ([`crate::primitives`]):
//!
//! | index | name | bound | added to |
//! |---|---|---|---|
//! | 0, 1 | `place_x`, `place_y` | ±1.5 cm | every placement waypoint (transit over B_goal, pre-push, pushes, release; [`crate::primitives::place`]), in the frame of the slot placed |
//! | 2 | `place_z` | ±1 cm | those of them below the transit height (pre-push and release heights) |
//! | 3 | `place_yaw` | ±0.1 rad | the tool yaw of every placement waypoint |
//! | 4, 5 | `pick_x`, `pick_y` | ±1 cm | the contact points over B_init while nothing is held: the pick point, the push topple's strike, the nudge's press point, world frame |
//! | 6, 7 | `correct_x`, `correct_y` | ±1 cm | the start and end of each fine correction ([`crate::primitives::correct`]), world frame |
//!
//! (action components in [-1, 1], scaled by [`RESIDUAL_BOUNDS`]). The zero
//! action changes no waypoint: a zero-residual rollout is
//! bit-identical to the scripted V1 pipeline on the same seed
//! (`tightpack eval --pipeline v1`, tested), which is this id's scripted
//! baseline (`tightpack evaluate --policy scripted-v1`).
//!
//! Observation: `depth` (2 channels: B_init, B_goal, arm out of view),
//! `proprio`, `object_dims`, `target_slot` (the pipeline's next slot),
//! `task`. Reward terms: slot_progress, success, damage, drop, failure, time
//! (−0.01 per step). Terminated on success or the pipeline done or giving
//! up, as `tightpack eval` ends a run (damage, drops and objects leaving
//! both bins are reward terms only); truncated after
//! `pipeline_steps_per_object × count` steps (eval's budget, 6 × count) by
//! default.

use tightpack_env::config::CellConfig;
use tightpack_env::{TpError, TpResult};

use super::options::EnvOptions;
use super::reward::reward_range;
use super::sim_env::{info_keys, obs_fields, SimEnvCore};
use super::{EnvSpec, FieldBuf, GymEnv, StepResult};
use crate::cell::{CameraId, Cell};
use crate::noise::NoiseLevel;
use crate::pipeline::{
    PackingPolicy, PackingTask, PipelineVersion, ScriptedPipeline, StepDecisions, StepOutcome,
};
pub use crate::primitives::Residual;

/// The registered id.
pub const ID: &str = "tightpack/PackResidual-v0";

/// This id's statistics after the base ones: transfers, topples and fine
/// corrections in this step (the pipeline's counters).
pub const EXTRA_STATS: [&str; 4] = ["transfers", "topples", "corrections", "push_m"];

/// Bound of each action component in SI units (m, m, m, rad, m, m, m, m).
pub const RESIDUAL_BOUNDS: [f64; 8] = [0.015, 0.015, 0.01, 0.1, 0.01, 0.01, 0.01, 0.01];

/// The residual a validated action in [-1, 1]^8 stands for.
pub fn residual_from_action(a: &[f32]) -> Residual {
    let v = |i: usize| a[i] as f64 * RESIDUAL_BOUNDS[i];
    Residual {
        place_xy_m: [v(0), v(1)],
        place_z_m: v(2),
        place_yaw_rad: v(3),
        pick_xy_m: [v(4), v(5)],
        correct_xy_m: [v(6), v(7)],
    }
}

/// The spec of `PackResidual-v0` under `opts`.
pub fn spec(opts: &EnvOptions, cell: &CellConfig) -> EnvSpec {
    EnvSpec {
        id: ID.into(),
        obs: obs_fields(opts, cell, &[CameraId::Init, CameraId::Goal]),
        action_low: vec![-1.0; 8],
        action_high: vec![1.0; 8],
        action_names: [
            "place_x",
            "place_y",
            "place_z",
            "place_yaw",
            "pick_x",
            "pick_y",
            "correct_x",
            "correct_y",
        ]
        .map(String::from)
        .to_vec(),
        info_keys: info_keys(&[], &EXTRA_STATS),
        max_episode_steps: opts
            .max_episode_steps
            .unwrap_or((opts.pipeline_steps_per_object * opts.scenario.count.max(1)) as u32),
        render_shape: SimEnvCore::render_shape(),
        step_period_s: 0.0,
        reward_range: reward_range(
            opts.scenario.num_objects(),
            super::sim_env::TIME_PENALTY,
            0.0,
            0.0,
        ),
    }
}

/// The scripted pipeline inside `PackResidual-v0`'s step for an episode of
/// `task` with `seed`: V1 with the paper's settings under `noise`, reset —
/// exactly what `eval::run_episode` (and `tightpack deploy --policy
/// scripted-v1`) builds for this seed.
pub fn pipeline_for(task: &PackingTask, noise: NoiseLevel, seed: u64) -> ScriptedPipeline {
    super::sim_env::scripted_pipeline(PipelineVersion::V1, task, noise, seed)
}

/// What one `PackResidual-v0` step did ([`residual_step`]).
#[derive(Debug, Clone, PartialEq)]
pub struct ResidualStep {
    /// The pipeline step's outcome.
    pub outcome: StepOutcome,
    /// The id's statistics ([`EXTRA_STATS`]): transfers, topples, fine
    /// corrections and the placements' planar push length (m) in this step.
    pub stats: [f64; 4],
}

impl ResidualStep {
    /// The pipeline is done or gave up (the episode ends).
    pub fn done(&self) -> bool {
        matches!(self.outcome, StepOutcome::Done | StepOutcome::Failed(_))
    }
}

/// The step of `PackResidual-v0` on any cell (the simulator's in training,
/// the hardware cell in deployment): one pipeline step with `residual` as
/// its [`StepDecisions::residual`] (the primitives add it to the waypoints
/// each names; the placement components in the frame of the slot placed).
pub fn residual_step(
    pipe: &mut ScriptedPipeline,
    cell: &mut dyn Cell,
    task: &PackingTask,
    residual: &Residual,
) -> ResidualStep {
    let before = pipe.stats();
    let dec = StepDecisions {
        placement: None,
        residual: *residual,
    };
    let outcome = pipe.step_with(cell, task, &dec);
    let after = pipe.stats();
    ResidualStep {
        outcome,
        stats: [
            (after.transfers - before.transfers) as f64,
            (after.topples - before.topples) as f64,
            (after.corrections - before.corrections) as f64,
            after.push_distance_m - before.push_distance_m,
        ],
    }
}

/// One `PackResidual-v0` environment.
pub struct PackResidual {
    core: SimEnvCore,
    pipeline: Option<ScriptedPipeline>,
    stats: [f64; 4],
}

impl PackResidual {
    /// Build from validated options.
    pub fn new(opts: EnvOptions) -> TpResult<Self> {
        let cell = opts.cell_config()?;
        let spec = spec(&opts, &cell);
        Ok(Self {
            core: SimEnvCore::new(spec, opts, cell, &[CameraId::Init, CameraId::Goal])?,
            pipeline: None,
            stats: [0.0; 4],
        })
    }
}

impl GymEnv for PackResidual {
    fn spec(&self) -> &EnvSpec {
        &self.core.spec
    }

    fn reset(&mut self, seed: u64) -> TpResult<()> {
        self.core.reset(seed)?;
        let task = self.core.task.as_ref().expect("set by reset");
        self.pipeline = Some(pipeline_for(task, self.core.opts.noise, seed));
        self.stats = [0.0; 4];
        Ok(())
    }

    fn step(&mut self, action: &[f32]) -> TpResult<StepResult> {
        let residual = residual_from_action(action);
        let pipe = self
            .pipeline
            .as_mut()
            .ok_or_else(|| TpError::Command(format!("{ID}: reset() before step()")))?;
        let (sim, task) = self.core.parts()?;
        let out = residual_step(pipe, sim, task, &residual);
        // the pipeline's record: a placement fills a slot, a re-pick from
        // the goal bin empties one again
        self.core.sync_placed(pipe.filled_slots());
        self.stats = out.stats;
        Ok(self.core.end_step(&[], out.done()))
    }

    fn write_obs(&self, out: &mut [FieldBuf<'_>]) {
        self.core.write_obs(out);
    }

    fn write_info(&self, out: &mut [f64]) {
        self.core.write_info(out, &self.stats);
    }

    fn render_rgb(&self, out: &mut [u8]) {
        self.core.render_rgb(out);
    }

    /// The scripted plan itself: the zero residual.
    fn baseline_action(&mut self, out: &mut [f32]) -> bool {
        if self.core.sim.is_none() {
            return false;
        }
        out.fill(0.0);
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pipeline::PipelineParams;
    use crate::sim_cell::{SimCell, SimCellOptions};
    use tightpack_env::scenario::build_scenario;

    #[test]
    fn residual_scaling_matches_the_documented_bounds() {
        let r = residual_from_action(&[1.0, -1.0, 0.5, -1.0, 1.0, 0.0, -1.0, 1.0]);
        assert_eq!(r.place_xy_m, [0.015, -0.015]);
        assert_eq!(r.place_z_m, 0.005);
        assert_eq!(r.place_yaw_rad, -0.1);
        assert_eq!(r.pick_xy_m, [0.01, 0.0]);
        assert_eq!(r.correct_xy_m, [-0.01, 0.01]);
        assert!(residual_from_action(&[0.0; 8]).is_zero());
    }

    /// The zero residual reproduces the scripted V1 pipeline exactly: the
    /// same world state (bit for bit) after every step as `run_policy` on
    /// the cell `eval::run_episode` builds for the seed.
    #[test]
    fn zero_residual_rollout_is_the_scripted_pipeline() {
        let t = zero_residual_is_v1(
            r#"{"scenario": {"count": 2}, "image_size": 16, "noise": "low"}"#,
            3,
        );
        assert!(t >= 1);
    }

    /// The same on the task users run: 9 bars, the default cell, low and
    /// high noise, the whole episode: it ends where `run_policy` ends the
    /// run (the pipeline done or giving up, or every slot filled), never on
    /// a damage contact.
    #[test]
    fn zero_residual_is_v1_on_the_default_nine_bar_task() {
        for (noise, seed) in [("low", 11), ("high", 12)] {
            let json = format!(r#"{{"image_size": 16, "noise": "{noise}"}}"#);
            let t = zero_residual_is_v1(&json, seed);
            assert!(t >= 8, "{noise}: {t} of 9 bars transferred");
        }
    }

    /// Step `PackResidual-v0` with the zero residual and V1 on its own cell
    /// side by side, comparing the world state after every step, until the
    /// env's episode ends (terminated, or its step limit: eval's budget);
    /// returns the transfers. The env must end exactly when the pipeline
    /// does, or earlier only on success.
    fn zero_residual_is_v1(json: &str, seed: u64) -> usize {
        let opts = EnvOptions::from_json(json).unwrap();
        let mut env = PackResidual::new(opts.clone()).unwrap();
        env.reset(seed).unwrap();
        // the reference: the pipeline straight on a SimCell, as eval does
        let cell = opts.cell_config().unwrap();
        let sc = build_scenario(&cell, &opts.scenario, seed).unwrap();
        let task = PackingTask::for_target(sc.world.config(), sc.target).unwrap();
        let mut world = sc.world;
        world.drain_events();
        let mut sim = SimCell::new(
            world,
            SimCellOptions {
                noise: opts.noise,
                seed,
                provide_mask: true,
                ..SimCellOptions::default()
            },
        )
        .unwrap();
        let mut pipe = ScriptedPipeline::new(
            PipelineVersion::V1,
            PipelineParams::paper(&task, opts.noise),
            opts.noise,
        );
        pipe.reset(&task, seed);
        let mut transfers = 0;
        let limit = env.spec().max_episode_steps as usize;
        assert_eq!(limit, 6 * task.count, "the step limit is eval's budget");
        let mut info = vec![0.0; env.spec().info_keys.len()];
        let success_at = env.spec().info_keys.iter().position(|k| k == "success");
        for step in 0..limit {
            let r = env.step(&[0.0; 8]).unwrap();
            let out = pipe.step(&mut sim, &task);
            if r.terminated || step + 1 == limit {
                // the env scores its last step as eval scores a run
                sim.release_suction();
                crate::eval::return_home(&mut sim, &task);
            }
            let a = env.core.sim.as_ref().unwrap().world().state_hash();
            assert_eq!(a, sim.world().state_hash(), "step {step}: {out:?}");
            transfers += matches!(out, StepOutcome::Transferred { .. }) as usize;
            let pipeline_ended = matches!(out, StepOutcome::Done | StepOutcome::Failed(_));
            env.write_info(&mut info);
            let success = info[success_at.unwrap()] == 1.0;
            assert_eq!(
                r.terminated,
                pipeline_ended || success,
                "step {step}: {out:?}, success {success}"
            );
            if r.terminated {
                break;
            }
        }
        transfers
    }

    /// A placement residual changes the rollout only once something is
    /// placed (the pick is the same), and then it does.
    #[test]
    fn a_placement_residual_moves_the_placement() {
        let json = r#"{"scenario": {"count": 1}, "image_size": 16, "noise": "none"}"#;
        let mut a = make(json);
        let mut b = make(json);
        let mut act = [0.0f32; 8];
        act[0] = 1.0; // 1.5 cm along the slot's x
        for _ in 0..4 {
            a.step(&[0.0; 8]).unwrap();
            b.step(&act).unwrap();
            let (wa, wb) = (a.core.sim.as_ref().unwrap(), b.core.sim.as_ref().unwrap());
            if a.stats[0] > 0.0 {
                assert_ne!(wa.world().state_hash(), wb.world().state_hash());
                return;
            }
            assert_eq!(wa.world().state_hash(), wb.world().state_hash());
        }
        panic!("nothing placed in 4 steps");
    }

    fn make(json: &str) -> PackResidual {
        let mut e = PackResidual::new(EnvOptions::from_json(json).unwrap()).unwrap();
        e.reset(5).unwrap();
        e
    }
}
