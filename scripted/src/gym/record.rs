//! Recording training rollouts: one MCAP file per episode of every
//! environment of a [`GymBatch`](super::batch::GymBatch), written by the
//! batch itself (enable with
//! [`GymBatch::record_to`](super::batch::GymBatch::record_to); Python:
//! `gymnasium.make(id, record_dir=DIR)` / `make_vec(id, num_envs, record_dir=DIR)`).
//!
//! # Layout of one episode file
//! | topic | encoding / schema | content |
//! |---|---|---|
//! | `/observation` | JSON `tightpack.Observation` | `{"step": k, "fields": {name: [values]}}`: the non-image fields of observation `k` (`k = 0` after the reset, `k + 1` after step `k`), exact (f32 values written as their f64 widening) |
//! | `/observation/{name}` | protobuf `foxglove.RawImage` | the image fields of observation `k`, exact: a `(C, H, W)` field is one image `W` wide and `C * H` high (channels stacked), `mono8` for uint8 and `32FC1` for float32; `frame_id` is the field name; the `k`-th image of a field belongs to the `k`-th `/observation` message (logged right before it, same log time) |
//! | `/action` | JSON `tightpack.Action` | step `k`'s action (the f32 vector the env received, widened), `params` by action name |
//! | `/reward` | JSON `tightpack.Reward` | step `k`'s reward (the f32 the env returned, widened), the `reward/…` info entries as terms, terminated / truncated |
//! | `/info` | JSON `tightpack.Info` | `{"step": k, "values": {key: value}}`: the info vector after the reset (`k = 0`) and after step `k` (`step = k + 1`) |
//!
//! Metadata record `tightpack` carries the env id, the JSON options, the
//! observation spec (`obs_spec`: name, shape, dtype, is_image per field),
//! action names, info keys, the env index in its batch, the episode index
//! and seed, and `recording_kind = rollout`; the attachment `cell.toml` is
//! the cell the env was built from.
//!
//! Log times are the env's simulated time: the `sim_time_s` info entry
//! when the id has one, else `steps × step_period_s` (kept non-decreasing).
//!
//! A file is finished (summary and index) when its episode ends, when the
//! env is reset before the end, or when the batch is dropped; a crash leaves
//! it readable up to its last complete step (each step's messages go into
//! one chunk that is handed to the operating system at the end of the step,
//! which costs a fifth of flushing every message).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use super::options::EnvOptions;
use super::{EnvSpec, FieldBuf};
use tightpack_env::record::{
    ActionRecord, FlushPolicy, RawImageData, RecordOptions, Recorder, RecordingMeta, RewardRecord,
};
use tightpack_env::{TpError, TpResult};

/// Topic of the non-image observation fields (and the step index of the
/// image fields that follow).
pub const OBSERVATION_TOPIC: &str = "/observation";
/// Topic of the info vectors.
pub const INFO_TOPIC: &str = "/info";
/// Metadata value of `recording_kind` for rollout files.
pub const ROLLOUT_KIND: &str = "rollout";

/// Topic of an image observation field.
pub fn observation_image_topic(field: &str) -> String {
    format!("{OBSERVATION_TOPIC}/{field}")
}

/// What every episode file of a batch shares.
#[derive(Debug, Clone)]
pub struct RolloutConfig {
    dir: PathBuf,
    spec: EnvSpec,
    options_json: String,
    cell_toml: String,
    scenario_toml: Option<String>,
    time_key: Option<usize>,
}

impl RolloutConfig {
    /// Episodes of envs of `spec` built from `options_json` (the JSON the
    /// registry got) go to `dir` (created if missing).
    pub fn new(dir: impl AsRef<Path>, spec: &EnvSpec, options_json: &str) -> TpResult<Self> {
        let dir = dir.as_ref().to_path_buf();
        std::fs::create_dir_all(&dir)
            .map_err(|e| TpError::Io(format!("record_dir {}: {e}", dir.display())))?;
        let opts = EnvOptions::from_json(options_json)?;
        let cell = opts.cell_config()?;
        let scenario_toml = toml::to_string(&opts.scenario).ok();
        Ok(Self {
            dir,
            time_key: spec.info_keys.iter().position(|k| k == "sim_time_s"),
            spec: spec.clone(),
            options_json: options_json.to_string(),
            cell_toml: cell.to_toml_string(),
            scenario_toml,
        })
    }

