//! The packing pipelines V1-V5 of Sec. VI-C as policies with one interface.
//!
//! * **V1** full pipeline: pose estimation, toppling, push-to-place
//!   (TIGHTPUSHPLACE, Alg. 3 over ADAPTIVEPUSH, Alg. 2) and fine correction
//!   (Alg. 4, at most 4 corrections per object).
//! * **V2** = V1 without fine correction.
//! * **V3** = V2 without push-to-place: the object is lowered straight onto
//!   its slot.
//! * **V4** = V2 without toppling: only objects showing a valid top face are
//!   picked; one picked from the wrong face is dropped (a naive topple); when
//!   no object shows a valid face the run is declared failed.
//! * **V5** baseline: a pose-unaware pick at a locally graspable point of the
//!   highest segment, dropped from a tool pose raised above the slot centre,
//!   with no orientation adjustment.
//!
//! Primitives only use what a [`Cell`] offers (captures, tool pose, vacuum),
//! the object dimensions and the target arrangement ([`PackingTask`]).

use crate::cell::{CameraId, Capture, Cell, CellError, Waypoint};
use crate::correction::{
    find_misplaced, top_face_segments, CorrectionDecision, CorrectionParams, FineCorrection,
    Misplaced, SlotGoal,
};
use crate::noise::{NoiseLevel, NoiseModel};
use crate::perception::pick_point::select_pick_point_unaware;
use crate::perception::pose::PoseParams;
use crate::perception::{
    estimate_product_pose, select_pick_point, FaceUp, OrganizedCloud, PickPointParams,
};
use crate::pick::{at_height, segments_of, tool_at, yaw_of, MotionParams};
use crate::primitives::{
    self, CorrectionOutcome, ExecParams, HeldCheck, HeldCheckParams, PickOutcome, PlaceOutcome,
    PlaceParams, PlacementPlan, Residual, ToppleOutcome,
};
use crate::push::{self, PushParams, PushPlan};
use crate::topple::{ToppleFailure, ToppleParams};
use nalgebra::{Point3, Translation3, Vector3};
use serde::{Deserialize, Serialize};
use std::borrow::Cow;
use std::collections::BTreeMap;
use std::str::FromStr;
use tightpack_env::arrangement::{resting_frame, StableFace, TargetArrangement};
use tightpack_env::config::{BinConfig, CellConfig};
use tightpack_env::geom::Pose;
use tightpack_env::{TpError, TpResult};

/// The pipeline versions of Sec. VI-C.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PipelineVersion {
    /// Full pipeline.
    V1,
    /// No fine correction.
    V2,
    /// No fine correction, no push-to-place.
    V3,
    /// No fine correction, no toppling.
    V4,
    /// Pose-unaware baseline.
    V5,
}

impl PipelineVersion {
    /// All versions.
    pub const ALL: [PipelineVersion; 5] = [Self::V1, Self::V2, Self::V3, Self::V4, Self::V5];
    /// Lower-case name (`v1`..`v5`).
    pub fn name(self) -> &'static str {
        match self {
            Self::V1 => "v1",
            Self::V2 => "v2",
            Self::V3 => "v3",
            Self::V4 => "v4",
            Self::V5 => "v5",
        }
    }
    /// Uses fine correction (Alg. 4).
    pub fn fine_correction(self) -> bool {
        self == Self::V1
    }
    /// Uses push-to-place (Alg. 2-3).
    pub fn push_to_place(self) -> bool {
        matches!(self, Self::V1 | Self::V2 | Self::V4)
    }
    /// Uses toppling (Alg. 1).
    pub fn toppling(self) -> bool {
        matches!(self, Self::V1 | Self::V2 | Self::V3)
    }
    /// Uses pose estimation.
    pub fn pose_aware(self) -> bool {
        self != Self::V5
    }
}

impl FromStr for PipelineVersion {
    type Err = TpError;
    fn from_str(s: &str) -> TpResult<Self> {
        match s.to_ascii_lowercase().as_str() {
            "v1" => Ok(Self::V1),
            "v2" => Ok(Self::V2),
            "v3" => Ok(Self::V3),
            "v4" => Ok(Self::V4),
            "v5" => Ok(Self::V5),
            _ => Err(TpError::config("pipeline", s, "v1, v2, v3, v4, v5")),
        }
    }
}

/// Why a step of a pipeline did not make progress, or why a run ended
/// without filling the target. Counted by `eval`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FailureReason {
    /// No object segment in the source bin (it is empty or unseen).
    NoObjectsSeen,
    /// V4: no object shows a valid top face (terminal for V4).
    NoValidFace,
    /// No segment yielded a pose.
    PoseEstimationFailed,
    /// No planar neighbourhood large enough for the cup.
    NoPickPoint,
    /// The vacuum did not seal.
    PickFailed,
    /// The held object was lost in transfer.
    LostObject,
    /// The post-pick check saw the object held by the wrong face.
    WrongFace,
    /// The held object could not be seen after the pick.
    HeldNotSeen,
    /// The post-pick check saw a second object lifted with the held one
    /// (it leaned on it); both were put back.
    DoubleLift,
    /// TOPPLE found no toppling plane.
    ToppleNoPlane,
    /// ADAPTIVEPUSH / TIGHTPUSHPLACE failed (with the push's reason); the
    /// object was placed directly instead.
    PushFailed(String),
    /// A motion timed out.
    MotionTimeout,
    /// The cell refused a motion before moving: a target out of the arm's
    /// reach or without a feasible plan ([`CellError::Unreachable`]). The
    /// pipeline tries the next pick candidate or slot; not terminal.
    Unreachable,
    /// Another cell error.
    Cell(String),
    /// The step budget of the run was exhausted.
    StepBudget,
    /// A fine-correction round hit its tick timeout.
    CorrectionTimeout,
    /// The held object was knocked off the cup while being lowered or
    /// pushed in the goal bin (counted as placed there).
    KnockedOffInGoal,
    /// No visible object offers a top-down pickable face (e.g. leaning on a
    /// wall); it was nudged towards the bin centre.
    Nudged,
    /// A failed cup topple was followed by a rigid side-push topple.
    PushToppled,
    /// Every pick candidate left had lifted a second object along, the
    /// first of them at least [`REPEATED_DOUBLE_LIFTS`] times since the last
    /// transfer: the highest object was nudged instead of picking again; after
    /// [`MAX_REPEATED_DOUBLE_LIFT_NUDGES`] such nudges, terminal.
    RepeatedDoubleLift,
    /// The cell refused the pick of every candidate in
    /// [`REFUSED_PICK_STEPS`] steps in a row: the objects left lie out of
    /// the arm's reach (on the real arm, e.g. in a corner of B_init beyond
    /// its reach; the simulator's free tool reaches everywhere). Terminal:
    /// nothing the pipeline can do changes the pile.
    ObjectsOutOfReach,
    /// Every pick candidate was refused (out of the arm's reach), and one of
    /// them was picked off centre, at a reachable point of its top face, low
    /// ([`primitives::pull_height_m`]), and dropped back over B_init's
    /// centre, where the arm reaches it ([`primitives::pull_inwards`]).
    PulledInwards,
    /// The object picked was taken for a product whose slots are all
    /// filled (a mixed pile; its segment fitted that product's model
    /// best): put back.
    WrongProduct,
    /// The last [`MAX_NUDGES_IN_A_ROW`] steps each nudged the pile (no
    /// object offered a pick) and it still offers none: terminal, instead of
    /// pressing the same pile until the step budget (e.g. two toothpaste
    /// boxes side by side on their narrow face, one segment without the
    /// mask). Not in the paper.
    RepeatedNudges,
    /// Fine correction saw a part in the goal bin standing too high for its
    /// slot (on the wrong face, on top of another, across a neighbour;
    /// [`find_misplaced`]); it was picked up and put back into B_init, and
    /// its slot is open again. Not in the paper.
    MisplacedInGoal,
    /// A part leaning in the goal bin with its top face too tilted for the
    /// cup to seal on was pressed down at its raised end
    /// ([`primitives::press_flat`], [`CorrectionParams::max_presses`]); not
    /// terminal. Not in the paper.
    PressedTilted,
}

/// How a FINECORRECTION round ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum CorrectionEnd {
    /// NoError, the budget or the timeout: the placement is done.
    Finished,
    /// Stopped at a correction decision ([`PendingCorrection`]).
    Paused,
    /// A raised part was put back into B_init ([`ScriptedPipeline::repick`]).
    Repicked,
}

impl CorrectionEnd {
    /// The step's outcome after the placement into `slot` and this round.
    fn outcome(self, slot: usize) -> StepOutcome {
        match self {
            Self::Finished => StepOutcome::Transferred { slot },
            Self::Paused => StepOutcome::Deciding(DecisionKind::Correction),
            Self::Repicked => StepOutcome::Progress(Some(FailureReason::MisplacedInGoal)),
        }
    }
}

/// After this many steps in a row in which the cell refused the pick of
/// every candidate, the run ends with [`FailureReason::ObjectsOutOfReach`]
/// instead of asking again until the step budget. Not in the paper.
pub const REFUSED_PICK_STEPS: usize = 3;

/// An off-centre pick that pulls an object inwards keeps the cup this far
/// inside its top face's edge, beyond the cup radius (m).
pub const PULL_MARGIN_M: f64 = 0.005;

/// How many of the picks at `lifted_at` (the pipeline's record since the
/// last transfer) were at this object's position (within 3 cm).
fn double_lifts_at(lifted_at: &[Vector3<f64>], e: &crate::perception::CuboidEstimate) -> usize {
    let p = e.pose.translation.vector;
    lifted_at
        .iter()
        .filter(|b| (b.xy() - p.xy()).norm() < 0.03)
        .count()
}

/// After this many double lifts at one place since the last transfer, the
/// pipeline stops picking there and nudges the highest object instead (a
/// rider too tilted for a top-down pick would otherwise come up with the
/// same pick until the step budget ends the run). Not in the paper, whose
/// pipeline has no double-lift check.
pub const REPEATED_DOUBLE_LIFTS: usize = 2;

/// After this many nudges for [`FailureReason::RepeatedDoubleLift`] since
/// the last transfer, the next one ends the run with that reason instead of
/// nudging the same pile again until the step budget. Not in the paper.
pub const MAX_REPEATED_DOUBLE_LIFT_NUDGES: usize = 2;

/// At most this many rigid push topples ([`primitives::push_topple`]) at one
/// place: a bar pushed that slides instead of tipping (a toothpaste box on
/// its narrow side) is then picked again and toppled with the cup
/// ([`primitives::plan_topple_on`]), instead of being pushed back and forth
/// until the step budget. Not in the paper, whose pipeline has no push
/// topple.
pub const MAX_PUSH_TOPPLES_AT: usize = 2;

/// After this many steps in a row that nudged the pile, a step that would
/// nudge it again ends the run with [`FailureReason::RepeatedNudges`]. Not in
/// the paper. A bar leaning at 46 deg needed five presses to lie flat enough
/// for a pick (default pile 16, each press lowering it by 2-14 deg); two flat
/// boxes that form one segment without the mask never change (mixed-three
/// pile 3006: 36 presses until the step budget). The bound costs slots
/// where a long run of presses did free a bar in the end: in the reproduce
/// run, 10 of 4,700 bins lost 1-4 slots at 8 (13 at 6), e.g. default pile 53
/// without noise, whose last bar stands on its end in a corner and fell at
/// the ninth press. A press that changes nothing calls for another action
/// (a side push); not built yet.
pub const MAX_NUDGES_IN_A_ROW: usize = 8;

impl FailureReason {
    /// [`FailureReason::name`], with the cell's message for a cell error
    /// (`cell_error: ...`): what a report shows.
    pub fn describe(&self) -> String {
        match self {
            Self::Cell(m) => format!("cell_error: {m}"),
            other => other.name(),
        }
    }

