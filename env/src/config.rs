//! The cell configuration, read from TOML.
//!
//! Every field has a documented default (unit and reason); unknown fields are
//! rejected; [`CellConfig::validate`] names the offending field and the allowed
//! range. The paper's cell (Sec. VI-A, and the authors' released simulator) is
//! the default and ships as `config/cell.toml`.
//!
//! **Omitted fields** take the default of *their own section*, the value
//! `config/cell.toml` shows: a partial `[init_bin]`, `[init_bin.pose]` or
//! `[init_camera.noise]` keeps the init bin's / init camera's other defaults
//! (not those of the goal bin, which is what [`BinConfig::default`] is). An
//! omitted section is the default section; `[[objects]]` replaces the whole
//! catalog (an entry may omit only `friction`).
//!
//! **Cross-field checks** of [`CellConfig::validate`]: the bins' outer
//! footprints must not intersect, and each camera must see the interior
//! centre of its bin (in front of it, inside the image, within its range).
//!
//! ```
//! use tightpack_env::config::CellConfig;
//! let cfg = CellConfig::from_toml_str("[physics]\ndt_s = 0.002\n").unwrap();
//! assert_eq!(cfg.physics.dt_s, 0.002);
//! assert_eq!(cfg.objects[0].name, "soap");
//! assert!(CellConfig::from_toml_str("[physics]\ndt_s = -1.0\n").is_err());
//! ```

use crate::error::{TpError, TpResult};
use crate::geom::{pose_xyz_rpy, Pose};
use nalgebra::{Point3, Vector2};
use serde::de::{DeserializeOwned, Deserializer};
use serde::{Deserialize, Serialize};

/// The default cell, as shipped in `config/cell.toml` (kept identical by a test).
pub const DEFAULT_CELL_TOML: &str = include_str!("../../config/cell.toml");

/// `config/cell-fast.toml`: the default cell with both cameras in the
/// SR300's 320x240 mode (kept so by a test), for fast training and tests.
pub const FAST_CELL_TOML: &str = include_str!("../../config/cell-fast.toml");

/// A pose in TOML: translation (m) and roll-pitch-yaw (rad).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PoseConfig {
    /// Translation (m). Default the origin (a pose inside a cell section
    /// defaults to that section's pose, see [`CellConfig`]).
    #[serde(default)]
    pub xyz_m: [f64; 3],
    /// Roll, pitch, yaw (rad), `R = Rz(yaw) Ry(pitch) Rx(roll)`.
    #[serde(default)]
    pub rpy_rad: [f64; 3],
}

impl PoseConfig {
    /// The pose as an isometry.
    pub fn pose(&self) -> Pose {
        pose_xyz_rpy(self.xyz_m, self.rpy_rad)
    }
}

/// The whole cell: robot, tool, bins, object catalog, cameras, physics.
///
/// A missing section is the section of [`CellConfig::default`]; a section
/// given in part keeps that section's defaults for the fields it omits, at
/// every depth (see the module doc).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CellConfig {
    /// The robot arm.
    #[serde(deserialize_with = "robot_over_default")]
    pub robot: RobotConfig,
    /// The suction tool and its compliant cup.
    pub tool: ToolConfig,
    /// The source bin B_init.
    #[serde(deserialize_with = "init_bin_over_default")]
    pub init_bin: BinConfig,
    /// The target bin B_goal.
    #[serde(deserialize_with = "goal_bin_over_default")]
    pub goal_bin: BinConfig,
    /// The object catalog (cuboid products).
    pub objects: Vec<ObjectConfig>,
    /// Camera above B_init.
    #[serde(deserialize_with = "init_camera_over_default")]
    pub init_camera: CameraConfig,
    /// Camera above B_goal.
    #[serde(deserialize_with = "goal_camera_over_default")]
    pub goal_camera: CameraConfig,
    /// Physics settings.
    pub physics: PhysicsConfig,
    /// Goal bins after B_goal, each with the camera above it: goal bin `k`
    /// (k >= 1) is `extra_goal_bins[k - 1]`, goal bin 0 is `[goal_bin]` seen
    /// by `[goal_camera]`. A heterogeneous pile is sorted into them, a block
    /// per product in the bin its scenario item names (Sec. VI-D, "packing
    /// them into separate boxes"). Default none (the paper's two-bin cell).
    pub extra_goal_bins: Vec<ExtraGoalBin>,
}

/// One more goal bin and its camera (`[[extra_goal_bins]]`).
///
/// In TOML, `[extra_goal_bins.bin]` omits fields as `[goal_bin]` does (they
/// take B_goal's defaults; give at least its pose, or it overlaps B_goal),
/// and an omitted `[extra_goal_bins.camera]` is the default camera mount
/// above this bin's centre (fields given in part keep that mount's other
/// values).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ExtraGoalBin {
    /// The bin.
    pub bin: BinConfig,
    /// The camera above it.
    pub camera: CameraConfig,
}

impl ExtraGoalBin {
    /// A bin with the default camera mount above its centre.
    pub fn with_default_camera(bin: BinConfig) -> Self {
        let camera = CameraConfig::above(bin.pose.xyz_m);
        Self { bin, camera }
    }
}

impl<'de> Deserialize<'de> for ExtraGoalBin {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        #[derive(Deserialize)]
        #[serde(deny_unknown_fields)]
        struct Raw {
            #[serde(default)]
            bin: Option<toml::Value>,
            #[serde(default)]
            camera: Option<toml::Value>,
        }
        let raw = Raw::deserialize(d)?;
        let bin: BinConfig = merged_over("extra_goal_bins.bin", BinConfig::paper_goal(), raw.bin)?;
        let camera = merged_over(
            "extra_goal_bins.camera",
            CameraConfig::above(bin.pose.xyz_m),
            raw.camera,
        )?;
        Ok(Self { bin, camera })
    }
}

