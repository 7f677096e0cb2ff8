//! A batch of [`GymEnv`]s stepped in parallel into caller-owned buffers.
//!
//! Rayon parallelizes across environments (one world per task; rapier's own
//! `parallel` feature is never used, see DESIGN.md), on a private thread pool
//! of `num_threads`. Every environment is independent and seeded explicitly,
//! so the results are bit-identical for any thread count and any batch size:
//! environment `i` of a batch reset with seed `s` is environment 0 of a batch
//! of one reset with seed `s + i`.
//!
//! Autoreset follows gymnasium's `SAME_STEP` mode: when an episode ends in
//! [`GymBatch::step`] with `autoreset`, its last observation and info are
//! written to the `final_obs` / `final_info` rows, the environment is reset
//! (to the next seed of its own stream, [`episode_seed`]) and the returned
//! observation row is the new episode's first.

use super::record::{EpisodeRecorder, RolloutConfig};
use super::{episode_seed, Dtype, EnvSpec, FieldBuf, GymEnv};
use rayon::prelude::*;
use tightpack_env::{TpError, TpResult};

/// The output buffers of one batch call; every field holds `num_envs` rows.
#[derive(Debug)]
pub struct BatchOut<'a> {
    /// One buffer per observation field (`num_envs * field.len()` elements).
    pub obs: Vec<FieldBuf<'a>>,
    /// Rewards.
    pub reward: &'a mut [f32],
    /// Episode ended in a terminal state.
    pub terminated: &'a mut [bool],
    /// Episode was cut (step limit or environment-side truncation).
    pub truncated: &'a mut [bool],
    /// Info vectors (`num_envs * info_keys.len()`).
    pub info: &'a mut [f64],
    /// Last observation of the episodes that ended in this call (rows of the
    /// other environments are left as they were).
    pub final_obs: Vec<FieldBuf<'a>>,
    /// Last info of the episodes that ended in this call.
    pub final_info: &'a mut [f64],
}

/// N environments of one id, stepped in parallel.
pub struct GymBatch {
    envs: Vec<Box<dyn GymEnv>>,
    spec: EnvSpec,
    pool: Option<rayon::ThreadPool>,
    base_seed: Vec<u64>,
    episode: Vec<u64>,
    steps: Vec<u32>,
    needs_reset: Vec<bool>,
    ever_reset: bool,
    recording: Option<BatchRecording>,
}

/// Rollout recording of a batch ([`GymBatch::record_to`]): the shared
/// configuration and each env's open episode file.
struct BatchRecording {
    cfg: RolloutConfig,
    envs: Vec<Option<EpisodeRecorder>>,
}

/// One env's recording slot, handed to the per-env job.
type RecSlot<'a> = Option<(&'a RolloutConfig, &'a mut Option<EpisodeRecorder>)>;

/// The batch recording's per-env slots, in env order (`None` when off: no
/// allocation, nothing per env).
fn rec_slots(
    rec: &mut Option<BatchRecording>,
) -> Option<impl Iterator<Item = (&RolloutConfig, &mut Option<EpisodeRecorder>)>> {
    rec.as_mut().map(|r| {
        let cfg = &r.cfg;
        r.envs.iter_mut().map(move |e| (cfg, e))
    })
}

fn rec_err(index: usize, e: TpError) -> TpError {
    TpError::Io(format!(
        "env {index}: rollout recording failed (the env stepped normally; recording of this episode stopped): {e}"
    ))
}

/// Closes env `index`'s open episode file (if any) and opens the next one
/// with the env's first observation and info.
fn rec_restart(
    slot: &mut RecSlot<'_>,
    index: usize,
    episode: u64,
    seed: u64,
    obs: &[FieldBuf<'_>],
    info: &[f64],
) -> TpResult<()> {
    let Some((cfg, open)) = slot else {
        return Ok(());
    };
    let finished = open.take().map(EpisodeRecorder::finish);
    **open = Some(
        EpisodeRecorder::start(cfg, index, episode, seed, obs, info)
            .map_err(|e| rec_err(index, e))?,
    );
    match finished {
        Some(Err(e)) => Err(rec_err(index, e)),
        _ => Ok(()),
    }
}

struct ResetJob<'a> {
    index: usize,
    rec: RecSlot<'a>,
    env: &'a mut Box<dyn GymEnv>,
    obs: Vec<FieldBuf<'a>>,
    info: &'a mut [f64],
    base: &'a mut u64,
    episode: &'a mut u64,
    steps: &'a mut u32,
    needs: &'a mut bool,
}