    /// A short stable name for counting.
    pub fn name(&self) -> String {
        match self {
            Self::NoObjectsSeen => "no_objects_seen".into(),
            Self::NoValidFace => "no_valid_face".into(),
            Self::PoseEstimationFailed => "pose_estimation_failed".into(),
            Self::NoPickPoint => "no_pick_point".into(),
            Self::PickFailed => "pick_failed".into(),
            Self::LostObject => "lost_object".into(),
            Self::WrongFace => "wrong_face".into(),
            Self::HeldNotSeen => "held_not_seen".into(),
            Self::DoubleLift => "double_lift".into(),
            Self::ToppleNoPlane => "topple_no_plane".into(),
            Self::PushFailed(r) => format!("push_failed:{r}"),
            Self::MotionTimeout => "motion_timeout".into(),
            Self::Unreachable => "unreachable".into(),
            Self::Cell(_) => "cell_error".into(),
            Self::StepBudget => "step_budget".into(),
            Self::CorrectionTimeout => "correction_timeout".into(),
            Self::KnockedOffInGoal => "knocked_off_in_goal".into(),
            Self::Nudged => "nudged".into(),
            Self::PushToppled => "push_toppled".into(),
            Self::RepeatedDoubleLift => "repeated_double_lift".into(),
            Self::ObjectsOutOfReach => "objects_out_of_reach".into(),
            Self::PulledInwards => "pulled_inwards".into(),
            Self::MisplacedInGoal => "misplaced_in_goal".into(),
            Self::PressedTilted => "pressed_tilted".into(),
            Self::WrongProduct => "wrong_product".into(),
            Self::RepeatedNudges => "repeated_nudges".into(),
        }
    }
}

impl From<CellError> for FailureReason {
    fn from(e: CellError) -> Self {
        match e {
            CellError::MotionTimeout { .. } => FailureReason::MotionTimeout,
            CellError::Unreachable(_) => FailureReason::Unreachable,
            other => FailureReason::Cell(other.to_string()),
        }
    }
}

/// Vertical extent (m) of a box of full size `size_m` at `pose`.
pub fn vertical_extent_m(pose: &Pose, size_m: &Vector3<f64>) -> f64 {
    let r = pose.rotation.to_rotation_matrix();
    (0..3).map(|k| r[(2, k)].abs() * size_m[k]).sum()
}

/// One product of a task: a catalog object, its size and the face its
/// slots rest on.
#[derive(Debug, Clone, PartialEq)]
pub struct Product {
    /// Catalog name.
    pub object: String,
    /// Full size (m).
    pub size_m: Vector3<f64>,
    /// The resting face of its slots.
    pub face: StableFace,
    /// Number of its slots.
    pub count: usize,
    /// The goal bin of its slots (0: B_goal, k >= 1: the cell's
    /// `extra_goal_bins[k - 1]`).
    pub goal_bin: usize,
    /// How far a pull's turn winds the compliant cup before static friction
    /// lets one of its objects, resting on `face` on its goal bin's floor,
    /// turn (rad): [`cup_twist_lag_rad`] of its catalog mass and friction.
    pub cup_twist_lag_rad: f64,
}

/// The turn (rad) that winds the compliant cup before static friction lets
/// a box resting on `face` turn about its centre under the cup: the friction
/// torque over the cup's torsional stiffness, `mu m g r / k`, with `mu` the
/// mean of the object's and the floor's friction coefficients, `g` the
/// cell's gravity (`physics.gravity_z_mps2`, its magnitude) and `r` the
/// half-diagonal of the resting footprint (the friction acts at the
/// footprint's corners, where a resting box's contacts are in the
/// simulator; a real cell's lag would be measured the same way, with one
/// turn of a resting object). A model of the pull's execution, not in the
/// paper (Sec. VI-A gives the cup's compliance), checked against the
/// simulator in `primitives_contract.rs`: 3.25 deg for the soap bar and
/// 6.1 deg for the toothpaste box on their wide faces. 0 for a
/// non-positive or non-finite stiffness, or a non-finite result.
pub fn cup_twist_lag_rad(
    size_m: &Vector3<f64>,
    face: StableFace,
    mass_kg: f64,
    object_friction: f64,
    floor_friction: f64,
    gravity_mps2: f64,
    cup_angular_stiffness_nmprad: f64,
) -> f64 {
    let [a, b] = resting_frame(&[size_m.x, size_m.y, size_m.z], face).footprint_m;
    let k = cup_angular_stiffness_nmprad;
    if !(k.is_finite() && k > 0.0) {
        return 0.0;
    }
    let mu = 0.5 * (object_friction + floor_friction);
    let lag = mu * mass_kg * gravity_mps2.abs() * 0.5 * a.hypot(b) / k;
    if lag.is_finite() {
        lag.max(0.0)
    } else {
        0.0
    }
}

impl Product {
    /// The face that must be up in its slots.
    pub fn face_up(&self) -> FaceUp {
        face_up_of(self.face)
    }
}

/// Whether `e` shows the target face of the product it was taken for.
fn on_target_face(task: &PackingTask, e: &crate::perception::CuboidEstimate) -> bool {
    e.face_up == task.products[e.model].face_up()
}

fn face_up_of(f: StableFace) -> FaceUp {
    match f {
        StableFace::Wide => FaceUp::Wide,
        StableFace::Narrow => FaceUp::Narrow,
        StableFace::End => FaceUp::End,
    }
}

/// Everything a policy may know about the task: object dimensions, target
/// arrangement, bins (geometry, known poses), tool characteristics. No
/// object poses.
///
/// A mixed pile (several products, a block of slots per product, Sec. VI's
/// demonstration) lists them in [`Self::products`]; `object`, `size_m` and
/// `target.face` are always those of one of them, the product being handled
/// ([`Self::for_product`] gives the task seen for another).
#[derive(Debug, Clone)]
pub struct PackingTask {
    /// Catalog name of the object (the product being handled).
    pub object: String,
    /// Full object size (m) (the product being handled).
    pub size_m: Vector3<f64>,
    /// Every product of the target, in the order of its first slot; one for
    /// a single-product task.
    pub products: Vec<Product>,
    /// Number of objects to transfer (= slots).
    pub count: usize,
    /// The unlabeled target arrangement.
    pub target: TargetArrangement,
    /// The source bin.
    pub init_bin: BinConfig,
    /// The target bin (of the product being handled).
    pub goal_bin: BinConfig,
    /// The camera above [`Self::goal_bin`].
    pub goal_camera: CameraId,
    /// Every goal bin of the cell, by index (0: B_goal): transit heights
    /// clear all of them.
    pub goal_bins: Vec<BinConfig>,
    /// Suction cup radius (m).
    pub cup_radius_m: f64,
    /// Radius of the tool body above the cup (m): perception ignores points
    /// within it of the tool axis, the tool's own.
    pub tool_body_radius_m: f64,
    /// Largest cup/face misalignment for a pick (rad).
    pub align_tolerance_rad: f64,
    /// Tool home pose (out of both cameras' views).
    pub home: Pose,
}

/// [`cup_twist_lag_rad`] of catalog object `o` resting on `face` on the
/// floor of goal bin `bin` of `cell` (B_goal's floor if there is no such
/// bin).
fn twist_lag_of(
    cell: &CellConfig,
    o: &tightpack_env::config::ObjectConfig,
    face: StableFace,
    bin: usize,
) -> f64 {
    let floor = cell.goal_bin_at(bin).unwrap_or(&cell.goal_bin).friction;
    cup_twist_lag_rad(
        &Vector3::new(o.size_m[0], o.size_m[1], o.size_m[2]),
        face,
        o.mass_kg,
        o.friction,
        floor,
        cell.physics.gravity_z_mps2,
        cell.tool.cup_angular_stiffness_nmprad,
    )
}

impl PackingTask {
    /// The task of a cell configuration and a target arrangement. Errors if
    /// the object is unknown, the target is empty, a slot is smaller than
    /// the object, or a slot is outside the goal bin.
    pub fn new(cell: &CellConfig, object: &str, target: TargetArrangement) -> TpResult<Self> {
        let o = cell.object(object)?;
        let size_m = Vector3::new(o.size_m[0], o.size_m[1], o.size_m[2]);
        if target.slots.is_empty() {
            return Err(TpError::Scenario("target arrangement has no slots".into()));
        }
        for (i, s) in target.slots.iter().enumerate() {
            let Some(gb) = cell.goal_bin_at(s.bin) else {
                return Err(TpError::Scenario(format!(
                    "slot {i} is in goal bin {}; the cell has {} goal bin(s)",
                    s.bin,
                    cell.num_goal_bins()
                )));
            };
            let gp = gb.pose.pose();
            let mut a: Vec<f64> = size_m.iter().copied().collect();
            let mut b: Vec<f64> = s.size_m.iter().copied().collect();
            a.sort_by(|x, y| x.total_cmp(y));
            b.sort_by(|x, y| x.total_cmp(y));
            if a.iter().zip(&b).any(|(x, y)| *x > *y + 1e-6) {
                return Err(TpError::Scenario(format!(
                    "slot {i} ({:?}) is smaller than the object {object} ({:?})",
                    s.size_m, o.size_m
                )));
            }
            let local = gp.inverse() * Point3::from(s.pose.translation.vector);
            if local.x.abs() > gb.inner_size_m[0] / 2.0 + 1e-6
                || local.y.abs() > gb.inner_size_m[1] / 2.0 + 1e-6
            {
                return Err(TpError::Scenario(format!(
                    "slot {i} lies outside goal bin {}",
                    s.bin
                )));
            }
        }
        let h = cell.robot.home_xyz_m;
        let products = vec![Product {
            object: object.to_string(),
            size_m,
            face: target.face,
            count: target.slots.len(),
            goal_bin: target.bin,
            cup_twist_lag_rad: twist_lag_of(cell, o, target.face, target.bin),
        }];
        let goal_bins: Vec<BinConfig> = (0..cell.num_goal_bins())
            .filter_map(|k| cell.goal_bin_at(k).cloned())
            .collect();
        let bin_k = target.bin.min(goal_bins.len() - 1);
        Ok(Self {
            object: object.to_string(),
            size_m,
            products,
            count: target.slots.len(),
            target,
            init_bin: cell.init_bin.clone(),
            goal_bin: goal_bins[bin_k].clone(),
            goal_camera: CameraId::goal(bin_k),
            goal_bins,
            cup_radius_m: cell.tool.cup_radius_m,
            tool_body_radius_m: cell.tool.body_radius_m,
            align_tolerance_rad: cell.tool.align_tolerance_rad,
            home: tool_at(&Point3::new(h[0], h[1], h[2]), 0.0),
        })
    }

    /// The task of a target arrangement with one or several products: each
    /// slot's product is its catalog object (`Slot::object`), with the face of
    /// its grid region. Errors as [`Self::new`], per product.
    pub fn for_target(cell: &CellConfig, target: TargetArrangement) -> TpResult<Self> {
        let mut products: Vec<Product> = Vec::new();
        for (i, s) in target.slots.iter().enumerate() {
            if let Some(p) = products.iter_mut().find(|p| p.object == s.object) {
                if p.goal_bin != s.bin {
                    return Err(TpError::Scenario(format!(
                        "slot {i} puts `{}` into goal bin {} and an earlier slot into goal bin \
                         {}: a product's slots lie in one goal bin",
                        s.object, s.bin, p.goal_bin
                    )));
                }
                p.count += 1;
                continue;
            }
            let o = cell.object(&s.object)?;
            let face = target
                .regions
                .iter()
                .find(|r| r.object == s.object)
                .map_or(target.face, |r| r.face);
            products.push(Product {
                object: s.object.clone(),
                size_m: Vector3::new(o.size_m[0], o.size_m[1], o.size_m[2]),
                face,
                count: 1,
                goal_bin: s.bin,
                cup_twist_lag_rad: twist_lag_of(cell, o, face, s.bin),
            });
        }
        let Some(first) = products.first().cloned() else {
            return Err(TpError::Scenario("target arrangement has no slots".into()));
        };
        // slot fits and bin checks, per product
        let mut task = None;
        for p in &products {
            let mut t = target
                .seen_from_bin(p.goal_bin)
                .unwrap_or_else(|| target.clone());
            t.slots.retain(|s| s.object == p.object);
            let pt = Self::new(cell, &p.object, t)?;
            task.get_or_insert(pt);
        }
        let mut task = task.expect("at least one product");
        task.count = target.slots.len();
        task.target = target.seen_from_bin(first.goal_bin).unwrap_or(target);
        task.target.face = first.face;
        task.products = products;
        Ok(task)
    }

