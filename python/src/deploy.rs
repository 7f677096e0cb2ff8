//! `tightpack._core.deploy`: run a policy on the real cell or the emulated
//! one (`tightpack deploy`), and the bridge that lets a Python camera (the
//! SR300 through pyrealsense2) be the cell's depth source.

use crate::errors::{guard, internal_panic, IntoPy, Seed};
use nalgebra::{Matrix3, Rotation3, Translation3, UnitQuaternion};
use numpy::{PyArray1, PyArrayMethods};
use numpy::{PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use tightpack_env::geom::{DepthFrame, Pose};
use tightpack_env::TpError;
use tightpack_hardware::cell::depth::{DepthImage, DepthSource};
use tightpack_hardware::config::{split_cell_toml, to_tp, HardwareConfig};
use tightpack_hardware::deploy::{deploy, DeployConfig, DeployPolicy};
use tightpack_hardware::emulated::ScheduledFault;
use tightpack_hardware::policy_env::CellEnv;
use tightpack_scripted::cell::{CameraId, CameraIntrinsics, CellError};
use tightpack_scripted::gym::batch::OwnedBuffers;
use tightpack_scripted::gym::options::EnvOptions;
use tightpack_scripted::gym::{Dtype, EnvSpec};

/// A Python object with `capture(camera: str, stamp_s: float) -> dict` (keys
/// `depth_m` (H x W float32, metres, 0 = no return), `intrinsics` (`width`,
/// `height`, `fx`, `fy`, `cx`, `cy`), `world_from_camera` (4 x 4)).
struct PyDepthSource {
    obj: Py<PyAny>,
}

fn pose_of(m: &[Vec<f64>]) -> Result<Pose, String> {
    if m.len() != 4 || m.iter().any(|r| r.len() != 4) {
        return Err("world_from_camera must be 4 x 4".into());
    }
    if m.iter().flatten().any(|v| !v.is_finite()) {
        return Err("world_from_camera is not finite".into());
    }
    let r = Matrix3::from_fn(|i, j| m[i][j]);
    if (r.transpose() * r - Matrix3::identity()).abs().max() > 1e-6 || r.determinant() < 0.0 {
        return Err("world_from_camera's rotation is not a rotation (1e-6)".into());
    }
    let q = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
    Ok(Pose::from_parts(
        Translation3::new(m[0][3], m[1][3], m[2][3]),
        q,
    ))
}

impl PyDepthSource {
    fn grab_py(
        &self,
        py: Python<'_>,
        camera: CameraId,
        stamp_s: f64,
    ) -> PyResult<Result<DepthImage, String>> {
        let name = match camera {
            CameraId::Init => "init".to_string(),
            CameraId::Goal => "goal".to_string(),
            CameraId::ExtraGoal(i) => format!("goal{}", i + 1),
        };
        let out = self.obj.bind(py).call_method1("capture", (name, stamp_s))?;
        let d = out.cast::<PyDict>()?;
        let get = |k: &str| -> PyResult<Bound<'_, PyAny>> {
            d.get_item(k)?
                .ok_or_else(|| pyo3::exceptions::PyKeyError::new_err(k.to_string()))
        };
        let depth: PyReadonlyArray2<'_, f32> = get("depth_m")?.extract()?;
        let shape = depth.shape().to_vec();
        let (h, w) = (shape[0], shape[1]);
        let depth_m: Vec<f32> = depth.as_array().iter().copied().collect();
        let k = get("intrinsics")?;
        let kd = k.cast::<PyDict>()?;
        let f = |key: &str| -> PyResult<f64> {
            kd.get_item(key)?
                .ok_or_else(|| pyo3::exceptions::PyKeyError::new_err(key.to_string()))?
                .extract()
        };
        let intrinsics = CameraIntrinsics {
            width: f("width")? as usize,
            height: f("height")? as usize,
            fx: f("fx")?,
            fy: f("fy")?,
            cx: f("cx")?,
            cy: f("cy")?,
        };
        let m: Vec<Vec<f64>> = get("world_from_camera")?.extract()?;
        let world_from_camera = match pose_of(&m) {
            Ok(p) => p,
            Err(e) => return Ok(Err(e)),
        };
        Ok(Ok(DepthImage {
            frame: DepthFrame {
                width: w,
                height: h,
                mask: vec![0; depth_m.len()],
                depth_m,
                stamp_s,
            },
            intrinsics,
            world_from_camera,
            has_mask: false,
            cloud: None,
        }))
    }
}