struct Row<'a> {
    index: usize,
    rec: RecSlot<'a>,
    env: &'a mut Box<dyn GymEnv>,
    action: &'a [f32],
    obs: Vec<FieldBuf<'a>>,
    final_obs: Vec<FieldBuf<'a>>,
    reward: &'a mut f32,
    terminated: &'a mut bool,
    truncated: &'a mut bool,
    info: &'a mut [f64],
    final_info: &'a mut [f64],
    steps: &'a mut u32,
    episode: &'a mut u64,
    base_seed: u64,
    needs_reset: &'a mut bool,
}

fn split_rows<'b>(
    bufs: &'b mut [FieldBuf<'_>],
    spec: &EnvSpec,
    n: usize,
) -> Vec<Vec<FieldBuf<'b>>> {
    let mut rows: Vec<Vec<FieldBuf<'b>>> = (0..n).map(|_| Vec::with_capacity(bufs.len())).collect();
    for (buf, field) in bufs.iter_mut().zip(&spec.obs) {
        let len = field.len();
        match buf {
            FieldBuf::U8(s) => {
                for (row, c) in rows.iter_mut().zip(s.chunks_mut(len)) {
                    row.push(FieldBuf::U8(c));
                }
            }
            FieldBuf::F32(s) => {
                for (row, c) in rows.iter_mut().zip(s.chunks_mut(len)) {
                    row.push(FieldBuf::F32(c));
                }
            }
        }
    }
    rows
}