    /// The task as seen while handling product `k` (`object`, `size_m` and
    /// the target face are product `k`'s); borrowed when it already is.
    ///
    /// # Panics
    /// If `k >= products.len()`.
    pub fn for_product(&self, k: usize) -> Cow<'_, PackingTask> {
        let p = &self.products[k];
        if p.object == self.object && p.goal_bin == self.target.bin {
            return Cow::Borrowed(self);
        }
        let mut t = self.clone();
        t.object = p.object.clone();
        t.size_m = p.size_m;
        if p.goal_bin != self.target.bin {
            if let (Some(view), Some(bin)) = (
                self.target.seen_from_bin(p.goal_bin),
                self.goal_bins.get(p.goal_bin),
            ) {
                t.target = view;
                t.goal_bin = bin.clone();
                t.goal_camera = CameraId::goal(p.goal_bin);
            }
        }
        t.target.face = p.face;
        Cow::Owned(t)
    }

    /// Index in [`Self::products`] of the product of slot `i` (0 if `i` is
    /// out of range).
    pub fn slot_product(&self, i: usize) -> usize {
        self.target
            .slots
            .get(i)
            .and_then(|s| self.products.iter().position(|p| p.object == s.object))
            .unwrap_or(0)
    }

    /// The face that must be up in the target (the stable face of the
    /// slots of the product being handled).
    pub fn target_face(&self) -> FaceUp {
        face_up_of(self.target.face)
    }

    /// Interior `[xmin, ymin, xmax, ymax]` of a bin (axis-aligned bound of
    /// the possibly yawed interior, shrunk by `margin_m`), and its floor z.
    pub fn bin_region(bin: &BinConfig, margin_m: f64) -> ([f64; 4], f64) {
        let p = bin.pose.pose();
        let (hx, hy) = (
            bin.inner_size_m[0] / 2.0 - margin_m,
            bin.inner_size_m[1] / 2.0 - margin_m,
        );
        let mut r = [f64::MAX, f64::MAX, f64::MIN, f64::MIN];
        for (sx, sy) in [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)] {
            let q = p * Point3::new(sx * hx, sy * hy, 0.0);
            r[0] = r[0].min(q.x);
            r[1] = r[1].min(q.y);
            r[2] = r[2].max(q.x);
            r[3] = r[3].max(q.y);
        }
        (r, p.translation.z)
    }

    /// Height at which a held object clears both bins' walls (tool z, m).
    pub fn transit_z_m(&self) -> f64 {
        // `goal_bin` is one of `goal_bins`
        let top = self.goal_bins.iter().fold(
            self.init_bin.pose.xyz_m[2] + self.init_bin.wall_height_m,
            |t, b| t.max(b.pose.xyz_m[2] + b.wall_height_m),
        );
        top + self.size_m.max() + 0.03
    }
}

/// Counters a policy keeps over a run.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct PolicyStats {
    /// Objects released into the goal bin.
    pub transfers: usize,
    /// Pick attempts (suction on at a pick point).
    pub picks: usize,
    /// Toppling actions executed.
    pub topples: usize,
    /// Fine-correction actions executed.
    pub corrections: usize,
    /// Planar push length commanded by the placements that released an
    /// object into the goal bin, summed (m; [`PlacementPlan::push_distance_m`]).
    #[serde(default)]
    pub push_distance_m: f64,
    /// Objects dropped back after a wrong-face pick (V4's naive topple).
    pub drops: usize,
    /// Non-terminal failures, by reason name.
    pub failures: BTreeMap<String, usize>,
}

impl PolicyStats {
    fn count(&mut self, r: &FailureReason) {
        *self.failures.entry(r.name()).or_insert(0) += 1;
    }
}

/// What one step of a policy did.
#[derive(Debug, Clone, PartialEq)]
pub enum StepOutcome {
    /// An object was released into the goal bin at slot `slot`.
    Transferred {
        /// Slot index.
        slot: usize,
    },
    /// The step changed the source bin (topple, drop) or failed recoverably.
    Progress(Option<FailureReason>),
    /// Every slot has been filled.
    Done,
    /// The policy gives up (terminal).
    Failed(FailureReason),
    /// Only from [`ScriptedPipeline::step_to_placement`]: the step stopped
    /// at its placement decision for slot `slot`, the object held
    /// ([`ScriptedPipeline::pending_placement`]); it goes on with
    /// [`ScriptedPipeline::resume_placement`].
    Placing {
        /// Slot index.
        slot: usize,
    },
    /// Only from [`ScriptedPipeline::step_to_decision`]: the step stopped at
    /// a pick, topple or correction decision ([`ScriptedPipeline::pending`]);
    /// it goes on with [`ScriptedPipeline::resume`].
    Deciding(DecisionKind),
}

/// The one interface of packing policies (scripted pipelines here, learned
/// policies later): reset for a task, then step until done or failed.
pub trait PackingPolicy {
    /// A name for reports.
    fn name(&self) -> String;
    /// Prepare for a new run of `task` (`seed` drives the policy's own noise).
    fn reset(&mut self, task: &PackingTask, seed: u64);
    /// Perform one step (one sense-act cycle) on the cell.
    fn step(&mut self, cell: &mut dyn Cell, task: &PackingTask) -> StepOutcome;
    /// Counters since the last reset.
    fn stats(&self) -> PolicyStats;
}

/// The log of one run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunLog {
    /// Counters.
    pub stats: PolicyStats,
    /// Steps taken.
    pub steps: usize,
    /// All slots were filled.
    pub completed: bool,
    /// The terminal failure, if the run was given up.
    pub terminal_failure: Option<FailureReason>,
}

/// A [`Cell`] seen as `&mut dyn Cell`: implemented for every sized cell and
/// for `dyn Cell` itself, so [`run_policy_observed`] runs on either and its
/// observer gets the concrete cell back (simulation's ground truth for
/// metrics, never for the policy).
pub trait AsCell {
    /// This cell as a trait object.
    fn as_cell(&mut self) -> &mut dyn Cell;
}

impl<C: Cell> AsCell for C {
    fn as_cell(&mut self) -> &mut dyn Cell {
        self
    }
}

impl AsCell for dyn Cell + '_ {
    fn as_cell(&mut self) -> &mut dyn Cell {
        self
    }
}

/// Run a policy until done, failed, or `max_steps` steps.
pub fn run_policy(
    policy: &mut dyn PackingPolicy,
    cell: &mut dyn Cell,
    task: &PackingTask,
    seed: u64,
    max_steps: usize,
) -> RunLog {
    run_policy_observed(policy, cell, task, seed, max_steps, &mut |_, _, _| {})
}

/// [`run_policy`], calling `observe(cell, policy, outcome)` after every
/// step (e.g. a ground-truth metric per placement, Fig. 10). The observer
/// only reads: the run is the same with any observer.
pub fn run_policy_observed<C: AsCell + ?Sized>(
    policy: &mut dyn PackingPolicy,
    cell: &mut C,
    task: &PackingTask,
    seed: u64,
    max_steps: usize,
    observe: &mut dyn FnMut(&C, &dyn PackingPolicy, &StepOutcome),
) -> RunLog {
    policy.reset(task, seed);
    let mut steps = 0;
    let mut terminal = None;
    let mut completed = false;
    while steps < max_steps {
        steps += 1;
        let outcome = policy.step(cell.as_cell(), task);
        observe(cell, &*policy, &outcome);
        match outcome {
            StepOutcome::Done => {
                completed = true;
                break;
            }
            StepOutcome::Failed(r) => {
                terminal = Some(r);
                break;
            }
            StepOutcome::Transferred { .. }
            | StepOutcome::Progress(_)
            | StepOutcome::Placing { .. }
            | StepOutcome::Deciding(_) => {}
        }
    }
    if !completed && terminal.is_none() {
        terminal = Some(FailureReason::StepBudget);
    }
    let mut stats = policy.stats();
    if let Some(r) = &terminal {
        stats.count(r);
    }
    RunLog {
        stats,
        steps,
        completed,
        terminal_failure: terminal,
    }
}

/// The constant-displacement push of Sec. VI-E's baseline
/// ([`PipelineParams::constant_push_m`]) for an object going to `slot`:
/// lowered at the slot raised by `raise_m` and moved `distance_m` along the
/// goal bin's (+x, +y) diagonal, then pushed back by that much.
pub fn constant_push(task: &PackingTask, slot: &Pose, distance_m: f64, raise_m: f64) -> PushPlan {
    let u = task.target.bin_pose.rotation * Vector3::new(1.0, 1.0, 0.0).normalize();
    let end = slot.translation.vector + Vector3::z() * raise_m;
    PushPlan {
        pre_push: Pose::from_parts(Translation3::from(end + u * distance_m), slot.rotation),
        push_m: -u * distance_m,
        end: Pose::from_parts(Translation3::from(end), slot.rotation),
        expansion_m: 0.0,
        iterations: 0,
    }
}

/// Vertical extent of the objects in their target slots (m): what the
/// pre-push raise `h` is a fraction of (Sec. VI-E).
pub fn target_height_m(task: &PackingTask) -> f64 {
    match task.target.slots.first() {
        Some(s) => vertical_extent_m(&s.pose, &s.size_m),
        None => task.size_m.min(),
    }
}

/// The translation noise ADAPTIVEPUSH's expansion `eps` is a multiple of
/// (m): the level's maximum, at least 4 mm.
pub fn expansion_noise_m(noise: NoiseLevel) -> f64 {
    noise.max_translation_m().max(0.004)
}

/// Parameters of the scripted pipelines.
#[derive(Debug, Clone, PartialEq)]
pub struct PipelineParams {
    /// Motion speeds and clearances.
    pub motion: MotionParams,
    /// Pose estimation.
    pub pose: PoseParams,
    /// TOPPLE.
    pub topple: ToppleParams,
    /// ADAPTIVEPUSH / TIGHTPUSHPLACE.
    pub push: PushParams,
    /// FINECORRECTION.
    pub correction: CorrectionParams,
    /// Tick timeout of one fine-correction round, as simulated/robot
    /// seconds (converted with the cell's tick). Default 120.
    pub correction_timeout_s: f64,
    /// Tilt of the target-face axis from vertical still accepted as a valid
    /// face (rad). Default: the cup's alignment tolerance.
    pub valid_face_tilt_rad: Option<f64>,
    /// Minimum segment size (px). Default 200.
    pub min_segment_pixels: usize,
    /// Post-pick check: above this fraction of the held segment outside the
    /// estimated box, a second object was lifted along (both are put back).
    /// Default 0.15.
    pub max_held_outside_fraction: f64,
    /// Settling time after a release (s). Default 0.4.
    pub settle_s: f64,
    /// The constant-displacement baseline of Sec. VI-E (Fig. 9 left) in
    /// place of TIGHTPUSHPLACE: the pre-push pose is the slot raised by
    /// `push.raise_m` and moved this far (m) along the goal bin's diagonal
    /// away from the arrangement's pivot corner (the side the slots fill
    /// towards, where the free space is), then pushed back onto the slot.
    /// No snapshot, no collision check. `None` (default): the pipeline's own
    /// placement.
    pub constant_push_m: Option<f64>,
}

