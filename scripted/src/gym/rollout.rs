//! Whole episodes of a cell-based id under its scripted action (or the zero
//! action), scored as `tightpack eval` scores a pipeline run: the contract
//! that each id's scripted action reproduces its pipeline on the same seeds
//! (`scripted/tests/episodes_match_eval.rs`, the `episodes_vs_eval`
//! example), and what `tightpack eval --env ID --policy scripted-v1` runs
//! in Python.

use tightpack_env::{TpError, TpResult};

use super::registry::make_env;
use super::sim_env::EPISODE_STATS;

/// The action a rollout takes at every step.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RolloutPolicy {
    /// The id's scripted action ([`super::GymEnv::baseline_action`]).
    Scripted,
    /// All zeros.
    Zero,
}

/// One finished episode.
#[derive(Debug, Clone, PartialEq)]
pub struct RolloutEpisode {
    /// The episode's seed.
    pub seed: u64,
    /// Steps taken.
    pub steps: u32,
    /// Ended by termination (else at the step limit).
    pub terminated: bool,
    /// The sum of the step rewards.
    pub return_sum: f64,
    /// The final-state metrics, in [`EPISODE_STATS`] order.
    pub final_stats: [f64; EPISODE_STATS.len()],
    /// The sum over steps of the id's `corrections` statistic (0 where the
    /// id has none).
    pub corrections: f64,
}

impl RolloutEpisode {
    /// The final-state metric `key` (an [`EPISODE_STATS`] name without the
    /// `episode/` prefix, e.g. `slots_filled_rate`).
    pub fn metric(&self, key: &str) -> f64 {
        EPISODE_STATS
            .iter()
            .position(|k| k.strip_prefix("episode/") == Some(key))
            .map_or(f64::NAN, |i| self.final_stats[i])
    }
}

/// Run one episode of `id` (options `options_json`) seeded `seed` under
/// `policy` until it terminates or reaches its step limit.
pub fn run_episode(
    id: &str,
    options_json: &str,
    seed: u64,
    policy: RolloutPolicy,
) -> TpResult<RolloutEpisode> {
    let mut env = make_env(id, options_json)?;
    let spec = env.spec().clone();
    let at = |k: &str| spec.info_keys.iter().position(|x| x == k);
    let (Some(first), corrections) = (at(EPISODE_STATS[0]), at("corrections")) else {
        return Err(TpError::Command(format!("{id}: no final-state metrics")));
    };
    env.reset(seed)?;
    let mut a = vec![0.0f32; spec.action_low.len()];
    let mut info = vec![0.0; spec.info_keys.len()];
    let mut out = RolloutEpisode {
        seed,
        steps: 0,
        terminated: false,
        return_sum: 0.0,
        final_stats: [0.0; EPISODE_STATS.len()],
        corrections: 0.0,
    };
    while out.steps < spec.max_episode_steps {
        a.fill(0.0);
        if policy == RolloutPolicy::Scripted && !env.baseline_action(&mut a) {
            return Err(TpError::Command(format!("{id}: no scripted action")));
        }
        let r = env.step(&a)?;
        out.steps += 1;
        out.return_sum += r.reward;
        env.write_info(&mut info);
        if let Some(c) = corrections {
            out.corrections += info[c];
        }
        if r.terminated {
            out.terminated = true;
            break;
        }
        if r.truncated {
            // the env truncated itself (e.g. PackPlace-v0 at eval's pipeline
            // budget): the episode is over, as at the step limit
            break;
        }
    }
    out.final_stats
        .copy_from_slice(&info[first..first + EPISODE_STATS.len()]);
    Ok(out)
}