impl DepthSource for PyDepthSource {
    fn grab(&mut self, camera: CameraId, stamp_s: f64) -> Result<DepthImage, CellError> {
        Python::attach(|py| match self.grab_py(py, camera, stamp_s) {
            Ok(Ok(img)) => Ok(img),
            Ok(Err(e)) => Err(CellError::Device(format!("camera {camera:?}: {e}"))),
            Err(e) => Err(CellError::Device(format!("camera {camera:?}: {e}"))),
        })
    }
}

/// Deploy `policy` (`scripted-v1` .. `scripted-v5`; `PATH.zip` is refused:
/// not supported on hardware yet) on the cell and return the report JSON
/// (the keys of `evaluate_scripted` plus `deploy`). `cell_toml` may carry a
/// `[hardware]` section; `hardware_toml` (fields at the top level) replaces
/// it. With `emulate` the emulated cell runs on loopback; otherwise the FRI
/// client answers the robot and `camera` provides the depth frames.
/// `faults_json` injects robot-side faults in emulation (a JSON list of
/// `{"fault": "safety_stop"|"vacuum_lost"|"disconnect", "trigger":
/// {"held_for": N} | {"at_cycle": N}}`). The GIL is released while the cell
/// runs (re-acquired for each camera capture).
#[pyfunction]
#[pyo3(signature = (policy, cell_toml = None, hardware_toml = None, scenario_toml = None, seed = Seed(0), noise = "none", dry_run = false, record_dir = None, emulate = false, camera = None, faults_json = None, emulator_json = None))]
#[allow(clippy::too_many_arguments)]
pub fn deploy_policy(
    py: Python<'_>,
    policy: &str,
    cell_toml: Option<String>,
    hardware_toml: Option<String>,
    scenario_toml: Option<String>,
    seed: Seed,
    noise: &str,
    dry_run: bool,
    record_dir: Option<String>,
    emulate: bool,
    camera: Option<Py<PyAny>>,
    faults_json: Option<String>,
    emulator_json: Option<String>,
) -> PyResult<String> {
    let seed = seed.0;
    let depth: Option<Box<dyn DepthSource + Send>> =
        camera.map(|obj| Box::new(PyDepthSource { obj }) as Box<dyn DepthSource + Send>);
    let call = format!("deploy_policy({policy})");
    guard(
        move || call,
        || {
            py.detach(move || -> Result<String, TpError> {
                let policy: DeployPolicy = policy.parse()?;
                let cfg = deploy_config(
                    policy,
                    DeployArgs {
                        cell_toml,
                        hardware_toml,
                        scenario_toml,
                        seed,
                        noise,
                        dry_run,
                        record_dir,
                        emulate,
                        faults_json,
                        emulator_json,
                    },
                )?;
                let report = deploy(&cfg, depth)?;
                serde_json::to_string(&report).map_err(|e| TpError::Io(e.to_string()))
            })
            .py()
        },
    )
}

/// The deploy options shared by `deploy_policy` and `CellPolicyEnv`.
struct DeployArgs<'a> {
    cell_toml: Option<String>,
    hardware_toml: Option<String>,
    scenario_toml: Option<String>,
    seed: u64,
    noise: &'a str,
    dry_run: bool,
    record_dir: Option<String>,
    emulate: bool,
    faults_json: Option<String>,
    emulator_json: Option<String>,
}