impl PipelineParams {
    /// The paper's settings for a task under a noise level (Sec. VI-E:
    /// expansion 1.25 x the noise, h = 0.25 x the object height).
    pub fn paper(task: &PackingTask, noise: NoiseLevel) -> Self {
        let height = target_height_m(task);
        let noise_m = expansion_noise_m(noise);
        Self {
            motion: MotionParams::default(),
            pose: PoseParams::default(),
            topple: ToppleParams::default(),
            push: PushParams::paper(height, noise_m),
            correction: CorrectionParams {
                cup_radius_m: task.cup_radius_m,
                ..CorrectionParams::default()
            },
            correction_timeout_s: 120.0,
            valid_face_tilt_rad: None,
            min_segment_pixels: 200,
            max_held_outside_fraction: 0.15,
            settle_s: 0.4,
            constant_push_m: None,
        }
    }
}

impl PipelineParams {
    /// How the primitives move and settle under these parameters.
    pub fn exec(&self) -> ExecParams {
        ExecParams {
            motion: self.motion,
            settle_s: self.settle_s,
        }
    }

    /// The post-pick check's parameters.
    pub fn held_check(&self) -> HeldCheckParams {
        HeldCheckParams {
            pose: self.pose,
            max_outside_fraction: self.max_held_outside_fraction,
        }
    }
}

/// What an outer policy decides at the pipeline's named decision points
/// for one step ([`ScriptedPipeline::step_with`]): the gym ids pass their
/// action here. The default leaves every decision to the pipeline.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct StepDecisions {
    /// The placement decision: `None`, the pipeline's own (TIGHTPUSHPLACE
    /// for V1, V2, V4, straight lowering for V3); `Some`, ADAPTIVEPUSH's
    /// parameters ([`PlacementPlan::Params`], `PackPlace-v0`'s action). V5
    /// drops and ignores it.
    pub placement: Option<PlaceParams>,
    /// A bounded residual on the primitives' waypoints
    /// (`PackResidual-v0`'s action; see [`Residual`] for which).
    pub residual: Residual,
}

/// A scripted pipeline V1-V5: an oracle that decides, from sensor data,
/// which primitive ([`crate::primitives`]) runs next and with which
/// parameters.
pub struct ScriptedPipeline {
    version: PipelineVersion,
    params: PipelineParams,
    noise_level: NoiseLevel,
    noise: NoiseModel,
    stats: PolicyStats,
    filled: Vec<bool>,
    /// FINECORRECTION's state, per goal bin (one entry for a one-bin task).
    correction: BTreeMap<usize, FineCorrection>,
    topple_history: Vec<Vector3<f64>>,
    /// Where a pick lifted a second object along (cleared by a transfer).
    buried: Vec<Vector3<f64>>,
    /// Where a rigid push topple moved an object (the object's position
    /// before the push).
    push_history: Vec<Vector3<f64>>,
    /// Nudges after [`FailureReason::RepeatedDoubleLift`] since the last
    /// transfer.
    rdl_nudges: usize,
    /// Steps in a row that ended in a nudge.
    nudge_streak: usize,
    /// Slots a placement motion was refused for (out of the arm's reach):
    /// skipped for the rest of the run.
    unreachable_slots: Vec<bool>,
    /// Steps in a row in which every pick candidate was refused.
    refused_pick_steps: usize,
    /// The decision points steps stop at ([`Self::step_to_decision`]).
    pause: DecisionPoints,
    /// The decision a step stopped at.
    pending: Option<Pending>,
    /// Index in [`PackingTask::products`] of the object being handled
    /// (picked, toppled, placed, corrected).
    active_product: usize,
    /// Re-pick attempts in each goal bin ([`CorrectionParams::max_repicks`]).
    repicks: BTreeMap<usize, usize>,
    /// Where a re-pick did not seal or was refused: not tried again.
    repick_tried: Vec<Point3<f64>>,
    /// Presses of tilted parts in each goal bin
    /// ([`CorrectionParams::max_presses`]).
    presses: BTreeMap<usize, usize>,
    /// Where tilted parts were pressed this run (not pressed there again).
    press_tried: Vec<Point3<f64>>,
    /// The slots filled, in the order they were (a re-pick removes its
    /// slot).
    fill_log: Vec<usize>,
}

/// The kinds of decision the pipeline makes within a step, in the order a
/// step meets them: which object to pick (Sec. IV-A), TOPPLE's offset for
/// an object held by the wrong face (Alg. 1), the placement (Alg. 2-3),
/// and each fine correction (Alg. 4).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum DecisionKind {
    /// Which candidate of the sensed pile to pick ([`PendingPick`]).
    Pick,
    /// GETOFFSET's ε for the held object's topple ([`PendingTopple`]).
    Topple,
    /// How to place the held object ([`PendingPlacement`]).
    Placement,
    /// One corrective push or pull on a placed object
    /// ([`PendingCorrection`]).
    Correction,
}

impl DecisionKind {
    /// Every kind, in [`Self::index`] order.
    pub const ALL: [DecisionKind; 4] = [
        DecisionKind::Pick,
        DecisionKind::Topple,
        DecisionKind::Placement,
        DecisionKind::Correction,
    ];

    /// Position in [`Self::ALL`].
    pub fn index(self) -> usize {
        self as usize
    }

    /// Lower-case name for reports.
    pub fn name(self) -> &'static str {
        match self {
            DecisionKind::Pick => "pick",
            DecisionKind::Topple => "topple",
            DecisionKind::Placement => "placement",
            DecisionKind::Correction => "correction",
        }
    }
}

/// Which decision points a step stops at ([`ScriptedPipeline::step_to_decision`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct DecisionPoints {
    /// Stop at the pick decision.
    pub pick: bool,
    /// Stop at the topple decision.
    pub topple: bool,
    /// Stop at the placement decision.
    pub placement: bool,
    /// Stop at each correction decision.
    pub correction: bool,
}

impl DecisionPoints {
    /// No stop: a step runs through.
    pub const NONE: Self = Self {
        pick: false,
        topple: false,
        placement: false,
        correction: false,
    };
    /// Only the placement decision (`PackPlace-v0`).
    pub const PLACEMENT: Self = Self {
        placement: true,
        ..Self::NONE
    };
    /// Every decision point (`PackPrimitive-v1`).
    pub const ALL: Self = Self {
        pick: true,
        topple: true,
        placement: true,
        correction: true,
    };
}

/// A decision a step stopped at.
#[derive(Debug, Clone)]
pub enum Pending {
    /// Which object to pick.
    Pick(PendingPick),
    /// TOPPLE's offset.
    Topple(PendingTopple),
    /// The placement.
    Placement(PendingPlacement),
    /// A fine correction.
    Correction(PendingCorrection),
}

impl Pending {
    /// Its kind.
    pub fn kind(&self) -> DecisionKind {
        match self {
            Pending::Pick(_) => DecisionKind::Pick,
            Pending::Topple(_) => DecisionKind::Topple,
            Pending::Placement(_) => DecisionKind::Placement,
            Pending::Correction(_) => DecisionKind::Correction,
        }
    }

    /// The capture the decision was made on (none for a placement the
    /// version lowers straight without looking).
    pub fn capture(&self) -> Option<&Capture> {
        match self {
            Pending::Pick(p) => Some(&p.capture),
            Pending::Topple(p) => Some(&p.capture),
            Pending::Placement(p) => p.snapshot.as_ref(),
            Pending::Correction(p) => Some(&p.capture),
        }
    }
}

/// The pick decision (Sec. IV-A): B_init sensed, its objects' poses
/// estimated and ranked. The pipeline's own choice is the first candidate
/// (the highest showing the slot's face, then the topple candidates; the
/// first whose pick point the cell reaches is picked).
#[derive(Debug, Clone)]
pub struct PendingPick {
    /// The ranked candidates (estimated poses, with the pipeline's
    /// perception noise).
    pub candidates: Vec<crate::perception::CuboidEstimate>,
    /// How many candidates show the slot's face.
    pub n_valid: usize,
    /// The capture of B_init the ranking was made on.
    pub capture: Capture,
    cloud: OrganizedCloud,
    segments: Vec<crate::perception::Segment>,
    streak: usize,
}

/// The topple decision (Alg. 1): the object is held by the wrong face, its
/// pose estimated after the pick; the pipeline's own choice is its
/// [`ToppleParams`].
#[derive(Debug, Clone)]
pub struct PendingTopple {
    /// The post-pick check's capture.
    pub capture: Capture,
    /// The held object's estimated pose (world).
    pub held_pose: Pose,
    /// The tool pose when it was estimated.
    pub tool: Pose,
}

/// A correction decision (Alg. 4): FINECORRECTION's next action for a
/// placed object, on a snapshot of B_goal.
#[derive(Debug, Clone)]
pub struct PendingCorrection {
    /// The slot the step placed an object into (the step reports it
    /// transferred when its corrections end).
    pub placed_slot: usize,
    /// FINECORRECTION's action (the pipeline's own choice).
    pub action: crate::correction::CorrectionAction,
    /// The snapshot of B_goal it was found on.
    pub capture: Capture,
    deadline_ticks: u64,
}

/// What an outer policy decides at a pending decision
/// ([`ScriptedPipeline::resume`]).
#[derive(Debug, Clone, PartialEq)]
pub enum Choice {
    /// The pipeline's own decision.
    Own,
    /// Pick candidate `.0` of [`PendingPick::candidates`] first (the others
    /// follow in the pipeline's order, as fall-backs).
    Pick(usize),
    /// TOPPLE with these parameters.
    Topple(ToppleParams),
    /// Place by this plan.
    Placement(PlacementPlan),
    /// Correct: `shift_m` added to the action's planar motion (world frame),
    /// `yaw_rad` to a pull's yaw turn; `stop` ends this placement's
    /// corrections instead.
    Correction {
        /// Added to the planar push or drag (m).
        shift_m: [f64; 2],
        /// Added to a pull's yaw turn (rad).
        yaw_rad: f64,
        /// Stop correcting this placement.
        stop: bool,
    },
}

/// A placement decision a step stopped at ([`ScriptedPipeline::step_to_placement`]):
/// the object is held above B_goal's side at the transit height, and the
/// pipeline has made its own decision from its snapshot of B_goal.
#[derive(Debug, Clone)]
pub struct PendingPlacement {
    /// The slot the object goes to.
    pub slot: usize,
    /// Where the object goes ([`primitives::placement_geometry`]).
    pub geometry: primitives::PlacementGeometry,
    /// The sensed grasp: the held object's pose in the tool frame.
    pub tool_from_obj: Pose,
    /// The pipeline's own decision (TIGHTPUSHPLACE's plans, or the straight
    /// lowering without one).
    pub plan: PlacementPlan,
    /// The snapshot of B_goal the decision was made on (none where the
    /// version lowers straight without looking).
    pub snapshot: Option<Capture>,
}

impl PendingPlacement {
    /// The pipeline's decision as placement parameters
    /// ([`PlaceParams::from_plan`] in the slot's frame).
    pub fn params(&self, task: &PackingTask) -> PlaceParams {
        PlaceParams::from_plan(
            &self.plan,
            &task.target.slots[self.slot].pose,
            self.geometry.slot_yaw_rad,
        )
    }
}

