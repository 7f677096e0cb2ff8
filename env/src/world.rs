//! The simulated packing cell on rapier3d (Sec. III, V): the floor (the plane
//! z = 0, shared by both bins), two bins whose walls yield by millimetres
//! under pushes, dynamic cuboid products, and a kinematic suction tool with a
//! compliant cup.
//!
//! Modelling choices (and why):
//! - **Compliant walls** (Sec. IV-C, Alg. 3 pushes into them): each wall is a
//!   dynamic body joined to the fixed floor body by a prismatic joint along
//!   the wall's outward normal whose motor is a force-based spring
//!   (`F = -k x - c v`, stiffness/damping from [`BinConfig`]). Rapier solves
//!   the motor implicitly, so any stiffness up to the validated 1e8 N/m is
//!   stable at dt = 1/240 s (an explicit spring force of 2000 N/m on a
//!   0.2 kg wall would already use 40 % of the explicit stability margin).
//!   The other five DoFs are locked. Walls do not touch the floor or each
//!   other (collision groups), so floor friction does not stiffen them.
//! - **Compliant cup** (the authors' 6-DoF spring, ±5 mm / ±0.5 rad): a
//!   rapier generic joint between the kinematic tool and the held object,
//!   with all six DoFs free, a force-based spring motor on each (config
//!   stiffness/damping, implicit and stable) and a limit of
//!   ±`cup_linear_travel_m` / ±`cup_angular_travel_rad` on each (the travel
//!   stops). The cup load is the force the joint transmits: motor + limit
//!   impulses of the last solver substep divided by the substep length; the
//!   object detaches when that load, low-pass filtered with the time
//!   constant `detach_filter_s`, exceeds `holding_force_n` (a seal fails
//!   under a sustained pull; the travel stop's one-tick impulses, measured
//!   at 9-13 N while carrying an off-centre pick at 0.25 m/s, do not break
//!   it). With `tool.seal_load = "tension_and_shear"` the axial part of the
//!   load counts only as a pull ([`SimWorld::seal_load_n`]).
//! - **Tool** as a finger: the kinematic tool body carries a box collider
//!   (what the renderer draws is what collides), so TOPPLE and the fine
//!   correction push objects with it.
//! - **Units**: rapier runs in f32; its `length_unit` is set to 0.1 (the
//!   objects are decimetre-sized), which scales its slop, prediction
//!   distance and contact-recycling distance down to the millimetre scale of
//!   tight packing.

use crate::config::{BinConfig, CellConfig, SealLoad};
use crate::error::{TpError, TpResult};
use crate::geom::{BoxKind, Pose, SceneBox, MASK_BIN, MASK_TOOL};
use crate::tool::{pick_check, MotionLimits, PickTolerances, ToolCommand, ToolMotion};
use nalgebra::{Quaternion, Translation3, UnitQuaternion, Vector3};
use rapier3d::prelude as rp;
use std::sync::Mutex;

pub use crate::tool::PickRefusal;

/// Which bin.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum BinId {
    /// The source bin B_init (random pile).
    Init,
    /// The target bin B_goal (grid arrangement): goal bin 0.
    Goal,
    /// Goal bin `i + 1`, `extra_goal_bins[i]` of the cell.
    ExtraGoal(usize),
}

impl BinId {
    /// Goal bin `k` (0: [`BinId::Goal`], k >= 1: [`BinId::ExtraGoal`]`(k - 1)`).
    pub fn goal(k: usize) -> Self {
        match k {
            0 => Self::Goal,
            _ => Self::ExtraGoal(k - 1),
        }
    }
}

/// What an object of the world is (from the catalog).
#[derive(Debug, Clone, PartialEq)]
pub struct ObjectInfo {
    /// Catalog name.
    pub catalog: String,
    /// Full extents along the object's own axes (m).
    pub size_m: Vector3<f64>,
    /// Mass (kg).
    pub mass_kg: f64,
}

/// Something that happened during a step.
#[derive(Debug, Clone, PartialEq)]
pub enum SimEvent {
    /// The cup attached to an object.
    Attached {
        /// Object index.
        object: usize,
        /// Simulation time (s).
        t_s: f64,
    },
    /// The suction was switched off while holding an object.
    Released {
        /// Object index.
        object: usize,
        /// Simulation time (s).
        t_s: f64,
    },
    /// The load on the cup exceeded the holding force: the object fell off.
    Detached {
        /// Object index.
        object: usize,
        /// The load at detachment (N).
        load_n: f64,
        /// Simulation time (s).
        t_s: f64,
    },
    /// A contact force above `tool.damage_force_n` started (reported once
    /// when a pair's force rises above the threshold).
    PossibleDamage {
        /// The object involved (the first of the pair if both are objects);
        /// None for a tool-wall contact.
        object: Option<usize>,
        /// Total contact force of the pair (N, sum of point magnitudes).
        force_n: f64,
        /// Simulation time (s).
        t_s: f64,
    },
}

/// Which parts of the cell a world is built with. The default is the full
/// paper cell; benchmarks (the soap-bin scene) use one bin and static walls.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WorldLayout {
    /// Build B_init's walls.
    pub init_bin: bool,
    /// Build B_goal's walls.
    pub goal_bin: bool,
    /// Walls are fixed bodies instead of springs (infinitely stiff).
    pub static_walls: bool,
}

impl Default for WorldLayout {
    fn default() -> Self {
        Self {
            init_bin: true,
            goal_bin: true,
            static_walls: false,
        }
    }
}

/// Contact statistics of the current state (for benchmarks and tests).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContactStats {
    /// Number of active solver contact points.
    pub contact_points: usize,
    /// Largest penetration depth among them (m, >= 0).
    pub max_penetration_m: f64,
}

// Collision groups.
const G_GROUND: rp::Group = rp::Group::GROUP_1;
const G_WALL: rp::Group = rp::Group::GROUP_2;
const G_OBJECT: rp::Group = rp::Group::GROUP_3;
const G_TOOL: rp::Group = rp::Group::GROUP_4;
const G_PUSHER: rp::Group = rp::Group::GROUP_5;

// Collider user_data tags (high bits) + index (low 32 bits).
const TAG_OBJECT: u128 = 1 << 64;
const TAG_WALL: u128 = 2 << 64;
const TAG_TOOL: u128 = 3 << 64;
const TAG_PUSHER: u128 = 4 << 64;
const TAG_GROUND: u128 = 5 << 64;

/// Consecutive ticks below the rest speed for [`SimWorld::settle`].
const REST_TICKS: u64 = 12;