fn deploy_config(policy: DeployPolicy, a: DeployArgs<'_>) -> Result<DeployConfig, TpError> {
    let mut cfg = DeployConfig::new(policy, a.seed);
    if let Some(t) = a.cell_toml {
        let (cell, hw) = split_cell_toml(&t)?;
        cfg.cell = cell;
        cfg.hardware = hw;
    }
    if let Some(t) = a.hardware_toml {
        cfg.hardware = HardwareConfig::from_toml_str(&t)?;
    }
    if let Some(t) = a.scenario_toml {
        cfg.scenario = tightpack_env::scenario::ScenarioConfig::from_toml_str(&t)?;
    }
    cfg.noise = a
        .noise
        .parse()
        .map_err(|_| TpError::config("noise", a.noise, "none, low, high"))?;
    cfg.dry_run = a.dry_run;
    cfg.record_dir = a.record_dir.map(std::path::PathBuf::from);
    cfg.emulate = a.emulate;
    if let Some(j) = a.faults_json {
        let f: Vec<ScheduledFault> = serde_json::from_str(&j)
            .map_err(|e| TpError::config("faults", e, "a JSON list of scheduled faults"))?;
        if !a.emulate && !f.is_empty() {
            return Err(TpError::config(
                "faults",
                "given",
                "only with emulate (faults are injected by the emulator)",
            ));
        }
        cfg.faults = f;
    }
    if let Some(j) = a.emulator_json {
        if !a.emulate {
            return Err(TpError::config(
                "emulator",
                "given",
                "only with emulate (settings of the emulated cell)",
            ));
        }
        cfg.hardware.emulator = merge_emulator(&cfg.hardware.emulator, &j)?;
        cfg.hardware.validate().map_err(to_tp)?;
    }
    Ok(cfg)
}

/// `base` with the fields of the JSON object `j` replaced (the keys of the
/// `[emulator]` section of the hardware config; unknown keys are errors).
fn merge_emulator(
    base: &tightpack_hardware::config::EmulatorSection,
    j: &str,
) -> Result<tightpack_hardware::config::EmulatorSection, TpError> {
    let over: serde_json::Map<String, serde_json::Value> = serde_json::from_str(j)
        .map_err(|e| TpError::config("emulator", e, "a JSON object of [emulator] fields"))?;
    let mut v = serde_json::to_value(base).map_err(|e| TpError::Io(e.to_string()))?;
    if let Some(m) = v.as_object_mut() {
        m.extend(over);
    }
    serde_json::from_value(v)
        .map_err(|e| TpError::config("emulator", e, "fields of the [emulator] section"))
}

/// A primitive-level env id (`PackPlace-v0`, `PackResidual-v0`,
/// `PackPrimitive-v1`) on the cell, for a learned policy (`tightpack deploy
/// --policy PATH.zip --env ID`): one episode on the emulated cell
/// (`emulate`) or the real one (`camera` the SR300s). The observation comes
/// from the cell's cameras (arm moved home), never from simulator ground
/// truth; rewards and the info statistics come from the simulator behind
/// the emulated cell (on the real cell only the terms without ground truth).
/// `env_kwargs_json`: the training's env options (image size and dtype,
/// step limit, success tolerance); the cell, the scenario and the noise
/// level are the deploy's. Other arguments as for `deploy_policy`;
/// `policy_name` names the policy in reports.
///
/// A panic under a call is `InternalError`; the episode cannot go on after
/// it (`observe`, `step` and `baseline_action` refuse), but `finish()` still
/// ends it (release, home, report) as far as it can.
#[pyclass(module = "tightpack._core", unsendable)]
pub struct CellPolicyEnv {
    env: Option<CellEnv>,
    buf: OwnedBuffers,
    info: Vec<f64>,
    spec: EnvSpec,
    /// The message of the panic that aborted the episode, if one did.
    aborted: Option<String>,
}

impl CellPolicyEnv {
    fn env(&mut self) -> PyResult<&mut CellEnv> {
        self.env.as_mut().ok_or_else(|| {
            crate::errors::to_py(TpError::Command(
                "CellPolicyEnv: finish() was called already".into(),
            ))
        })
    }

    /// Run method `method`'s body `f`: refused after an earlier panic
    /// (unless `after_abort`), and a panic in it aborts the episode.
    fn guarded<T>(
        &mut self,
        method: &str,
        after_abort: bool,
        f: impl FnOnce(&mut Self) -> PyResult<T>,
    ) -> PyResult<T> {
        if let (Some(why), false) = (&self.aborted, after_abort) {
            return Err(crate::errors::to_py(TpError::Internal(format!(
                "CellPolicyEnv.{method} ({}): the episode was aborted by an earlier panic \
                 ({why}); call finish() to end it",
                self.spec.id
            ))));
        }
        match std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| f(self))) {
            Ok(r) => r,
            Err(payload) => {
                let e = internal_panic(
                    &format!("CellPolicyEnv.{method} ({})", self.spec.id),
                    payload.as_ref(),
                );
                let TpError::Internal(m) = &e else {
                    unreachable!("internal_panic is Internal")
                };
                self.aborted.get_or_insert_with(|| m.clone());
                Err(crate::errors::to_py(TpError::Internal(format!(
                    "{m}. The episode is aborted: call finish() to end it"
                ))))
            }
        }
    }
}