/// The robot arm (KUKA LBR iiwa 14 R820).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RobotConfig {
    /// World pose of the robot base. Default: the world origin (the cell is
    /// laid out in the robot's base frame, as in the paper's Fig. 1).
    pub base_pose: PoseConfig,
    /// Tool home position (m), above and between the bins, where episodes
    /// start. Default (0.5, 0, 0.35): inside the 40-70 cm annulus (Sec. VI-A).
    pub home_xyz_m: [f64; 3],
    /// Top-down reachability annulus, inner radius (m). Default 0.40 (Sec. VI-A).
    pub reach_min_m: f64,
    /// Top-down reachability annulus, outer radius (m). Default 0.70 (Sec. VI-A).
    pub reach_max_m: f64,
}

impl Default for RobotConfig {
    fn default() -> Self {
        Self {
            base_pose: PoseConfig {
                xyz_m: [0.0, 0.0, 0.0],
                rpy_rad: [0.0; 3],
            },
            home_xyz_m: [0.5, 0.0, 0.35],
            reach_min_m: 0.40,
            reach_max_m: 0.70,
        }
    }
}

/// The suction tool: a kinematic body following commanded poses, with a
/// compliant cup modelled as a 6-DoF spring to the held object (Sec. V).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ToolConfig {
    /// Cartesian speed limit (m/s). Default 0.25: a conservative iiwa
    /// Cartesian speed for packing work.
    pub max_speed_mps: f64,
    /// Cartesian acceleration limit (m/s²). Default 1.0.
    pub max_accel_mps2: f64,
    /// Yaw rate limit of the tool (rad/s). Default 1.5.
    pub max_yaw_rate_radps: f64,
    /// Suction cup radius (m). Default 0.01 (a 20 mm cup).
    pub cup_radius_m: f64,
    /// Radius of the tool body drawn and collided above the cup (m). Default 0.015.
    pub body_radius_m: f64,
    /// Length of the tool body above the cup (m). Default 0.12.
    pub body_length_m: f64,
    /// Linear travel of the compliant cup (m). Default 0.005: the authors'
    /// simulator used ±5 mm.
    pub cup_linear_travel_m: f64,
    /// Angular travel of the compliant cup (rad). Default 0.5 (authors' simulator).
    pub cup_angular_travel_rad: f64,
    /// Linear stiffness of the cup spring (N/m). Default 400: a 0.1 kg bar
    /// sags 2.5 mm under gravity, within the ±5 mm travel.
    pub cup_linear_stiffness_npm: f64,
    /// Angular stiffness of the cup spring (N·m/rad). Default 0.5.
    pub cup_angular_stiffness_nmprad: f64,
    /// Linear damping of the cup spring (N·s/m). Default 8 (about critical
    /// damping for 0.1 kg at 400 N/m).
    pub cup_linear_damping_nspm: f64,
    /// Angular damping of the cup spring (N·m·s/rad). Default 0.01.
    pub cup_angular_damping_nmsprad: f64,
    /// Holding force of the vacuum (N): a load above it detaches the object.
    /// Default 12 N (a 20 mm cup at about -40 kPa).
    pub holding_force_n: f64,
    /// Time constant of the low-pass filter on the cup load that the
    /// holding force is compared with (s). Default 0.02: a seal fails under
    /// a sustained pull, not under the one-tick impulse of the cup's travel
    /// stop. 0 compares the raw per-tick load.
    pub detach_filter_s: f64,
    /// Which part of the cup load can break the seal. Default
    /// [`SealLoad::Total`] (the whole load, as every committed result was
    /// made); [`SealLoad::TensionAndShear`] leaves out a push along the cup
    /// axis (an object pressed into the cup), which closes a real seal
    /// rather than opening it.
    pub seal_load: SealLoad,
    /// Maximum angle between the cup axis and the face normal for a pick
    /// (rad). Default 0.26 (15°).
    pub align_tolerance_rad: f64,
    /// Maximum distance between the cup and the face for a pick (m). Default 0.004.
    pub contact_tolerance_m: f64,
    /// Contact force above which a contact is reported as possible damage (N).
    /// Default 150: calibrated on the forces V1 produces on the default task
    /// (`bench/results/damage-forces-2026-12-17.md`, the `damage_forces`
    /// example). Drops, topples and pushes stay below it (their impacts are
    /// impulse over one tick, 10-60 N for a 0.1 kg bar); above it are the
    /// tool pressing an object into the floor (a rigid tool against a rigid
    /// bar: the squeeze the real arm's force limit would stop).
    pub damage_force_n: f64,
}

impl Default for ToolConfig {
    fn default() -> Self {
        Self {
            max_speed_mps: 0.25,
            max_accel_mps2: 1.0,
            max_yaw_rate_radps: 1.5,
            cup_radius_m: 0.01,
            body_radius_m: 0.015,
            body_length_m: 0.12,
            cup_linear_travel_m: 0.005,
            cup_angular_travel_rad: 0.5,
            cup_linear_stiffness_npm: 400.0,
            cup_angular_stiffness_nmprad: 0.5,
            cup_linear_damping_nspm: 8.0,
            cup_angular_damping_nmsprad: 0.01,
            holding_force_n: 12.0,
            detach_filter_s: 0.02,
            seal_load: SealLoad::Total,
            align_tolerance_rad: 0.26,
            contact_tolerance_m: 0.004,
            damage_force_n: 150.0,
        }
    }
}

/// Which part of the load the compliant cup transmits is compared with the
/// holding force (`[tool] seal_load`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SealLoad {
    /// The whole force (all three axes, either sign): `"total"`. Pressing
    /// an object into the cup counts like pulling it off.
    #[default]
    Total,
    /// The force across the cup axis plus a pull along it, not a push:
    /// `"tension_and_shear"`.
    TensionAndShear,
}

