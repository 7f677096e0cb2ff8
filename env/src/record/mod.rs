//! Episode recording in MCAP with Foxglove schemas (issue 6).
//!
//! One [`Recorder`] writes one episode to one `.mcap` file that Foxglove opens
//! directly and that [`read`] (Rust) and `tightpack.datasets` (Python) read
//! back. The recorder takes plain data from [`crate::geom`] only, never the
//! world, so the hardware adapter writes the same format as the simulator.
//!
//! # Channels
//! | topic | encoding / schema | content |
//! |---|---|---|
//! | `/camera/{name}/depth` | protobuf `foxglove.RawImage` | depth, `32FC1` metres (default) or `16UC1` in depth units, 0 = no return |
//! | `/camera/{name}/mask` | protobuf `foxglove.RawImage` | instance mask, `mono16` little endian ([`crate::geom::SceneBox::mask_id`]) |
//! | `/camera/{name}/calibration` | protobuf `foxglove.CameraCalibration` | pinhole K, P (no distortion) |
//! | `/camera/{name}/points` | protobuf `foxglove.PointCloud` | world-frame points: `x`,`y`,`z` f32 at 0/4/8, `instance` u16 at 12, stride 16 |
//! | `/tf` | protobuf `foxglove.FrameTransforms` | `world` -> `tool`, `object_{i}`, `bin_init`, `bin_goal`, `camera_{name}` |
//! | `/scene` | protobuf `foxglove.SceneUpdate` | every [`SceneBox`] as a cube (`object_{i}`, `bin_wall_{k}`, `tool`) |
//! | `/action` | JSON, schema `tightpack.Action` | [`ActionRecord`] |
//! | `/reward` | JSON, schema `tightpack.Reward` | [`RewardRecord`] (reward, terms, terminated, truncated) |
//! | `/primitive` | JSON, schema `tightpack.PrimitiveEvent` | [`PrimitiveEvent`] (pick, topple, push, correction, place) |
//! | `/metrics` | JSON, schema `tightpack.Metrics` | the final episode metrics |
//! | `/replay/log` | JSON, schema `tightpack.ReplayRecord` | world commands and state hashes ([`replay`]) |
//!
//! Rollout recordings of the gym envs (`record_dir=`) use `/action`,
//! `/reward`, and add `/observation` (JSON), `/observation/{field}`
//! (`foxglove.RawImage`) and `/info` (JSON); see
//! `tightpack_scripted::gym::record`. `tightpack eval --record` recordings
//! carry the `/replay/log` that [`replay::verify`] re-simulates.
//!
//! Metadata record `tightpack` (format version, scenario name, seed, source,
//! policy, crate versions, depth encoding, time base) and attachments
//! `cell.toml` and `scenario.toml` are written when the file is created, so a
//! crashed recording still has them.
//!
//! # Time
//! Log time and publish time of every message are the **simulation time** in
//! nanoseconds ([`log_time_ns`]); the recorder never reads a clock. On
//! hardware the adapter passes its own monotonic episode time.
//!
//! # Crash safety
//! With [`FlushPolicy::EveryMessage`] (the default) each message closes its
//! own MCAP chunk and the chunk is handed to the operating system before the
//! `log_*` call returns: if the process dies (SIGINT, SIGKILL, abort) the file
//! is readable up to the last completed message with a linear reader that
//! does not require the end magic ([`read::read_file`] does this). A panic
//! unwinds through the writer's `Drop`, which finishes the file. A file ended
//! by [`Recorder::finish`] has its summary section, chunk index and
//! statistics.
//!
//! Cost (`examples/record_bench.rs`, 2 cameras, 60 ticks per step, one
//! thread on a heavily loaded 2-core machine): at 64x64 recording takes
//! about 1.2-1.9 ms per step, 15-20 % of a step, 0.6-2.3 MB per 40-step
//! episode; at 640x480 32-70 ms per step (50-110 % of a step dominated by
//! the 55 ms render), 26 MB (16UC1 + zstd) to 148 MB (32FC1 raw) per
//! episode. Closing a chunk per message instead of per step costs within
//! the measurement noise. At 640x480 zstd shrinks an episode 5x (148 to
//! 30 MB) for about 35 ms per step; `compress: false` is the fast option
//! when disk space is plentiful.

pub mod read;
pub mod replay;
pub mod world_log;

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use foxglove::messages as fg;
use foxglove::Encode;
use nalgebra::Point3;
use serde::{Deserialize, Serialize};

use crate::config::CellConfig;
use crate::error::{TpError, TpResult};
use crate::geom::{BoxKind, DepthFrame, PointCloud, Pose, SceneBox};

/// Version of the recording layout (channels, fields, metadata keys). Bumped
/// whenever a reader would have to change.
pub const FORMAT_VERSION: u32 = 1;

/// MCAP profile string written into the header.
pub const PROFILE: &str = "tightpack";

/// Name of the metadata record holding [`RecordingMeta`].
pub const METADATA_NAME: &str = "tightpack";

/// Attachment name of the cell configuration (TOML).
pub const CELL_ATTACHMENT: &str = "cell.toml";

/// Attachment name of the scenario configuration (TOML).
pub const SCENARIO_ATTACHMENT: &str = "scenario.toml";

/// Frame id of the world (the robot base frame, z up).
pub const WORLD_FRAME: &str = "world";