fn check_obs(what: &str, bufs: &[FieldBuf<'_>], spec: &EnvSpec, n: usize) -> TpResult<()> {
    if bufs.len() != spec.obs.len() {
        return Err(TpError::Command(format!(
            "{what}: {} buffers given, expected {}",
            bufs.len(),
            spec.obs.len()
        )));
    }
    for (b, f) in bufs.iter().zip(&spec.obs) {
        if b.dtype() != f.dtype || b.len() != n * f.len() {
            return Err(TpError::Command(format!(
                "{what} `{}`: buffer of {} {} elements, expected {} {}",
                f.name,
                b.len(),
                b.dtype().numpy_name(),
                n * f.len(),
                f.dtype.numpy_name()
            )));
        }
    }
    Ok(())
}

fn check_len(what: &str, got: usize, expected: usize) -> TpResult<()> {
    if got == expected {
        Ok(())
    } else {
        Err(TpError::Command(format!(
            "{what}: buffer of {got} elements, expected {expected}"
        )))
    }
}

impl GymBatch {
    /// A batch over `envs` (at least one, all of the same spec), stepped on
    /// `num_threads` threads (0 = one per core; 1 = on the calling thread).
    pub fn new(envs: Vec<Box<dyn GymEnv>>, num_threads: usize) -> TpResult<Self> {
        let first = envs
            .first()
            .ok_or_else(|| TpError::config("num_envs", 0, ">= 1"))?;
        let spec = first.spec().clone();
        if envs.iter().any(|e| e.spec() != &spec) {
            return Err(TpError::config(
                "envs",
                "environments of different specs",
                "one env id per batch",
            ));
        }
        if spec.info_keys.is_empty() || spec.action_low.is_empty() {
            return Err(TpError::config(
                "spec",
                "no info keys or no action",
                "at least one of each",
            ));
        }
        if spec.obs.iter().any(|f| f.is_empty()) {
            return Err(TpError::config("obs", "an empty field", "non-empty fields"));
        }
        let n = envs.len();
        let pool = if num_threads == 1 || n == 1 {
            None
        } else {
            Some(
                rayon::ThreadPoolBuilder::new()
                    .num_threads(num_threads)
                    .build()
                    .map_err(|e| TpError::config("num_threads", num_threads, e.to_string()))?,
            )
        };
        Ok(Self {
            envs,
            spec,
            pool,
            base_seed: (0..n as u64).collect(),
            episode: vec![0; n],
            steps: vec![0; n],
            needs_reset: vec![true; n],
            ever_reset: false,
            recording: None,
        })
    }

    /// Record every episode of every env from now on, one MCAP file per
    /// episode (see [`super::record`]); the files of episodes in progress
    /// start at their next reset. Replaces an earlier recording (its open
    /// files are finished).
    pub fn record_to(&mut self, cfg: RolloutConfig) -> TpResult<()> {
        let old = self.stop_recording();
        self.recording = Some(BatchRecording {
            cfg,
            envs: (0..self.num_envs()).map(|_| None).collect(),
        });
        old.map(|_| ())
    }

    /// Stop recording: finishes the open episode files and returns their
    /// paths (the first error if one could not be finished).
    pub fn stop_recording(&mut self) -> TpResult<Vec<std::path::PathBuf>> {
        let Some(r) = self.recording.take() else {
            return Ok(Vec::new());
        };
        r.envs
            .into_iter()
            .flatten()
            .map(EpisodeRecorder::finish)
            .collect()
    }

    /// Whether rollouts are being recorded.
    pub fn recording(&self) -> bool {
        self.recording.is_some()
    }

    /// The spec shared by all environments.
    pub fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    /// Number of environments.
    pub fn num_envs(&self) -> usize {
        self.envs.len()
    }

    /// Steps taken in each environment's current episode.
    pub fn episode_steps(&self) -> &[u32] {
        &self.steps
    }

    /// Reset every environment. `seeds[i] = Some(s)` starts a new seed stream
    /// at `s`; `None` moves environment `i` to the next episode of its stream
    /// (the first reset of a never-seeded batch uses seed `i`). Writes the
    /// first observations and (zero-reward) infos.
    pub fn reset(
        &mut self,
        seeds: &[Option<u64>],
        obs: &mut [FieldBuf<'_>],
        info: &mut [f64],
    ) -> TpResult<()> {
        let n = self.num_envs();
        check_len("seeds", seeds.len(), n)?;
        check_obs("obs", obs, &self.spec, n)?;
        let k = self.spec.info_keys.len();
        check_len("info", info.len(), n * k)?;
        let ever_reset = self.ever_reset;
        let mut obs_rows = split_rows(obs, &self.spec, n);
        let mut jobs: Vec<ResetJob<'_>> = Vec::with_capacity(n);
        let mut it_info = info.chunks_mut(k.max(1));
        let mut it_rec = rec_slots(&mut self.recording);
        for (index, ((((env, obs), base), episode), (steps, needs))) in self
            .envs
            .iter_mut()
            .zip(obs_rows.drain(..))
            .zip(self.base_seed.iter_mut())
            .zip(self.episode.iter_mut())
            .zip(self.steps.iter_mut().zip(self.needs_reset.iter_mut()))
            .enumerate()
        {
            let info = it_info.next().unwrap_or_default();
            jobs.push(ResetJob {
                index,
                rec: it_rec.as_mut().and_then(Iterator::next),
                env,
                obs,
                info,
                base,
                episode,
                steps,
                needs,
            });
        }
        let run = |j: ResetJob<'_>| -> TpResult<()> {
            let seed = seeds[j.index];
            match seed {
                Some(s) => {
                    *j.base = s;
                    *j.episode = 0;
                }
                None if ever_reset => *j.episode += 1,
                None => *j.episode = 0,
            }
            let ResetJob {
                index,
                mut rec,
                env,
                mut obs,
                info,
                base,
                episode,
                steps,
                needs,
            } = j;
            let seed = episode_seed(*base, *episode);
            env.reset(seed)?;
            *steps = 0;
            *needs = false;
            env.write_obs(&mut obs);
            env.write_info(&mut info[..k]);
            rec_restart(&mut rec, index, *episode, seed, &obs, &info[..k])
        };
        let results: Vec<TpResult<()>> = match &self.pool {
            Some(pool) => pool.install(|| jobs.into_par_iter().map(run).collect()),
            None => jobs.into_iter().map(run).collect(),
        };
        self.ever_reset = true;
        results.into_iter().collect()
    }

    /// Step every environment with its row of `actions` (`num_envs *
    /// action_dim`, row-major). All actions are validated first: an invalid
    /// one is an error naming the environment and component, and no
    /// environment moves. Without `autoreset`, stepping an environment whose
    /// episode ended is an error (call [`reset`](Self::reset)).
    pub fn step(
        &mut self,
        actions: &[f32],
        autoreset: bool,
        out: &mut BatchOut<'_>,
    ) -> TpResult<()> {
        let n = self.num_envs();
        let a = self.spec.action_dim();
        let k = self.spec.info_keys.len();
        check_len("actions", actions.len(), n * a)?;
        check_obs("obs", &out.obs, &self.spec, n)?;
        check_obs("final_obs", &out.final_obs, &self.spec, n)?;
        check_len("reward", out.reward.len(), n)?;
        check_len("terminated", out.terminated.len(), n)?;
        check_len("truncated", out.truncated.len(), n)?;
        check_len("info", out.info.len(), n * k)?;
        check_len("final_info", out.final_info.len(), n * k)?;
        for (i, row) in actions.chunks(a.max(1)).enumerate().take(n) {
            self.spec.validate_action(row).map_err(|e| match e {
                TpError::Command(m) if n > 1 => TpError::Command(format!("env {i}: {m}")),
                other => other,
            })?;
        }
        if let Some(i) = self.needs_reset.iter().position(|&r| r) {
            if !autoreset || !self.ever_reset {
                return Err(TpError::Command(format!(
                    "env {i}: the episode is over (or never started); call reset() before step()"
                )));
            }
        }
        let max_steps = self.spec.max_episode_steps;
        let mut obs_rows = split_rows(&mut out.obs, &self.spec, n);
        let mut final_rows = split_rows(&mut out.final_obs, &self.spec, n);
        let mut rows: Vec<Row<'_>> = Vec::with_capacity(n);
        let mut it_env = self.envs.iter_mut();
        let mut it_obs = obs_rows.drain(..);
        let mut it_final = final_rows.drain(..);
        let mut it_reward = out.reward.iter_mut();
        let mut it_term = out.terminated.iter_mut();
        let mut it_trunc = out.truncated.iter_mut();
        let mut it_info = out.info.chunks_mut(k.max(1));
        let mut it_final_info = out.final_info.chunks_mut(k.max(1));
        let mut it_steps = self.steps.iter_mut();
        let mut it_episode = self.episode.iter_mut();
        let mut it_needs = self.needs_reset.iter_mut();
        let mut it_rec = rec_slots(&mut self.recording);
        for i in 0..n {
            // Every iterator has exactly n items (checked above).
            let (
                Some(env),
                Some(obs),
                Some(final_obs),
                Some(reward),
                Some(terminated),
                Some(truncated),
            ) = (
                it_env.next(),
                it_obs.next(),
                it_final.next(),
                it_reward.next(),
                it_term.next(),
                it_trunc.next(),
            )
            else {
                unreachable!("buffer lengths checked")
            };
            let (Some(info), Some(final_info), Some(steps), Some(episode), Some(needs_reset)) = (
                it_info.next(),
                it_final_info.next(),
                it_steps.next(),
                it_episode.next(),
                it_needs.next(),
            ) else {
                unreachable!("buffer lengths checked")
            };
            rows.push(Row {
                index: i,
                rec: it_rec.as_mut().and_then(Iterator::next),
                env,
                action: &actions[i * a..(i + 1) * a],
                obs,
                final_obs,
                reward,
                terminated,
                truncated,
                info: &mut info[..k],
                final_info: &mut final_info[..k],
                steps,
                episode,
                base_seed: self.base_seed[i],
                needs_reset,
            });
        }
        let run = |r: Row<'_>| -> TpResult<()> {
            let Row {
                index,
                mut rec,
                env,
                action,
                mut obs,
                mut final_obs,
                reward,
                terminated,
                truncated,
                info,
                final_info,
                steps,
                episode,
                base_seed,
                needs_reset,
            } = r;
            if *needs_reset {
                // Only reachable with autoreset, after a reset-less end
                // (an earlier step without autoreset): start the next episode.
                *episode += 1;
                let seed = episode_seed(base_seed, *episode);
                env.reset(seed)?;
                *steps = 0;
                *needs_reset = false;
                if rec.is_some() {
                    // The recording starts with the first observation (the
                    // rows are overwritten below).
                    env.write_obs(&mut obs);
                    env.write_info(info);
                    rec_restart(&mut rec, index, *episode, seed, &obs, info)?;
                }
            }
            let res = env.step(action)?;
            *steps += 1;
            let step_index = u64::from(*steps - 1);
            let term = res.terminated;
            let trunc = !term && (res.truncated || *steps >= max_steps);
            *reward = if res.reward.is_finite() {
                res.reward as f32
            } else {
                0.0
            };
            *terminated = term;
            *truncated = trunc;
            let mut rec_result = Ok(());
            if (term || trunc) && autoreset {
                env.write_obs(&mut final_obs);
                env.write_info(final_info);
                if let Some((cfg, open)) = rec.as_mut() {
                    if let Some(mut r) = open.take() {
                        rec_result = r
                            .log_step(
                                cfg, step_index, action, *reward, term, trunc, &final_obs,
                                final_info,
                            )
                            .and_then(|()| r.finish().map(|_| ()))
                            .map_err(|e| rec_err(index, e));
                    }
                }
                *episode += 1;
                env.reset(episode_seed(base_seed, *episode))?;
                *steps = 0;
            } else if term || trunc {
                *needs_reset = true;
            }
            env.write_obs(&mut obs);
            env.write_info(info);
            if let Some((cfg, open)) = rec.as_mut() {
                if (term || trunc) && autoreset {
                    let seed = episode_seed(base_seed, *episode);
                    let started = rec_restart(&mut rec, index, *episode, seed, &obs, info);
                    rec_result = rec_result.and(started);
                } else if let Some(mut r) = open.take() {
                    let logged = r
                        .log_step(cfg, step_index, action, *reward, term, trunc, &obs, info)
                        .map_err(|e| rec_err(index, e));
                    if logged.is_ok() && !(term || trunc) {
                        **open = Some(r);
                    } else if logged.is_ok() {
                        rec_result = r.finish().map(|_| ()).map_err(|e| rec_err(index, e));
                    } else {
                        rec_result = logged;
                    }
                }
            }
            rec_result
        };
        let results: Vec<TpResult<()>> = match &self.pool {
            Some(pool) => pool.install(|| rows.into_par_iter().map(run).collect()),
            None => rows.into_iter().map(run).collect(),
        };
        results.into_iter().collect()
    }

    /// The scripted baseline's actions for every environment (`num_envs *
    /// action_dim`), computed in parallel; an error for ids without one.
    pub fn baseline_actions(&mut self, out: &mut [f32]) -> TpResult<()> {
        let a = self.spec.action_dim();
        check_len("baseline actions", out.len(), self.num_envs() * a)?;
        let run = |(env, row): (&mut Box<dyn GymEnv>, &mut [f32])| env.baseline_action(row);
        let jobs: Vec<_> = self.envs.iter_mut().zip(out.chunks_mut(a)).collect();
        let ok: Vec<bool> = match &self.pool {
            Some(pool) => pool.install(|| jobs.into_par_iter().map(run).collect()),
            None => jobs.into_iter().map(run).collect(),
        };
        if ok.iter().all(|&b| b) {
            Ok(())
        } else {
            Err(TpError::NotFound(format!(
                "a scripted baseline policy for {}",
                self.spec.id
            )))
        }
    }

    /// Draw environment `i`'s shaded image into `out` (`render_shape`).
    pub fn render(&self, i: usize, out: &mut [u8]) -> TpResult<()> {
        let env = self
            .envs
            .get(i)
            .ok_or_else(|| TpError::NotFound(format!("env index {i} of {}", self.envs.len())))?;
        let [h, w, c] = self.spec.render_shape;
        check_len("render", out.len(), h * w * c)?;
        env.render_rgb(out);
        Ok(())
    }
}