#[pymethods]
impl CellPolicyEnv {
    #[new]
    #[pyo3(signature = (env_id, env_kwargs_json = "{}", cell_toml = None, hardware_toml = None, scenario_toml = None, seed = Seed(0), noise = "none", dry_run = false, record_dir = None, emulate = false, camera = None, faults_json = None, policy_name = "policy.zip", emulator_json = None))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        env_id: &str,
        env_kwargs_json: &str,
        cell_toml: Option<String>,
        hardware_toml: Option<String>,
        scenario_toml: Option<String>,
        seed: Seed,
        noise: &str,
        dry_run: bool,
        record_dir: Option<String>,
        emulate: bool,
        camera: Option<Py<PyAny>>,
        faults_json: Option<String>,
        policy_name: &str,
        emulator_json: Option<String>,
    ) -> PyResult<Self> {
        let seed = seed.0;
        let call = format!("CellPolicyEnv({env_id})");
        guard(
            move || call,
            move || {
                Self::build(
                    env_id,
                    env_kwargs_json,
                    cell_toml,
                    hardware_toml,
                    scenario_toml,
                    seed,
                    noise,
                    dry_run,
                    record_dir,
                    emulate,
                    camera,
                    faults_json,
                    policy_name,
                    emulator_json,
                )
            },
        )
    }

    /// The spec dict (as `tightpack._core.env_spec`).
    fn spec<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        crate::spec_dict(py, &self.spec)
    }

    /// The current observation: a dict of numpy arrays (fresh copies) in
    /// the spec's shapes and dtypes.
    fn observe<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        self.guarded("observe", false, |me| me.observe_inner(py))
    }

    /// One step with a float32 action of the spec's length: `(reward,
    /// terminated, truncated, info)` with `info` a dict over the spec's
    /// `info_keys`. Bad actions raise `ActionError`-like core errors.
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        action: Vec<f32>,
    ) -> PyResult<(f64, bool, bool, Bound<'py, PyDict>)> {
        self.guarded("step", false, |me| me.step_inner(py, action))
    }

    /// The id's scripted baseline action from the cell's last captures
    /// (ADAPTIVEPUSH's parameters, the zero residual, V1's primitive).
    fn baseline_action(&mut self) -> PyResult<Vec<f32>> {
        self.guarded("baseline_action", false, Self::baseline_inner)
    }

    /// Whether the episode ended (also after a panic aborted it).
    fn ended(&self) -> bool {
        self.aborted.is_some() || self.env.as_ref().is_none_or(|e| e.ended())
    }

    /// End the episode (release, home, final capture, metrics, recording):
    /// the report JSON (`deploy`, `final_metrics`, `pipeline`, `steps`).
    /// Allowed after a panic aborted the episode.
    fn finish(&mut self) -> PyResult<String> {
        self.guarded("finish", true, Self::finish_inner)
    }
}

impl CellPolicyEnv {
    #[allow(clippy::too_many_arguments)]
    fn build(
        env_id: &str,
        env_kwargs_json: &str,
        cell_toml: Option<String>,
        hardware_toml: Option<String>,
        scenario_toml: Option<String>,
        seed: u64,
        noise: &str,
        dry_run: bool,
        record_dir: Option<String>,
        emulate: bool,
        camera: Option<Py<PyAny>>,
        faults_json: Option<String>,
        policy_name: &str,
        emulator_json: Option<String>,
    ) -> PyResult<Self> {
        let depth: Option<Box<dyn DepthSource + Send>> =
            camera.map(|obj| Box::new(PyDepthSource { obj }) as Box<dyn DepthSource + Send>);
        let env = (|| -> Result<CellEnv, TpError> {
            let opts = EnvOptions::from_json(env_kwargs_json)?;
            let cfg = deploy_config(
                DeployPolicy::Sb3(policy_name.into()),
                DeployArgs {
                    cell_toml,
                    hardware_toml,
                    scenario_toml,
                    seed,
                    noise,
                    dry_run,
                    record_dir,
                    emulate,
                    faults_json,
                    emulator_json,
                },
            )?;
            CellEnv::new(env_id, opts, &cfg, depth)
        })()
        .py()?;
        let spec = env.spec().clone();
        Ok(CellPolicyEnv {
            buf: OwnedBuffers::new(&spec, 1),
            info: vec![0.0; spec.info_keys.len()],
            env: Some(env),
            spec,
            aborted: None,
        })
    }