impl ScriptedPipeline {
    /// A pipeline of `version` with `params`; `noise` is the perception
    /// noise injected into what pose estimation reports (Sec. VI-E).
    pub fn new(version: PipelineVersion, params: PipelineParams, noise: NoiseLevel) -> Self {
        Self {
            version,
            params,
            noise_level: noise,
            noise: NoiseModel::new(noise, 0),
            stats: PolicyStats::default(),
            filled: Vec::new(),
            correction: BTreeMap::new(),
            topple_history: Vec::new(),
            buried: Vec::new(),
            push_history: Vec::new(),
            rdl_nudges: 0,
            nudge_streak: 0,
            unreachable_slots: Vec::new(),
            refused_pick_steps: 0,
            pause: DecisionPoints::NONE,
            pending: None,
            active_product: 0,
            repicks: BTreeMap::new(),
            repick_tried: Vec::new(),
            presses: BTreeMap::new(),
            press_tried: Vec::new(),
            fill_log: Vec::new(),
        }
    }

    /// The version.
    pub fn version(&self) -> PipelineVersion {
        self.version
    }

    /// The parameters.
    pub fn params(&self) -> &PipelineParams {
        &self.params
    }

    /// Per slot: whether the cell refused a placement into it (out of the
    /// arm's reach; skipped for the rest of the run). Empty before a reset.
    pub fn refused_slots(&self) -> &[bool] {
        &self.unreachable_slots
    }

    /// Per slot: whether the pipeline has placed an object into it. Empty
    /// before a reset.
    pub fn filled_slots(&self) -> &[bool] {
        &self.filled
    }

    /// The slot the next placement goes to: the first neither filled nor
    /// refused as out of reach.
    pub fn next_slot(&self) -> Option<usize> {
        (0..self.filled.len()).find(|&i| self.slot_open(i))
    }

    /// The slot the next placement of an `object` goes to: the first slot
    /// for it neither filled nor refused.
    pub fn next_slot_for(&self, task: &PackingTask, object: &str) -> Option<usize> {
        (0..self.filled.len()).find(|&i| {
            self.slot_open(i) && task.target.slots.get(i).is_some_and(|s| s.object == object)
        })
    }

    /// The pose estimate of `seg` with the models of the products `open`
    /// (`sizes[j]` is product `open[j]`'s size): the best-fitting one, its
    /// `model` the index in [`PackingTask::products`].
    fn estimate(
        &self,
        oc: &OrganizedCloud,
        seg: &crate::perception::Segment,
        open: &[usize],
        sizes: &[Vector3<f64>],
    ) -> Result<crate::perception::CuboidEstimate, crate::perception::pose::PoseFailure> {
        let mut est = estimate_product_pose(oc, seg, sizes, &self.params.pose)?;
        est.model = open[est.model];
        Ok(est)
    }

    fn slot_open(&self, i: usize) -> bool {
        !self.filled[i] && !self.unreachable_slots.get(i).copied().unwrap_or(false)
    }

    fn perturb(&mut self, est: &mut crate::perception::CuboidEstimate) {
        if self.noise_level == NoiseLevel::None {
            return;
        }
        let old = est.pose;
        est.pose = self.noise.perturb_pose(&old);
        let delta = est.pose * old.inverse();
        est.top_center_m = delta * est.top_center_m;
        est.top_normal = delta.rotation * est.top_normal;
    }

    fn valid_tilt(&self, task: &PackingTask) -> f64 {
        self.params
            .valid_face_tilt_rad
            .unwrap_or(task.align_tolerance_rad)
    }

    fn sense_and_pick(
        &mut self,
        cell: &mut dyn Cell,
        task: &PackingTask,
        dec: &StepDecisions,
    ) -> Result<StepOutcome, FailureReason> {
        let m = self.params.motion;
        let pick_shift = dec.residual.pick_xy_m;
        // steps in a row with every pick refused, this one not yet counted
        let streak = std::mem::take(&mut self.refused_pick_steps);
        let (region, floor) = PackingTask::bin_region(&task.init_bin, 0.0);
        primitives::go_home(cell, task, &m)?;
        let cap = cell.capture(CameraId::Init)?;
        // Normals only around the source bin: a segment kept by
        // `segments_of` lies in `region` (geometric) or has its centroid
        // there (mask), and no visible point of a box is farther than its
        // diagonal from that centroid.
        let grow = task.size_m.norm();
        let oc = OrganizedCloud::from_capture_where(&cap, |_, p| {
            p.x >= region[0] - grow
                && p.y >= region[1] - grow
                && p.x <= region[2] + grow
                && p.y <= region[3] + grow
        });
        let segs = segments_of(&cap, &oc, floor, region, self.params.min_segment_pixels);
        if segs.is_empty() {
            return Err(FailureReason::NoObjectsSeen);
        }
        let pp = PickPointParams::for_cup(task.cup_radius_m);
        // the products that still have an open slot, and their sizes (the
        // models a segment is matched against)
        let open: Vec<usize> = (0..task.products.len())
            .filter(|&k| self.next_slot_for(task, &task.products[k].object).is_some())
            .collect();
        let open = if open.is_empty() { vec![0] } else { open };
        let sizes: Vec<Vector3<f64>> = open.iter().map(|&k| task.products[k].size_m).collect();
        if !self.version.pose_aware() {
            // V5: pose-unaware pick at a locally graspable point of the
            // highest segment that has one
            let mut unreachable = false;
            for seg in &segs {
                if let Ok(pick) = select_pick_point_unaware(&oc, seg, &pp) {
                    if pick.normal.z.clamp(-1.0, 1.0).acos() > task.align_tolerance_rad {
                        continue;
                    }
                    // which product: the best-fitting model (pose-unaware
                    // otherwise: the pose itself is not used)
                    let k = if task.products.len() > 1 {
                        self.estimate(&oc, seg, &open, &sizes)
                            .map_or(0, |e| e.model)
                    } else {
                        0
                    };
                    self.active_product = k;
                    let view = task.for_product(k);
                    self.stats.picks += 1;
                    match primitives::pick(cell, &view, &pick.position_m, 0.0, pick_shift, &m)? {
                        PickOutcome::Sealed => return self.place_any(cell, &view, None, dec),
                        PickOutcome::Missed => {
                            return Ok(StepOutcome::Progress(Some(FailureReason::PickFailed)))
                        }
                        PickOutcome::Refused => {
                            // refused before moving: the next segment
                            self.stats.picks -= 1;
                            self.stats.count(&FailureReason::Unreachable);
                            unreachable = true;
                            continue;
                        }
                    }
                }
            }
            if unreachable {
                // counted per refused candidate
                return Ok(self.all_picks_refused(streak));
            }
            // nothing graspable: press the highest object flatter
            return self.nudge_or_give_up(cell, task, &oc, &segs[0], pick_shift);
        }
        // Sec. IV-A: descending mean height; first object with a valid top
        // face; else (toppling versions) the highest object.
        let tilt_ok = self.valid_tilt(task);
        let mut valid = Vec::new();
        let mut any = Vec::new();
        for seg in &segs {
            let Ok(mut est) = self.estimate(&oc, seg, &open, &sizes) else {
                continue;
            };
            self.perturb(&mut est);
            let top_tilt = est.top_normal.z.clamp(-1.0, 1.0).acos();
            if top_tilt > task.align_tolerance_rad {
                continue; // no top-down pick possible
            }
            if on_target_face(task, &est) && est.tilt_rad <= tilt_ok {
                valid.push(est);
            } else {
                any.push(est);
            }
        }
        // objects under another one (a double lift there) go last, after
        // the topple candidates; the more double lifts at a place, the later
        let lifted_at = &self.buried;
        let buried = |e: &crate::perception::CuboidEstimate| double_lifts_at(lifted_at, e);
        if !any.is_empty() && valid.iter().all(|e| buried(e) > 0) && self.version.toppling() {
            any.append(&mut valid);
        } else {
            valid.sort_by_key(buried);
        }
        let candidates: Vec<_> = if !valid.is_empty() {
            // valid faces first; if none of them offers a pick point (e.g.
            // covered by a leaning neighbour), the topple candidates
            let mut c = valid;
            if self.version.toppling() {
                any.sort_by_key(|e| (buried(e), self.tried_topples(e)));
                c.extend(any);
            }
            c
        } else if !self.version.toppling() {
            // V4: nothing shows a permitted picking surface: declare failure
            return Ok(StepOutcome::Failed(FailureReason::NoValidFace));
        } else if any.is_empty() {
            // no top-down pickable face at all (objects leaning on a wall or
            // on each other): press the highest point down so it lies flatter
            return self.nudge_or_give_up(cell, task, &oc, &segs[0], pick_shift);
        } else {
            // topple candidates, those already toppled in vain last (by
            // position: a failed topple leaves the object where it was)
            let mut any = any;
            // stable: keeps the height order among equally tried ones; an
            // object that lifted another along goes after the others
            any.sort_by_key(|e| (buried(e), self.tried_topples(e)));
            any
        };
        let n_valid = candidates
            .iter()
            .filter(|e| on_target_face(task, e))
            .count();
        let sensed = PendingPick {
            candidates,
            n_valid,
            capture: cap,
            cloud: oc,
            segments: segs,
            streak,
        };
        if self.pause.pick {
            self.pending = Some(Pending::Pick(sensed));
            return Ok(StepOutcome::Deciding(DecisionKind::Pick));
        }
        self.pick_from(cell, task, sensed, dec)
    }