fn groups(member: rp::Group, filter: rp::Group) -> rp::InteractionGroups {
    rp::InteractionGroups::new(member, filter, rp::InteractionTestMode::And)
}

fn v_rp(v: &Vector3<f64>) -> rp::Vector {
    rp::Vector::new(v.x as f32, v.y as f32, v.z as f32)
}

fn v_na(v: rp::Vector) -> Vector3<f64> {
    Vector3::new(v.x as f64, v.y as f64, v.z as f64)
}

fn pose_rp(p: &Pose) -> rp::Pose {
    let q = p.rotation.quaternion();
    rp::Pose::from_parts(
        v_rp(&p.translation.vector),
        rp::Rotation::from_xyzw(q.i as f32, q.j as f32, q.k as f32, q.w as f32).normalize(),
    )
}

fn pose_na(p: &rp::Pose) -> Pose {
    let q = p.rotation;
    Pose::from_parts(
        Translation3::from(v_na(p.translation)),
        UnitQuaternion::new_normalize(Quaternion::new(
            q.w as f64, q.x as f64, q.y as f64, q.z as f64,
        )),
    )
}

fn finite_pose(p: &Pose) -> bool {
    p.translation.vector.iter().all(|x| x.is_finite())
        && p.rotation.quaternion().coords.iter().all(|x| x.is_finite())
}

/// Solver workspace: carries no simulation state (rapier documents the
/// pipeline and the CCD solver as workspace, left out of its snapshots), so
/// a clone is a fresh one.
struct Workspace {
    pipeline: rp::PhysicsPipeline,
    ccd: rp::CCDSolver,
}

impl Clone for Workspace {
    fn clone(&self) -> Self {
        Self::default()
    }
}

impl Default for Workspace {
    fn default() -> Self {
        Self {
            pipeline: rp::PhysicsPipeline::new(),
            ccd: rp::CCDSolver::new(),
        }
    }
}

#[derive(Debug, Clone)]
struct Wall {
    bin: BinId,
    body: rp::RigidBodyHandle,
    /// Rest pose of the wall centre; its x axis is the outward normal.
    rest: Pose,
    half: Vector3<f64>,
}

#[derive(Debug, Clone)]
struct Object {
    info: ObjectInfo,
    body: rp::RigidBodyHandle,
    half: Vector3<f64>,
}

#[derive(Debug, Clone)]
struct Pusher {
    body: rp::RigidBodyHandle,
    half: Vector3<f64>,
    pose: Pose,
    vel: Vector3<f64>,
}

#[derive(Debug, Clone)]
struct Grip {
    object: usize,
    joint: rp::ImpulseJointHandle,
    /// The cup frame on the object (object local): where the tool frame sits
    /// at zero cup deflection.
    frame_local: Pose,
    /// The cup load low-pass filtered over `tool.detach_filter_s` (N).
    load_filtered_n: f64,
}

#[derive(Debug, Clone)]
struct Tool {
    body: rp::RigidBodyHandle,
    half: Vector3<f64>,
    motion: ToolMotion,
    limits: MotionLimits,
    suction: bool,
    grip: Option<Grip>,
}

/// Collects contact-force events during one step (rapier calls the handler
/// through `&self`, hence the mutex; it is uncontended: one world steps on
/// one thread).
#[derive(Default)]
struct ForceEvents(Mutex<Vec<ForceRecord>>);

/// (tag1, tag2, collider index 1, collider index 2, total force).
type ForceRecord = (u128, u128, u32, u32, f32);

impl rp::EventHandler for ForceEvents {
    fn handle_collision_event(
        &self,
        _bodies: &rp::RigidBodySet,
        _colliders: &rp::ColliderSet,
        _event: rp::CollisionEvent,
        _contact_pair: Option<&rp::ContactPair>,
    ) {
    }

    fn handle_contact_force_event(
        &self,
        _dt: rp::Real,
        _bodies: &rp::RigidBodySet,
        colliders: &rp::ColliderSet,
        pair: &rp::ContactPair,
        total_force_magnitude: rp::Real,
    ) {
        let tag = |h: rp::ColliderHandle| colliders.get(h).map(|c| c.user_data).unwrap_or(0);
        let (a, b) = (tag(pair.collider1), tag(pair.collider2));
        let (ia, ib) = (
            pair.collider1.0.into_raw_parts().0,
            pair.collider2.0.into_raw_parts().0,
        );
        if let Ok(mut v) = self.0.lock() {
            v.push((a, b, ia, ib, total_force_magnitude));
        }
    }

    fn handle_soft_body_tear_event(
        &self,
        _soft_bodies: &rp::SoftBodySet,
        _event: &rp::SoftBodyTearEvent,
    ) {
    }
}

/// A bit-identical copy of a world's whole simulation state.
#[derive(Clone)]
pub struct WorldSnapshot(Box<SimWorld>);

impl WorldSnapshot {
    /// The simulation time of the snapshot (s).
    pub fn time_s(&self) -> f64 {
        self.0.time_s()
    }
}

/// The simulated packing cell. See the module docs for the model.
#[derive(Clone)]
pub struct SimWorld {
    cfg: CellConfig,
    layout: WorldLayout,
    params: rp::IntegrationParameters,
    gravity: rp::Vector,
    islands: rp::IslandManager,
    broad_phase: rp::DefaultBroadPhase,
    narrow_phase: rp::NarrowPhase,
    bodies: rp::RigidBodySet,
    colliders: rp::ColliderSet,
    joints: rp::ImpulseJointSet,
    multibody: rp::MultibodyJointSet,
    soft: rp::SoftBodySet,
    work: Workspace,
    ground: rp::RigidBodyHandle,
    walls: Vec<Wall>,
    objects: Vec<Object>,
    pushers: Vec<Pusher>,
    tool: Tool,
    events: Vec<SimEvent>,
    damage_pairs: Vec<(u32, u32)>,
    force_probe: Option<ForceProbe>,
    ticks: u64,
}

/// What a contact is between (for the force probe, [`SimWorld::enable_force_probe`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum ContactClass {
    /// The tool (cup body) and an object.
    ToolObject,
    /// Two objects.
    ObjectObject,
    /// An object and a bin wall.
    ObjectWall,
    /// An object and the floor.
    ObjectGround,
    /// A pusher (FINECORRECTION's pull tool) and an object.
    PusherObject,
    /// The tool and a wall or the floor.
    ToolStatic,
    /// Anything else.
    Other,
}