/// Allocate owned buffers for `n` environments of `spec` (for Rust callers
/// and benchmarks; Python passes numpy memory instead).
#[derive(Debug, Clone)]
pub struct OwnedBuffers {
    /// `uint8` fields (empty vectors for `float32` fields).
    pub u8_fields: Vec<Vec<u8>>,
    /// `float32` fields (empty vectors for `uint8` fields).
    pub f32_fields: Vec<Vec<f32>>,
    /// Final-observation `uint8` fields.
    pub final_u8: Vec<Vec<u8>>,
    /// Final-observation `float32` fields.
    pub final_f32: Vec<Vec<f32>>,
    /// Rewards.
    pub reward: Vec<f32>,
    /// Terminated flags.
    pub terminated: Vec<bool>,
    /// Truncated flags.
    pub truncated: Vec<bool>,
    /// Info vectors.
    pub info: Vec<f64>,
    /// Final info vectors.
    pub final_info: Vec<f64>,
}

impl OwnedBuffers {
    /// Zeroed buffers for `n` environments of `spec`.
    pub fn new(spec: &EnvSpec, n: usize) -> Self {
        let sized = |d: Dtype, f: &super::FieldSpec| if f.dtype == d { n * f.len() } else { 0 };
        let u8_fields: Vec<Vec<u8>> = spec
            .obs
            .iter()
            .map(|f| vec![0; sized(Dtype::U8, f)])
            .collect();
        let f32_fields: Vec<Vec<f32>> = spec
            .obs
            .iter()
            .map(|f| vec![0.0; sized(Dtype::F32, f)])
            .collect();
        Self {
            final_u8: u8_fields.clone(),
            final_f32: f32_fields.clone(),
            u8_fields,
            f32_fields,
            reward: vec![0.0; n],
            terminated: vec![false; n],
            truncated: vec![false; n],
            info: vec![0.0; n * spec.info_keys.len()],
            final_info: vec![0.0; n * spec.info_keys.len()],
        }
    }