    /// The folder the files go to.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    fn meta(&self, env_index: usize, episode: u64, seed: u64) -> RecordingMeta {
        let spec_json: Vec<serde_json::Value> = self
            .spec
            .obs
            .iter()
            .map(|f| {
                serde_json::json!({
                    "name": f.name,
                    "shape": f.shape,
                    "dtype": f.dtype.numpy_name(),
                    "is_image": f.is_image,
                })
            })
            .collect();
        let mut extra = BTreeMap::new();
        extra.insert("recording_kind".into(), ROLLOUT_KIND.into());
        extra.insert("env_id".into(), self.spec.id.clone());
        extra.insert("env_options".into(), self.options_json.clone());
        extra.insert(
            "obs_spec".into(),
            serde_json::Value::Array(spec_json).to_string(),
        );
        extra.insert(
            "action_names".into(),
            serde_json::json!(self.spec.action_names).to_string(),
        );
        extra.insert(
            "info_keys".into(),
            serde_json::json!(self.spec.info_keys).to_string(),
        );
        extra.insert("env_index".into(), env_index.to_string());
        extra.insert("episode".into(), episode.to_string());
        extra.insert(
            "step_period_s".into(),
            format!("{:e}", self.spec.step_period_s),
        );
        RecordingMeta {
            cell_toml: self.cell_toml.clone(),
            scenario_toml: self.scenario_toml.clone(),
            scenario_name: self.spec.id.clone(),
            seed,
            source: tightpack_env::record::RecordingSource::Sim,
            policy: "rollout".into(),
            extra,
        }
    }

    /// A path for the episode that does not exist yet
    /// (`{Id}_env{i}_ep{k}_seed{s}.mcap`, with `-1`, `-2`, … appended when
    /// an earlier run left that name).
    fn path(&self, env_index: usize, episode: u64, seed: u64) -> PathBuf {
        let short = self.spec.id.rsplit('/').next().unwrap_or("env").replace(
            |c: char| !(c.is_ascii_alphanumeric() || c == '-' || c == '_'),
            "_",
        );
        let stem = format!("{short}_env{env_index:03}_ep{episode:06}_seed{seed}");
        let mut p = self.dir.join(format!("{stem}.mcap"));
        let mut n = 1;
        while p.exists() {
            p = self.dir.join(format!("{stem}-{n}.mcap"));
            n += 1;
        }
        p
    }
}

/// The open episode file of one env.
pub struct EpisodeRecorder {
    rec: Recorder,
    last_t_s: f64,
}

