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
//!
//! # Panics
//!
//! A panic is a bug, but it must neither tear down the caller nor leave the
//! batch half-stepped. Every per-env call of a batch call (the env's
//! `reset`, `step`, `write_obs`, `write_info`, `baseline_action`,
//! `render_rgb`, and its rollout recording) runs under `catch_unwind` inside
//! that env's job. When env `i` panics during [`GymBatch::step`]:
//!
//! * the call returns [`TpError::Internal`] naming the env id, env `i`, the
//!   call that panicked (`step`, `reset (autoreset)`, `write_obs`, ...) and
//!   the panic message; when several envs panic, the lowest-index one, with
//!   the others' errors appended (a panic takes precedence over the other
//!   errors of the same call);
//! * every other env completes its step exactly as without the panic: its
//!   state, its rows of every output buffer and its later trajectory are
//!   bit-identical to those of a batch where nothing panicked;
//! * env `i`'s episode is abandoned and the env is marked as needing a reset
//!   ([`GymBatch::needs_reset`]). Its rows read: observation, final
//!   observation, info and final info all zeros, reward 0, `terminated`
//!   false, `truncated` true. Its open episode recording is finished (the
//!   file holds the steps before the panic);
//! * the next `step` without `autoreset` is the usual "call reset() before
//!   step()" [`TpError::Command`] (nothing moves); the next `step` with
//!   `autoreset` starts env `i`'s next episode (the next seed of its own
//!   stream: the abandoned episode's seed is not retried) and steps it with
//!   its action, as after any reset-less end; [`GymBatch::reset`] recovers
//!   it as well.
//!
//! A panic in env `i`'s reset during [`GymBatch::reset`] is handled the same
//! way: the other envs are reset, env `i` still needs a reset (its rows are
//! zeros); so does an env whose reset returned an error. In
//! [`GymBatch::baseline_actions`] the panicking env needs a reset and its
//! row is left as it was. [`GymBatch::render`] only reads the env: a panic
//! there is an error and nothing needs a reset. A panic in the batch's own
//! bookkeeping, outside every env's calls, marks every env as needing a
//! reset. The panic hook still runs (the default one prints the panic and
//! its location to stderr).
//!
//! The Python bindings raise `tightpack.errors.InternalError` for
//! [`TpError::Internal`]. The `fault_injection` env option ([`super::fault`])
//! makes an env panic at a chosen step, for the tests.

use std::any::Any;
use std::cell::Cell;
use std::panic::{catch_unwind, AssertUnwindSafe};

use super::observe::zero_fields;
use super::record::{EpisodeRecorder, RolloutConfig};
use super::{episode_seed, Dtype, EnvSpec, FieldBuf, GymEnv};
use rayon::prelude::*;
use tightpack_env::error::panic_message;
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

/// The error of env `index`'s `call` that panicked during the batch's
/// `outer` call (`rec_note`: what happened to its recording, if anything).
fn env_panic(
    spec_id: &str,
    index: usize,
    n: usize,
    call: &str,
    outer: &str,
    payload: &(dyn Any + Send),
    rec_note: &str,
) -> TpError {
    TpError::Internal(format!(
        "{spec_id} env {index} (of {n}): `{call}` panicked during the batch's {outer}: {}. \
         Env {index}'s episode is abandoned and it needs a reset (reset(), or the next \
         step with autoreset starts its next episode); the other envs completed the \
         {outer} normally.{rec_note}",
        panic_message(payload)
    ))
}

/// Finishes the open episode file of an env whose call panicked (the file
/// holds the steps before the panic); a note for the error message when
/// that failed too. Nothing when not recording.
fn close_failed_recording(slot: &mut RecSlot<'_>) -> String {
    let Some((_, open)) = slot.as_mut() else {
        return String::new();
    };
    let Some(rec) = open.take() else {
        return String::new();
    };
    match catch_unwind(AssertUnwindSafe(|| rec.finish())) {
        Ok(Ok(path)) => format!(
            " Its episode recording {} ends at the last step before the panic.",
            path.display()
        ),
        Ok(Err(e)) => format!(" Finishing its episode recording failed: {e}"),
        Err(p) => format!(
            " Finishing its episode recording panicked: {}",
            panic_message(p.as_ref())
        ),
    }
}

