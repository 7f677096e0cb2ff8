//! Python bindings of tightpack: the `tightpack._core` extension module.
//!
//! This crate is the only place where pyo3 and numpy types appear; the
//! environments themselves live in `tightpack_scripted::gym` as plain Rust.
//! A [`Batch`] is bound once to numpy arrays allocated by Python; every
//! `reset`/`step` then fills those arrays in place (no copies) with the GIL
//! released (`py.detach`) while rayon steps the worlds.
//!
//! No Rust panic reaches Python as pyo3's `PanicException`: the batch
//! catches a panic of each env's call itself (`GymBatch`'s module docs: the
//! env is named, needs a reset, the others complete the call), and every
//! entry point that reaches simulation code runs under [`errors::guard`],
//! which turns any other panic into `InternalError` naming the call.

/// Rust allocations of the extension (frames, clouds, worlds) go through
/// mimalloc: glibc returns the pages of the ~20 MB per-capture buffers to the
/// kernel on every free and faults them in again (about 8 % of a V1 bin);
/// mimalloc's arena purge multiplier is raised at import for the same reason
/// (`tightpack_scripted::alloc`). Python and numpy objects keep Python's
/// allocator.
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

use numpy::{PyArrayDyn, PyArrayMethods, PyReadwriteArrayDyn, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};
use tightpack_env::TpError;
use tightpack_scripted::gym::batch::{BatchOut, GymBatch, OwnedBuffers};
use tightpack_scripted::gym::record::RolloutConfig;
use tightpack_scripted::gym::{registry, Dtype, EnvSpec, FieldBuf};

mod deploy;
mod errors;
use errors::{action_error, check_seed_span, guard, IntoPy, Seed};

/// One observation buffer as Python allocated it.
enum ObsArray {
    U8(Py<PyArrayDyn<u8>>),
    F32(Py<PyArrayDyn<f32>>),
}

/// The numpy buffers a batch writes into.
struct Buffers {
    obs: Vec<ObsArray>,
    final_obs: Vec<ObsArray>,
    reward: Py<PyArrayDyn<f32>>,
    terminated: Py<PyArrayDyn<bool>>,
    truncated: Py<PyArrayDyn<bool>>,
    info: Py<PyArrayDyn<f64>>,
    final_info: Py<PyArrayDyn<f64>>,
}

/// Borrowed (writeable) views of one `ObsArray` list.
enum ObsBorrow<'py> {
    U8(PyReadwriteArrayDyn<'py, u8>),
    F32(PyReadwriteArrayDyn<'py, f32>),
}

fn borrow_obs<'py>(py: Python<'py>, arrays: &[ObsArray]) -> PyResult<Vec<ObsBorrow<'py>>> {
    arrays
        .iter()
        .map(|a| {
            Ok(match a {
                ObsArray::U8(x) => ObsBorrow::U8(x.bind(py).try_readwrite()?),
                ObsArray::F32(x) => ObsBorrow::F32(x.bind(py).try_readwrite()?),
            })
        })
        .collect()
}