impl ContactClass {
    /// Every class, in order.
    pub const ALL: [ContactClass; 7] = [
        Self::ToolObject,
        Self::ObjectObject,
        Self::ObjectWall,
        Self::ObjectGround,
        Self::PusherObject,
        Self::ToolStatic,
        Self::Other,
    ];

    /// A snake_case name for reports.
    pub fn name(self) -> &'static str {
        match self {
            Self::ToolObject => "tool_object",
            Self::ObjectObject => "object_object",
            Self::ObjectWall => "object_wall",
            Self::ObjectGround => "object_ground",
            Self::PusherObject => "pusher_object",
            Self::ToolStatic => "tool_static",
            Self::Other => "other",
        }
    }

    fn of(a: u128, b: u128) -> Self {
        let kind = |t: u128| t & (0xffff_u128 << 64);
        let (ka, kb) = (kind(a), kind(b));
        let (lo, hi) = (ka.min(kb), ka.max(kb));
        match (lo, hi) {
            (TAG_OBJECT, TAG_OBJECT) => Self::ObjectObject,
            (TAG_OBJECT, TAG_WALL) => Self::ObjectWall,
            (TAG_OBJECT, TAG_TOOL) => Self::ToolObject,
            (TAG_OBJECT, TAG_PUSHER) => Self::PusherObject,
            (TAG_OBJECT, TAG_GROUND) => Self::ObjectGround,
            (TAG_WALL, TAG_TOOL) | (TAG_TOOL, TAG_GROUND) => Self::ToolStatic,
            _ => Self::Other,
        }
    }
}

/// One contact run seen by the force probe: a pair's total contact force
/// (N, sum of point magnitudes) stayed above `tool.damage_force_n` on every
/// tick from `start_s` to `end_s`; `peak_n` is its largest value.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ForcePeak {
    /// What the contact was between.
    pub class: ContactClass,
    /// The largest total force of the run (N).
    pub peak_n: f64,
    /// First tick of the run (simulation time, s).
    pub start_s: f64,
    /// Last tick of the run (simulation time, s).
    pub end_s: f64,
    /// An object of the pair was held by the cup at the peak.
    pub held: bool,
}

/// The force probe's state: the runs in progress (by collider pair) and the
/// finished ones.
#[derive(Debug, Clone, Default)]
struct ForceProbe {
    active: Vec<((u32, u32), ForcePeak)>,
    done: Vec<ForcePeak>,
}

impl SimWorld {
    /// The paper's cell from a (validated) configuration: floor, both bins
    /// with compliant walls, the tool at the robot's home position, no
    /// objects.
    pub fn new(cfg: &CellConfig) -> TpResult<Self> {
        Self::with_layout(cfg, WorldLayout::default())
    }

    /// A world with a chosen subset of the cell (see [`WorldLayout`]).
    pub fn with_layout(cfg: &CellConfig, layout: WorldLayout) -> TpResult<Self> {
        cfg.validate()?;
        let p = &cfg.physics;
        let params = rp::IntegrationParameters {
            dt: p.dt_s as f32,
            num_solver_iterations: p.solver_iterations,
            length_unit: 0.1,
            // Stiffer contacts than rapier's game defaults (30 Hz, 60 Hz
            // against fixed bodies): a body resting under gravity sinks
            // about g / (2 pi f)^2, i.e. 0.28 mm at 30 Hz but 0.07 mm at
            // 60 Hz and 0.017 mm at 120 Hz, well below the millimetre
            // tolerances of tight packing. Still far below the substep
            // rate (960 Hz at dt = 1/240 s and 4 substeps).
            contact_softness: rp::SpringCoefficients {
                natural_frequency: 60.0,
                damping_ratio: 10.0,
            },
            static_contact_softness: rp::SpringCoefficients {
                natural_frequency: 120.0,
                damping_ratio: 10.0,
            },
            ..Default::default()
        };
        let mut bodies = rp::RigidBodySet::new();
        let mut colliders = rp::ColliderSet::new();
        let mut joints = rp::ImpulseJointSet::new();
        // The floor: a fixed slab whose top face is z = 0.
        let ground = bodies
            .insert(rp::RigidBodyBuilder::fixed().translation(rp::Vector::new(0.0, 0.0, -0.5)));
        colliders.insert_with_parent(
            rp::ColliderBuilder::cuboid(50.0, 50.0, 0.5)
                .friction(cfg.goal_bin.friction as f32)
                .collision_groups(groups(G_GROUND, G_OBJECT | G_TOOL | G_PUSHER))
                .user_data(TAG_GROUND),
            ground,
            &mut bodies,
        );
        let mut walls = Vec::new();
        let mut bins = vec![
            (BinId::Init, &cfg.init_bin, layout.init_bin),
            (BinId::Goal, &cfg.goal_bin, layout.goal_bin),
        ];
        for (i, e) in cfg.extra_goal_bins.iter().enumerate() {
            bins.push((BinId::ExtraGoal(i), &e.bin, layout.goal_bin));
        }
        for (id, bin, on) in bins {
            if !on {
                continue;
            }
            for (rest, half) in wall_rest_poses(bin) {
                let k = walls.len() as u128;
                let body = if layout.static_walls {
                    bodies.insert(rp::RigidBodyBuilder::fixed().pose(pose_rp(&rest)))
                } else {
                    bodies.insert(
                        rp::RigidBodyBuilder::dynamic()
                            .pose(pose_rp(&rest))
                            .can_sleep(p.sleeping),
                    )
                };
                colliders.insert_with_parent(
                    rp::ColliderBuilder::cuboid(half.x as f32, half.y as f32, half.z as f32)
                        .mass(bin.wall_mass_kg as f32)
                        .friction(bin.friction as f32)
                        .restitution(0.0)
                        .collision_groups(groups(G_WALL, G_OBJECT | G_TOOL | G_PUSHER))
                        .user_data(TAG_WALL | k),
                    body,
                    &mut bodies,
                );
                if !layout.static_walls {
                    // Floor body is at (0, 0, -0.5): express the rest frame in it.
                    let ground_pose = Pose::translation(0.0, 0.0, -0.5);
                    let frame1 = ground_pose.inverse() * rest;
                    let joint = rp::GenericJointBuilder::new(
                        rp::JointAxesMask::LIN_Y
                            | rp::JointAxesMask::LIN_Z
                            | rp::JointAxesMask::ANG_X
                            | rp::JointAxesMask::ANG_Y
                            | rp::JointAxesMask::ANG_Z,
                    )
                    .local_frame1(pose_rp(&frame1))
                    .local_frame2(rp::Pose::IDENTITY)
                    .motor_model(rp::JointAxis::LinX, rp::MotorModel::ForceBased)
                    .motor_position(
                        rp::JointAxis::LinX,
                        0.0,
                        bin.wall_stiffness_npm as f32,
                        bin.wall_damping_nspm as f32,
                    )
                    .contacts_enabled(false)
                    .build();
                    joints.insert(ground, body, joint, true);
                }
                walls.push(Wall {
                    bin: id,
                    body,
                    rest,
                    half,
                });
            }
        }
        // The tool: kinematic, a box above the cup tip.
        let t = &cfg.tool;
        let home = Pose::translation(
            cfg.robot.home_xyz_m[0],
            cfg.robot.home_xyz_m[1],
            cfg.robot.home_xyz_m[2],
        );
        let tool_half = Vector3::new(t.body_radius_m, t.body_radius_m, t.body_length_m / 2.0);
        let tool_body = bodies.insert(
            rp::RigidBodyBuilder::kinematic_position_based()
                .pose(pose_rp(&home))
                .can_sleep(false),
        );
        colliders.insert_with_parent(
            rp::ColliderBuilder::cuboid(tool_half.x as f32, tool_half.y as f32, tool_half.z as f32)
                .translation(rp::Vector::new(0.0, 0.0, tool_half.z as f32))
                .friction(0.5)
                .collision_groups(groups(G_TOOL, G_GROUND | G_WALL | G_OBJECT))
                .active_events(rp::ActiveEvents::CONTACT_FORCE_EVENTS)
                .contact_force_event_threshold(t.damage_force_n as f32)
                .user_data(TAG_TOOL),
            tool_body,
            &mut bodies,
        );
        let limits = MotionLimits {
            max_speed_mps: t.max_speed_mps,
            max_accel_mps2: t.max_accel_mps2,
            max_ang_rate_radps: t.max_yaw_rate_radps,
            // Full angular rate is reached in 0.25 s.
            max_ang_accel_radps2: 4.0 * t.max_yaw_rate_radps,
        };
        let tool = Tool {
            body: tool_body,
            half: tool_half,
            motion: ToolMotion::at_rest(home, t.max_speed_mps),
            limits,
            suction: false,
            grip: None,
        };
        Ok(Self {
            cfg: cfg.clone(),
            layout,
            params,
            gravity: rp::Vector::new(0.0, 0.0, p.gravity_z_mps2 as f32),
            islands: rp::IslandManager::new(),
            broad_phase: rp::DefaultBroadPhase::default(),
            narrow_phase: rp::NarrowPhase::new(),
            bodies,
            colliders,
            joints,
            multibody: rp::MultibodyJointSet::new(),
            soft: rp::SoftBodySet::default(),
            work: Workspace::default(),
            ground,
            walls,
            objects: Vec::new(),
            pushers: Vec::new(),
            tool,
            events: Vec::new(),
            damage_pairs: Vec::new(),
            force_probe: None,
            ticks: 0,
        })
    }