/// A bin: a floor and four walls, each wall a dynamic body on a stiff spring to
/// its rest pose so that it yields by millimetres under pushes (Sec. IV-C,
/// Alg. 3).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BinConfig {
    /// Inner size along the bin's x and y (m).
    pub inner_size_m: [f64; 2],
    /// Wall height above the floor (m).
    pub wall_height_m: f64,
    /// Wall thickness (m).
    pub wall_thickness_m: f64,
    /// Pose of the centre of the bin floor's top surface.
    pub pose: PoseConfig,
    /// Stiffness of each wall's spring to its rest pose (N/m). Default 2000:
    /// a 2 N push deflects a wall by 1 mm (cardboard-like).
    pub wall_stiffness_npm: f64,
    /// Damping of each wall's spring (N·s/m). Default 40.
    pub wall_damping_nspm: f64,
    /// Mass of each wall (kg). Default 0.2.
    pub wall_mass_kg: f64,
    /// Friction coefficient of floor and walls. Default 0.5.
    pub friction: f64,
}

impl BinConfig {
    /// The default source bin B_init (`[init_bin]` of `config/cell.toml`).
    pub fn paper_init() -> Self {
        Self {
            // Authors' simulator bin: 0.45 × 0.30 × 0.11 m.
            inner_size_m: [0.30, 0.45],
            wall_height_m: 0.11,
            wall_thickness_m: 0.01,
            pose: PoseConfig {
                xyz_m: [0.50, 0.27, 0.0],
                rpy_rad: [0.0; 3],
            },
            wall_stiffness_npm: 2000.0,
            wall_damping_nspm: 40.0,
            wall_mass_kg: 0.2,
            friction: 0.5,
        }
    }
    /// The default target bin B_goal (`[goal_bin]` of `config/cell.toml`).
    pub fn paper_goal() -> Self {
        Self {
            // 3×3 soap grid is 0.285 × 0.204 m; the default leaves 7.5 mm /
            // 8 mm of clearance per side (the scenario option
            // `fit_goal_bin` makes it exactly the grid, Sec. VI-D).
            inner_size_m: [0.30, 0.22],
            wall_height_m: 0.11,
            wall_thickness_m: 0.01,
            pose: PoseConfig {
                xyz_m: [0.50, -0.20, 0.0],
                rpy_rad: [0.0; 3],
            },
            wall_stiffness_npm: 2000.0,
            wall_damping_nspm: 40.0,
            wall_mass_kg: 0.2,
            friction: 0.5,
        }
    }
}

/// The goal bin ([`BinConfig::paper_goal`]). `CellConfig`'s `init_bin`
/// does not default to this: its omitted fields are those of
/// [`BinConfig::paper_init`].
impl Default for BinConfig {
    fn default() -> Self {
        Self::paper_goal()
    }
}

/// A cuboid product of the catalog.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObjectConfig {
    /// Catalog name (`soap`, `toothpaste`, ...).
    pub name: String,
    /// Full extents along the box's x, y, z (m), largest first by convention.
    pub size_m: [f64; 3],
    /// Mass (kg).
    pub mass_kg: f64,
    /// Friction coefficient.
    #[serde(default = "default_friction")]
    pub friction: f64,
}

fn default_friction() -> f64 {
    0.5
}

/// A pinhole depth camera with the Intel RealSense SR300's characteristics.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CameraConfig {
    /// Camera centre (m).
    pub eye_m: [f64; 3],
    /// Point the optical axis passes through (m).
    pub look_at_m: [f64; 3],
    /// World direction that appears as "up" in the image.
    pub up: [f64; 3],
    /// Image width (px). Default 640 (SR300 depth).
    pub width: usize,
    /// Image height (px). Default 480.
    pub height: usize,
    /// Focal length in x (px) at `width`. Default 615.96 (authors' simulator).
    pub fx: f64,
    /// Focal length in y (px) at `height`. Default 615.96.
    pub fy: f64,
    /// Principal point x (px). Default 319.5 (the image centre, pixel-centre convention).
    pub cx: f64,
    /// Principal point y (px). Default 239.5.
    pub cy: f64,
    /// Minimum range (m). Default 0.2 (SR300).
    pub min_range_m: f64,
    /// Maximum range (m). Default 1.5 (SR300).
    pub max_range_m: f64,
    /// Depth quantization (m). Default 0.000125 (SR300 depth unit 1/8 mm).
    pub depth_unit_m: f64,
    /// The noise model.
    pub noise: NoiseConfig,
}

impl CameraConfig {
    /// The default camera above a bin whose floor centre is `center`: the
    /// `[init_camera]` / `[goal_camera]` of `config/cell.toml` for the
    /// default bins.
    pub fn above(center: [f64; 3]) -> Self {
        Self {
            // Mounted on a frame on the far side of the bin from the robot
            // (Sec. VI-A), 0.65 m above the floor, looking at the bin centre.
            eye_m: [center[0] + 0.05, center[1], 0.65],
            look_at_m: [center[0], center[1], 0.0],
            up: [1.0, 0.0, 0.0],
            width: 640,
            height: 480,
            fx: 615.96,
            fy: 615.96,
            cx: 319.5,
            cy: 239.5,
            min_range_m: 0.2,
            max_range_m: 1.5,
            depth_unit_m: 0.000125,
            noise: NoiseConfig::default(),
        }
    }
}

/// The camera above the default goal bin (`CellConfig`'s `init_camera`
/// does not default to this: its omitted fields are those of the camera
/// above [`BinConfig::paper_init`]).
impl Default for CameraConfig {
    fn default() -> Self {
        Self::above([0.50, -0.20, 0.0])
    }
}