fn slices<'a>(borrows: &'a mut [ObsBorrow<'_>]) -> PyResult<Vec<FieldBuf<'a>>> {
    borrows
        .iter_mut()
        .map(|b| {
            Ok(match b {
                ObsBorrow::U8(x) => FieldBuf::U8(x.as_slice_mut().map_err(contig)?),
                ObsBorrow::F32(x) => FieldBuf::F32(x.as_slice_mut().map_err(contig)?),
            })
        })
        .collect()
}

fn contig(e: numpy::AsSliceError) -> PyErr {
    errors::to_py(TpError::Command(format!("buffer is not C-contiguous: {e}")))
}

fn take_obs_list(spec: &EnvSpec, list: &Bound<'_, PyList>, what: &str) -> PyResult<Vec<ObsArray>> {
    if list.len() != spec.obs.len() {
        return Err(errors::to_py(TpError::Command(format!(
            "{what}: {} arrays given, expected {}",
            list.len(),
            spec.obs.len()
        ))));
    }
    spec.obs
        .iter()
        .zip(list.iter())
        .map(|(f, item)| {
            Ok(match f.dtype {
                Dtype::U8 => ObsArray::U8(item.cast_into::<PyArrayDyn<u8>>()?.unbind()),
                Dtype::F32 => ObsArray::F32(item.cast_into::<PyArrayDyn<f32>>()?.unbind()),
            })
        })
        .collect()
}

fn spec_dict<'py>(py: Python<'py>, spec: &EnvSpec) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("id", &spec.id)?;
    let fields = PyList::empty(py);
    for f in &spec.obs {
        let fd = PyDict::new(py);
        fd.set_item("name", &f.name)?;
        fd.set_item("shape", f.shape.clone())?;
        fd.set_item("dtype", f.dtype.numpy_name())?;
        fd.set_item("low", f.low)?;
        fd.set_item("high", f.high)?;
        fd.set_item("is_image", f.is_image)?;
        fields.append(fd)?;
    }
    d.set_item("obs", fields)?;
    d.set_item("action_low", spec.action_low.clone())?;
    d.set_item("action_high", spec.action_high.clone())?;
    d.set_item("action_names", spec.action_names.clone())?;
    d.set_item("info_keys", spec.info_keys.clone())?;
    d.set_item("max_episode_steps", spec.max_episode_steps)?;
    d.set_item("render_shape", spec.render_shape.to_vec())?;
    d.set_item("step_period_s", spec.step_period_s)?;
    d.set_item("reward_range", spec.reward_range.to_vec())?;
    Ok(d)
}

/// `num_envs` environments of one id, stepped in parallel into numpy arrays.
///
/// `options_json` is a JSON object of the environment's options (unknown keys
/// are a `ConfigError` naming them). `record_dir` records every episode of
/// every environment as one MCAP file in that folder
/// (`tightpack_scripted::gym::record`).
#[pyclass(module = "tightpack._core")]
struct Batch {
    batch: GymBatch,
    buffers: Option<Buffers>,
}

#[pymethods]
impl Batch {
    #[new]
    #[pyo3(signature = (env_id, num_envs, num_threads = 0, options_json = "{}", record_dir = None))]
    fn new(
        py: Python<'_>,
        env_id: &str,
        num_envs: usize,
        num_threads: usize,
        options_json: &str,
        record_dir: Option<String>,
    ) -> PyResult<Self> {
        guard(
            || format!("Batch({env_id}, {num_envs} envs)"),
            || {
                let batch = py
                    .detach(|| {
                        let envs = (0..num_envs)
                            .map(|_| registry::make_env(env_id, options_json))
                            .collect::<Result<Vec<_>, _>>()?;
                        let mut batch = GymBatch::new(envs, num_threads)?;
                        if let Some(dir) = record_dir {
                            let cfg = RolloutConfig::new(dir, batch.spec(), options_json)?;
                            batch.record_to(cfg)?;
                        }
                        Ok::<_, TpError>(batch)
                    })
                    .py()?;
                Ok(Self {
                    batch,
                    buffers: None,
                })
            },
        )
    }

    /// Number of environments.
    #[getter]
    fn num_envs(&self) -> usize {
        self.batch.num_envs()
    }