    /// Start recording every contact run whose force exceeds
    /// `tool.damage_force_n` with its peak (a diagnostic for calibrating that
    /// threshold: lower it in the config to see the whole distribution; the
    /// threshold only filters reports, the dynamics do not depend on it).
    pub fn enable_force_probe(&mut self) {
        self.force_probe.get_or_insert_with(ForceProbe::default);
    }

    /// The contact runs the force probe saw end since the last call, and
    /// (with `flush`) those still in progress.
    pub fn take_force_peaks(&mut self, flush: bool) -> Vec<ForcePeak> {
        let Some(p) = &mut self.force_probe else {
            return Vec::new();
        };
        let mut out = std::mem::take(&mut p.done);
        if flush {
            out.extend(p.active.drain(..).map(|(_, r)| r));
        }
        out
    }

    /// The configuration the world was built from.
    pub fn config(&self) -> &CellConfig {
        &self.cfg
    }

    /// The layout the world was built with.
    pub fn layout(&self) -> WorldLayout {
        self.layout
    }

    /// Add a dynamic cuboid of catalog entry `catalog` at `pose` (solid-box
    /// inertia, catalog mass and friction, no restitution). Returns its index
    /// (its mask id is index + 1).
    pub fn add_object(&mut self, catalog: &str, pose: Pose) -> TpResult<usize> {
        let oc = self
            .cfg
            .objects
            .iter()
            .find(|o| o.name == catalog)
            .ok_or_else(|| TpError::NotFound(format!("catalog object `{catalog}`")))?
            .clone();
        if !finite_pose(&pose) {
            return Err(TpError::Command(format!(
                "object pose is not finite: {pose:?}"
            )));
        }
        let size = Vector3::new(oc.size_m[0], oc.size_m[1], oc.size_m[2]);
        let half = size / 2.0;
        let idx = self.objects.len();
        let body = self.bodies.insert(
            rp::RigidBodyBuilder::dynamic()
                .pose(pose_rp(&pose))
                .can_sleep(self.cfg.physics.sleeping),
        );
        self.colliders.insert_with_parent(
            rp::ColliderBuilder::cuboid(half.x as f32, half.y as f32, half.z as f32)
                .mass(oc.mass_kg as f32)
                .friction(oc.friction as f32)
                .restitution(0.0)
                .collision_groups(groups(
                    G_OBJECT,
                    G_GROUND | G_WALL | G_OBJECT | G_TOOL | G_PUSHER,
                ))
                .active_events(rp::ActiveEvents::CONTACT_FORCE_EVENTS)
                .contact_force_event_threshold(self.cfg.tool.damage_force_n as f32)
                .user_data(TAG_OBJECT | idx as u128),
            body,
            &mut self.bodies,
        );
        self.objects.push(Object {
            info: ObjectInfo {
                catalog: oc.name.clone(),
                size_m: size,
                mass_kg: oc.mass_kg,
            },
            body,
            half,
        });
        Ok(idx)
    }

    /// Move object `i` to `pose` at rest (a teleport: zero velocity, awake).
    /// For building scenarios only (e.g. dropping an object again that
    /// left the bin while the pile settled), never inside an episode.
    pub fn place_object(&mut self, i: usize, pose: Pose) -> TpResult<()> {
        if !finite_pose(&pose) {
            return Err(TpError::Command(format!(
                "object pose is not finite: {pose:?}"
            )));
        }
        let o = self
            .objects
            .get(i)
            .ok_or_else(|| TpError::NotFound(format!("object {i}")))?;
        let b = &mut self.bodies[o.body];
        b.set_position(pose_rp(&pose), true);
        b.set_linvel(v_rp(&Vector3::zeros()), true);
        b.set_angvel(v_rp(&Vector3::zeros()), true);
        Ok(())
    }