    fn views<'a>(spec: &EnvSpec, u: &'a mut [Vec<u8>], f: &'a mut [Vec<f32>]) -> Vec<FieldBuf<'a>> {
        spec.obs
            .iter()
            .zip(u.iter_mut().zip(f.iter_mut()))
            .map(|(fs, (u, f))| match fs.dtype {
                Dtype::U8 => FieldBuf::U8(u.as_mut_slice()),
                Dtype::F32 => FieldBuf::F32(f.as_mut_slice()),
            })
            .collect()
    }

    /// Views of the observation buffers, in spec order.
    pub fn obs_views<'a>(&'a mut self, spec: &EnvSpec) -> Vec<FieldBuf<'a>> {
        Self::views(spec, &mut self.u8_fields, &mut self.f32_fields)
    }

    /// The [`BatchOut`] over these buffers.
    pub fn out<'a>(&'a mut self, spec: &EnvSpec) -> BatchOut<'a> {
        BatchOut {
            obs: Self::views(spec, &mut self.u8_fields, &mut self.f32_fields),
            final_obs: Self::views(spec, &mut self.final_u8, &mut self.final_f32),
            reward: &mut self.reward,
            terminated: &mut self.terminated,
            truncated: &mut self.truncated,
            info: &mut self.info,
            final_info: &mut self.final_info,
        }
    }

    /// Reset into these buffers.
    pub fn reset(&mut self, batch: &mut GymBatch, seeds: &[Option<u64>]) -> TpResult<()> {
        let spec = batch.spec().clone();
        let mut obs = Self::views(&spec, &mut self.u8_fields, &mut self.f32_fields);
        batch.reset(seeds, &mut obs, &mut self.info)
    }

    /// Step into these buffers.
    pub fn step(&mut self, batch: &mut GymBatch, actions: &[f32], autoreset: bool) -> TpResult<()> {
        let spec = batch.spec().clone();
        let mut out = self.out(&spec);
        batch.step(actions, autoreset, &mut out)
    }
}