/// SR300-like depth noise: axial Gaussian noise whose standard deviation grows
/// quadratically with distance, `sigma(z) = axial_sigma_m_at_1m * z²`
/// (+ `axial_sigma_floor_m`), and dropouts at grazing angles and depth edges.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NoiseConfig {
    /// Master switch. Default true.
    pub enabled: bool,
    /// Axial noise standard deviation at 1 m (m). Default 0.0015 (structured
    /// light error grows with z²; about 0.4 mm at 0.5 m).
    pub axial_sigma_m_at_1m: f64,
    /// Constant floor of the axial standard deviation (m). Default 0.0.
    pub axial_sigma_floor_m: f64,
    /// Incidence angle beyond which pixels drop out (rad). Default 1.31 (75°).
    pub grazing_dropout_rad: f64,
    /// Depth jump to a 4-neighbour above which a pixel may drop out (m). Default 0.01.
    pub edge_jump_m: f64,
    /// Probability that a pixel at a depth edge drops out. Default 0.3.
    pub edge_dropout_prob: f64,
}

impl Default for NoiseConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            axial_sigma_m_at_1m: 0.0015,
            axial_sigma_floor_m: 0.0,
            grazing_dropout_rad: 1.31,
            edge_jump_m: 0.01,
            edge_dropout_prob: 0.3,
        }
    }
}

/// Physics settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PhysicsConfig {
    /// Time step (s). Default 1/240 (the soap-bin reference scene, Bullet's default).
    pub dt_s: f64,
    /// Solver iterations per step. Default 4 (rapier's default).
    pub solver_iterations: usize,
    /// Gravity along z (m/s²). Default -9.81.
    pub gravity_z_mps2: f64,
    /// Let bodies at rest sleep (rapier's deterministic sleeping: a body
    /// touched by a moving one wakes up). Default true: a scripted V1 bin
    /// steps about 10x faster (most of the 9 bars and the 8 spring-mounted
    /// walls are at rest most of the time). The soap-bin benchmark reports
    /// its figures with sleeping off (comparable to engines that do not
    /// sleep) and on.
    pub sleeping: bool,
    /// Speed under which an object counts as at rest (m/s). Default 0.002.
    pub rest_speed_mps: f64,
    /// Maximum settling time of a dropped pile (s). Default 6.
    pub max_settle_s: f64,
}

impl Default for PhysicsConfig {
    fn default() -> Self {
        Self {
            dt_s: 1.0 / 240.0,
            solver_iterations: 4,
            gravity_z_mps2: -9.81,
            sleeping: true,
            rest_speed_mps: 0.002,
            max_settle_s: 6.0,
        }
    }
}

impl Default for CellConfig {
    fn default() -> Self {
        let init_bin = BinConfig::paper_init();
        let goal_bin = BinConfig::paper_goal();
        let init_camera = CameraConfig::above(init_bin.pose.xyz_m);
        let goal_camera = CameraConfig::above(goal_bin.pose.xyz_m);
        Self {
            robot: RobotConfig::default(),
            tool: ToolConfig::default(),
            init_bin,
            goal_bin,
            objects: vec![
                ObjectConfig {
                    name: "soap".into(),
                    size_m: [0.095, 0.068, 0.036],
                    mass_kg: 0.1,
                    friction: 0.5,
                },
                ObjectConfig {
                    name: "toothpaste".into(),
                    size_m: [0.19, 0.045, 0.035],
                    mass_kg: 0.12,
                    friction: 0.5,
                },
                // the scenario suite's flat box and near-cube
                // (`config/scenarios/`)
                ObjectConfig {
                    name: "tea".into(),
                    size_m: [0.12, 0.08, 0.025],
                    mass_kg: 0.08,
                    friction: 0.5,
                },
                ObjectConfig {
                    name: "cube".into(),
                    size_m: [0.065, 0.06, 0.055],
                    mass_kg: 0.15,
                    friction: 0.5,
                },
            ],
            init_camera,
            goal_camera,
            physics: PhysicsConfig::default(),
            extra_goal_bins: Vec::new(),
        }
    }
}

/// The cell's sections deserialized with their types' own defaults, never
/// used as a config: [`CellConfig::from_toml_str`] parses this first so that
/// a malformed or unknown field is reported with its key and position
/// (deserializing a section over its own defaults goes through a merged
/// `toml::Value`, which has neither).
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
#[allow(dead_code)]
struct CellShape {
    robot: Option<RobotConfig>,
    tool: Option<ToolConfig>,
    init_bin: Option<BinConfig>,
    goal_bin: Option<BinConfig>,
    objects: Option<Vec<ObjectConfig>>,
    init_camera: Option<CameraConfig>,
    goal_camera: Option<CameraConfig>,
    physics: Option<PhysicsConfig>,
    extra_goal_bins: Option<Vec<ExtraGoalBinShape>>,
}

/// Strict shape of `[[extra_goal_bins]]` (key and position of a bad field).
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
#[allow(dead_code)]
struct ExtraGoalBinShape {
    bin: Option<BinConfig>,
    camera: Option<CameraConfig>,
}

/// Overlay the TOML value `given` on `base`: tables merge key by key (at
/// every depth), anything else replaces.
fn merge_toml(base: &mut toml::Value, given: toml::Value) {
    match (base, given) {
        (toml::Value::Table(b), toml::Value::Table(g)) => {
            for (k, v) in g {
                match b.get_mut(&k) {
                    Some(slot) => merge_toml(slot, v),
                    None => {
                        b.insert(k, v);
                    }
                }
            }
        }
        (slot, v) => *slot = v,
    }
}

/// Deserialize the section `section` as the fields given over `default`, the
/// section's own default: a field the input omits (at any depth) keeps its
/// value in `default`. Unknown fields are still rejected (the merged table
/// is deserialized strictly).
fn over_default<'de, D, T>(d: D, section: &str, default: T) -> Result<T, D::Error>
where
    D: Deserializer<'de>,
    T: Serialize + DeserializeOwned,
{
    let given = toml::Value::deserialize(d)?;
    merged_over(section, default, Some(given))
}

/// `given` (if any) overlaid on `default` ([`merge_toml`]) and read back
/// strictly; an error names the section.
fn merged_over<T, E>(section: &str, default: T, given: Option<toml::Value>) -> Result<T, E>
where
    T: Serialize + DeserializeOwned,
    E: serde::de::Error,
{
    let mut merged = toml::Value::try_from(default).map_err(E::custom)?;
    if let Some(g) = given {
        merge_toml(&mut merged, g);
    }
    merged
        .try_into()
        .map_err(|e: toml::de::Error| E::custom(format!("in [{section}]: {}", e.message())))
}