    /// The environment spec as a dict (observation fields, action bounds, info keys, ...).
    #[getter]
    fn spec<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        spec_dict(py, self.batch.spec())
    }

    /// Which environments must be reset before they step again: their
    /// episode ended without autoreset, never started, or was abandoned
    /// after an `InternalError` (a panic).
    #[getter]
    fn needs_reset(&self) -> Vec<bool> {
        self.batch.needs_reset().to_vec()
    }

    /// Bind the output arrays (allocated by Python, C-contiguous, shapes
    /// `(num_envs, *field.shape)`); they are filled in place by `reset`/`step`.
    #[allow(clippy::too_many_arguments)]
    fn bind(
        &mut self,
        obs: &Bound<'_, PyList>,
        final_obs: &Bound<'_, PyList>,
        reward: Bound<'_, PyArrayDyn<f32>>,
        terminated: Bound<'_, PyArrayDyn<bool>>,
        truncated: Bound<'_, PyArrayDyn<bool>>,
        info: Bound<'_, PyArrayDyn<f64>>,
        final_info: Bound<'_, PyArrayDyn<f64>>,
    ) -> PyResult<()> {
        let spec = self.batch.spec();
        let n = self.batch.num_envs();
        let obs = take_obs_list(spec, obs, "obs")?;
        let final_obs = take_obs_list(spec, final_obs, "final_obs")?;
        let k = spec.info_keys.len();
        for (what, len, want) in [
            ("reward", reward.len(), n),
            ("terminated", terminated.len(), n),
            ("truncated", truncated.len(), n),
            ("info", info.len(), n * k),
            ("final_info", final_info.len(), n * k),
        ] {
            if len != want {
                return Err(errors::to_py(TpError::Command(format!(
                    "{what}: array of {len} elements, expected {want}"
                ))));
            }
        }
        self.buffers = Some(Buffers {
            obs,
            final_obs,
            reward: reward.unbind(),
            terminated: terminated.unbind(),
            truncated: truncated.unbind(),
            info: info.unbind(),
            final_info: final_info.unbind(),
        });
        Ok(())
    }

    /// Reset every environment: `seeds[i]` an int starts env `i`'s seed
    /// stream there, `None` moves it to its next episode.
    /// Seeds are ints in `[0, 2**63)` (others raise `ConfigError`).
    fn reset(&mut self, py: Python<'_>, seeds: Vec<Option<Seed>>) -> PyResult<()> {
        let seeds: Vec<Option<u64>> = seeds.into_iter().map(|s| s.map(|s| s.0)).collect();
        let call = self.call("reset");
        guard(call, || {
            let bufs = self.buffers.as_ref().ok_or_else(not_bound)?;
            let mut obs_b = borrow_obs(py, &bufs.obs)?;
            let mut obs = slices(&mut obs_b)?;
            let mut info_b = bufs.info.bind(py).try_readwrite()?;
            let info = info_b.as_slice_mut().map_err(contig)?;
            let batch = &mut self.batch;
            py.detach(|| batch.reset(&seeds, &mut obs, info)).py()
        })
    }

    /// Step every environment with `actions` (float32, C-contiguous,
    /// `(num_envs, action_dim)`); with `autoreset`, ended episodes restart in
    /// the same step (their last obs/info go to the final buffers). An env
    /// that panics raises `InternalError` naming it once the others have
    /// stepped; it needs a reset (see `needs_reset`).
    fn step(
        &mut self,
        py: Python<'_>,
        actions: Bound<'_, PyArrayDyn<f32>>,
        autoreset: bool,
    ) -> PyResult<()> {
        let call = self.call("step");
        guard(call, || self.step_inner(py, actions, autoreset))
    }

    /// The scripted baseline's actions `(num_envs, action_dim)` for the
    /// current states (`NotFoundError` for ids without a baseline).
    fn baseline_actions<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f32>>> {
        let call = self.call("baseline_actions");
        guard(call, || {
            let n = self.batch.num_envs();
            let a = self.batch.spec().action_dim();
            let mut out = vec![0f32; n * a];
            let batch = &mut self.batch;
            py.detach(|| batch.baseline_actions(&mut out)).py()?;
            numpy::PyArray1::from_vec(py, out).reshape(vec![n, a])
        })
    }

    /// Finish the open rollout recordings (if any) and stop recording;
    /// returns the paths of the files it finished.
    fn stop_recording(&mut self, py: Python<'_>) -> PyResult<Vec<String>> {
        let call = self.call("stop_recording");
        guard(call, || {
            let batch = &mut self.batch;
            let paths = py.detach(|| batch.stop_recording()).py()?;
            Ok(paths.iter().map(|p| p.display().to_string()).collect())
        })
    }

    /// A shaded RGB image `(h, w, 3)` of environment `index`.
    fn render<'py>(&self, py: Python<'py>, index: usize) -> PyResult<Bound<'py, PyArrayDyn<u8>>> {
        guard(self.call("render"), || {
            let [h, w, c] = self.batch.spec().render_shape;
            let mut img = vec![0u8; h * w * c];
            let batch = &self.batch;
            py.detach(|| batch.render(index, &mut img)).py()?;
            let arr = numpy::PyArray1::from_vec(py, img);
            arr.reshape(vec![h, w, c])
        })
    }
}