/// The per-env results of one batch call as one: `Ok` when every env
/// succeeded; otherwise the first panic ([`TpError::Internal`]) if any env
/// panicked, with the other envs' errors appended, else the first error.
fn combine(results: Vec<TpResult<()>>) -> TpResult<()> {
    let mut errors: Vec<TpError> = results.into_iter().filter_map(Result::err).collect();
    let Some(first_panic) = errors
        .iter()
        .position(|e| matches!(e, TpError::Internal(_)))
    else {
        return errors.into_iter().next().map_or(Ok(()), Err);
    };
    let TpError::Internal(mut msg) = errors.remove(first_panic) else {
        unreachable!("position matched Internal")
    };
    if !errors.is_empty() {
        let others: Vec<String> = errors.iter().map(ToString::to_string).collect();
        msg.push_str(&format!(
            " Other envs failed in the same call: {}",
            others.join(" | ")
        ));
    }
    Err(TpError::Internal(msg))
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

    /// Which environments must be reset before they can step again (their
    /// episode ended without autoreset, never started, or was abandoned
    /// after a panic).
    pub fn needs_reset(&self) -> &[bool] {
        &self.needs_reset
    }

    /// Reset every environment. `seeds[i] = Some(s)` starts a new seed stream
    /// at `s`; `None` moves environment `i` to the next episode of its stream
    /// (the first reset of a never-seeded batch uses seed `i`). Writes the
    /// first observations and (zero-reward) infos. An env whose reset fails
    /// or panics needs another reset (see the module docs); the others are
    /// reset normally.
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
        let outcome = catch_unwind(AssertUnwindSafe(|| self.reset_envs(seeds, obs, info)));
        self.after_batch_call("reset", outcome)
    }

    /// The parallel part of [`reset`](Self::reset) (buffers checked).
    fn reset_envs(
        &mut self,
        seeds: &[Option<u64>],
        obs: &mut [FieldBuf<'_>],
        info: &mut [f64],
    ) -> TpResult<()> {
        let n = self.num_envs();
        let k = self.spec.info_keys.len();
        let id = self.spec.id.as_str();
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
        let run = |j: &mut ResetJob<'_>, call: &Cell<&'static str>| -> TpResult<()> {
            match seeds[j.index] {
                Some(s) => {
                    *j.base = s;
                    *j.episode = 0;
                }
                None if ever_reset => *j.episode += 1,
                None => *j.episode = 0,
            }
            let seed = episode_seed(*j.base, *j.episode);
            // Until the reset succeeds the env has no episode to step.
            *j.needs = true;
            call.set("reset");
            j.env.reset(seed)?;
            *j.steps = 0;
            *j.needs = false;
            call.set("write_obs");
            j.env.write_obs(&mut j.obs);
            call.set("write_info");
            j.env.write_info(&mut j.info[..k]);
            call.set("recording");
            rec_restart(&mut j.rec, j.index, *j.episode, seed, &j.obs, &j.info[..k])
        };
        let guarded = |mut j: ResetJob<'_>| -> TpResult<()> {
            let call = Cell::new("reset");
            match catch_unwind(AssertUnwindSafe(|| run(&mut j, &call))) {
                Ok(r) => r,
                Err(payload) => {
                    *j.needs = true;
                    zero_fields(&mut j.obs);
                    j.info.fill(0.0);
                    let rec_note = close_failed_recording(&mut j.rec);
                    Err(env_panic(
                        id,
                        j.index,
                        n,
                        call.get(),
                        "reset",
                        payload.as_ref(),
                        &rec_note,
                    ))
                }
            }
        };
        let results: Vec<TpResult<()>> = match &self.pool {
            Some(pool) => pool.install(|| jobs.into_par_iter().map(guarded).collect()),
            None => jobs.into_iter().map(guarded).collect(),
        };
        self.ever_reset = true;
        combine(results)
    }

    /// Step every environment with its row of `actions` (`num_envs *
    /// action_dim`, row-major). All actions are validated first: an invalid
    /// one is an error naming the environment and component, and no
    /// environment moves. Without `autoreset`, stepping an environment whose
    /// episode ended is an error (call [`reset`](Self::reset)). An env that
    /// panics is reported as [`TpError::Internal`] and needs a reset while
    /// the others step normally (see the module docs).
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
                    "env {i}: the episode is over, never started or was abandoned after an \
                     internal error; call reset() before step()"
                )));
            }
        }
        let outcome = catch_unwind(AssertUnwindSafe(|| self.step_envs(actions, autoreset, out)));
        self.after_batch_call("step", outcome)
    }

    /// The parallel part of [`step`](Self::step) (buffers and actions
    /// checked).
    fn step_envs(
        &mut self,
        actions: &[f32],
        autoreset: bool,
        out: &mut BatchOut<'_>,
    ) -> TpResult<()> {
        let n = self.num_envs();
        let a = self.spec.action_dim();
        let k = self.spec.info_keys.len();
        let id = self.spec.id.as_str();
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
        let run = |r: &mut Row<'_>, call: &Cell<&'static str>| -> TpResult<()> {
            let index = r.index;
            let action = r.action;
            let base_seed = r.base_seed;
            let rec = &mut r.rec;
            let env = &mut **r.env;
            let obs = &mut r.obs[..];
            let final_obs = &mut r.final_obs[..];
            let info = &mut *r.info;
            let final_info = &mut *r.final_info;
            if *r.needs_reset {
                // Only reachable with autoreset, after a reset-less end (an
                // earlier step without autoreset, or a panic): start the
                // next episode.
                *r.episode += 1;
                let seed = episode_seed(base_seed, *r.episode);
                call.set("reset (autoreset)");
                env.reset(seed)?;
                *r.steps = 0;
                *r.needs_reset = false;
                if rec.is_some() {
                    // The recording starts with the first observation (the
                    // rows are overwritten below).
                    call.set("write_obs");
                    env.write_obs(obs);
                    call.set("write_info");
                    env.write_info(info);
                    call.set("recording");
                    rec_restart(rec, index, *r.episode, seed, obs, info)?;
                }
            }
            call.set("step");
            let res = env.step(action)?;
            *r.steps += 1;
            let step_index = u64::from(*r.steps - 1);
            let term = res.terminated;
            let trunc = !term && (res.truncated || *r.steps >= max_steps);
            let reward = if res.reward.is_finite() {
                res.reward as f32
            } else {
                0.0
            };
            *r.reward = reward;
            *r.terminated = term;
            *r.truncated = trunc;
            let mut rec_result = Ok(());
            if (term || trunc) && autoreset {
                call.set("write_obs");
                env.write_obs(final_obs);
                call.set("write_info");
                env.write_info(final_info);
                call.set("recording");
                if let Some((cfg, open)) = rec.as_mut() {
                    if let Some(mut r) = open.take() {
                        rec_result = r
                            .log_step(
                                cfg, step_index, action, reward, term, trunc, final_obs, final_info,
                            )
                            .and_then(|()| r.finish().map(|_| ()))
                            .map_err(|e| rec_err(index, e));
                    }
                }
                *r.episode += 1;
                call.set("reset (autoreset)");
                // A panic from here on abandons the new episode.
                *r.needs_reset = true;
                env.reset(episode_seed(base_seed, *r.episode))?;
                *r.needs_reset = false;
                *r.steps = 0;
            } else if term || trunc {
                *r.needs_reset = true;
            }
            call.set("write_obs");
            env.write_obs(obs);
            call.set("write_info");
            env.write_info(info);
            call.set("recording");
            if let Some((cfg, open)) = rec.as_mut() {
                if (term || trunc) && autoreset {
                    let seed = episode_seed(base_seed, *r.episode);
                    let started = rec_restart(rec, index, *r.episode, seed, obs, info);
                    rec_result = rec_result.and(started);
                } else if let Some(mut rr) = open.take() {
                    let logged = rr
                        .log_step(cfg, step_index, action, reward, term, trunc, obs, info)
                        .map_err(|e| rec_err(index, e));
                    if logged.is_ok() && !(term || trunc) {
                        **open = Some(rr);
                    } else if logged.is_ok() {
                        rec_result = rr.finish().map(|_| ()).map_err(|e| rec_err(index, e));
                    } else {
                        rec_result = logged;
                    }
                }
            }
            rec_result
        };
        let guarded = |mut r: Row<'_>| -> TpResult<()> {
            let call = Cell::new("step");
            match catch_unwind(AssertUnwindSafe(|| run(&mut r, &call))) {
                Ok(res) => res,
                Err(payload) => {
                    *r.needs_reset = true;
                    zero_fields(&mut r.obs);
                    zero_fields(&mut r.final_obs);
                    r.info.fill(0.0);
                    r.final_info.fill(0.0);
                    *r.reward = 0.0;
                    *r.terminated = false;
                    *r.truncated = true;
                    let rec_note = close_failed_recording(&mut r.rec);
                    Err(env_panic(
                        id,
                        r.index,
                        n,
                        call.get(),
                        "step",
                        payload.as_ref(),
                        &rec_note,
                    ))
                }
            }
        };
        let results: Vec<TpResult<()>> = match &self.pool {
            Some(pool) => pool.install(|| rows.into_par_iter().map(guarded).collect()),
            None => rows.into_iter().map(guarded).collect(),
        };
        combine(results)
    }

    /// The result of a batch call whose parallel part ran under
    /// `catch_unwind`: a panic outside every env's own calls (which are
    /// caught per env) leaves no env in a known state, so every env needs a
    /// reset.
    fn after_batch_call(
        &mut self,
        outer: &str,
        outcome: std::thread::Result<TpResult<()>>,
    ) -> TpResult<()> {
        outcome.unwrap_or_else(|payload| {
            self.needs_reset.fill(true);
            Err(TpError::Internal(format!(
                "{} batch of {}: the batch's {outer} panicked outside the envs' own calls: {}. \
                 Every env needs a reset().",
                self.spec.id,
                self.num_envs(),
                panic_message(payload.as_ref())
            )))
        })
    }

    /// The scripted baseline's actions for every environment (`num_envs *
    /// action_dim`), computed in parallel; an error for ids without one. An
    /// env whose `baseline_action` panics is reported as
    /// [`TpError::Internal`] and needs a reset (its row of `out` is left as
    /// it was); the other rows are written.
    pub fn baseline_actions(&mut self, out: &mut [f32]) -> TpResult<()> {
        let a = self.spec.action_dim();
        check_len("baseline actions", out.len(), self.num_envs() * a)?;
        let outcome = catch_unwind(AssertUnwindSafe(|| self.baseline_envs(out)));
        self.after_batch_call("baseline_actions", outcome)
    }

    fn baseline_envs(&mut self, out: &mut [f32]) -> TpResult<()> {
        let a = self.spec.action_dim();
        let n = self.num_envs();
        let id = self.spec.id.as_str();
        type Job<'a> = (
            usize,
            ((&'a mut Box<dyn GymEnv>, &'a mut [f32]), &'a mut bool),
        );
        let run = |(index, ((env, row), needs)): Job<'_>| -> TpResult<bool> {
            catch_unwind(AssertUnwindSafe(|| env.baseline_action(row))).map_err(|payload| {
                *needs = true;
                env_panic(
                    id,
                    index,
                    n,
                    "baseline_action",
                    "baseline_actions",
                    payload.as_ref(),
                    "",
                )
            })
        };
        let jobs: Vec<Job<'_>> = self
            .envs
            .iter_mut()
            .zip(out.chunks_mut(a))
            .zip(self.needs_reset.iter_mut())
            .enumerate()
            .collect();
        let results: Vec<TpResult<bool>> = match &self.pool {
            Some(pool) => pool.install(|| jobs.into_par_iter().map(run).collect()),
            None => jobs.into_iter().map(run).collect(),
        };
        let mut all = true;
        let mut errors = Vec::new();
        for r in results {
            match r {
                Ok(found) => all &= found,
                Err(e) => errors.push(Err(e)),
            }
        }
        combine(errors)?;
        if all {
            Ok(())
        } else {
            Err(TpError::NotFound(format!(
                "a scripted baseline policy for {}",
                self.spec.id
            )))
        }
    }

    /// Draw environment `i`'s shaded image into `out` (`render_shape`). A
    /// panic while drawing is [`TpError::Internal`]; rendering only reads
    /// the env, so it needs no reset.
    pub fn render(&self, i: usize, out: &mut [u8]) -> TpResult<()> {
        let env = self
            .envs
            .get(i)
            .ok_or_else(|| TpError::NotFound(format!("env index {i} of {}", self.envs.len())))?;
        let [h, w, c] = self.spec.render_shape;
        check_len("render", out.len(), h * w * c)?;
        catch_unwind(AssertUnwindSafe(|| env.render_rgb(out))).map_err(|payload| {
            TpError::Internal(format!(
                "{} env {i} (of {}): `render_rgb` panicked during render: {}. The image is \
                 not valid; rendering only reads the env, which needs no reset.",
                self.spec.id,
                self.num_envs(),
                panic_message(payload.as_ref())
            ))
        })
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
        /// Panic in this call (`write_obs` at t = 2, `render_rgb`,
        /// `baseline_action`); "" never.
        boom: &'static str,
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
                    reward_range: [-1e3, 1e3],
                },
                rng: ChaCha8Rng::seed_from_u64(0),
                pos: 0.0,
                t: 0,
                last_reward: 0.0,
                boom: "",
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
            if self.boom == "write_obs" && self.t == 2 {
                panic!("write_obs boom");
            }
            let s = out[0].as_f32_mut().unwrap();
            s[0] = self.pos;
            s[1] = self.t as f32;
            out[1].as_u8_mut().unwrap().fill(self.t.min(255) as u8);
        }
        fn write_info(&self, out: &mut [f64]) {
            out[0] = self.last_reward;
        }
        fn render_rgb(&self, out: &mut [u8]) {
            assert!(self.boom != "render_rgb", "render boom");
            out.fill(self.t.min(255) as u8);
        }
        fn baseline_action(&mut self, out: &mut [f32]) -> bool {
            if self.boom == "baseline_action" {
                panic!("{}", String::from("baseline boom"));
            }
            out[0] = -self.pos.clamp(-1.0, 1.0);
            true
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

    /// A batch of 4 walks; env `i` of `faults` is wrapped in a
    /// [`FaultInjected`](crate::gym::fault::FaultInjected) with that fault.
    fn faulty_batch(threads: usize, faults: &[(usize, u64, u32)]) -> GymBatch {
        use crate::gym::fault::{FaultInjected, FaultInjection};
        let envs: Vec<Box<dyn GymEnv>> = (0..4)
            .map(|i| {
                let walk = Box::new(Walk::new(20)) as Box<dyn GymEnv>;
                match faults.iter().find(|f| f.0 == i) {
                    Some(&(_, seed, panic_at_step)) => Box::new(FaultInjected::new(
                        walk,
                        FaultInjection {
                            seed,
                            panic_at_step,
                        },
                    )) as Box<dyn GymEnv>,
                    None => walk,
                }
            })
            .collect();
        GymBatch::new(envs, threads).unwrap()
    }

    /// Env `i`'s rows of every output buffer.
    fn rows_of(buf: &OwnedBuffers, i: usize) -> (Vec<f32>, Vec<u8>, f32, bool, bool, Vec<f64>) {
        (
            buf.f32_fields[0][2 * i..2 * i + 2].to_vec(),
            buf.u8_fields[1][4 * i..4 * i + 4].to_vec(),
            buf.reward[i],
            buf.terminated[i],
            buf.truncated[i],
            buf.info[i..i + 1].to_vec(),
        )
    }

    fn actions_at(t: usize) -> Vec<f32> {
        (0..4)
            .map(|i| ((t * 7 + i * 3) % 5) as f32 / 2.0 - 1.0)
            .collect()
    }

    #[test]
    fn a_panicking_env_fails_alone_and_the_others_are_bit_identical() {
        for threads in [1, 3] {
            // Env 2 (seed 102) panics in step 3 of its first episode.
            let mut faulty = faulty_batch(threads, &[(2, 102, 3)]);
            let mut clean = faulty_batch(threads, &[]);
            let mut fb = OwnedBuffers::new(faulty.spec(), 4);
            let mut cb = OwnedBuffers::new(clean.spec(), 4);
            let seeds: Vec<Option<u64>> = (100..104).map(Some).collect();
            fb.reset(&mut faulty, &seeds).unwrap();
            cb.reset(&mut clean, &seeds).unwrap();
            // Env 2 after the panic is a fresh env on the next seed of its stream.
            let mut alone = batch(1, 1, 20);
            let mut ab = OwnedBuffers::new(alone.spec(), 1);
            let mut panicked = false;
            for t in 0..12 {
                let actions = actions_at(t);
                let r = fb.step(&mut faulty, &actions, true);
                cb.step(&mut clean, &actions, true).unwrap();
                if t == 2 {
                    let e = r.unwrap_err();
                    let m = e.to_string();
                    assert!(matches!(e, TpError::Internal(_)), "{m}");
                    for part in [
                        "test/Walk-v0 env 2 (of 4)",
                        "`step` panicked during the batch's step",
                        "fault injection: panic in step 3 of the episode seeded 102",
                        "needs a reset",
                    ] {
                        assert!(m.contains(part), "{part}: {m}");
                    }
                    assert_eq!(faulty.needs_reset(), &[false, false, true, false]);
                    assert_eq!(
                        rows_of(&fb, 2),
                        (vec![0.0; 2], vec![0; 4], 0.0, false, true, vec![0.0])
                    );
                    assert_eq!(fb.final_f32[0][4..6], [0.0, 0.0]);
                    panicked = true;
                    ab.reset(&mut alone, &[Some(episode_seed(102, 1))]).unwrap();
                } else {
                    r.unwrap();
                    assert!(faulty.needs_reset().iter().all(|&x| !x));
                }
                for i in [0, 1, 3] {
                    assert_eq!(rows_of(&fb, i), rows_of(&cb, i), "env {i}, t = {t}");
                    if fb.terminated[i] || fb.truncated[i] {
                        assert_eq!(
                            fb.final_f32[0][2 * i..2 * i + 2],
                            cb.final_f32[0][2 * i..2 * i + 2]
                        );
                    }
                }
                if t > 2 {
                    // The next autoreset step started env 2's next episode.
                    ab.step(&mut alone, &actions[2..3], true).unwrap();
                    assert_eq!(rows_of(&fb, 2), rows_of(&ab, 0), "env 2, t = {t}");
                }
            }
            assert!(panicked);
            assert_eq!(faulty.episode_steps()[..2], clean.episode_steps()[..2]);
        }
    }

    #[test]
    fn without_autoreset_the_panicked_env_needs_reset_first() {
        let mut b = faulty_batch(2, &[(1, 11, 2)]);
        let mut buf = OwnedBuffers::new(b.spec(), 4);
        let seeds: Vec<Option<u64>> = (10..14).map(Some).collect();
        buf.reset(&mut b, &seeds).unwrap();
        buf.step(&mut b, &[0.0; 4], false).unwrap();
        let e = buf.step(&mut b, &[0.0; 4], false).unwrap_err().to_string();
        assert!(e.contains("env 1 (of 4)") && e.contains("`step`"), "{e}");
        // The batch never counted env 1's failed step.
        assert_eq!(b.episode_steps(), &[2, 1, 2, 2]);
        let before = buf.f32_fields[0].clone();
        let e = buf.step(&mut b, &[0.0; 4], false).unwrap_err();
        assert!(
            matches!(&e, TpError::Command(m) if m.contains("env 1") && m.contains("call reset()")),
            "{e}"
        );
        assert_eq!(before, buf.f32_fields[0]);
        assert_eq!(b.episode_steps(), &[2, 1, 2, 2]);
        // Another seed: no panic this time.
        buf.reset(&mut b, &[None; 4]).unwrap();
        assert!(b.needs_reset().iter().all(|&x| !x));
        for _ in 0..3 {
            buf.step(&mut b, &[0.0; 4], false).unwrap();
        }
        // The same seed again: the same panic, deterministically.
        buf.reset(&mut b, &seeds).unwrap();
        buf.step(&mut b, &[0.0; 4], false).unwrap();
        assert!(buf.step(&mut b, &[0.0; 4], false).is_err());
    }

    #[test]
    fn a_panic_in_reset_leaves_that_env_unreset() {
        let mut b = faulty_batch(3, &[(1, 21, 0)]);
        let mut clean = faulty_batch(3, &[]);
        let mut buf = OwnedBuffers::new(b.spec(), 4);
        let mut cb = OwnedBuffers::new(b.spec(), 4);
        let seeds: Vec<Option<u64>> = (20..24).map(Some).collect();
        buf.f32_fields[0].fill(7.0);
        let e = buf.reset(&mut b, &seeds).unwrap_err().to_string();
        assert!(
            e.contains("env 1 (of 4): `reset` panicked during the batch's reset")
                && e.contains("panic in the reset of the episode seeded 21"),
            "{e}"
        );
        cb.reset(&mut clean, &seeds).unwrap();
        assert_eq!(b.needs_reset(), &[false, true, false, false]);
        for i in [0, 2, 3] {
            assert_eq!(rows_of(&buf, i), rows_of(&cb, i));
        }
        assert_eq!(buf.f32_fields[0][2..4], [0.0, 0.0]);
        assert!(buf.step(&mut b, &[0.0; 4], false).is_err());
        // With autoreset, env 1 starts its next episode in the step.
        buf.step(&mut b, &[0.0; 4], true).unwrap();
        cb.step(&mut clean, &[0.0; 4], true).unwrap();
        for i in [0, 2, 3] {
            assert_eq!(rows_of(&buf, i), rows_of(&cb, i));
        }
        assert!(b.needs_reset().iter().all(|&x| !x));
        assert_eq!(b.episode_steps(), &[1, 1, 1, 1]);
    }

    #[test]
    fn several_panics_in_one_call_are_all_reported() {
        let mut b = faulty_batch(2, &[(3, 33, 1), (0, 30, 1)]);
        let mut buf = OwnedBuffers::new(b.spec(), 4);
        buf.reset(&mut b, &(30..34).map(Some).collect::<Vec<_>>())
            .unwrap();
        let e = buf.step(&mut b, &[0.0; 4], true).unwrap_err().to_string();
        let (first, rest) = e.split_once("Other envs failed").unwrap();
        assert!(first.contains("env 0 (of 4)"), "{e}");
        assert!(
            rest.contains("env 3 (of 4)") && rest.contains("seeded 33"),
            "{e}"
        );
        assert_eq!(b.needs_reset(), &[true, false, false, true]);
    }

    #[test]
    fn panics_outside_step_name_their_call() {
        let mut envs: Vec<Box<dyn GymEnv>> = Vec::new();
        for boom in ["", "write_obs", "render_rgb", "baseline_action"] {
            let mut w = Walk::new(20);
            w.boom = boom;
            envs.push(Box::new(w));
        }
        let mut b = GymBatch::new(envs, 2).unwrap();
        let mut buf = OwnedBuffers::new(b.spec(), 4);
        buf.reset(&mut b, &[Some(1), Some(2), Some(3), Some(4)])
            .unwrap();
        let mut img = vec![0u8; 12];
        b.render(0, &mut img).unwrap();
        let e = b.render(2, &mut img).unwrap_err().to_string();
        assert!(
            e.contains("env 2 (of 4): `render_rgb` panicked") && e.contains("render boom"),
            "{e}"
        );
        assert!(b.needs_reset().iter().all(|&x| !x));
        let mut acts = vec![9.0f32; 4];
        let e = b.baseline_actions(&mut acts).unwrap_err().to_string();
        assert!(
            e.contains("env 3 (of 4): `baseline_action` panicked") && e.contains("baseline boom"),
            "{e}"
        );
        assert_eq!(acts[3], 9.0);
        assert_ne!(acts[0], 9.0);
        assert_eq!(b.needs_reset(), &[false, false, false, true]);
        buf.reset(&mut b, &[None; 4]).unwrap();
        buf.step(&mut b, &[0.0; 4], false).unwrap();
        let e = buf.step(&mut b, &[0.0; 4], false).unwrap_err().to_string();
        assert!(
            e.contains("env 1 (of 4): `write_obs` panicked during the batch's step"),
            "{e}"
        );
        assert_eq!(b.needs_reset(), &[false, true, false, false]);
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