fn robot_over_default<'de, D: Deserializer<'de>>(d: D) -> Result<RobotConfig, D::Error> {
    over_default(d, "robot", RobotConfig::default())
}

fn init_bin_over_default<'de, D: Deserializer<'de>>(d: D) -> Result<BinConfig, D::Error> {
    over_default(d, "init_bin", BinConfig::paper_init())
}

fn goal_bin_over_default<'de, D: Deserializer<'de>>(d: D) -> Result<BinConfig, D::Error> {
    over_default(d, "goal_bin", BinConfig::paper_goal())
}

fn init_camera_over_default<'de, D: Deserializer<'de>>(d: D) -> Result<CameraConfig, D::Error> {
    let c = CameraConfig::above(BinConfig::paper_init().pose.xyz_m);
    over_default(d, "init_camera", c)
}

fn goal_camera_over_default<'de, D: Deserializer<'de>>(d: D) -> Result<CameraConfig, D::Error> {
    let c = CameraConfig::above(BinConfig::paper_goal().pose.xyz_m);
    over_default(d, "goal_camera", c)
}

fn check_range(field: &str, v: f64, lo: f64, hi: f64) -> TpResult<()> {
    if v.is_finite() && v >= lo && v <= hi {
        Ok(())
    } else {
        Err(TpError::config(field, v, format!("[{lo}, {hi}]")))
    }
}

fn check_positive(field: &str, v: f64, hi: f64) -> TpResult<()> {
    if v.is_finite() && v > 0.0 && v <= hi {
        Ok(())
    } else {
        Err(TpError::config(field, v, format!("(0, {hi}]")))
    }
}

fn check_finite3(field: &str, v: [f64; 3], bound: f64) -> TpResult<()> {
    for (i, x) in v.iter().enumerate() {
        check_range(&format!("{field}[{i}]"), *x, -bound, bound)?;
    }
    Ok(())
}

/// Most goal bins after B_goal (`extra_goal_bins`).
pub const MAX_EXTRA_GOAL_BINS: usize = 8;

/// The outer footprints of two bins (sections `na`, `nb`) (inner size plus a wall
/// thickness on each side, turned by the bin's yaw) must not intersect
/// (touching is allowed). Separating-axis test on the four edge
/// directions; the error gives the axis of least overlap and the centre
/// distance along it that would separate the bins.
fn check_bins_apart(na: &str, ba: &BinConfig, nb: &str, bb: &BinConfig) -> TpResult<()> {
    struct Rect {
        c: Vector2<f64>,
        axes: [Vector2<f64>; 2],
        half: [f64; 2],
    }
    let rect = |b: &BinConfig| {
        let yaw = b.pose.rpy_rad[2];
        let (s, c) = yaw.sin_cos();
        Rect {
            c: Vector2::new(b.pose.xyz_m[0], b.pose.xyz_m[1]),
            axes: [Vector2::new(c, s), Vector2::new(-s, c)],
            half: [
                0.5 * b.inner_size_m[0] + b.wall_thickness_m,
                0.5 * b.inner_size_m[1] + b.wall_thickness_m,
            ],
        }
    };
    let (a, b) = (rect(ba), rect(bb));
    let radius = |r: &Rect, n: &Vector2<f64>| {
        r.half[0] * r.axes[0].dot(n).abs() + r.half[1] * r.axes[1].dot(n).abs()
    };
    let d = b.c - a.c;
    // (overlap, needed centre distance, current distance, axis name)
    let mut least: Option<(f64, f64, f64, String)> = None;
    for (k, n) in a.axes.iter().chain(b.axes.iter()).enumerate() {
        let need = radius(&a, n) + radius(&b, n);
        let dist = d.dot(n).abs();
        let overlap = need - dist;
        if overlap <= 1e-12 {
            return Ok(());
        }
        if least.as_ref().is_none_or(|l| overlap < l.0) {
            let name = format!(
                "{}'s {} axis",
                if k < 2 { na } else { nb },
                ["x", "y"][k % 2]
            );
            least = Some((overlap, need, dist, name));
        }
    }
    let (overlap, need, dist, axis) = least.expect("four axes were tested");
    Err(TpError::config(
        format!("{na}.pose.xyz_m, {nb}.pose.xyz_m"),
        format!(
            "bin centres {:?} and {:?} whose outer footprints (inner_size_m + 2 * \
             wall_thickness_m) overlap by {overlap:.4} m along {axis}",
            ba.pose.xyz_m, bb.pose.xyz_m
        ),
        format!(
            "bins that do not intersect: centres at least {need:.4} m apart along {axis} \
             (now {dist:.4} m), or smaller inner_size_m"
        ),
    ))
}