/// Topic of the frame transforms.
pub const TF_TOPIC: &str = "/tf";
/// Topic of the scene cubes.
pub const SCENE_TOPIC: &str = "/scene";
/// Topic of the actions.
pub const ACTION_TOPIC: &str = "/action";
/// Topic of the rewards.
pub const REWARD_TOPIC: &str = "/reward";
/// Topic of the primitive events.
pub const PRIMITIVE_TOPIC: &str = "/primitive";
/// Topic of the final metrics.
pub const METRICS_TOPIC: &str = "/metrics";
/// Topic of the replay log (commands and state hashes).
pub const REPLAY_TOPIC: &str = "/replay/log";

/// Topic of a camera's depth images.
pub fn depth_topic(camera: &str) -> String {
    format!("/camera/{camera}/depth")
}
/// Topic of a camera's instance masks.
pub fn mask_topic(camera: &str) -> String {
    format!("/camera/{camera}/mask")
}
/// Topic of a camera's calibration.
pub fn calibration_topic(camera: &str) -> String {
    format!("/camera/{camera}/calibration")
}
/// Topic of a camera's point clouds.
pub fn points_topic(camera: &str) -> String {
    format!("/camera/{camera}/points")
}
/// Frame id of a camera (OpenCV optical frame: x right, y down, z forward).
pub fn camera_frame(camera: &str) -> String {
    format!("camera_{camera}")
}

/// Converts a simulation time (s) into an MCAP log time (ns), rounding to the
/// nearest nanosecond. Negative or non-finite times, and times beyond
/// `u64::MAX` ns (584 years), are a [`TpError::Command`].
pub fn log_time_ns(t_s: f64) -> TpResult<u64> {
    if !t_s.is_finite() || t_s < 0.0 {
        return Err(TpError::Command(format!(
            "log time must be finite and >= 0 s, got {t_s}"
        )));
    }
    let ns = (t_s * 1e9).round();
    if ns >= u64::MAX as f64 {
        return Err(TpError::Command(format!("log time {t_s} s out of range")));
    }
    Ok(ns as u64)
}

fn timestamp(ns: u64) -> fg::Timestamp {
    // Simulation times fit into u32 seconds (136 years).
    let sec = u32::try_from(ns / 1_000_000_000).unwrap_or(u32::MAX);
    fg::Timestamp::new(sec, (ns % 1_000_000_000) as u32)
}

/// How depth images are stored on `/camera/{name}/depth`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum DepthEncoding {
    /// `32FC1`: little-endian f32 depth in metres, 0.0 = no return. Lossless
    /// for [`DepthFrame::depth_m`].
    Float32Metres,
    /// `16UC1`: little-endian u16 depth in multiples of `unit_m` (the SR300
    /// unit is 0.000125 m), rounded to nearest, 0 = no return, depths beyond
    /// `65535 * unit_m` saturate. What a RealSense driver delivers; half the
    /// size of `32FC1`.
    Uint16Units {
        /// Depth unit (m), > 0.
        unit_m: f64,
    },
}

impl DepthEncoding {
    /// The `RawImage.encoding` string.
    pub fn image_encoding(&self) -> &'static str {
        match self {
            DepthEncoding::Float32Metres => "32FC1",
            DepthEncoding::Uint16Units { .. } => "16UC1",
        }
    }
}

/// When the writer closes a chunk and hands it to the operating system.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FlushPolicy {
    /// After every message (crash safe to the last message; default).
    EveryMessage,
    /// When a chunk reaches this many uncompressed bytes, and at
    /// [`Recorder::flush`]. A crash loses at most the open chunk.
    ChunkBytes(u64),
}

/// Writer options.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RecordOptions {
    /// Chunk compression: `true` = zstd (level 1), `false` = none.
    pub compress: bool,
    /// When chunks are closed.
    pub flush: FlushPolicy,
    /// Depth image storage.
    pub depth_encoding: DepthEncoding,
}

impl Default for RecordOptions {
    fn default() -> Self {
        Self {
            compress: true,
            flush: FlushPolicy::EveryMessage,
            depth_encoding: DepthEncoding::Float32Metres,
        }
    }
}

/// Where a recording comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum RecordingSource {
    /// The rapier simulator.
    Sim,
    /// The real cell (hardware adapter).
    Hardware,
}

impl RecordingSource {
    fn as_str(&self) -> &'static str {
        match self {
            RecordingSource::Sim => "sim",
            RecordingSource::Hardware => "hardware",
        }
    }
}

/// What is known about an episode before it starts; written as MCAP metadata
/// and attachments at [`Recorder::create`].
#[derive(Debug, Clone, PartialEq)]
pub struct RecordingMeta {
    /// The cell configuration as TOML (attachment `cell.toml`).
    pub cell_toml: String,
    /// The scenario configuration as TOML (attachment `scenario.toml`), if
    /// the episode was built from one.
    pub scenario_toml: Option<String>,
    /// A short scenario name (`soap-bin`, ...).
    pub scenario_name: String,
    /// The episode seed.
    pub seed: u64,
    /// Simulator or real cell.
    pub source: RecordingSource,
    /// The policy that acted (`V1` .. `V5`, a model name, ...).
    pub policy: String,
    /// Free-form extra metadata (must not reuse a key the recorder writes).
    pub extra: BTreeMap<String, String>,
}