#[cfg(test)]
mod tests {
    use super::super::{FieldSpec, StepResult};
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// A small random walk: obs = [position, step], reward = -|position|,
    /// terminated when |position| > 3, seeded by ChaCha8.
    struct Walk {
        spec: EnvSpec,
        rng: ChaCha8Rng,
        pos: f32,
        t: u32,
        last_reward: f64,
    }

    impl Walk {
        fn new(max_steps: u32) -> Self {
            Self {
                spec: EnvSpec {
                    id: "test/Walk-v0".into(),
                    obs: vec![
                        FieldSpec {
                            name: "state".into(),
                            shape: vec![2],
                            dtype: Dtype::F32,
                            low: -1e3,
                            high: 1e3,
                            is_image: false,
                        },
                        FieldSpec {
                            name: "img".into(),
                            shape: vec![1, 2, 2],
                            dtype: Dtype::U8,
                            low: 0.0,
                            high: 255.0,
                            is_image: true,
                        },
                    ],
                    action_low: vec![-1.0],
                    action_high: vec![1.0],
                    action_names: vec!["push".into()],
                    info_keys: vec!["reward/pos".into()],
                    max_episode_steps: max_steps,
                    render_shape: [2, 2, 3],
                    step_period_s: 0.1,
                },
                rng: ChaCha8Rng::seed_from_u64(0),
                pos: 0.0,
                t: 0,
                last_reward: 0.0,
            }
        }
    }