    /// The pick decision's execution: the candidates in `sensed`'s order
    /// (the first whose pick point the cell reaches is picked, then checked,
    /// toppled or placed), a rigid push topple for an object whose cup
    /// topple failed, and the fall-backs when no candidate can be picked
    /// (pull one inwards, nudge the pile).
    fn pick_from(
        &mut self,
        cell: &mut dyn Cell,
        task: &PackingTask,
        sensed: PendingPick,
        dec: &StepDecisions,
    ) -> Result<StepOutcome, FailureReason> {
        let m = self.params.motion;
        let ex = self.params.exec();
        let pick_shift = dec.residual.pick_xy_m;
        let pp = PickPointParams::for_cup(task.cup_radius_m);
        let PendingPick {
            candidates,
            n_valid,
            capture: cap,
            cloud: oc,
            segments: segs,
            streak,
        } = sensed;
        let lifted_at = &self.buried;
        let buried = |e: &crate::perception::CuboidEstimate| double_lifts_at(lifted_at, e);
        let mut unreachable = false;
        let mut refused: Vec<&crate::perception::CuboidEstimate> = Vec::new();
        // a candidate on its target face that lifted nothing along: while
        // there is one, a cup topple that failed is not replaced by a push
        let valid_free = n_valid > 0
            && candidates
                .iter()
                .any(|e| on_target_face(task, e) && buried(e) == 0);
        for est in &candidates {
            self.active_product = est.model;
            let task = &*task.for_product(est.model);
            if !valid_free
                && self.tried_topples(est) >= 1
                && self.push_topples_at(task, est) < MAX_PUSH_TOPPLES_AT
            {
                // a cup topple of this object already failed: tip it with a
                // rigid side push instead (at most MAX_PUSH_TOPPLES_AT
                // times at one place: a bar that slides instead of tipping
                // goes back to the cup and TOPPLE)
                match primitives::push_topple(cell, task, &cap, est, pick_shift, &ex) {
                    Ok(true) => {
                        self.topple_history.push(est.pose.translation.vector);
                        self.push_history.push(est.pose.translation.vector);
                        self.stats.topples += 1;
                        return Ok(StepOutcome::Progress(Some(FailureReason::PushToppled)));
                    }
                    Ok(false) => {}
                    // refused before moving (push_topple commands one
                    // motion): try the cup pick instead
                    Err(CellError::Unreachable(_)) => {
                        self.stats.count(&FailureReason::Unreachable);
                        unreachable = true;
                    }
                    Err(e) => return Err(e.into()),
                }
            }
            if buried(est) >= REPEATED_DOUBLE_LIFTS {
                // every candidate left lifted another object along, this one
                // repeatedly: picking it again would lift the rider again.
                // Change the pile instead: press the highest object (the
                // rider, often too tilted for a top-down pick) flatter or
                // off it.
                // At most MAX_REPEATED_DOUBLE_LIFT_NUDGES such nudges
                // since the last transfer; then give up by name (each
                // nudge pressed the same pile, and the double-lift record
                // keeps every candidate here until a transfer).
                self.stats.count(&FailureReason::RepeatedDoubleLift);
                if self.rdl_nudges >= MAX_REPEATED_DOUBLE_LIFT_NUDGES {
                    return Ok(StepOutcome::Failed(FailureReason::RepeatedDoubleLift));
                }
                self.rdl_nudges += 1;
                primitives::nudge(cell, task, &oc, &segs[0], pick_shift, &ex)?;
                return Ok(StepOutcome::Progress(Some(FailureReason::Nudged)));
            }
            let Ok(pick) = select_pick_point(&oc, est, &pp) else {
                continue;
            };
            // pick yaw: align the tool with the object's long horizontal axis
            // (any yaw works for a cup; this keeps the wrist turn small later)
            let yaw = crate::pick::wrap_pi(yaw_of(&est.pose));
            self.stats.picks += 1;
            match primitives::pick(cell, task, &pick.position_m, yaw, pick_shift, &m)? {
                PickOutcome::Sealed => return self.after_pick(cell, task, est, Some(&cap), dec),
                PickOutcome::Missed => {
                    return Ok(StepOutcome::Progress(Some(FailureReason::PickFailed)))
                }
                PickOutcome::Refused => {
                    // the cell refused the approach before moving (out of
                    // the arm's reach): the next candidate
                    self.stats.picks -= 1;
                    self.stats.count(&FailureReason::Unreachable);
                    unreachable = true;
                    refused.push(est);
                    continue;
                }
            }
        }
        if unreachable {
            // Every candidate with a pick point was refused: pull one of
            // them inwards by an off-centre pick where the arm reaches its
            // top face (the paper's bins lie inside the reach, Sec. VI-A; a
            // real cell's corners may not). Never on the simulator's free
            // tool, which refuses nothing.
            for est in refused {
                self.active_product = est.model;
                let task = &*task.for_product(est.model);
                let yaw = crate::pick::wrap_pi(yaw_of(&est.pose));
                let Some((p, yaw)) =
                    primitives::reachable_off_centre_pick(cell, task, est, yaw, &m, PULL_MARGIN_M)
                else {
                    continue;
                };
                self.stats.picks += 1;
                match primitives::pull_inwards(cell, task, &p, yaw, &ex)? {
                    PickOutcome::Sealed => {
                        self.stats.count(&FailureReason::PulledInwards);
                        return Ok(StepOutcome::Progress(Some(FailureReason::PulledInwards)));
                    }
                    PickOutcome::Missed => {
                        return Ok(StepOutcome::Progress(Some(FailureReason::PickFailed)))
                    }
                    PickOutcome::Refused => self.stats.picks -= 1,
                }
            }
            // counted per refused candidate
            return Ok(self.all_picks_refused(streak));
        }
        // no candidate offers a pick point: press the highest object so the
        // pile changes (a bar leaning on another lies flatter or slides off)
        self.stats.count(&FailureReason::NoPickPoint);
        self.nudge_or_give_up(cell, task, &oc, &segs[0], pick_shift)
    }

    /// Nudge the highest object ([`primitives::nudge`] of `seg`), unless the
    /// last [`MAX_NUDGES_IN_A_ROW`] steps nudged already: then give up by
    /// name ([`FailureReason::RepeatedNudges`]).
    fn nudge_or_give_up(
        &mut self,
        cell: &mut dyn Cell,
        task: &PackingTask,
        oc: &OrganizedCloud,
        seg: &crate::perception::Segment,
        pick_shift: [f64; 2],
    ) -> Result<StepOutcome, FailureReason> {
        if self.nudge_streak >= MAX_NUDGES_IN_A_ROW {
            return Ok(StepOutcome::Failed(FailureReason::RepeatedNudges));
        }
        primitives::nudge(cell, task, oc, seg, pick_shift, &self.params.exec())?;
        Ok(StepOutcome::Progress(Some(FailureReason::Nudged)))
    }

    fn after_pick(
        &mut self,
        cell: &mut dyn Cell,
        task: &PackingTask,
        pre: &crate::perception::CuboidEstimate,
        before: Option<&Capture>,
        dec: &StepDecisions,
    ) -> Result<StepOutcome, FailureReason> {
        let ex = self.params.exec();
        // post-pick pose check (Sec. IV-B)
        let held = primitives::check_held(cell, task, &self.params.held_check(), before)?;
        let (estimate, cap) = match held {
            HeldCheck::Lost => return Ok(StepOutcome::Progress(Some(FailureReason::LostObject))),
            HeldCheck::DoubleLift => {
                // a second object came up with the held one (it lies on it):
                // set the held one down where it was, and pick something
                // else (the one on top) first
                primitives::set_down(cell, pre.top_center_m.z, &ex.motion)?;
                self.buried.push(pre.pose.translation.vector);
                self.stats.drops += 1;
                return Ok(StepOutcome::Progress(Some(FailureReason::DoubleLift)));
            }
            HeldCheck::Held { estimate, capture } => (estimate, capture),
        };
        let tool = cell.tool_pose();
        let estimate = match estimate {
            Some(mut h) => {
                self.perturb(&mut h);
                Some(h)
            }
            None => {
                self.stats.count(&FailureReason::HeldNotSeen);
                None
            }
        };
        let held_pose = primitives::held_pose(estimate.as_ref(), pre, &tool);
        let (face, tilt) = crate::perception::face_up(&task.size_m, &held_pose);
        let target_face = task.target_face();
        if face != target_face || tilt > self.valid_tilt(task) + 0.15 {
            self.stats.count(&FailureReason::WrongFace);
            if self.version.toppling() {
                if self.pause.topple {
                    self.pending = Some(Pending::Topple(PendingTopple {
                        capture: *cap,
                        held_pose,
                        tool,
                    }));
                    return Ok(StepOutcome::Deciding(DecisionKind::Topple));
                }
                let tp = self.params.topple;
                return self.topple(cell, task, &cap, &held_pose, &tool, &tp, dec);
            }
            // V4: drop it back (a naive topple)
            primitives::drop_back(cell, task, &ex)?;
            self.stats.drops += 1;
            return Ok(StepOutcome::Progress(Some(FailureReason::WrongFace)));
        }
        let tool_from_obj = tool.inverse() * held_pose;
        self.place_any(cell, task, Some(&tool_from_obj), dec)
    }

    /// How many rigid push topples moved an object at this object's
    /// position (within half its longest side, at least 4 cm: a bar that
    /// slides instead of tipping moves by a few centimetres each time).
    fn push_topples_at(&self, task: &PackingTask, e: &crate::perception::CuboidEstimate) -> usize {
        let p = e.pose.translation.vector;
        let r = (task.size_m.max() / 2.0).max(0.04);
        self.push_history
            .iter()
            .filter(|q| (q.xy() - p.xy()).norm() < r)
            .count()
    }

    /// How many topples were attempted at this object's position.
    fn tried_topples(&self, e: &crate::perception::CuboidEstimate) -> usize {
        let p = e.pose.translation.vector;
        self.topple_history
            .iter()
            .filter(|q| (q.xy() - p.xy()).norm() < 0.04)
            .count()
    }

    /// TOPPLE (Alg. 1) of the held object with `tp`
    /// ([`primitives::plan_topple_on`], [`primitives::execute_topple`]); an
    /// object that needs no topple after all is placed, one without a plane
    /// dropped back.
    #[allow(clippy::too_many_arguments)]
    fn topple(
        &mut self,
        cell: &mut dyn Cell,
        task: &PackingTask,
        cap: &Capture,
        held_pose: &Pose,
        tool: &Pose,
        tp: &ToppleParams,
        dec: &StepDecisions,
    ) -> Result<StepOutcome, FailureReason> {
        let ex = self.params.exec();
        let plan =
            match primitives::plan_topple_on(&*cell, task, cap, held_pose, tool, tp, &ex.motion) {
                Ok(p) => p,
                Err(ToppleFailure::NotNeeded) => {
                    // the face is right after all (tilt only): place it
                    let tool_from_obj = tool.inverse() * held_pose;
                    return self.place_any(cell, task, Some(&tool_from_obj), dec);
                }
                Err(_) => {
                    // remember where: the object lands back about here, and the
                    // next attempt on it is a rigid push-topple
                    self.topple_history.push(held_pose.translation.vector);
                    primitives::drop_back(cell, task, &ex)?;
                    self.stats.drops += 1;
                    return Ok(StepOutcome::Progress(Some(FailureReason::ToppleNoPlane)));
                }
            };
        self.topple_history.push(plan.p_plane.translation.vector);
        match primitives::execute_topple(cell, task, &plan, &ex)? {
            ToppleOutcome::Toppled => {
                self.stats.topples += 1;
                Ok(StepOutcome::Progress(None))
            }
            ToppleOutcome::Refused => {
                // refused before moving: as without a plane, it was put back
                self.stats.count(&FailureReason::Unreachable);
                self.stats.drops += 1;
                Ok(StepOutcome::Progress(Some(FailureReason::Unreachable)))
            }
        }
    }

    /// Place the held object into the next slot ([`Self::place_in`]; V5:
    /// [`primitives::drop_over_slot`] when `tool_from_obj` is `None`). A slot
    /// whose placement motion the cell refuses before moving (out of the
    /// arm's reach) is skipped for the rest of the run and the next one
    /// tried; with none left the object is put back into B_init and the run
    /// ends (`unreachable`). Stopping at placement decisions, returns
    /// [`StepOutcome::Placing`] there.
    fn place_any(
        &mut self,
        cell: &mut dyn Cell,
        task: &PackingTask,
        tool_from_obj: Option<&Pose>,
        dec: &StepDecisions,
    ) -> Result<StepOutcome, FailureReason> {
        let ex = self.params.exec();
        loop {
            let Some(slot_i) = self.next_slot_for(task, &task.object) else {
                if self.filled.iter().all(|f| *f) {
                    return Ok(StepOutcome::Done);
                }
                primitives::put_back(cell, task, &ex)?;
                self.stats.drops += 1;
                if self.next_slot().is_some() {
                    // slots remain, none for this product (every one of
                    // them filled: the object was taken for another product)
                    return Ok(StepOutcome::Progress(Some(FailureReason::WrongProduct)));
                }
                return Ok(StepOutcome::Failed(FailureReason::Unreachable));
            };
            let placed = match tool_from_obj {
                Some(t) => match self.place_in(cell, task, t, slot_i, dec)? {
                    Some(out) => out,
                    None => return Ok(StepOutcome::Placing { slot: slot_i }),
                },
                None => primitives::drop_over_slot(cell, task, slot_i, &ex)?,
            };
            if let Some(out) =
                self.after_placement(cell, task, slot_i, placed, tool_from_obj.is_some(), dec)?
            {
                return Ok(out);
            }
        }
    }