    /// Add a kinematic box (a pusher finger, e.g. the soap-bin benchmark's
    /// pusher) at `pose`, moved at a constant velocity set by
    /// [`Self::set_pusher_velocity`]. It collides with the floor, the walls
    /// and the objects. Returns its index.
    pub fn add_pusher(&mut self, half_extents_m: Vector3<f64>, pose: Pose) -> TpResult<usize> {
        if !finite_pose(&pose)
            || !half_extents_m
                .iter()
                .all(|h| h.is_finite() && *h > 0.0 && *h < 10.0)
        {
            return Err(TpError::Command(format!(
                "pusher needs a finite pose and half extents in (0, 10) m, got {half_extents_m:?}"
            )));
        }
        let idx = self.pushers.len();
        let body = self.bodies.insert(
            rp::RigidBodyBuilder::kinematic_position_based()
                .pose(pose_rp(&pose))
                .can_sleep(false),
        );
        let h = half_extents_m;
        self.colliders.insert_with_parent(
            rp::ColliderBuilder::cuboid(h.x as f32, h.y as f32, h.z as f32)
                .friction(0.5)
                .collision_groups(groups(G_PUSHER, G_GROUND | G_WALL | G_OBJECT))
                .user_data(TAG_PUSHER | idx as u128),
            body,
            &mut self.bodies,
        );
        self.pushers.push(Pusher {
            body,
            half: h,
            pose,
            vel: Vector3::zeros(),
        });
        Ok(idx)
    }

    /// Set the constant velocity of pusher `i` (m/s, world).
    pub fn set_pusher_velocity(&mut self, i: usize, lin_mps: Vector3<f64>) -> TpResult<()> {
        if !lin_mps.iter().all(|x| x.is_finite()) {
            return Err(TpError::Command(format!(
                "pusher velocity not finite: {lin_mps:?}"
            )));
        }
        let p = self
            .pushers
            .get_mut(i)
            .ok_or_else(|| TpError::NotFound(format!("pusher {i}")))?;
        p.vel = lin_mps;
        Ok(())
    }

    /// Pose of pusher `i`.
    pub fn pusher_pose(&self, i: usize) -> TpResult<Pose> {
        self.pushers
            .get(i)
            .map(|p| p.pose)
            .ok_or_else(|| TpError::NotFound(format!("pusher {i}")))
    }

    /// Number of objects.
    pub fn num_objects(&self) -> usize {
        self.objects.len()
    }

    /// Catalog data of object `i`.
    ///
    /// # Panics
    /// If `i >= num_objects()` (an index, like a slice index).
    pub fn object_info(&self, i: usize) -> &ObjectInfo {
        &self.objects[i].info
    }

    /// GROUND TRUTH pose of object `i` (metrics only; primitives must use
    /// perception). Panics if `i >= num_objects()`.
    pub fn object_pose(&self, i: usize) -> Pose {
        pose_na(self.bodies[self.objects[i].body].position())
    }

    /// GROUND TRUTH poses of all objects (metrics only).
    pub fn object_poses(&self) -> Vec<Pose> {
        (0..self.objects.len())
            .map(|i| self.object_pose(i))
            .collect()
    }

    /// Linear (m/s) and angular (rad/s) velocity of object `i` (world).
    /// Panics if `i >= num_objects()`.
    pub fn object_velocity(&self, i: usize) -> (Vector3<f64>, Vector3<f64>) {
        let b = &self.bodies[self.objects[i].body];
        (v_na(b.linvel()), v_na(b.angvel()))
    }

    /// Speed of the fastest point of any object (m/s): |v| + |w| r with r the
    /// half diagonal.
    pub fn max_object_speed_mps(&self) -> f64 {
        self.objects
            .iter()
            .map(|o| {
                let b = &self.bodies[o.body];
                v_na(b.linvel()).norm() + v_na(b.angvel()).norm() * o.half.norm()
            })
            .fold(0.0, f64::max)
    }

    /// Time step (s).
    pub fn dt_s(&self) -> f64 {
        self.cfg.physics.dt_s
    }

    /// Simulated time (s) = ticks × dt.
    pub fn time_s(&self) -> f64 {
        self.ticks as f64 * self.cfg.physics.dt_s
    }

    /// Number of steps taken.
    pub fn ticks(&self) -> u64 {
        self.ticks
    }

    /// Advance the world by one tick.
    pub fn step(&mut self) {
        let dt = self.cfg.physics.dt_s;
        // Tool and pushers: kinematic targets for this tick.
        let tool_pose = self.tool.motion.step(dt, &self.tool.limits);
        if let Some(b) = self.bodies.get_mut(self.tool.body) {
            b.set_next_kinematic_position(pose_rp(&tool_pose));
        }
        for p in &mut self.pushers {
            p.pose.translation.vector += p.vel * dt;
            if let Some(b) = self.bodies.get_mut(p.body) {
                b.set_next_kinematic_position(pose_rp(&p.pose));
            }
        }
        let handler = ForceEvents::default();
        self.work.pipeline.step(
            self.gravity,
            &self.params,
            &mut self.islands,
            &mut self.broad_phase,
            &mut self.narrow_phase,
            &mut self.bodies,
            &mut self.colliders,
            &mut self.joints,
            &mut self.multibody,
            &mut self.soft,
            &mut self.work.ccd,
            &(),
            &handler,
        );
        self.ticks += 1;
        let t_s = self.time_s();
        // Possible damage: report pairs whose force rose above the threshold.
        let mut forces = handler.0.into_inner().unwrap_or_default();
        forces.sort_by_key(|f| (f.2.min(f.3), f.2.max(f.3)));
        let mut now = Vec::with_capacity(forces.len());
        for (a, b, ia, ib, f) in forces {
            let key = (ia.min(ib), ia.max(ib));
            if !self.damage_pairs.contains(&key) {
                let obj = |tag: u128| {
                    (tag & (0xffff_u128 << 64) == TAG_OBJECT)
                        .then_some((tag & 0xffff_ffff) as usize)
                };
                self.events.push(SimEvent::PossibleDamage {
                    object: obj(a).or(obj(b)),
                    force_n: f as f64,
                    t_s,
                });
            }
            now.push(key);
            if let Some(p) = &mut self.force_probe {
                let held = self.tool.grip.as_ref().is_some_and(|g| {
                    let o = TAG_OBJECT | g.object as u128;
                    a == o || b == o
                });
                let f = f as f64;
                match p.active.iter_mut().find(|(k, _)| *k == key) {
                    Some((_, r)) => {
                        r.end_s = t_s;
                        if f > r.peak_n {
                            r.peak_n = f;
                            r.held = held;
                        }
                    }
                    None => p.active.push((
                        key,
                        ForcePeak {
                            class: ContactClass::of(a, b),
                            peak_n: f,
                            start_s: t_s,
                            end_s: t_s,
                            held,
                        },
                    )),
                }
            }
        }
        if let Some(p) = &mut self.force_probe {
            let (still, ended): (Vec<_>, Vec<_>) =
                p.active.drain(..).partition(|(k, _)| now.contains(k));
            p.done.extend(ended.into_iter().map(|(_, r)| r));
            p.active = still;
        }
        self.damage_pairs = now;
        // Cup load: detach when its low-pass filtered value exceeds the
        // holding force.
        if let Some(load) = self.seal_load_n() {
            let tau = self.cfg.tool.detach_filter_s;
            let a = if tau > 0.0 {
                (self.cfg.physics.dt_s / tau).min(1.0)
            } else {
                1.0
            };
            let over = self.tool.grip.as_mut().is_some_and(|g| {
                g.load_filtered_n += a * (load - g.load_filtered_n);
                g.load_filtered_n > self.cfg.tool.holding_force_n
            });
            if over {
                if let Some(g) = self.tool.grip.take() {
                    self.joints.remove(g.joint, true);
                    self.events.push(SimEvent::Detached {
                        object: g.object,
                        load_n: g.load_filtered_n,
                        t_s,
                    });
                }
            }
        }
    }