impl EpisodeRecorder {
    /// Opens the file of episode `episode` (seed `seed`) of env `env_index`
    /// and logs the first observation and info (after `reset`).
    pub fn start(
        cfg: &RolloutConfig,
        env_index: usize,
        episode: u64,
        seed: u64,
        obs: &[FieldBuf<'_>],
        info: &[f64],
    ) -> TpResult<Self> {
        let path = cfg.path(env_index, episode, seed);
        let opts = RecordOptions {
            compress: true,
            // one chunk per step, closed by `flush` at the end of the step
            flush: FlushPolicy::ChunkBytes(64 << 20),
            ..RecordOptions::default()
        };
        let rec = Recorder::create_with_options(&path, &cfg.meta(env_index, episode, seed), opts)?;
        let mut me = Self { rec, last_t_s: 0.0 };
        let t = me.time(cfg, info, 0);
        me.log_obs(cfg, t, 0, obs)?;
        me.log_info(t, 0, &cfg.spec.info_keys, info)?;
        me.rec.flush()?;
        Ok(me)
    }

    fn time(&mut self, cfg: &RolloutConfig, info: &[f64], steps: u64) -> f64 {
        let t = cfg
            .time_key
            .and_then(|k| info.get(k).copied())
            .filter(|t| t.is_finite() && *t >= 0.0)
            .unwrap_or(steps as f64 * cfg.spec.step_period_s.max(0.0));
        self.last_t_s = t.max(self.last_t_s);
        self.last_t_s
    }

    fn log_obs(
        &mut self,
        cfg: &RolloutConfig,
        t_s: f64,
        step: u64,
        obs: &[FieldBuf<'_>],
    ) -> TpResult<()> {
        let mut fields = serde_json::Map::new();
        for (f, b) in cfg.spec.obs.iter().zip(obs) {
            if f.is_image {
                continue;
            }
            let values: Vec<serde_json::Value> = match b {
                FieldBuf::U8(s) => s.iter().map(|&x| x.into()).collect(),
                FieldBuf::F32(s) => s.iter().map(|&x| f64::from(x).into()).collect(),
            };
            fields.insert(f.name.clone(), serde_json::Value::Array(values));
        }
        self.rec.log_json(
            OBSERVATION_TOPIC,
            t_s,
            &serde_json::json!({"step": step, "fields": fields}),
        )?;
        for (f, b) in cfg.spec.obs.iter().zip(obs) {
            if !f.is_image {
                continue;
            }
            let width = *f.shape.last().unwrap_or(&1);
            let height = f.len() / width.max(1);
            let (encoding, data) = match b {
                FieldBuf::U8(s) => ("mono8", s.to_vec()),
                FieldBuf::F32(s) => {
                    let mut v = Vec::with_capacity(s.len() * 4);
                    for x in s.iter() {
                        v.extend_from_slice(&x.to_le_bytes());
                    }
                    ("32FC1", v)
                }
            };
            self.rec.log_raw_image(
                &observation_image_topic(&f.name),
                t_s,
                RawImageData {
                    frame_id: &f.name,
                    width: width as u32,
                    height: height as u32,
                    encoding,
                    data,
                },
            )?;
        }
        Ok(())
    }

    fn log_info(&mut self, t_s: f64, step: u64, keys: &[String], info: &[f64]) -> TpResult<()> {
        let values: serde_json::Map<String, serde_json::Value> = keys
            .iter()
            .zip(info)
            .map(|(k, &v)| {
                let v = if v.is_finite() {
                    v.into()
                } else {
                    serde_json::Value::Null
                };
                (k.clone(), v)
            })
            .collect();
        self.rec.log_json(
            INFO_TOPIC,
            t_s,
            &serde_json::json!({"step": step, "values": values}),
        )
    }

    /// Logs step `step` (0-based): its action at the time of the observation
    /// it answered, then its reward, done flags, info and the observation it
    /// produced (`obs`: the episode's last one when it ended).
    #[allow(clippy::too_many_arguments)]
    pub fn log_step(
        &mut self,
        cfg: &RolloutConfig,
        step: u64,
        action: &[f32],
        reward: f32,
        terminated: bool,
        truncated: bool,
        obs: &[FieldBuf<'_>],
        info: &[f64],
    ) -> TpResult<()> {
        let t_act = self.last_t_s;
        let params: serde_json::Map<String, serde_json::Value> = cfg
            .spec
            .action_names
            .iter()
            .zip(action)
            .map(|(n, &a)| (n.clone(), f64::from(a).into()))
            .collect();
        self.rec.log_action(
            t_act,
            &ActionRecord {
                step,
                abstraction: cfg.spec.id.clone(),
                vector: action.iter().map(|&a| f64::from(a)).collect(),
                params: serde_json::Value::Object(params),
            },
        )?;
        let t = self.time(cfg, info, step + 1);
        let terms: BTreeMap<String, f64> = cfg
            .spec
            .info_keys
            .iter()
            .zip(info)
            .filter_map(|(k, &v)| {
                k.strip_prefix("reward/")
                    .filter(|_| v.is_finite())
                    .map(|n| (n.to_string(), v))
            })
            .collect();
        self.rec.log_reward(
            t,
            &RewardRecord {
                step,
                reward: f64::from(reward),
                terms,
                terminated,
                truncated,
            },
        )?;
        self.log_info(t, step + 1, &cfg.spec.info_keys, info)?;
        self.log_obs(cfg, t, step + 1, obs)?;
        self.rec.flush()
    }

    /// Finishes the file (summary and index).
    pub fn finish(self) -> TpResult<PathBuf> {
        Ok(self.rec.finish()?.path)
    }
}