    /// What a placement into `slot_i` leads to: a refused one marks the slot
    /// out of reach (`None`: the caller tries the next slot), a lost object
    /// is a recoverable failure, a placed one fills the slot and is followed
    /// by fine correction (V1; `corrects`: the object was placed with a
    /// known grasp).
    fn after_placement(
        &mut self,
        cell: &mut dyn Cell,
        task: &PackingTask,
        slot_i: usize,
        placed: PlaceOutcome,
        corrects: bool,
        dec: &StepDecisions,
    ) -> Result<Option<StepOutcome>, FailureReason> {
        match placed {
            PlaceOutcome::Refused => {
                self.stats.count(&FailureReason::Unreachable);
                if self.unreachable_slots.len() != self.filled.len() {
                    self.unreachable_slots = vec![false; self.filled.len()];
                }
                self.unreachable_slots[slot_i] = true;
                Ok(None)
            }
            PlaceOutcome::Lost => Ok(Some(StepOutcome::Progress(Some(FailureReason::LostObject)))),
            PlaceOutcome::Placed { knocked_off } => {
                if knocked_off {
                    self.stats.count(&FailureReason::KnockedOffInGoal);
                }
                self.filled[slot_i] = true;
                self.fill_log.push(slot_i);
                self.buried.clear();
                self.rdl_nudges = 0;
                self.stats.transfers += 1;
                if corrects && self.version.fine_correction() {
                    return Ok(Some(
                        self.fine_correct(cell, task, slot_i, dec)?.outcome(slot_i),
                    ));
                }
                Ok(Some(StepOutcome::Transferred { slot: slot_i }))
            }
        }
    }

    /// The placement decision for slot `slot_i` and its execution
    /// ([`primitives::place`]): the decision's parameters if it has any,
    /// else TIGHTPUSHPLACE on a snapshot of B_goal taken with the arm above
    /// it at the transit height (push-to-place versions) or the straight
    /// lowering (V3). Stopping at placement decisions, the decision is kept
    /// ([`Self::pending_placement`]) and `None` returned before executing it.
    fn place_in(
        &mut self,
        cell: &mut dyn Cell,
        task: &PackingTask,
        tool_from_obj: &Pose,
        slot_i: usize,
        dec: &StepDecisions,
    ) -> Result<Option<PlaceOutcome>, FailureReason> {
        let m = self.params.motion;
        let transit = task.transit_z_m();
        let g = primitives::placement_geometry(&*cell, task, slot_i, tool_from_obj);
        let mut snapshot = None;
        let plan = if let Some(p) = dec.placement {
            PlacementPlan::Params(p)
        } else if let (Some(d), true) = (self.params.constant_push_m, self.version.push_to_place())
        {
            PlacementPlan::Pushes(vec![constant_push(
                task,
                &g.variant,
                d,
                self.params.push.raise_m,
            )])
        } else if self.version.push_to_place() {
            // snapshot of the goal bin without the arm in view
            let here = cell.tool_pose();
            cell.move_through(&[Waypoint::new(
                at_height(&here, transit),
                m.approach_speed_mps.max(0.1),
            )])?;
            let gcap = cell.capture(task.goal_camera)?;
            let plan = match push::tight_push_place(
                gcap.cloud(),
                &g.variant,
                &task.size_m,
                g.container_h_m,
                &self.params.push,
            ) {
                Ok(plans) => PlacementPlan::Pushes(plans),
                Err(f) => {
                    self.stats
                        .count(&FailureReason::PushFailed(f.reason().to_string()));
                    PlacementPlan::Lower
                }
            };
            snapshot = Some(gcap);
            plan
        } else {
            PlacementPlan::Lower
        };
        if self.pause.placement && dec.placement.is_none() {
            self.pending = Some(Pending::Placement(PendingPlacement {
                slot: slot_i,
                geometry: g,
                tool_from_obj: *tool_from_obj,
                plan,
                snapshot,
            }));
            return Ok(None);
        }
        let out = self.place_counted(cell, task, &g, tool_from_obj, &plan, &dec.residual)?;
        Ok(Some(out))
    }

    /// [`primitives::place`] by `plan`, its push length counted when it
    /// placed the object.
    fn place_counted(
        &mut self,
        cell: &mut dyn Cell,
        task: &PackingTask,
        g: &primitives::PlacementGeometry,
        tool_from_obj: &Pose,
        plan: &PlacementPlan,
        residual: &Residual,
    ) -> Result<PlaceOutcome, CellError> {
        let out = primitives::place(
            cell,
            task,
            g,
            tool_from_obj,
            plan,
            residual,
            &self.params.exec(),
        )?;
        if matches!(out, PlaceOutcome::Placed { .. }) {
            self.stats.push_distance_m += plan.push_distance_m(g);
        }
        Ok(out)
    }

    /// FINECORRECTION (Alg. 4) after a placement into `slot`: snapshot, act,
    /// repeat until the cloud agrees with the target (NoError), the
    /// per-object budget (4, Sec. VI-E) is spent, or the tick timeout passes.
    /// Each action is [`primitives::correct`]. Before each decision, a part
    /// no correction can fix ([`find_misplaced`]) is picked up and put back
    /// into B_init ([`Self::repick`]).
    fn fine_correct(
        &mut self,
        cell: &mut dyn Cell,
        task: &PackingTask,
        slot: usize,
        dec: &StepDecisions,
    ) -> Result<CorrectionEnd, FailureReason> {
        let deadline =
            cell.elapsed_ticks() + (self.params.correction_timeout_s / cell.tick_s()).ceil() as u64;
        self.correction_loop(cell, task, slot, deadline, None, dec)
    }

    /// FINECORRECTION's loop until `deadline_ticks`, starting with `first`
    /// (a decided action) if given, else with a snapshot.
    fn correction_loop(
        &mut self,
        cell: &mut dyn Cell,
        task: &PackingTask,
        slot: usize,
        deadline_ticks: u64,
        mut first: Option<crate::correction::CorrectionAction>,
        dec: &StepDecisions,
    ) -> Result<CorrectionEnd, FailureReason> {
        let m = self.params.motion;
        let ex = self.params.exec();
        // the slots of the bin being packed (every slot for a one-bin task),
        // checked against that bin's camera
        let bin = task.target.bin;
        let goals: Vec<SlotGoal> = task
            .target
            .slots
            .iter()
            .enumerate()
            .filter(|(_, s)| s.bin == bin)
            .map(|(i, s)| SlotGoal {
                pose: s.pose,
                size_m: s.size_m,
                twist_lag_rad: task.products[task.slot_product(i)].cup_twist_lag_rad,
            })
            .collect();
        // goal i of this bin is slot global[i] of the task
        let global: Vec<usize> = (0..task.target.slots.len())
            .filter(|&i| task.target.slots[i].bin == bin)
            .collect();
        let transit = task.transit_z_m();
        let cp = self.params.correction.clone();
        let n_goals = goals.len();
        self.correction
            .entry(bin)
            .or_insert_with(|| FineCorrection::new(cp, n_goals));
        loop {
            let action = match first.take() {
                Some(a) => a,
                None => {
                    if cell.elapsed_ticks() >= deadline_ticks {
                        self.stats.count(&FailureReason::CorrectionTimeout);
                        break;
                    }
                    // snapshot without the arm in view
                    let cur = cell.tool_pose();
                    let z = transit.max(cur.translation.z);
                    let home_high = at_height(&task.home, z);
                    match cell.move_through(&[
                        Waypoint::new(at_height(&cur, z), m.approach_speed_mps.max(0.1)),
                        Waypoint::new(home_high, m.transit_speed_mps),
                    ]) {
                        Ok(_) => {}
                        Err(CellError::Unreachable(_)) => {
                            self.stats.count(&FailureReason::Unreachable);
                            break;
                        }
                        Err(e) => return Err(e.into()),
                    }
                    let cap = cell.capture(task.goal_camera)?;
                    let cp = &self.params.correction;
                    let segs = top_face_segments(cap.cloud(), &goals, &task.target.bin_pose, cp);
                    let repicks_left =
                        self.repicks.get(&bin).copied().unwrap_or(0) < cp.max_repicks;
                    let presses_left =
                        self.presses.get(&bin).copied().unwrap_or(0) < cp.max_presses;
                    if repicks_left || presses_left {
                        let placed: Vec<Option<usize>> = global
                            .iter()
                            .map(|&g| self.fill_log.iter().rposition(|&f| f == g))
                            .collect();
                        let misplaced = find_misplaced(&segs, &goals, &placed, cp);
                        let press_depth = cp.press_depth_m;
                        // a face the cup can seal on (within 3/4 of its
                        // alignment tolerance) is re-picked, not where a
                        // re-pick failed
                        let tilt_max = 0.75 * task.align_tolerance_rad;
                        let tried = &self.repick_tried;
                        let next = misplaced.iter().find(|m| {
                            m.tilt_rad <= tilt_max
                                && !tried.iter().any(|t| (t.xy() - m.pick_m.xy()).norm() < 0.02)
                        });
                        if let (true, Some(m)) = (repicks_left, next) {
                            if self.repick(cell, task, bin, m, m.slot.map(|i| (i, global[i])))? {
                                return Ok(CorrectionEnd::Repicked);
                            }
                            continue;
                        }
                        // a face too tilted for the cup, of a part lying
                        // along its slot (`Misplaced::face_fits_slot`), is
                        // pressed flat at its raised end, once per place
                        let pressed = &self.press_tried;
                        let tilted = misplaced.iter().find(|m| {
                            m.tilt_rad > tilt_max
                                && m.face_fits_slot
                                && !pressed
                                    .iter()
                                    .any(|t| (t.xy() - m.press_m.xy()).norm() < 0.01)
                        });
                        if let (true, Some(m)) = (presses_left, tilted) {
                            *self.presses.entry(bin).or_insert(0) += 1;
                            self.press_tried.push(m.press_m);
                            match primitives::press_flat(
                                cell,
                                task,
                                &m.press_m,
                                m.flat_top_z_m,
                                press_depth,
                                &ex,
                            ) {
                                // out of the arm's reach: not pressed (the
                                // place is not tried again)
                                Ok(()) => self.stats.count(&FailureReason::PressedTilted),
                                Err(CellError::Unreachable(_)) => {
                                    self.stats.count(&FailureReason::Unreachable)
                                }
                                Err(e) => return Err(e.into()),
                            }
                            continue;
                        }
                    }
                    let fc = self.correction.get_mut(&bin).expect("inserted above");
                    let action = match fc.next_action_on(
                        cap.cloud(),
                        &segs,
                        &goals,
                        &task.target.bin_pose,
                    ) {
                        CorrectionDecision::Act(a) => a,
                        CorrectionDecision::Done => break,
                        CorrectionDecision::BudgetExhausted | CorrectionDecision::NoProgress => {
                            break
                        }
                    };
                    if self.pause.correction {
                        self.pending = Some(Pending::Correction(PendingCorrection {
                            placed_slot: slot,
                            action,
                            capture: cap,
                            deadline_ticks,
                        }));
                        return Ok(CorrectionEnd::Paused);
                    }
                    action
                }
            };
            match primitives::correct(cell, task, &action, dec.residual.correct_xy_m, &ex)? {
                CorrectionOutcome::Done => self.stats.corrections += 1,
                CorrectionOutcome::Refused => {
                    // a correction the arm cannot execute (refused before
                    // that motion moved): stop correcting this placement
                    self.stats.count(&FailureReason::Unreachable);
                    break;
                }
            }
        }
        Ok(CorrectionEnd::Finished)
    }