    /// Advance `n` ticks.
    pub fn step_n(&mut self, n: u64) {
        for _ in 0..n {
            self.step();
        }
    }

    /// Step until every object is at rest (fastest point below
    /// `physics.rest_speed_mps` for 12 consecutive ticks) or `max_ticks`
    /// have passed. Returns true when the objects came to rest.
    pub fn settle(&mut self, max_ticks: u64) -> bool {
        let rest = self.cfg.physics.rest_speed_mps;
        let mut calm = 0;
        for _ in 0..max_ticks {
            self.step();
            if self.max_object_speed_mps() < rest {
                calm += 1;
                if calm >= REST_TICKS {
                    return true;
                }
            } else {
                calm = 0;
            }
        }
        false
    }

    /// Current tool pose (cup tip frame, world).
    pub fn tool_pose(&self) -> Pose {
        self.tool.motion.pose
    }

    /// Current tool velocity: linear (m/s) and angular (rad/s), world.
    pub fn tool_velocity(&self) -> (Vector3<f64>, Vector3<f64>) {
        (self.tool.motion.lin_vel_mps, self.tool.motion.ang_vel_radps)
    }

    /// Command the tool to move to `pose` (under the speed and acceleration
    /// limits, from the next step on). A non-finite pose is rejected with
    /// [`TpError::Command`] and changes nothing.
    pub fn set_tool_target(&mut self, pose: Pose) -> TpResult<()> {
        if !finite_pose(&pose) {
            return Err(TpError::Command(format!(
                "tool target pose is not finite: {pose:?}"
            )));
        }
        let mut pose = pose;
        pose.rotation.renormalize();
        self.tool.motion.command = ToolCommand::Target(pose);
        Ok(())
    }

    /// Cap the tool speed for subsequent motion (m/s, in (0, tool.max_speed_mps];
    /// larger values are clamped to the configured maximum).
    pub fn set_tool_speed_limit(&mut self, speed_mps: f64) -> TpResult<()> {
        if !(speed_mps.is_finite() && speed_mps > 0.0) {
            return Err(TpError::Command(format!(
                "tool speed limit must be finite and > 0, got {speed_mps}"
            )));
        }
        self.tool.motion.speed_cap_mps = speed_mps.min(self.cfg.tool.max_speed_mps);
        Ok(())
    }

    /// Velocity mode: hold this linear velocity (m/s, clamped to the speed
    /// cap) and yaw rate (rad/s about world z, clamped to the yaw-rate
    /// limit), reached under the acceleration limits. A later
    /// [`Self::set_tool_target`] leaves velocity mode. Non-finite input is
    /// rejected and changes nothing.
    pub fn set_tool_velocity(
        &mut self,
        lin_mps: Vector3<f64>,
        yaw_rate_radps: f64,
    ) -> TpResult<()> {
        if !(lin_mps.iter().all(|x| x.is_finite()) && yaw_rate_radps.is_finite()) {
            return Err(TpError::Command(format!(
                "tool velocity not finite: {lin_mps:?}, {yaw_rate_radps}"
            )));
        }
        let w = self.tool.limits.max_ang_rate_radps;
        self.tool.motion.command = ToolCommand::Velocity {
            lin_mps,
            yaw_rate_radps: yaw_rate_radps.clamp(-w, w),
        };
        Ok(())
    }

    /// True when the tool follows a target pose and rests exactly on it.
    pub fn tool_at_target(&self) -> bool {
        self.tool.motion.at_target()
    }

    fn pick_tolerances(&self) -> PickTolerances {
        let t = &self.cfg.tool;
        PickTolerances {
            cup_radius_m: t.cup_radius_m,
            align_tolerance_rad: t.align_tolerance_rad,
            contact_tolerance_m: t.contact_tolerance_m,
        }
    }

    /// Whether the cup at `tool` could pick object `object` (Sec. III): cup
    /// axis within `align_tolerance_rad` of a face normal, the cup disk fully
    /// on that face, gap within `contact_tolerance_m`.
    pub fn is_pick_feasible(&self, object: usize, tool: &Pose) -> Result<(), PickRefusal> {
        let o = self
            .objects
            .get(object)
            .ok_or(PickRefusal::NoObjectUnderCup)?;
        if !finite_pose(tool) {
            return Err(PickRefusal::NoObjectUnderCup);
        }
        pick_check(
            &self.object_pose(object),
            &o.half,
            tool,
            &self.pick_tolerances(),
        )
        .map(|_| ())
    }