impl RecordingMeta {
    /// Metadata for a simulated episode of `cell` with the given scenario.
    pub fn sim(
        cell: &CellConfig,
        scenario_toml: Option<String>,
        scenario_name: &str,
        seed: u64,
        policy: &str,
    ) -> Self {
        Self {
            cell_toml: cell.to_toml_string(),
            scenario_toml,
            scenario_name: scenario_name.to_string(),
            seed,
            source: RecordingSource::Sim,
            policy: policy.to_string(),
            extra: BTreeMap::new(),
        }
    }

    /// The key-value map of the `tightpack` metadata record.
    pub fn metadata_map(&self, options: &RecordOptions) -> TpResult<BTreeMap<String, String>> {
        let mut m = BTreeMap::new();
        m.insert("format_version".into(), FORMAT_VERSION.to_string());
        m.insert("scenario".into(), self.scenario_name.clone());
        m.insert("seed".into(), self.seed.to_string());
        m.insert("source".into(), self.source.as_str().into());
        m.insert("policy".into(), self.policy.clone());
        m.insert(
            "tightpack_env_version".into(),
            env!("CARGO_PKG_VERSION").into(),
        );
        m.insert("mcap_crate".into(), "0.26".into());
        m.insert("foxglove_crate".into(), "0.30".into());
        m.insert(
            "depth_encoding".into(),
            options.depth_encoding.image_encoding().into(),
        );
        if let DepthEncoding::Uint16Units { unit_m } = options.depth_encoding {
            m.insert("depth_unit_m".into(), format!("{unit_m:e}"));
        }
        m.insert("time_base".into(), "simulation_ns".into());
        for (k, v) in &self.extra {
            if m.contains_key(k) {
                return Err(TpError::Command(format!(
                    "metadata key `{k}` is reserved by the recorder"
                )));
            }
            m.insert(k.clone(), v.clone());
        }
        Ok(m)
    }
}

/// Pinhole intrinsics of a depth image (pixels), no distortion.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PinholeIntrinsics {
    /// Focal length x (px).
    pub fx: f64,
    /// Focal length y (px).
    pub fy: f64,
    /// Principal point x (px).
    pub cx: f64,
    /// Principal point y (px).
    pub cy: f64,
}

impl From<&crate::camera::Intrinsics> for PinholeIntrinsics {
    fn from(k: &crate::camera::Intrinsics) -> Self {
        Self {
            fx: k.fx,
            fy: k.fy,
            cx: k.cx,
            cy: k.cy,
        }
    }
}

/// One action of a policy step.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ActionRecord {
    /// Step index within the episode (0-based).
    pub step: u64,
    /// The action abstraction (`primitive`, `delta_pose`, ...).
    pub abstraction: String,
    /// The action as the flat vector the policy emitted (what behaviour
    /// cloning learns).
    pub vector: Vec<f64>,
    /// The action decoded into named parameters (free form).
    #[serde(default)]
    pub params: serde_json::Value,
}

/// The reward of a policy step and its terms.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RewardRecord {
    /// Step index within the episode (the step whose action earned it).
    pub step: u64,
    /// Total reward.
    pub reward: f64,
    /// Named reward terms (their sum is `reward` by the env's convention).
    pub terms: BTreeMap<String, f64>,
    /// The episode ended (success or failure).
    pub terminated: bool,
    /// The episode was cut off (time limit).
    pub truncated: bool,
}

/// Which manipulation primitive an event is about (Sec. IV).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PrimitiveKind {
    /// Suction pick (Sec. IV-A).
    Pick,
    /// Topple (Sec. IV-B).
    Topple,
    /// Adaptive push / tight push-place (Sec. IV-C, Alg. 3).
    Push,
    /// Fine correction (Sec. IV-D).
    Correction,
    /// Place into the goal bin.
    Place,
}

/// One primitive execution with its parameters and outcome.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PrimitiveEvent {
    /// Which primitive.
    pub kind: PrimitiveKind,
    /// Start (simulation time, s).
    pub start_s: f64,
    /// End (simulation time, s); the message is logged at this time.
    pub end_s: f64,
    /// The object acted on, if any.
    pub object: Option<usize>,
    /// Parameters (free form: poses, distances, forces).
    pub params: serde_json::Value,
    /// Whether the primitive achieved its goal.
    pub success: bool,
    /// Outcome detail (`attached`, `refused: misaligned`, ...).
    pub outcome: String,
}

/// What [`Recorder::finish`] reports.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordingSummary {
    /// The file written.
    pub path: PathBuf,
    /// Messages per topic.
    pub messages_per_topic: BTreeMap<String, u64>,
    /// All messages.
    pub messages: u64,
    /// Smallest and largest log time (ns); `None` without messages.
    pub time_range_ns: Option<(u64, u64)>,
    /// File size (bytes).
    pub bytes: u64,
}