impl Batch {
    /// What `guard` names when method `method` panics.
    fn call(&self, method: &'static str) -> impl FnOnce() -> String {
        let id = self.batch.spec().id.clone();
        let n = self.batch.num_envs();
        move || format!("Batch.{method} ({id}, {n} envs)")
    }

    fn step_inner(
        &mut self,
        py: Python<'_>,
        actions: Bound<'_, PyArrayDyn<f32>>,
        autoreset: bool,
    ) -> PyResult<()> {
        let bufs = self.buffers.as_ref().ok_or_else(not_bound)?;
        let actions_r = actions.try_readonly()?;
        let actions = actions_r
            .as_slice()
            .map_err(|e| action_error(format!("actions must be C-contiguous: {e}")))?;
        let mut obs_b = borrow_obs(py, &bufs.obs)?;
        let mut final_b = borrow_obs(py, &bufs.final_obs)?;
        let mut reward_b = bufs.reward.bind(py).try_readwrite()?;
        let mut term_b = bufs.terminated.bind(py).try_readwrite()?;
        let mut trunc_b = bufs.truncated.bind(py).try_readwrite()?;
        let mut info_b = bufs.info.bind(py).try_readwrite()?;
        let mut final_info_b = bufs.final_info.bind(py).try_readwrite()?;
        let mut out = BatchOut {
            obs: slices(&mut obs_b)?,
            final_obs: slices(&mut final_b)?,
            reward: reward_b.as_slice_mut().map_err(contig)?,
            terminated: term_b.as_slice_mut().map_err(contig)?,
            truncated: trunc_b.as_slice_mut().map_err(contig)?,
            info: info_b.as_slice_mut().map_err(contig)?,
            final_info: final_info_b.as_slice_mut().map_err(contig)?,
        };
        let batch = &mut self.batch;
        py.detach(|| batch.step(actions, autoreset, &mut out)).py()
    }
}

fn not_bound() -> PyErr {
    errors::to_py(TpError::Command(
        "Batch.bind() must be called before reset/step".into(),
    ))
}

/// The registered environment ids.
#[pyfunction]
fn env_ids() -> Vec<String> {
    registry::ENV_IDS.iter().map(|s| s.to_string()).collect()
}

/// The spec of `env_id` under `options_json`, without building a batch.
#[pyfunction]
#[pyo3(signature = (env_id, options_json = "{}"))]
fn env_spec<'py>(
    py: Python<'py>,
    env_id: &str,
    options_json: &str,
) -> PyResult<Bound<'py, PyDict>> {
    guard(
        || format!("env_spec({env_id})"),
        || {
            let spec = py.detach(|| registry::spec(env_id, options_json)).py()?;
            spec_dict(py, &spec)
        },
    )
}

/// The soap-bin reference benchmark (`shared/scenes/soap-bin.md`) as JSON:
/// figures S, A, B, C, D with sleeping off at the top level and on under
/// `sleeping_on` (the `soapbin` binary's output). `quick`: 2 repetitions.
#[pyfunction]
#[pyo3(signature = (quick = false))]
fn bench_soapbin(py: Python<'_>, quick: bool) -> PyResult<String> {
    guard(
        || "bench_soapbin".into(),
        || {
            py.detach(|| -> Result<String, TpError> {
                let v = tightpack_env::soapbin::figures_json(quick)?;
                Ok(v.to_string())
            })
            .py()
        },
    )
}

/// The text of a cell TOML shipped with the package: `"default"`
/// (`config/cell.toml`) or `"fast"` (`config/cell-fast.toml`, the cameras at
/// 320x240).
#[pyfunction]
fn builtin_cell_toml(name: &str) -> PyResult<&'static str> {
    match name {
        "default" => Ok(tightpack_env::config::DEFAULT_CELL_TOML),
        "fast" => Ok(tightpack_env::config::FAST_CELL_TOML),
        other => Err(TpError::config("name", other, "default, fast")).py(),
    }
}

/// Whether this extension was built with the release profile (`"release"`)
/// or a development profile (`"debug"`): benchmark reports say which.
#[pyfunction]
fn build_profile() -> &'static str {
    if cfg!(debug_assertions) {
        "debug"
    } else {
        "release"
    }
}