    fn observe_inner<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let spec = self.spec.clone();
        let env = self.env.as_ref().ok_or_else(|| {
            crate::errors::to_py(TpError::Command(
                "CellPolicyEnv: finish() was called already".into(),
            ))
        })?;
        env.write_obs(&mut self.buf.obs_views(&spec));
        let d = PyDict::new(py);
        for (i, f) in spec.obs.iter().enumerate() {
            match f.dtype {
                Dtype::U8 => {
                    let a = PyArray1::from_slice(py, &self.buf.u8_fields[i])
                        .reshape(f.shape.clone())?;
                    d.set_item(&f.name, a)?;
                }
                Dtype::F32 => {
                    let a = PyArray1::from_slice(py, &self.buf.f32_fields[i])
                        .reshape(f.shape.clone())?;
                    d.set_item(&f.name, a)?;
                }
            }
        }
        Ok(d)
    }

    fn step_inner<'py>(
        &mut self,
        py: Python<'py>,
        action: Vec<f32>,
    ) -> PyResult<(f64, bool, bool, Bound<'py, PyDict>)> {
        let mut info = std::mem::take(&mut self.info);
        let env = self.env()?;
        let r = env.step(&action).py();
        if r.is_ok() {
            env.write_info(&mut info);
        }
        self.info = info;
        let r = r?;
        let d = PyDict::new(py);
        for (k, v) in self.spec.info_keys.iter().zip(&self.info) {
            d.set_item(k, *v)?;
        }
        Ok((r.reward, r.terminated, r.truncated, d))
    }

    fn baseline_inner(&mut self) -> PyResult<Vec<f32>> {
        let n = self.spec.action_dim();
        let env = self.env()?;
        let mut a = vec![0.0f32; n];
        if !env.baseline_action(&mut a) {
            return Err(crate::errors::to_py(TpError::Command(
                "CellPolicyEnv: no capture for the baseline".into(),
            )));
        }
        Ok(a)
    }

    fn finish_inner(&mut self) -> PyResult<String> {
        let env = self.env.take().ok_or_else(|| {
            crate::errors::to_py(TpError::Command(
                "CellPolicyEnv: finish() was called already".into(),
            ))
        })?;
        let rep = env.finish().py()?;
        serde_json::to_string(&rep).map_err(|e| crate::errors::to_py(TpError::Io(e.to_string())))
    }
}

/// Capture once from a Python `camera` through the same bridge and checks
/// the cell uses (`deploy_policy(camera=...)`): returns the world-frame
/// points of the capture (N x 3, pixel order) as a flat list. For tests.
#[pyfunction]
pub fn _capture_through_bridge(camera: Py<PyAny>, name: &str) -> PyResult<Vec<f64>> {
    guard(
        || format!("_capture_through_bridge({name})"),
        || capture_through_bridge(camera, name),
    )
}

fn capture_through_bridge(camera: Py<PyAny>, name: &str) -> PyResult<Vec<f64>> {
    let id = match name {
        "init" => CameraId::Init,
        "goal" => CameraId::Goal,
        other => {
            return Err(crate::errors::to_py(TpError::config(
                "camera",
                other,
                "init, goal",
            )))
        }
    };
    let mut src = PyDepthSource { obj: camera };
    let cap = src
        .grab(id, 0.0)
        .and_then(|img| tightpack_hardware::cell::depth::to_capture(id, img))
        .map_err(|e| crate::errors::to_py(TpError::Io(e.to_string())))?;
    Ok(cap
        .cloud()
        .points_m
        .iter()
        .flat_map(|p| [p.x, p.y, p.z])
        .collect())
}