const JSON_ACTION_SCHEMA: &str = r#"{"title":"tightpack.Action","type":"object","properties":{"step":{"type":"integer","minimum":0},"abstraction":{"type":"string"},"vector":{"type":"array","items":{"type":"number"}},"params":{}},"required":["step","abstraction","vector"]}"#;
const JSON_REWARD_SCHEMA: &str = r#"{"title":"tightpack.Reward","type":"object","properties":{"step":{"type":"integer","minimum":0},"reward":{"type":"number"},"terms":{"type":"object","additionalProperties":{"type":"number"}},"terminated":{"type":"boolean"},"truncated":{"type":"boolean"}},"required":["step","reward","terms","terminated","truncated"]}"#;
const JSON_PRIMITIVE_SCHEMA: &str = r#"{"title":"tightpack.PrimitiveEvent","type":"object","properties":{"kind":{"type":"string","enum":["pick","topple","push","correction","place"]},"start_s":{"type":"number"},"end_s":{"type":"number"},"object":{"type":["integer","null"]},"params":{},"success":{"type":"boolean"},"outcome":{"type":"string"}},"required":["kind","start_s","end_s","success","outcome"]}"#;
const JSON_METRICS_SCHEMA: &str = r#"{"title":"tightpack.Metrics","type":"object","description":"final episode metrics (Sec. VI-B)"}"#;
const JSON_GENERIC_SCHEMA: &str = r#"{"title":"tightpack.Json","type":"object"}"#;

fn json_schema_for(topic: &str) -> (&'static str, &'static str) {
    match topic {
        ACTION_TOPIC => ("tightpack.Action", JSON_ACTION_SCHEMA),
        REWARD_TOPIC => ("tightpack.Reward", JSON_REWARD_SCHEMA),
        PRIMITIVE_TOPIC => ("tightpack.PrimitiveEvent", JSON_PRIMITIVE_SCHEMA),
        METRICS_TOPIC => ("tightpack.Metrics", JSON_METRICS_SCHEMA),
        REPLAY_TOPIC => ("tightpack.ReplayRecord", replay::JSON_REPLAY_SCHEMA),
        _ => ("tightpack.Json", JSON_GENERIC_SCHEMA),
    }
}

fn mcap_err(e: mcap::McapError) -> TpError {
    TpError::Io(format!("mcap: {e}"))
}

fn check_name(what: &str, name: &str) -> TpResult<()> {
    let ok = !name.is_empty()
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-');
    if ok {
        Ok(())
    } else {
        Err(TpError::Command(format!(
            "{what} `{name}` must be non-empty ASCII letters, digits, `_` or `-`"
        )))
    }
}

fn check_pose(what: &str, p: &Pose) -> TpResult<()> {
    let t = p.translation.vector;
    let q = p.rotation.coords;
    if t.iter().chain(q.iter()).all(|x| x.is_finite()) {
        Ok(())
    } else {
        Err(TpError::Command(format!("{what}: pose is not finite")))
    }
}

fn fg_pose(p: &Pose) -> fg::Pose {
    let t = p.translation.vector;
    let q = p.rotation.coords; // (x, y, z, w)
    fg::Pose {
        position: Some(fg::Vector3 {
            x: t.x,
            y: t.y,
            z: t.z,
        }),
        orientation: Some(fg::Quaternion {
            x: q.x,
            y: q.y,
            z: q.z,
            w: q.w,
        }),
    }
}

fn fg_transform(ns: u64, child: &str, p: &Pose) -> fg::FrameTransform {
    let fp = fg_pose(p);
    fg::FrameTransform {
        timestamp: Some(timestamp(ns)),
        parent_frame_id: WORLD_FRAME.to_string(),
        child_frame_id: child.to_string(),
        translation: fp.position,
        rotation: fp.orientation,
    }
}

/// The Foxglove entity id of a scene box: `object_{mask_id - 1}`, `tool`, or
/// `bin_wall_{k}` with `k` counting the bin boxes in slice order.
pub fn scene_entity_id(b: &SceneBox, bin_index: usize) -> String {
    match b.kind {
        BoxKind::Object => format!("object_{}", b.mask_id.saturating_sub(1)),
        BoxKind::Bin => format!("bin_wall_{bin_index}"),
        BoxKind::Tool => "tool".to_string(),
    }
}

fn scene_color(kind: BoxKind) -> fg::Color {
    match kind {
        BoxKind::Object => fg::Color {
            r: 0.95,
            g: 0.6,
            b: 0.2,
            a: 1.0,
        },
        BoxKind::Bin => fg::Color {
            r: 0.55,
            g: 0.45,
            b: 0.35,
            a: 0.6,
        },
        BoxKind::Tool => fg::Color {
            r: 0.2,
            g: 0.5,
            b: 0.95,
            a: 1.0,
        },
    }
}

/// An image for [`Recorder::log_raw_image`]: `height` rows of `width`
/// pixels of `encoding` (`mono8`, `mono16`, `16UC1`, `32FC1`, `rgb8`),
/// tightly packed, little endian.
#[derive(Debug, Clone, PartialEq)]
pub struct RawImageData<'a> {
    /// Frame id of the image.
    pub frame_id: &'a str,
    /// Width (px).
    pub width: u32,
    /// Height (px).
    pub height: u32,
    /// Pixel encoding.
    pub encoding: &'a str,
    /// Pixel bytes (`width * height * bytes per pixel`).
    pub data: Vec<u8>,
}