/// Env-steps per second of the raw Rust batch: `num_envs` envs reset with
/// seeds `seed + i`, then `steps` batch steps with the mid-range action and
/// autoreset, into Rust-owned buffers (the reference for the Python overhead).
#[pyfunction]
#[pyo3(signature = (env_id, num_envs, steps, num_threads = 0, options_json = "{}", seed = Seed(0)))]
fn bench_raw(
    py: Python<'_>,
    env_id: &str,
    num_envs: usize,
    steps: usize,
    num_threads: usize,
    options_json: &str,
    seed: Seed,
) -> PyResult<f64> {
    let seed = seed.0;
    check_seed_span(seed, num_envs, "environments").py()?;
    guard(
        || format!("bench_raw({env_id})"),
        || bench_raw_inner(py, env_id, num_envs, steps, num_threads, options_json, seed),
    )
}

fn bench_raw_inner(
    py: Python<'_>,
    env_id: &str,
    num_envs: usize,
    steps: usize,
    num_threads: usize,
    options_json: &str,
    seed: u64,
) -> PyResult<f64> {
    py.detach(|| -> Result<f64, TpError> {
        let envs = (0..num_envs)
            .map(|_| registry::make_env(env_id, options_json))
            .collect::<Result<Vec<_>, _>>()?;
        let mut batch = GymBatch::new(envs, num_threads)?;
        let spec = batch.spec().clone();
        let mut bufs = OwnedBuffers::new(&spec, num_envs);
        let seeds: Vec<Option<u64>> = (0..num_envs as u64).map(|i| Some(seed + i)).collect();
        bufs.reset(&mut batch, &seeds)?;
        let mid: Vec<f32> = spec
            .action_low
            .iter()
            .zip(&spec.action_high)
            .map(|(l, h)| 0.5 * (l + h))
            .collect();
        let actions: Vec<f32> = (0..num_envs).flat_map(|_| mid.iter().copied()).collect();
        let t0 = std::time::Instant::now();
        for _ in 0..steps {
            bufs.step(&mut batch, &actions, true)?;
        }
        Ok((num_envs * steps) as f64 / t0.elapsed().as_secs_f64().max(1e-9))
    })
    .py()
}

/// Raise the exception a core error variant maps to (exposes the mapping of
/// `errors.rs` to the tests); kind `"panic"` panics with `message` under
/// [`errors::guard`] (an `InternalError`, never a `PanicException`).
#[pyfunction]
fn _raise_core_error(kind: &str, message: String) -> PyResult<()> {
    if kind == "panic" {
        return guard(
            || "_raise_core_error(\"panic\")".into(),
            || panic!("{message}"),
        );
    }
    let e = match kind {
        "config" => TpError::config("physics.dt_s", -1.0, "(0, 0.1]"),
        "parse" => TpError::Parse(message),
        "scenario" => TpError::Scenario(message),
        "command" => TpError::Command(message),
        "not_found" => TpError::NotFound(message),
        "io" => TpError::Io(message),
        "internal" => TpError::Internal(message),
        other => TpError::NotFound(format!("error kind `{other}`")),
    };
    Err(errors::to_py(e))
}