impl CellConfig {
    /// Parse TOML (unknown fields rejected, missing fields take their
    /// defaults) and validate.
    pub fn from_toml_str(s: &str) -> TpResult<Self> {
        // Malformed and unknown fields first, reported with their key and
        // position (the merge over each section's defaults loses both).
        toml::from_str::<CellShape>(s).map_err(|e| TpError::toml(s, &e))?;
        let cfg: CellConfig = toml::from_str(s).map_err(|e| TpError::toml(s, &e))?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Read and validate a TOML file.
    pub fn from_file(path: impl AsRef<std::path::Path>) -> TpResult<Self> {
        let s = std::fs::read_to_string(path.as_ref())
            .map_err(|e| TpError::Io(format!("{}: {e}", path.as_ref().display())))?;
        Self::from_toml_str(&s)
    }

    /// Serialize to TOML.
    pub fn to_toml_string(&self) -> String {
        toml::to_string_pretty(self).expect("config serializes")
    }

    /// Number of goal bins: B_goal and the `extra_goal_bins`.
    pub fn num_goal_bins(&self) -> usize {
        1 + self.extra_goal_bins.len()
    }

    /// Goal bin `k` (0: `goal_bin`, k >= 1: `extra_goal_bins[k - 1]`).
    pub fn goal_bin_at(&self, k: usize) -> Option<&BinConfig> {
        match k {
            0 => Some(&self.goal_bin),
            _ => self.extra_goal_bins.get(k - 1).map(|e| &e.bin),
        }
    }

    /// The camera above goal bin `k`.
    pub fn goal_camera_at(&self, k: usize) -> Option<&CameraConfig> {
        match k {
            0 => Some(&self.goal_camera),
            _ => self.extra_goal_bins.get(k - 1).map(|e| &e.camera),
        }
    }

    /// The TOML section of goal bin `k` (`goal_bin`, `extra_goal_bins[0].bin`, ...).
    pub fn goal_bin_section(k: usize) -> String {
        match k {
            0 => "goal_bin".into(),
            _ => format!("extra_goal_bins[{}].bin", k - 1),
        }
    }

    /// Every bin with its TOML section: B_init, B_goal, the extra goal bins.
    fn named_bins(&self) -> Vec<(String, &BinConfig)> {
        let mut v = vec![
            ("init_bin".to_string(), &self.init_bin),
            ("goal_bin".to_string(), &self.goal_bin),
        ];
        for (i, e) in self.extra_goal_bins.iter().enumerate() {
            v.push((Self::goal_bin_section(i + 1), &e.bin));
        }
        v
    }

    /// Every camera with its TOML section, in the order of [`Self::named_bins`].
    fn named_cameras(&self) -> Vec<(String, &CameraConfig)> {
        let mut v = vec![
            ("init_camera".to_string(), &self.init_camera),
            ("goal_camera".to_string(), &self.goal_camera),
        ];
        for (i, e) in self.extra_goal_bins.iter().enumerate() {
            v.push((format!("extra_goal_bins[{i}].camera"), &e.camera));
        }
        v
    }

    /// The catalog entry named `name`.
    pub fn object(&self, name: &str) -> TpResult<&ObjectConfig> {
        self.objects.iter().find(|o| o.name == name).ok_or_else(|| {
            let names: Vec<&str> = self.objects.iter().map(|o| o.name.as_str()).collect();
            TpError::NotFound(format!("object `{name}` not in catalog {names:?}"))
        })
    }

    /// Check every field; the error names the field and the allowed range.
    pub fn validate(&self) -> TpResult<()> {
        check_finite3("robot.base_pose.xyz_m", self.robot.base_pose.xyz_m, 10.0)?;
        check_finite3("robot.base_pose.rpy_rad", self.robot.base_pose.rpy_rad, 7.0)?;
        check_finite3("robot.home_xyz_m", self.robot.home_xyz_m, 10.0)?;
        check_range("robot.reach_min_m", self.robot.reach_min_m, 0.0, 2.0)?;
        check_range(
            "robot.reach_max_m",
            self.robot.reach_max_m,
            self.robot.reach_min_m,
            2.0,
        )?;
        let t = &self.tool;
        check_positive("tool.max_speed_mps", t.max_speed_mps, 2.0)?;
        check_positive("tool.max_accel_mps2", t.max_accel_mps2, 20.0)?;
        check_positive("tool.max_yaw_rate_radps", t.max_yaw_rate_radps, 10.0)?;
        check_positive("tool.cup_radius_m", t.cup_radius_m, 0.05)?;
        check_positive("tool.body_radius_m", t.body_radius_m, 0.1)?;
        check_positive("tool.body_length_m", t.body_length_m, 1.0)?;
        check_positive("tool.cup_linear_travel_m", t.cup_linear_travel_m, 0.05)?;
        check_positive("tool.cup_angular_travel_rad", t.cup_angular_travel_rad, 1.5)?;
        check_positive(
            "tool.cup_linear_stiffness_npm",
            t.cup_linear_stiffness_npm,
            1e6,
        )?;
        check_positive(
            "tool.cup_angular_stiffness_nmprad",
            t.cup_angular_stiffness_nmprad,
            1e4,
        )?;
        check_range(
            "tool.cup_linear_damping_nspm",
            t.cup_linear_damping_nspm,
            0.0,
            1e5,
        )?;
        check_range(
            "tool.cup_angular_damping_nmsprad",
            t.cup_angular_damping_nmsprad,
            0.0,
            1e3,
        )?;
        check_positive("tool.holding_force_n", t.holding_force_n, 1e4)?;
        check_range("tool.detach_filter_s", t.detach_filter_s, 0.0, 1.0)?;
        check_positive("tool.align_tolerance_rad", t.align_tolerance_rad, 1.0)?;
        check_positive("tool.contact_tolerance_m", t.contact_tolerance_m, 0.05)?;
        check_positive("tool.damage_force_n", t.damage_force_n, 1e5)?;
        for (name, b) in self.named_bins() {
            check_positive(&format!("{name}.inner_size_m[0]"), b.inner_size_m[0], 5.0)?;
            check_positive(&format!("{name}.inner_size_m[1]"), b.inner_size_m[1], 5.0)?;
            check_positive(&format!("{name}.wall_height_m"), b.wall_height_m, 2.0)?;
            check_range(
                &format!("{name}.wall_thickness_m"),
                b.wall_thickness_m,
                0.001,
                0.2,
            )?;
            check_finite3(&format!("{name}.pose.xyz_m"), b.pose.xyz_m, 10.0)?;
            check_finite3(&format!("{name}.pose.rpy_rad"), b.pose.rpy_rad, 7.0)?;
            if b.pose.rpy_rad[0] != 0.0 || b.pose.rpy_rad[1] != 0.0 {
                return Err(TpError::config(
                    format!("{name}.pose.rpy_rad"),
                    format!("{:?}", b.pose.rpy_rad),
                    "roll = pitch = 0 (bins stand level; yaw is free)",
                ));
            }
            check_positive(
                &format!("{name}.wall_stiffness_npm"),
                b.wall_stiffness_npm,
                1e8,
            )?;
            check_range(
                &format!("{name}.wall_damping_nspm"),
                b.wall_damping_nspm,
                0.0,
                1e6,
            )?;
            check_positive(&format!("{name}.wall_mass_kg"), b.wall_mass_kg, 100.0)?;
            check_range(&format!("{name}.friction"), b.friction, 0.0, 2.0)?;
        }
        if self.objects.is_empty() {
            return Err(TpError::config("objects", "[]", "at least one object"));
        }
        for (i, o) in self.objects.iter().enumerate() {
            if o.name.is_empty() {
                return Err(TpError::config(
                    format!("objects[{i}].name"),
                    "\"\"",
                    "a non-empty name",
                ));
            }
            if self.objects[..i].iter().any(|p| p.name == o.name) {
                return Err(TpError::config(
                    format!("objects[{i}].name"),
                    &o.name,
                    "a name not used before",
                ));
            }
            for k in 0..3 {
                check_range(
                    &format!("objects[{i}].size_m[{k}]"),
                    o.size_m[k],
                    0.005,
                    1.0,
                )?;
            }
            check_range(&format!("objects[{i}].mass_kg"), o.mass_kg, 0.001, 50.0)?;
            check_range(&format!("objects[{i}].friction"), o.friction, 0.0, 2.0)?;
        }
        for (name, c) in self.named_cameras() {
            check_finite3(&format!("{name}.eye_m"), c.eye_m, 10.0)?;
            check_finite3(&format!("{name}.look_at_m"), c.look_at_m, 10.0)?;
            check_finite3(&format!("{name}.up"), c.up, 10.0)?;
            let d = [
                c.look_at_m[0] - c.eye_m[0],
                c.look_at_m[1] - c.eye_m[1],
                c.look_at_m[2] - c.eye_m[2],
            ];
            let dn = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
            let un = (c.up[0] * c.up[0] + c.up[1] * c.up[1] + c.up[2] * c.up[2]).sqrt();
            let cross = [
                d[1] * c.up[2] - d[2] * c.up[1],
                d[2] * c.up[0] - d[0] * c.up[2],
                d[0] * c.up[1] - d[1] * c.up[0],
            ];
            let cn = (cross[0] * cross[0] + cross[1] * cross[1] + cross[2] * cross[2]).sqrt();
            if dn < 1e-6 || un < 1e-9 || cn < 1e-6 * dn * un {
                return Err(TpError::config(
                    format!("{name}.up"),
                    format!("{:?}", c.up),
                    "a non-zero vector not parallel to look_at_m - eye_m (which must differ)",
                ));
            }
            if !(1..=4096).contains(&c.width) {
                return Err(TpError::config(
                    format!("{name}.width"),
                    c.width,
                    "[1, 4096]",
                ));
            }
            if !(1..=4096).contains(&c.height) {
                return Err(TpError::config(
                    format!("{name}.height"),
                    c.height,
                    "[1, 4096]",
                ));
            }
            check_positive(&format!("{name}.fx"), c.fx, 1e5)?;
            check_positive(&format!("{name}.fy"), c.fy, 1e5)?;
            check_range(&format!("{name}.cx"), c.cx, -0.5, c.width as f64 - 0.5)?;
            check_range(&format!("{name}.cy"), c.cy, -0.5, c.height as f64 - 0.5)?;
            check_range(&format!("{name}.min_range_m"), c.min_range_m, 0.0, 10.0)?;
            check_range(
                &format!("{name}.max_range_m"),
                c.max_range_m,
                c.min_range_m,
                20.0,
            )?;
            check_range(&format!("{name}.depth_unit_m"), c.depth_unit_m, 0.0, 0.01)?;
            let n = &c.noise;
            check_range(
                &format!("{name}.noise.axial_sigma_m_at_1m"),
                n.axial_sigma_m_at_1m,
                0.0,
                0.1,
            )?;
            check_range(
                &format!("{name}.noise.axial_sigma_floor_m"),
                n.axial_sigma_floor_m,
                0.0,
                0.1,
            )?;
            check_range(
                &format!("{name}.noise.grazing_dropout_rad"),
                n.grazing_dropout_rad,
                0.0,
                std::f64::consts::FRAC_PI_2,
            )?;
            check_range(
                &format!("{name}.noise.edge_jump_m"),
                n.edge_jump_m,
                0.0,
                1.0,
            )?;
            check_range(
                &format!("{name}.noise.edge_dropout_prob"),
                n.edge_dropout_prob,
                0.0,
                1.0,
            )?;
        }
        if self.extra_goal_bins.len() > MAX_EXTRA_GOAL_BINS {
            return Err(TpError::config(
                "extra_goal_bins",
                format!("{} entries", self.extra_goal_bins.len()),
                format!("at most {MAX_EXTRA_GOAL_BINS}"),
            ));
        }
        let bins = self.named_bins();
        for (i, (na, a)) in bins.iter().enumerate() {
            for (nb, b) in &bins[i + 1..] {
                check_bins_apart(na, a, nb, b)?;
            }
        }
        for ((cn, c), (bn, b)) in self.named_cameras().into_iter().zip(bins) {
            self.check_camera_sees_bin(&cn, c, &bn, b)?;
        }
        let p = &self.physics;
        check_range("physics.dt_s", p.dt_s, 1e-5, 0.05)?;
        if !(1..=100).contains(&p.solver_iterations) {
            return Err(TpError::config(
                "physics.solver_iterations",
                p.solver_iterations,
                "[1, 100]",
            ));
        }
        check_range("physics.gravity_z_mps2", p.gravity_z_mps2, -50.0, 0.0)?;
        check_positive("physics.rest_speed_mps", p.rest_speed_mps, 1.0)?;
        check_positive("physics.max_settle_s", p.max_settle_s, 600.0)?;
        Ok(())
    }

    /// The camera `cam` (TOML section `cam_name`) must see the interior
    /// centre of its bin `bin` (section `bin_name`): the point half the wall
    /// height above the floor centre is in front of the camera, projects
    /// inside the image and lies within `[min_range_m, max_range_m]`.
    fn check_camera_sees_bin(
        &self,
        cam_name: &str,
        cam: &CameraConfig,
        bin_name: &str,
        bin: &BinConfig,
    ) -> TpResult<()> {
        let camera = crate::camera::DepthCamera::new(cam)?;
        let centre = bin.pose.pose() * Point3::new(0.0, 0.0, 0.5 * bin.wall_height_m);
        let c = [centre.x, centre.y, centre.z];
        let field = format!("{cam_name}.eye_m, {cam_name}.look_at_m, {bin_name}.pose.xyz_m");
        let (w, h) = (cam.width as f64, cam.height as f64);
        let got = match camera.project(&centre) {
            None => format!("the {bin_name} interior centre {c:.3?} is behind the camera"),
            Some((u, v, _)) if !(-0.5..=w - 0.5).contains(&u) || !(-0.5..=h - 0.5).contains(&v) => {
                format!(
                    "the {bin_name} interior centre {c:.3?} projects to pixel ({u:.1}, {v:.1}), \
                     outside the {}x{} image",
                    cam.width, cam.height
                )
            }
            Some((_, _, z)) if z < cam.min_range_m || z > cam.max_range_m => format!(
                "the {bin_name} interior centre {c:.3?} is at depth {z:.3} m, outside \
                 {cam_name}'s range"
            ),
            Some(_) => return Ok(()),
        };
        Err(TpError::config(
            field,
            got,
            format!(
                "a camera that sees its bin: the interior centre in front of it, at a pixel in \
                 [-0.5, {}] x [-0.5, {}], at a depth in [{}, {}] m (min_range_m, max_range_m)",
                w - 0.5,
                h - 0.5,
                cam.min_range_m,
                cam.max_range_m
            ),
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shipped_file_equals_default() {
        let shipped = CellConfig::from_toml_str(DEFAULT_CELL_TOML).unwrap();
        assert_eq!(shipped, CellConfig::default());
    }

    /// `config/cell-fast.toml` is the default cell with both cameras in the
    /// SR300's 320x240 mode (same field of view) and nothing else changed.
    #[test]
    fn fast_cell_is_the_default_at_half_resolution() {
        let fast = CellConfig::from_toml_str(FAST_CELL_TOML).unwrap();
        let mut want = CellConfig::default();
        for cam in [&mut want.init_camera, &mut want.goal_camera] {
            cam.width /= 2;
            cam.height /= 2;
            cam.fx /= 2.0;
            cam.fy /= 2.0;
            // pixel-centre convention: cx = (width - 1) / 2
            cam.cx = (cam.cx + 0.5) / 2.0 - 0.5;
            cam.cy = (cam.cy + 0.5) / 2.0 - 0.5;
        }
        assert_eq!(fast, want);
    }

    #[test]
    fn roundtrip_toml() {
        let c = CellConfig::default();
        let back = CellConfig::from_toml_str(&c.to_toml_string()).unwrap();
        assert_eq!(back, c);
    }

    #[test]
    fn unknown_field_rejected() {
        let e = CellConfig::from_toml_str("[physics]\ndt = 0.01\n").unwrap_err();
        assert!(
            matches!(e, TpError::Parse(ref m) if m.contains("dt")),
            "{e}"
        );
    }

    #[test]
    fn the_seal_rule_parses_by_name_and_a_wrong_name_lists_the_choices() {
        let c = CellConfig::from_toml_str("[tool]\nseal_load = \"tension_and_shear\"\n").unwrap();
        assert_eq!(c.tool.seal_load, SealLoad::TensionAndShear);
        // the rest of [tool] keeps its defaults
        assert_eq!(
            c.tool.holding_force_n,
            ToolConfig::default().holding_force_n
        );
        assert_eq!(CellConfig::default().tool.seal_load, SealLoad::Total);
        let e = CellConfig::from_toml_str("[tool]\nseal_load = \"pull\"\n").unwrap_err();
        let msg = e.to_string();
        assert!(
            msg.contains("seal_load") && msg.contains("total") && msg.contains("tension_and_shear"),
            "{msg}"
        );
    }

    #[test]
    fn out_of_range_names_field_and_range() {
        let e = CellConfig::from_toml_str("[goal_bin]\nwall_height_m = -0.1\n").unwrap_err();
        let msg = e.to_string();
        assert!(msg.contains("goal_bin.wall_height_m"), "{msg}");
        assert!(msg.contains("(0, 2]"), "{msg}");
        let e = CellConfig::from_toml_str("[physics]\nsolver_iterations = 0\n").unwrap_err();
        assert!(e.to_string().contains("physics.solver_iterations"));
        let e = CellConfig::from_toml_str("[init_camera]\nfx = nan\n").unwrap_err();
        assert!(e.to_string().contains("init_camera.fx"), "{e}");
    }

    #[test]
    fn camera_up_parallel_rejected() {
        let e = CellConfig::from_toml_str(
            "[goal_camera]\neye_m=[0,0,1]\nlook_at_m=[0,0,0]\nup=[0,0,1]\n",
        )
        .unwrap_err();
        assert!(e.to_string().contains("goal_camera.up"), "{e}");
    }

    #[test]
    fn duplicate_object_names_rejected() {
        let s = "[[objects]]\nname='a'\nsize_m=[0.1,0.1,0.1]\nmass_kg=0.1\n[[objects]]\nname='a'\nsize_m=[0.1,0.1,0.1]\nmass_kg=0.1\n";
        let e = CellConfig::from_toml_str(s).unwrap_err();
        assert!(e.to_string().contains("objects[1].name"), "{e}");
    }
}