/// Writes one episode to one MCAP file. See the [module docs](self) for the
/// channel layout, time base and crash-safety guarantees.
pub struct Recorder {
    writer: Option<mcap::Writer<BufWriter<File>>>,
    path: PathBuf,
    options: RecordOptions,
    schemas: HashMap<String, u16>,
    channels: HashMap<String, u16>,
    counts: BTreeMap<String, u64>,
    sequence: u32,
    time_range_ns: Option<(u64, u64)>,
    encode_buf: Vec<u8>,
}

impl Recorder {
    /// Creates (truncates) `path` and writes the header, the `tightpack`
    /// metadata and the configuration attachments, with default options.
    pub fn create(path: impl AsRef<Path>, meta: &RecordingMeta) -> TpResult<Recorder> {
        Self::create_with_options(path, meta, RecordOptions::default())
    }

    /// Like [`Recorder::create`] with explicit options.
    pub fn create_with_options(
        path: impl AsRef<Path>,
        meta: &RecordingMeta,
        options: RecordOptions,
    ) -> TpResult<Recorder> {
        if let DepthEncoding::Uint16Units { unit_m } = options.depth_encoding {
            if !(unit_m.is_finite() && unit_m > 0.0) {
                return Err(TpError::Command(format!(
                    "depth unit must be finite and > 0 m, got {unit_m}"
                )));
            }
        }
        if let FlushPolicy::ChunkBytes(0) = options.flush {
            return Err(TpError::Command("chunk size must be > 0 bytes".into()));
        }
        let metadata = meta.metadata_map(&options)?;
        let path = path.as_ref().to_path_buf();
        let file = File::create(&path)
            .map_err(|e| TpError::Io(format!("cannot create {}: {e}", path.display())))?;
        let chunk_size = match options.flush {
            FlushPolicy::EveryMessage => None,
            FlushPolicy::ChunkBytes(n) => Some(n),
        };
        let mut writer = mcap::WriteOptions::new()
            .profile(PROFILE)
            .library(format!("tightpack-env {}", env!("CARGO_PKG_VERSION")))
            .compression(options.compress.then_some(mcap::Compression::Zstd))
            .compression_level(1)
            // Single-threaded zstd in the caller's thread: worker threads
            // cost more than they gain on chunks of one message or one step,
            // and batched envs already use every core.
            .compression_threads(0)
            .chunk_size(chunk_size)
            .create(BufWriter::with_capacity(1 << 16, file))
            .map_err(mcap_err)?;
        writer
            .write_metadata(&mcap::records::Metadata {
                name: METADATA_NAME.to_string(),
                metadata,
            })
            .map_err(mcap_err)?;
        let mut attach = |name: &str, text: &str| {
            writer.attach(&mcap::Attachment {
                log_time: 0,
                create_time: 0,
                name: name.to_string(),
                media_type: "application/toml".to_string(),
                data: std::borrow::Cow::Borrowed(text.as_bytes()),
            })
        };
        attach(CELL_ATTACHMENT, &meta.cell_toml).map_err(mcap_err)?;
        if let Some(sc) = &meta.scenario_toml {
            attach(SCENARIO_ATTACHMENT, sc).map_err(mcap_err)?;
        }
        // Header, metadata and attachments reach the OS now.
        writer.flush().map_err(mcap_err)?;
        Ok(Recorder {
            writer: Some(writer),
            path,
            options,
            schemas: HashMap::new(),
            channels: HashMap::new(),
            counts: BTreeMap::new(),
            sequence: 0,
            time_range_ns: None,
            encode_buf: Vec::new(),
        })
    }

    /// The file being written.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The writer options.
    pub fn options(&self) -> &RecordOptions {
        &self.options
    }

    /// Messages written so far.
    pub fn messages(&self) -> u64 {
        self.counts.values().sum()
    }

    fn writer(&mut self) -> TpResult<&mut mcap::Writer<BufWriter<File>>> {
        self.writer
            .as_mut()
            .ok_or_else(|| TpError::Io("recorder already finished".into()))
    }

    fn channel(
        &mut self,
        topic: &str,
        schema_name: &str,
        schema_encoding: &str,
        schema_data: &[u8],
        message_encoding: &str,
    ) -> TpResult<u16> {
        if let Some(&id) = self.channels.get(topic) {
            return Ok(id);
        }
        let schema_id = match self.schemas.get(schema_name) {
            Some(&id) => id,
            None => {
                let id = self
                    .writer()?
                    .add_schema(schema_name, schema_encoding, schema_data)
                    .map_err(mcap_err)?;
                self.schemas.insert(schema_name.to_string(), id);
                id
            }
        };
        let id = self
            .writer()?
            .add_channel(schema_id, topic, message_encoding, &BTreeMap::new())
            .map_err(mcap_err)?;
        self.channels.insert(topic.to_string(), id);
        Ok(id)
    }

    fn write_raw(&mut self, channel_id: u16, topic: &str, ns: u64, data: &[u8]) -> TpResult<()> {
        let header = mcap::records::MessageHeader {
            channel_id,
            sequence: self.sequence,
            log_time: ns,
            publish_time: ns,
        };
        let flush_each = self.options.flush == FlushPolicy::EveryMessage;
        let w = self.writer()?;
        w.write_to_known_channel(&header, data).map_err(mcap_err)?;
        if flush_each {
            w.flush().map_err(mcap_err)?;
        }
        self.sequence = self.sequence.wrapping_add(1);
        *self.counts.entry(topic.to_string()).or_insert(0) += 1;
        self.time_range_ns = Some(match self.time_range_ns {
            None => (ns, ns),
            Some((a, b)) => (a.min(ns), b.max(ns)),
        });
        Ok(())
    }