    impl GymEnv for Walk {
        fn spec(&self) -> &EnvSpec {
            &self.spec
        }
        fn reset(&mut self, seed: u64) -> TpResult<()> {
            self.rng = ChaCha8Rng::seed_from_u64(seed);
            self.pos = self.rng.random_range(-1.0..1.0);
            self.t = 0;
            self.last_reward = 0.0;
            Ok(())
        }
        fn step(&mut self, action: &[f32]) -> TpResult<StepResult> {
            self.pos += action[0] + self.rng.random_range(-0.5..0.5);
            self.t += 1;
            self.last_reward = -(self.pos.abs() as f64);
            Ok(StepResult {
                reward: self.last_reward,
                terminated: self.pos.abs() > 3.0,
                truncated: false,
            })
        }
        fn write_obs(&self, out: &mut [FieldBuf<'_>]) {
            let s = out[0].as_f32_mut().unwrap();
            s[0] = self.pos;
            s[1] = self.t as f32;
            out[1].as_u8_mut().unwrap().fill(self.t.min(255) as u8);
        }
        fn write_info(&self, out: &mut [f64]) {
            out[0] = self.last_reward;
        }
        fn render_rgb(&self, out: &mut [u8]) {
            out.fill(self.t.min(255) as u8);
        }
    }

    fn batch(n: usize, threads: usize, max_steps: u32) -> GymBatch {
        let envs: Vec<Box<dyn GymEnv>> = (0..n)
            .map(|_| Box::new(Walk::new(max_steps)) as Box<dyn GymEnv>)
            .collect();
        GymBatch::new(envs, threads).unwrap()
    }

    /// Rollout of `steps` with actions a function of (t, env): returns all obs rows.
    fn rollout(n: usize, threads: usize, seed: u64, steps: usize) -> Vec<Vec<f32>> {
        let mut b = batch(n, threads, 20);
        let mut buf = OwnedBuffers::new(b.spec(), n);
        let seeds: Vec<Option<u64>> = (0..n as u64).map(|i| Some(seed + i)).collect();
        buf.reset(&mut b, &seeds).unwrap();
        let mut trace = vec![buf.f32_fields[0].clone()];
        for t in 0..steps {
            let actions: Vec<f32> = (0..n)
                .map(|i| ((t * 7 + i * 3) % 5) as f32 / 2.0 - 1.0)
                .collect();
            buf.step(&mut b, &actions, true).unwrap();
            let mut row = buf.f32_fields[0].clone();
            row.extend(buf.reward.iter());
            row.extend(buf.terminated.iter().map(|&d| d as u8 as f32));
            trace.push(row);
        }
        trace
    }

    #[test]
    fn same_seed_same_rollout_for_any_thread_count() {
        let a = rollout(8, 1, 42, 60);
        let b = rollout(8, 3, 42, 60);
        let c = rollout(8, 8, 42, 60);
        assert_eq!(a, b);
        assert_eq!(a, c);
        assert_ne!(a, rollout(8, 2, 43, 60));
    }

    #[test]
    fn env_i_of_a_batch_equals_a_batch_of_one_seeded_s_plus_i() {
        // Actions depend on the env index, so use the single batch with the
        // same action stream as env 3 of the batch of 8.
        let n = 8;
        let mut big = batch(n, 2, 20);
        let mut bb = OwnedBuffers::new(big.spec(), n);
        let seeds: Vec<Option<u64>> = (0..n as u64).map(|i| Some(100 + i)).collect();
        bb.reset(&mut big, &seeds).unwrap();
        let mut one = batch(1, 1, 20);
        let mut ob = OwnedBuffers::new(one.spec(), 1);
        ob.reset(&mut one, &[Some(103)]).unwrap();
        assert_eq!(&bb.f32_fields[0][6..8], &ob.f32_fields[0][..]);
        for t in 0..80 {
            let actions: Vec<f32> = (0..n).map(|i| ((t + i) % 3) as f32 - 1.0).collect();
            bb.step(&mut big, &actions, true).unwrap();
            ob.step(&mut one, &actions[3..4], true).unwrap();
            assert_eq!(&bb.f32_fields[0][6..8], &ob.f32_fields[0][..], "t = {t}");
            assert_eq!(bb.reward[3], ob.reward[0]);
            assert_eq!(bb.terminated[3], ob.terminated[0]);
            assert_eq!(bb.truncated[3], ob.truncated[0]);
        }
    }