/// Run the scripted pipeline `pipeline` (`v1`..`v5`) on `episodes` seeded
/// scenarios (seed `seed + i`) in parallel; returns `(report_json, table)`.
/// `cell_toml` / `scenario_toml` override the defaults; `record_dir` writes one
/// MCAP recording per episode. The GIL is released while the episodes run.
#[pyfunction]
#[pyo3(signature = (pipeline, noise, episodes, seed = Seed(0), threads = 0, cell_toml = None, scenario_toml = None, record_dir = None, provide_mask = true, ablation_json = None))]
#[allow(clippy::too_many_arguments)]
fn evaluate_scripted(
    py: Python<'_>,
    pipeline: &str,
    noise: &str,
    episodes: usize,
    seed: Seed,
    threads: usize,
    cell_toml: Option<String>,
    scenario_toml: Option<String>,
    record_dir: Option<String>,
    provide_mask: bool,
    ablation_json: Option<String>,
) -> PyResult<(String, String)> {
    use tightpack_scripted::eval::{evaluate, format_table, Ablation, EvalConfig};
    let seed = seed.0;
    check_seed_span(seed, episodes, "episodes").py()?;
    guard(
        || format!("evaluate_scripted({pipeline})"),
        || {
            py.detach(|| -> Result<(String, String), TpError> {
                let version = pipeline
                    .parse()
                    .map_err(|_| TpError::config("pipeline", pipeline, "v1, v2, v3, v4, v5"))?;
                let level = noise
                    .parse()
                    .map_err(|_| TpError::config("noise", noise, "none, low, high"))?;
                let mut cfg = EvalConfig::new(version, level, episodes, seed);
                cfg.threads = if threads == 0 {
                    std::thread::available_parallelism().map_or(1, |n| n.get())
                } else {
                    threads
                };
                if let Some(t) = cell_toml {
                    cfg.cell = tightpack_env::CellConfig::from_toml_str(&t)?;
                }
                if let Some(t) = scenario_toml {
                    cfg.scenario = tightpack_env::scenario::ScenarioConfig::from_toml_str(&t)?;
                }
                cfg.record_dir = record_dir.map(std::path::PathBuf::from);
                cfg.provide_mask = provide_mask;
                if let Some(j) = ablation_json {
                    cfg.ablation = serde_json::from_str::<Ablation>(&j).map_err(|e| {
                        TpError::Command(format!(
                            "ablation: {e} (fields: expansion_x_noise, raise_x_height, constant_push_m, execution_noise_x, min_progress_m, pull_overshoot_m, pull_yaw_overshoot_fraction, repick_rise_fraction, max_presses)"
                        ))
                    })?;
                }
                let report = evaluate(&cfg)?;
                let table = format_table(std::slice::from_ref(&report));
                let json =
                    serde_json::to_string(&report).map_err(|e| TpError::Io(e.to_string()))?;
                Ok((json, table))
            })
            .py()
        },
    )
}

/// A printable summary of an MCAP recording (channels, message counts,
/// metadata, attachments, time range).
#[pyfunction]
fn recording_summary(py: Python<'_>, path: &str) -> PyResult<String> {
    guard(
        || format!("recording_summary({path})"),
        || {
            py.detach(|| tightpack_env::record::read::summary(path).map(|s| s.to_string()))
                .py()
        },
    )
}

/// Re-simulate a recording from its recorded cell config, scenario, seed
/// and `/replay/log`, comparing every recorded state hash bit for bit.
/// Returns `(ok, report)`; a file without a replay log or configuration is a
/// `NotFoundError`. The GIL is released while it runs.
#[pyfunction]
fn verify_recording(py: Python<'_>, path: &str) -> PyResult<(bool, String)> {
    guard(
        || format!("verify_recording({path})"),
        || {
            py.detach(|| {
                tightpack_env::record::replay::verify(path).map(|r| (r.ok(), r.to_string()))
            })
            .py()
        },
    )
}

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    // keep freed capture buffers mapped between captures (issue 13)
    tightpack_scripted::alloc::retain_freed_memory();
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add_class::<Batch>()?;
    m.add_function(wrap_pyfunction!(env_ids, m)?)?;
    m.add_function(wrap_pyfunction!(env_spec, m)?)?;
    m.add_function(wrap_pyfunction!(bench_raw, m)?)?;
    m.add_function(wrap_pyfunction!(bench_soapbin, m)?)?;
    m.add_function(wrap_pyfunction!(build_profile, m)?)?;
    m.add_function(wrap_pyfunction!(builtin_cell_toml, m)?)?;
    m.add_function(wrap_pyfunction!(evaluate_scripted, m)?)?;
    m.add_function(wrap_pyfunction!(recording_summary, m)?)?;
    m.add_function(wrap_pyfunction!(deploy::deploy_policy, m)?)?;
    m.add_class::<deploy::CellPolicyEnv>()?;
    m.add_function(wrap_pyfunction!(deploy::_capture_through_bridge, m)?)?;
    m.add_function(wrap_pyfunction!(verify_recording, m)?)?;
    m.add_function(wrap_pyfunction!(_raise_core_error, m)?)?;
    Ok(())
}