    fn write_proto<M: Encode + prost::Message>(
        &mut self,
        topic: &str,
        ns: u64,
        msg: &M,
    ) -> TpResult<()> {
        let id = match self.channels.get(topic) {
            Some(&id) => id,
            None => {
                let schema = M::get_schema()
                    .ok_or_else(|| TpError::Io("foxglove message without schema".into()))?;
                self.channel(
                    topic,
                    &schema.name,
                    &schema.encoding,
                    &schema.data,
                    "protobuf",
                )?
            }
        };
        let mut buf = std::mem::take(&mut self.encode_buf);
        buf.clear();
        let res = prost::Message::encode(msg, &mut buf)
            .map_err(|e| TpError::Io(format!("protobuf encode: {e}")))
            .and_then(|()| self.write_raw(id, topic, ns, &buf));
        self.encode_buf = buf;
        res
    }

    /// Logs a JSON message on `topic` at simulation time `t_s`. The known
    /// topics (`/action`, `/reward`, `/primitive`, `/metrics`, `/replay/log`)
    /// get their `tightpack.*` JSON schema, any other topic a generic object
    /// schema. `value` must be a JSON object.
    pub fn log_json(&mut self, topic: &str, t_s: f64, value: &serde_json::Value) -> TpResult<()> {
        let ns = log_time_ns(t_s)?;
        if !topic.starts_with('/') || topic.len() < 2 {
            return Err(TpError::Command(format!(
                "topic `{topic}` must start with `/`"
            )));
        }
        if !value.is_object() {
            return Err(TpError::Command(format!(
                "JSON message on {topic} must be an object"
            )));
        }
        let (name, schema) = json_schema_for(topic);
        let id = self.channel(topic, name, "jsonschema", schema.as_bytes(), "json")?;
        let data = serde_json::to_vec(value).map_err(|e| TpError::Io(e.to_string()))?;
        self.write_raw(id, topic, ns, &data)
    }

    fn log_serialize<T: Serialize>(&mut self, topic: &str, t_s: f64, v: &T) -> TpResult<()> {
        let value = serde_json::to_value(v).map_err(|e| TpError::Io(e.to_string()))?;
        self.log_json(topic, t_s, &value)
    }

    /// Logs an action on `/action`. Non-finite entries are a [`TpError::Command`].
    pub fn log_action(&mut self, t_s: f64, action: &ActionRecord) -> TpResult<()> {
        if action.vector.iter().any(|x| !x.is_finite()) {
            return Err(TpError::Command("action vector is not finite".into()));
        }
        self.log_serialize(ACTION_TOPIC, t_s, action)
    }

    /// Logs a reward and its terms on `/reward`. Non-finite values are a
    /// [`TpError::Command`].
    pub fn log_reward(&mut self, t_s: f64, reward: &RewardRecord) -> TpResult<()> {
        if !reward.reward.is_finite() || reward.terms.values().any(|x| !x.is_finite()) {
            return Err(TpError::Command("reward is not finite".into()));
        }
        self.log_serialize(REWARD_TOPIC, t_s, reward)
    }

    /// Logs a primitive event on `/primitive` at its end time.
    pub fn log_primitive(&mut self, event: &PrimitiveEvent) -> TpResult<()> {
        if !(event.start_s.is_finite() && event.end_s >= event.start_s) {
            return Err(TpError::Command(format!(
                "primitive times must satisfy start <= end, got {} .. {}",
                event.start_s, event.end_s
            )));
        }
        self.log_serialize(PRIMITIVE_TOPIC, event.end_s, event)
    }

    /// Logs the final episode metrics (any serializable object, e.g.
    /// `metrics::EpisodeMetrics`) on `/metrics`.
    pub fn log_metrics<T: Serialize>(&mut self, t_s: f64, metrics: &T) -> TpResult<()> {
        self.log_serialize(METRICS_TOPIC, t_s, metrics)
    }