    #[test]
    fn same_step_autoreset_writes_final_obs_and_new_first_obs() {
        let mut b = batch(1, 1, 5);
        let mut buf = OwnedBuffers::new(b.spec(), 1);
        buf.reset(&mut b, &[Some(9)]).unwrap();
        let mut last = buf.f32_fields[0].clone();
        let mut ended = 0;
        for _ in 0..40 {
            buf.step(&mut b, &[0.0], true).unwrap();
            if buf.terminated[0] || buf.truncated[0] {
                ended += 1;
                // The final obs is the one the last step produced: step count
                // one more than the previous obs.
                assert_eq!(buf.final_f32[0][1], last[1] + 1.0);
                // The returned obs is a fresh episode's first (t = 0).
                assert_eq!(buf.f32_fields[0][1], 0.0);
                assert_eq!(buf.u8_fields[1], vec![0; 4]);
                assert_eq!(buf.final_u8[1], vec![buf.final_f32[0][1] as u8; 4]);
            } else {
                assert_eq!(buf.f32_fields[0][1], last[1] + 1.0);
            }
            last = buf.f32_fields[0].clone();
        }
        // Step limit 5: at least 40 / 5 episodes ended.
        assert!(ended >= 8, "{ended}");
    }

    #[test]
    fn truncation_at_the_step_limit() {
        let mut b = batch(1, 1, 3);
        let mut buf = OwnedBuffers::new(b.spec(), 1);
        buf.reset(&mut b, &[Some(1)]).unwrap();
        for t in 1..=3 {
            buf.step(&mut b, &[0.0], false).unwrap();
            if buf.terminated[0] {
                return; // a terminal state came first: not a truncation case
            }
            assert_eq!(buf.truncated[0], t == 3);
        }
        // Without autoreset the ended episode must be reset explicitly.
        let e = buf.step(&mut b, &[0.0], false).unwrap_err().to_string();
        assert!(e.contains("call reset()"), "{e}");
        buf.reset(&mut b, &[None]).unwrap();
        buf.step(&mut b, &[0.0], false).unwrap();
    }

    #[test]
    fn invalid_action_moves_no_env() {
        let mut b = batch(4, 2, 50);
        let mut buf = OwnedBuffers::new(b.spec(), 4);
        buf.reset(&mut b, &[Some(1), Some(2), Some(3), Some(4)])
            .unwrap();
        let before = buf.f32_fields[0].clone();
        let e = buf
            .step(&mut b, &[0.0, 0.0, f32::NAN, 0.0], true)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("env 2") && e.contains("`push`") && e.contains("not finite"),
            "{e}"
        );
        let e = buf
            .step(&mut b, &[0.0, 5.0, 0.0, 0.0], true)
            .unwrap_err()
            .to_string();
        assert!(e.contains("env 1") && e.contains("out of range"), "{e}");
        let e = buf.step(&mut b, &[0.0; 3], true).unwrap_err().to_string();
        assert!(e.contains("actions"), "{e}");
        assert_eq!(before, buf.f32_fields[0]);
        assert_eq!(b.episode_steps(), &[0, 0, 0, 0]);
        buf.step(&mut b, &[0.0; 4], true).unwrap();
        assert_eq!(b.episode_steps(), &[1, 1, 1, 1]);
    }

    #[test]
    fn different_seeds_differ_and_unseeded_resets_advance() {
        let mut b = batch(2, 1, 50);
        let mut buf = OwnedBuffers::new(b.spec(), 2);
        buf.reset(&mut b, &[Some(5), Some(5)]).unwrap();
        assert_eq!(buf.f32_fields[0][0], buf.f32_fields[0][2]);
        let first = buf.f32_fields[0][0];
        buf.reset(&mut b, &[None, None]).unwrap();
        assert_ne!(buf.f32_fields[0][0], first);
        buf.reset(&mut b, &[Some(5), Some(6)]).unwrap();
        assert_eq!(buf.f32_fields[0][0], first);
        assert_ne!(buf.f32_fields[0][0], buf.f32_fields[0][2]);
    }

    #[test]
    fn bad_buffers_and_sizes_are_errors() {
        assert!(GymBatch::new(vec![], 1).is_err());
        let mut b = batch(2, 1, 5);
        let mut small = OwnedBuffers::new(b.spec(), 1);
        assert!(small.reset(&mut b, &[Some(1), Some(2)]).is_err());
        let mut img = vec![0u8; 4];
        assert!(b.render(0, &mut img).is_err());
        let mut img = vec![0u8; 12];
        assert!(b.render(0, &mut img).is_ok());
        assert!(b.render(2, &mut img).is_err());
    }
}