    /// Switch the vacuum on. If the cup is on a feasible face of an object
    /// (the one with the smallest gap), it attaches to it: the compliant cup
    /// spring pulls the face onto the cup. Returns whether an object is
    /// attached. The vacuum stays on when nothing was attached (no later
    /// automatic attachment: call again to retry).
    pub fn suction_on(&mut self) -> bool {
        self.tool.suction = true;
        if self.tool.grip.is_some() {
            return true;
        }
        let tool = self.tool.motion.pose;
        let tol = self.pick_tolerances();
        let mut best: Option<(usize, crate::tool::PickFace)> = None;
        for (i, o) in self.objects.iter().enumerate() {
            if let Ok(f) = pick_check(&self.object_pose(i), &o.half, &tool, &tol) {
                if best
                    .as_ref()
                    .is_none_or(|(_, b)| f.gap_m.abs() < b.gap_m.abs())
                {
                    best = Some((i, f));
                }
            }
        }
        let Some((i, face)) = best else {
            return false;
        };
        let obj_pose = self.object_pose(i);
        // Cup frame on the object: at the face point under the tip, z along
        // the outward normal, yaw as the tool's current relative yaw.
        let rel = obj_pose.rotation.inverse() * tool.rotation;
        let mut normal = Vector3::zeros();
        normal[face.axis] = face.sign;
        let fix = UnitQuaternion::rotation_between(&(rel * Vector3::z()), &normal)
            .unwrap_or_else(UnitQuaternion::identity);
        let frame_local = Pose::from_parts(Translation3::from(face.contact_local_m), fix * rel);
        let t = &self.cfg.tool;
        let (kl, cl) = (
            t.cup_linear_stiffness_npm as f32,
            t.cup_linear_damping_nspm as f32,
        );
        let (ka, ca) = (
            t.cup_angular_stiffness_nmprad as f32,
            t.cup_angular_damping_nmsprad as f32,
        );
        let (tl, ta) = (
            t.cup_linear_travel_m as f32,
            t.cup_angular_travel_rad as f32,
        );
        let mut b = rp::GenericJointBuilder::new(rp::JointAxesMask::empty())
            .local_frame1(rp::Pose::IDENTITY)
            .local_frame2(pose_rp(&frame_local))
            .contacts_enabled(false);
        for (axis, k, c, lim) in [
            (rp::JointAxis::LinX, kl, cl, tl),
            (rp::JointAxis::LinY, kl, cl, tl),
            (rp::JointAxis::LinZ, kl, cl, tl),
            (rp::JointAxis::AngX, ka, ca, ta),
            (rp::JointAxis::AngY, ka, ca, ta),
            (rp::JointAxis::AngZ, ka, ca, ta),
        ] {
            b = b
                .limits(axis, [-lim, lim])
                .motor_model(axis, rp::MotorModel::ForceBased)
                .motor_position(axis, 0.0, k, c);
        }
        let joint = self
            .joints
            .insert(self.tool.body, self.objects[i].body, b.build(), true);
        self.tool.grip = Some(Grip {
            object: i,
            joint,
            frame_local,
            load_filtered_n: 0.0,
        });
        self.events.push(SimEvent::Attached {
            object: i,
            t_s: self.time_s(),
        });
        true
    }

    /// Switch the vacuum off, releasing the held object (if any).
    pub fn suction_off(&mut self) {
        self.tool.suction = false;
        if let Some(g) = self.tool.grip.take() {
            self.joints.remove(g.joint, true);
            self.events.push(SimEvent::Released {
                object: g.object,
                t_s: self.time_s(),
            });
        }
    }

    /// Whether the vacuum is on.
    pub fn suction_active(&self) -> bool {
        self.tool.suction
    }

    /// The held object, if any.
    pub fn attached(&self) -> Option<usize> {
        self.tool.grip.as_ref().map(|g| g.object)
    }

    /// The vacuum-ok signal: vacuum on and the cup sealed on an object.
    pub fn vacuum_ok(&self) -> bool {
        self.tool.suction && self.tool.grip.is_some()
    }

    /// Deflection of the compliant cup while holding: translation (m) and
    /// rotation angle (rad) of the object's cup frame relative to the tool.
    pub fn cup_deflection(&self) -> Option<(f64, f64)> {
        let g = self.tool.grip.as_ref()?;
        let frame = self.object_pose(g.object) * g.frame_local;
        let rel = self.tool.motion.pose.inverse() * frame;
        Some((rel.translation.vector.norm(), rel.rotation.angle()))
    }

    /// The force the cup transmits to the held object in the last step (N):
    /// spring motors plus travel stops, from the joint's solver impulses.
    pub fn cup_load_n(&self) -> Option<f64> {
        let [x, y, z] = self.cup_load_xyz_n()?;
        Some((x.powi(2) + y.powi(2) + z.powi(2)).sqrt())
    }

    /// The part of the cup load that the holding force is compared with
    /// (N): [`Self::cup_load_n`] for [`SealLoad::Total`]; for
    /// [`SealLoad::TensionAndShear`] the same norm with the axial component
    /// counted only as a pull (the joint's axial impulse is negative while
    /// the cup pulls the object towards the tool: a hanging 0.1 kg bar reads
    /// -0.98 N, a bar pressed into the cup positive).
    pub fn seal_load_n(&self) -> Option<f64> {
        let [x, y, z] = self.cup_load_xyz_n()?;
        let z = match self.cfg.tool.seal_load {
            SealLoad::Total => z,
            SealLoad::TensionAndShear => z.min(0.0),
        };
        Some((x.powi(2) + y.powi(2) + z.powi(2)).sqrt())
    }

    /// The cup load's components along the tool's x, y and z (the cup axis)
    /// in the last step (N): spring motors plus travel stops, signed as the
    /// joint's impulses (z negative while the cup pulls the object up).
    pub fn cup_load_xyz_n(&self) -> Option<[f64; 3]> {
        let g = self.tool.grip.as_ref()?;
        let j = self.joints.get(g.joint)?;
        let h = self.cfg.physics.dt_s / self.params.num_solver_iterations as f64;
        let f = |i: usize| (j.data.motors[i].impulse as f64 + j.data.limits[i].impulse as f64) / h;
        Some([f(0), f(1), f(2)])
    }

    /// Take the events that happened since the last call.
    pub fn drain_events(&mut self) -> Vec<SimEvent> {
        std::mem::take(&mut self.events)
    }

    /// The boxes of the scene: objects (mask index + 1), walls
    /// ([`MASK_BIN`]), the tool and pushers ([`MASK_TOOL`]). The floor (the
    /// plane z = 0) is not a box.
    pub fn scene_boxes(&self) -> Vec<SceneBox> {
        let mut v = Vec::with_capacity(self.objects.len() + self.walls.len() + 2);
        self.scene_boxes_into(&mut v);
        v
    }