    /// Logs one depth frame of camera `camera` at `frame.stamp_s`: the depth
    /// image, the instance mask, the calibration and the camera's transform
    /// `world -> camera_{camera}` (OpenCV optical frame).
    pub fn log_depth(
        &mut self,
        camera: &str,
        frame: &DepthFrame,
        world_from_camera: &Pose,
        intrinsics: &PinholeIntrinsics,
    ) -> TpResult<()> {
        check_name("camera", camera)?;
        check_pose("camera", world_from_camera)?;
        let n = frame.width.saturating_mul(frame.height);
        if frame.width == 0
            || frame.height == 0
            || frame.depth_m.len() != n
            || frame.mask.len() != n
            || frame.width > u32::MAX as usize / 4
            || frame.height > u32::MAX as usize
        {
            return Err(TpError::Command(format!(
                "depth frame {}x{} has {} depth and {} mask values",
                frame.width,
                frame.height,
                frame.depth_m.len(),
                frame.mask.len()
            )));
        }
        if frame.depth_m.iter().any(|d| !d.is_finite() || *d < 0.0) {
            return Err(TpError::Command(
                "depth frame has non-finite or negative depth".into(),
            ));
        }
        let k = [intrinsics.fx, intrinsics.fy, intrinsics.cx, intrinsics.cy];
        if k.iter().any(|x| !x.is_finite()) || intrinsics.fx <= 0.0 || intrinsics.fy <= 0.0 {
            return Err(TpError::Command(format!(
                "invalid intrinsics {intrinsics:?}"
            )));
        }
        let ns = log_time_ns(frame.stamp_s)?;
        let frame_id = camera_frame(camera);
        let (w, h) = (frame.width as u32, frame.height as u32);

        let (bytes_per_px, depth_bytes) = match self.options.depth_encoding {
            DepthEncoding::Float32Metres => {
                let mut v = Vec::with_capacity(n * 4);
                for d in &frame.depth_m {
                    v.extend_from_slice(&d.to_le_bytes());
                }
                (4, v)
            }
            DepthEncoding::Uint16Units { unit_m } => {
                let mut v = Vec::with_capacity(n * 2);
                for &d in &frame.depth_m {
                    let units = (f64::from(d) / unit_m).round().clamp(0.0, 65535.0) as u16;
                    v.extend_from_slice(&units.to_le_bytes());
                }
                (2, v)
            }
        };
        let depth = fg::RawImage {
            timestamp: Some(timestamp(ns)),
            frame_id: frame_id.clone(),
            width: w,
            height: h,
            encoding: self.options.depth_encoding.image_encoding().to_string(),
            step: w * bytes_per_px,
            data: depth_bytes.into(),
        };
        self.write_proto(&depth_topic(camera), ns, &depth)?;

        let mut m = Vec::with_capacity(n * 2);
        for id in &frame.mask {
            m.extend_from_slice(&id.to_le_bytes());
        }
        let mask = fg::RawImage {
            timestamp: Some(timestamp(ns)),
            frame_id: frame_id.clone(),
            width: w,
            height: h,
            encoding: "mono16".to_string(),
            step: w * 2,
            data: m.into(),
        };
        self.write_proto(&mask_topic(camera), ns, &mask)?;

        let (fx, fy, cx, cy) = (intrinsics.fx, intrinsics.fy, intrinsics.cx, intrinsics.cy);
        let calib = fg::CameraCalibration {
            timestamp: Some(timestamp(ns)),
            frame_id: frame_id.clone(),
            width: w,
            height: h,
            distortion_model: "plumb_bob".to_string(),
            d: vec![0.0; 5],
            k: vec![fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0],
            r: vec![1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            p: vec![fx, 0.0, cx, 0.0, 0.0, fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0],
        };
        self.write_proto(&calibration_topic(camera), ns, &calib)?;

        let tf = fg::FrameTransforms {
            transforms: vec![fg_transform(ns, &frame_id, world_from_camera)],
        };
        self.write_proto(TF_TOPIC, ns, &tf)
    }

    /// Logs an arbitrary image as a `foxglove.RawImage` on `topic` at `t_s`
    /// (e.g. a gym observation field). A size mismatch or an unknown
    /// encoding is a [`TpError::Command`].
    pub fn log_raw_image(
        &mut self,
        topic: &str,
        t_s: f64,
        image: RawImageData<'_>,
    ) -> TpResult<()> {
        let RawImageData {
            frame_id,
            width,
            height,
            encoding,
            data,
        } = image;
        if !topic.starts_with('/') || topic.len() < 2 {
            return Err(TpError::Command(format!(
                "topic `{topic}` must start with `/`"
            )));
        }
        let bpp: u32 = match encoding {
            "mono8" => 1,
            "mono16" | "16UC1" => 2,
            "rgb8" => 3,
            "32FC1" => 4,
            other => {
                return Err(TpError::Command(format!(
                    "image encoding `{other}` (allowed: mono8, mono16, 16UC1, rgb8, 32FC1)"
                )))
            }
        };
        let step = width.checked_mul(bpp);
        let want = step.and_then(|s| (s as usize).checked_mul(height as usize));
        if width == 0 || height == 0 || want != Some(data.len()) {
            return Err(TpError::Command(format!(
                "{encoding} image {width}x{height} needs {} bytes, got {}",
                want.map_or("too many".to_string(), |n| n.to_string()),
                data.len()
            )));
        }
        let ns = log_time_ns(t_s)?;
        let img = fg::RawImage {
            timestamp: Some(timestamp(ns)),
            frame_id: frame_id.to_string(),
            width,
            height,
            encoding: encoding.to_string(),
            step: step.unwrap_or(0),
            data: data.into(),
        };
        self.write_proto(topic, ns, &img)
    }

    /// Logs a world-frame point cloud of camera `camera` at `t_s`. Points
    /// are stored as f32 (`x`, `y`, `z` at byte 0, 4, 8) with the instance id
    /// as u16 at byte 12, stride 16 bytes. Non-finite points are a
    /// [`TpError::Command`].
    pub fn log_point_cloud(&mut self, camera: &str, t_s: f64, cloud: &PointCloud) -> TpResult<()> {
        check_name("camera", camera)?;
        let ns = log_time_ns(t_s)?;
        if cloud.mask.len() != cloud.points_m.len() {
            return Err(TpError::Command(format!(
                "point cloud has {} points and {} mask values",
                cloud.points_m.len(),
                cloud.mask.len()
            )));
        }
        if cloud
            .points_m
            .iter()
            .any(|p: &Point3<f64>| !p.coords.iter().all(|x| x.is_finite()))
        {
            return Err(TpError::Command("point cloud is not finite".into()));
        }
        let mut data = Vec::with_capacity(cloud.points_m.len() * 16);
        for (p, id) in cloud.points_m.iter().zip(&cloud.mask) {
            data.extend_from_slice(&(p.x as f32).to_le_bytes());
            data.extend_from_slice(&(p.y as f32).to_le_bytes());
            data.extend_from_slice(&(p.z as f32).to_le_bytes());
            data.extend_from_slice(&id.to_le_bytes());
            data.extend_from_slice(&[0, 0]);
        }
        use fg::packed_element_field::NumericType;
        let field = |name: &str, offset: u32, t: NumericType| fg::PackedElementField {
            name: name.to_string(),
            offset,
            r#type: t as i32,
        };
        let msg = fg::PointCloud {
            timestamp: Some(timestamp(ns)),
            frame_id: WORLD_FRAME.to_string(),
            pose: Some(fg_pose(&Pose::identity())),
            point_stride: 16,
            fields: vec![
                field("x", 0, NumericType::Float32),
                field("y", 4, NumericType::Float32),
                field("z", 8, NumericType::Float32),
                field("instance", 12, NumericType::Uint16),
            ],
            data: data.into(),
        };
        self.write_proto(&points_topic(camera), ns, &msg)
    }

    /// Logs the scene boxes as one `foxglove.SceneUpdate` of cubes (in the
    /// world frame; ids from [`scene_entity_id`], metadata `kind` and
    /// `mask_id`).
    pub fn log_scene(&mut self, t_s: f64, boxes: &[SceneBox]) -> TpResult<()> {
        let ns = log_time_ns(t_s)?;
        let mut entities = Vec::with_capacity(boxes.len());
        let mut bin_index = 0;
        for b in boxes {
            check_pose("scene box", &b.pose)?;
            let he = b.half_extents_m;
            if !he.iter().all(|x| x.is_finite() && *x >= 0.0) {
                return Err(TpError::Command(format!(
                    "scene box half extents invalid: {he:?}"
                )));
            }
            let id = scene_entity_id(b, bin_index);
            if b.kind == BoxKind::Bin {
                bin_index += 1;
            }
            let kind = match b.kind {
                BoxKind::Object => "object",
                BoxKind::Bin => "bin",
                BoxKind::Tool => "tool",
            };
            entities.push(fg::SceneEntity {
                timestamp: Some(timestamp(ns)),
                frame_id: WORLD_FRAME.to_string(),
                id,
                lifetime: None,
                frame_locked: false,
                metadata: vec![
                    fg::KeyValuePair {
                        key: "kind".into(),
                        value: kind.into(),
                    },
                    fg::KeyValuePair {
                        key: "mask_id".into(),
                        value: b.mask_id.to_string(),
                    },
                ],
                cubes: vec![fg::CubePrimitive {
                    pose: Some(fg_pose(&b.pose)),
                    size: Some(fg::Vector3 {
                        x: 2.0 * he.x,
                        y: 2.0 * he.y,
                        z: 2.0 * he.z,
                    }),
                    color: Some(scene_color(b.kind)),
                }],
                ..Default::default()
            });
        }
        let msg = fg::SceneUpdate {
            deletions: vec![],
            entities,
        };
        self.write_proto(SCENE_TOPIC, ns, &msg)
    }

    /// Logs `world -> child` transforms at `t_s` as one
    /// `foxglove.FrameTransforms` on `/tf`. Conventional children: `tool`,
    /// `object_{i}`, `bin_init`, `bin_goal`, `camera_{name}`.
    pub fn log_transforms(&mut self, t_s: f64, transforms: &[(&str, Pose)]) -> TpResult<()> {
        let ns = log_time_ns(t_s)?;
        let mut out = Vec::with_capacity(transforms.len());
        for (child, pose) in transforms {
            check_name("frame", child)?;
            check_pose(child, pose)?;
            out.push(fg_transform(ns, child, pose));
        }
        self.write_proto(TF_TOPIC, ns, &fg::FrameTransforms { transforms: out })
    }

    /// Closes the open chunk and hands everything written to the operating
    /// system (a no-op cost-wise with [`FlushPolicy::EveryMessage`]).
    pub fn flush(&mut self) -> TpResult<()> {
        self.writer()?.flush().map_err(mcap_err)
    }

    /// Writes the summary section (schemas, channels, statistics, chunk,
    /// attachment and metadata indexes), the footer and the end magic, and
    /// closes the file.
    pub fn finish(mut self) -> TpResult<RecordingSummary> {
        let mut writer = self
            .writer
            .take()
            .ok_or_else(|| TpError::Io("recorder already finished".into()))?;
        writer.finish().map_err(mcap_err)?;
        let buf = writer.into_inner();
        buf.into_inner()
            .map_err(|e| TpError::Io(format!("flush {}: {e}", self.path.display())))?
            .sync_all()?;
        let bytes = std::fs::metadata(&self.path)?.len();
        Ok(RecordingSummary {
            path: self.path.clone(),
            messages: self.counts.values().sum(),
            messages_per_topic: std::mem::take(&mut self.counts),
            time_range_ns: self.time_range_ns,
            bytes,
        })
    }
}