    /// Pick the raised part `m` out of goal bin `bin` and put it back into
    /// B_init ([`primitives::put_back`]); its slot (`slot`: its index among
    /// goal bin `bin`'s goals and in the task; `None` for a part beyond the
    /// slots filled) is open again and its corrections forgotten
    /// ([`FailureReason::MisplacedInGoal`]).
    /// False when the cup did not seal
    /// or the cell refused the pick: the point is not tried again this run,
    /// and correction goes on. Not in the paper.
    fn repick(
        &mut self,
        cell: &mut dyn Cell,
        task: &PackingTask,
        bin: usize,
        m: &Misplaced,
        slot: Option<(usize, usize)>,
    ) -> Result<bool, FailureReason> {
        let ex = self.params.exec();
        self.stats.picks += 1;
        *self.repicks.entry(bin).or_insert(0) += 1;
        match primitives::pick(cell, task, &m.pick_m, m.yaw_rad, [0.0; 2], &ex.motion)? {
            PickOutcome::Sealed => {
                // counted by the step's outcome
                primitives::put_back(cell, task, &ex)?;
                if let Some((local, slot)) = slot {
                    if let Some(f) = self.filled.get_mut(slot) {
                        *f = false;
                    }
                    self.fill_log.retain(|&f| f != slot);
                    if let Some(fc) = self.correction.get_mut(&bin) {
                        fc.forget_slot(local);
                    }
                }
                Ok(true)
            }
            PickOutcome::Missed => {
                self.stats.count(&FailureReason::PickFailed);
                self.repick_tried.push(m.pick_m);
                Ok(false)
            }
            PickOutcome::Refused => {
                self.stats.picks -= 1;
                *self.repicks.entry(bin).or_insert(0) -= 1;
                self.stats.count(&FailureReason::Unreachable);
                self.repick_tried.push(m.pick_m);
                Ok(false)
            }
        }
    }

    /// One step with the decisions of an outer policy at the named decision
    /// points ([`StepDecisions`]); [`PackingPolicy::step`] is this with the
    /// default (the pipeline decides everything).
    pub fn step_with(
        &mut self,
        cell: &mut dyn Cell,
        task: &PackingTask,
        dec: &StepDecisions,
    ) -> StepOutcome {
        self.pending = None;
        if self.filled.len() != task.target.slots.len() {
            self.filled = vec![false; task.target.slots.len()];
        }
        if self.next_slot().is_none() {
            if self.filled.iter().all(|f| *f) {
                return StepOutcome::Done;
            }
            // every slot left was refused as out of the arm's reach
            return StepOutcome::Failed(FailureReason::Unreachable);
        }
        let r = self.sense_and_pick(cell, task, dec);
        self.finish_step(cell, r)
    }

    /// The outcome of a step in which the cell refused the pick of every
    /// candidate: recoverable, until [`REFUSED_PICK_STEPS`] such steps in a
    /// row end the run ([`FailureReason::ObjectsOutOfReach`]).
    fn all_picks_refused(&mut self, streak: usize) -> StepOutcome {
        self.refused_pick_steps = streak + 1;
        if self.refused_pick_steps >= REFUSED_PICK_STEPS {
            StepOutcome::Failed(FailureReason::ObjectsOutOfReach)
        } else {
            StepOutcome::Progress(Some(FailureReason::Unreachable))
        }
    }

    /// One step that stops at its placement decision: as [`Self::step_with`]
    /// (with `dec`'s residual; its placement is left to the pipeline), but
    /// where the pipeline has decided how to place the held object it
    /// returns [`StepOutcome::Placing`] before executing it, the decision
    /// kept ([`Self::pending_placement`]). [`Self::resume_placement`] with
    /// the pipeline's own decision then does exactly what the uninterrupted
    /// step would have done, so a run of these pairs is the pipeline's run
    /// bit for bit; with another decision, that one is executed. This is how
    /// `PackPlace-v0` puts its step boundary at the decision point: the
    /// observation and the scripted action are those of the decision.
    pub fn step_to_placement(
        &mut self,
        cell: &mut dyn Cell,
        task: &PackingTask,
        dec: &StepDecisions,
    ) -> StepOutcome {
        self.step_to_decision(cell, task, dec, DecisionPoints::PLACEMENT)
    }

    /// One step that stops at the first of `points` it meets: as
    /// [`Self::step_with`] (with `dec`'s residual; its placement is left to
    /// the pipeline), but at a decision point in `points` it returns
    /// [`StepOutcome::Placing`] (placement) or [`StepOutcome::Deciding`]
    /// (pick, topple, correction) before acting on it, the decision kept
    /// ([`Self::pending`]). [`Self::resume`] goes on from there: with
    /// [`Choice::Own`] it does exactly what the uninterrupted step would
    /// have done, so a run of such steps and resumes is the pipeline's run
    /// bit for bit; with another choice, that one is executed.
    /// `PackPrimitive-v1` puts its step boundaries at every decision point.
    pub fn step_to_decision(
        &mut self,
        cell: &mut dyn Cell,
        task: &PackingTask,
        dec: &StepDecisions,
        points: DecisionPoints,
    ) -> StepOutcome {
        let dec = StepDecisions {
            placement: None,
            ..*dec
        };
        self.pause = points;
        let out = self.step_with(cell, task, &dec);
        self.pause = DecisionPoints::NONE;
        out
    }

    /// The decision the last [`Self::step_to_decision`] or [`Self::resume`]
    /// stopped at, if it did.
    pub fn pending(&self) -> Option<&Pending> {
        self.pending.as_ref()
    }

    /// The placement decision the last [`Self::step_to_placement`] (or
    /// [`Self::resume_placement`]) stopped at, if it did.
    pub fn pending_placement(&self) -> Option<&PendingPlacement> {
        match &self.pending {
            Some(Pending::Placement(p)) => Some(p),
            _ => None,
        }
    }

    /// Go on with the step stopped at a placement decision: execute
    /// `choice` (`None`: the pipeline's own decision), then what the step
    /// does after a placement (fine correction for V1; the next slot if the
    /// cell refused this one, which may stop at that slot's decision again:
    /// [`StepOutcome::Placing`]). `residual` shifts the placement's and the
    /// corrections' waypoints. Without a pending decision: `Progress(None)`,
    /// nothing done.
    pub fn resume_placement(
        &mut self,
        cell: &mut dyn Cell,
        task: &PackingTask,
        choice: Option<PlacementPlan>,
        residual: &Residual,
    ) -> StepOutcome {
        if self.pending_placement().is_none() {
            return StepOutcome::Progress(None);
        }
        let choice = choice.map_or(Choice::Own, Choice::Placement);
        self.resume(cell, task, choice, residual, DecisionPoints::PLACEMENT)
    }

    /// Go on with the step stopped at the pending decision: `choice` decides
    /// it ([`Choice::Own`]: the pipeline's own decision; a choice of another
    /// kind than the pending decision's counts as `Own`), then the step goes
    /// on to its end or to the next of `points`. `residual` shifts the
    /// primitives' waypoints from here on. Without a pending decision:
    /// `Progress(None)`, nothing done.
    pub fn resume(
        &mut self,
        cell: &mut dyn Cell,
        task: &PackingTask,
        choice: Choice,
        residual: &Residual,
        points: DecisionPoints,
    ) -> StepOutcome {
        let Some(p) = self.pending.take() else {
            return StepOutcome::Progress(None);
        };
        let dec = StepDecisions {
            placement: None,
            residual: *residual,
        };
        self.pause = points;
        let r = self.resume_inner(cell, task, p, choice, &dec);
        self.pause = DecisionPoints::NONE;
        self.finish_step(cell, r)
    }

    fn resume_inner(
        &mut self,
        cell: &mut dyn Cell,
        task: &PackingTask,
        pending: Pending,
        choice: Choice,
        dec: &StepDecisions,
    ) -> Result<StepOutcome, FailureReason> {
        // the object in hand (topple, placement, correction) is the active
        // product; a pick decision sets it per candidate
        let held = &*task.for_product(self.active_product);
        match pending {
            Pending::Pick(mut p) => {
                if let Choice::Pick(j) = choice {
                    let j = j.min(p.candidates.len().saturating_sub(1));
                    p.candidates[..=j].rotate_right(1);
                }
                self.pick_from(cell, task, p, dec)
            }
            Pending::Topple(p) => {
                let tp = match choice {
                    Choice::Topple(tp) => tp,
                    _ => self.params.topple,
                };
                self.topple(cell, held, &p.capture, &p.held_pose, &p.tool, &tp, dec)
            }
            Pending::Placement(p) => {
                let plan = match choice {
                    Choice::Placement(plan) => plan,
                    _ => p.plan.clone(),
                };
                let placed = self.place_counted(
                    cell,
                    held,
                    &p.geometry,
                    &p.tool_from_obj,
                    &plan,
                    &dec.residual,
                )?;
                match self.after_placement(cell, held, p.slot, placed, true, dec)? {
                    Some(out) => Ok(out),
                    None => self.place_any(cell, held, Some(&p.tool_from_obj), dec),
                }
            }
            Pending::Correction(p) => {
                let mut action = p.action;
                let first = match choice {
                    Choice::Correction { stop: true, .. } => None,
                    Choice::Correction {
                        shift_m, yaw_rad, ..
                    } => {
                        if shift_m != [0.0; 2] {
                            action.push_m += Vector3::new(shift_m[0], shift_m[1], 0.0);
                        }
                        if yaw_rad != 0.0 && action.kind == crate::correction::CorrectionKind::Pull
                        {
                            action.yaw_rad += yaw_rad;
                        }
                        Some(action)
                    }
                    _ => Some(action),
                };
                let end = match first {
                    Some(a) => self.correction_loop(
                        cell,
                        held,
                        p.placed_slot,
                        p.deadline_ticks,
                        Some(a),
                        dec,
                    )?,
                    None => CorrectionEnd::Finished,
                };
                Ok(end.outcome(p.placed_slot))
            }
        }
    }

    /// The end of every step: failures counted (refusals where they
    /// happened), the suction released after a recoverable failure, cell
    /// errors terminal.
    fn finish_step(
        &mut self,
        cell: &mut dyn Cell,
        r: Result<StepOutcome, FailureReason>,
    ) -> StepOutcome {
        let out = self.finish_outcome(cell, r);
        match &out {
            StepOutcome::Progress(Some(FailureReason::Nudged)) => self.nudge_streak += 1,
            // a decision point is within a step
            StepOutcome::Deciding(_) | StepOutcome::Placing { .. } => {}
            _ => self.nudge_streak = 0,
        }
        out
    }

    fn finish_outcome(
        &mut self,
        cell: &mut dyn Cell,
        r: Result<StepOutcome, FailureReason>,
    ) -> StepOutcome {
        match r {
            Ok(StepOutcome::Progress(Some(r))) => {
                // refusals are counted where they happened
                if r != FailureReason::Unreachable {
                    self.stats.count(&r);
                }
                if cell.vacuum_ok() {
                    let _ = cell.suction(false);
                }
                StepOutcome::Progress(Some(r))
            }
            Ok(o) => o,
            Err(FailureReason::NoObjectsSeen) => StepOutcome::Failed(FailureReason::NoObjectsSeen),
            Err(r) => {
                self.stats.count(&r);
                if cell.vacuum_ok() {
                    let _ = cell.suction(false);
                }
                if matches!(r, FailureReason::Cell(_)) {
                    StepOutcome::Failed(r)
                } else {
                    StepOutcome::Progress(Some(r))
                }
            }
        }
    }
}

impl PackingPolicy for ScriptedPipeline {
    fn name(&self) -> String {
        self.version.name().to_string()
    }

    fn reset(&mut self, task: &PackingTask, seed: u64) {
        self.stats = PolicyStats::default();
        self.filled = vec![false; task.target.slots.len()];
        self.noise = NoiseModel::new(self.noise_level, seed);
        self.correction.clear();
        self.topple_history.clear();
        self.buried.clear();
        self.push_history.clear();
        self.rdl_nudges = 0;
        self.nudge_streak = 0;
        self.unreachable_slots = vec![false; task.target.slots.len()];
        self.refused_pick_steps = 0;
        self.pending = None;
        self.active_product = 0;
        self.repicks.clear();
        self.repick_tried.clear();
        self.presses.clear();
        self.press_tried.clear();
        self.fill_log.clear();
    }

    fn step(&mut self, cell: &mut dyn Cell, task: &PackingTask) -> StepOutcome {
        self.step_with(cell, task, &StepDecisions::default())
    }

    fn stats(&self) -> PolicyStats {
        self.stats.clone()
    }
}