    /// [`Self::scene_boxes`] into a reused buffer (cleared first).
    pub fn scene_boxes_into(&self, out: &mut Vec<SceneBox>) {
        out.clear();
        for (i, o) in self.objects.iter().enumerate() {
            out.push(SceneBox {
                pose: pose_na(self.bodies[o.body].position()),
                half_extents_m: o.half,
                mask_id: (i + 1).min(MASK_BIN as usize - 1) as u16,
                kind: BoxKind::Object,
            });
        }
        for w in &self.walls {
            out.push(SceneBox {
                pose: pose_na(self.bodies[w.body].position()),
                half_extents_m: w.half,
                mask_id: MASK_BIN,
                kind: BoxKind::Bin,
            });
        }
        let tp = self.tool.motion.pose * Pose::translation(0.0, 0.0, self.tool.half.z);
        out.push(SceneBox {
            pose: tp,
            half_extents_m: self.tool.half,
            mask_id: MASK_TOOL,
            kind: BoxKind::Tool,
        });
        for p in &self.pushers {
            out.push(SceneBox {
                pose: p.pose,
                half_extents_m: p.half,
                mask_id: MASK_TOOL,
                kind: BoxKind::Tool,
            });
        }
    }

    /// The configuration of a bin.
    ///
    /// # Panics
    /// For an [`BinId::ExtraGoal`] the cell does not have.
    pub fn bin_config(&self, bin: BinId) -> &BinConfig {
        match bin {
            BinId::Init => &self.cfg.init_bin,
            BinId::Goal => &self.cfg.goal_bin,
            BinId::ExtraGoal(i) => &self.cfg.extra_goal_bins[i].bin,
        }
    }

    /// Outward deflection of each wall of `bin` from its rest pose (m), in
    /// the order +x, -x, +y, -y of the bin frame (zeros for a bin that is not
    /// built or has static walls).
    pub fn bin_wall_deflection_m(&self, bin: BinId) -> [f64; 4] {
        let mut out = [0.0; 4];
        for (k, w) in self.walls.iter().filter(|w| w.bin == bin).enumerate() {
            let pos = v_na(self.bodies[w.body].translation());
            let n = w.rest.rotation * Vector3::x();
            out[k] = (pos - w.rest.translation.vector).dot(&n);
        }
        out
    }

    /// The contact force (N) currently pressing object `i` against the walls
    /// of `bin` (the norm of the summed contact impulses of the last step,
    /// divided by dt).
    pub fn wall_contact_force_n(&self, bin: BinId, i: usize) -> f64 {
        let Some(o) = self.objects.get(i) else {
            return 0.0;
        };
        let oc = self.bodies[o.body].colliders()[0];
        let mut total = Vector3::zeros();
        for w in self.walls.iter().filter(|w| w.bin == bin) {
            let wc = self.bodies[w.body].colliders()[0];
            if let Some(p) = self.narrow_phase.contact_pair(oc, wc) {
                total += v_na(p.total_impulse());
            }
        }
        total.norm() / self.cfg.physics.dt_s
    }

    /// Active contact points and the deepest penetration, over all pairs.
    pub fn contact_stats(&self) -> ContactStats {
        let mut n = 0;
        let mut pen: f64 = 0.0;
        for pair in self.narrow_phase.contact_pairs() {
            for m in pair.solver_manifolds() {
                for c in m.data.solver_contacts.iter() {
                    n += 1;
                    pen = pen.max(-(c.dist as f64));
                }
            }
        }
        ContactStats {
            contact_points: n,
            max_penetration_m: pen,
        }
    }

    /// A copy of the whole simulation state; [`Self::restore`] continues
    /// bit-identically from it.
    pub fn snapshot(&self) -> WorldSnapshot {
        WorldSnapshot(Box::new(self.clone()))
    }

    /// Return to a snapshot's state (its configuration included).
    pub fn restore(&mut self, snap: &WorldSnapshot) {
        *self = (*snap.0).clone();
    }

    /// FNV-1a hash of the bits of every body's pose and velocity, the tool's
    /// motion state and the tick count.
    pub fn state_hash(&self) -> u64 {
        let mut h: u64 = 0xcbf2_9ce4_8422_2325;
        let mut eat = |x: u64| {
            for k in 0..8 {
                h ^= (x >> (8 * k)) & 0xff;
                h = h.wrapping_mul(0x100_0000_01b3);
            }
        };
        eat(self.ticks);
        for (_, b) in self.bodies.iter() {
            let p = b.position();
            for x in [
                p.translation.x,
                p.translation.y,
                p.translation.z,
                p.rotation.x,
                p.rotation.y,
                p.rotation.z,
                p.rotation.w,
            ] {
                eat(x.to_bits() as u64);
            }
            let (v, w) = (b.linvel(), b.angvel());
            for x in [v.x, v.y, v.z, w.x, w.y, w.z] {
                eat(x.to_bits() as u64);
            }
        }
        let m = &self.tool.motion;
        for x in m
            .pose
            .translation
            .vector
            .iter()
            .chain(m.pose.rotation.coords.iter())
            .chain(m.lin_vel_mps.iter())
            .chain(m.ang_vel_radps.iter())
        {
            eat(x.to_bits());
        }
        if let Some(g) = &self.tool.grip {
            eat(g.object as u64);
            eat(g.load_filtered_n.to_bits());
        }
        h
    }

    /// Handle of the floor body (for tests of the rapier model).
    #[doc(hidden)]
    pub fn ground_handle(&self) -> rp::RigidBodyHandle {
        self.ground
    }
}

/// Rest poses (x axis = outward normal) and half extents of the four walls of
/// a bin, in the order +x, -x, +y, -y. The ±y walls run over the corners
/// (length inner_x + 2 t), the ±x walls fit between them (length inner_y).
pub fn wall_rest_poses(bin: &BinConfig) -> [(Pose, Vector3<f64>); 4] {
    let (ix, iy) = (bin.inner_size_m[0], bin.inner_size_m[1]);
    let (t, h) = (bin.wall_thickness_m, bin.wall_height_m);
    let base = bin.pose.pose();
    let mk = |angle: f64, d: f64, len: f64| {
        let local = Pose::from_parts(
            Translation3::new(d * angle.cos(), d * angle.sin(), h / 2.0),
            UnitQuaternion::from_euler_angles(0.0, 0.0, angle),
        );
        (base * local, Vector3::new(t / 2.0, len / 2.0, h / 2.0))
    };
    let half_pi = std::f64::consts::FRAC_PI_2;
    [
        mk(0.0, ix / 2.0 + t / 2.0, iy),
        mk(std::f64::consts::PI, ix / 2.0 + t / 2.0, iy),
        mk(half_pi, iy / 2.0 + t / 2.0, ix + 2.0 * t),
        mk(-half_pi, iy / 2.0 + t / 2.0, ix + 2.0 * t),
    ]
}
