//! Fine correction with push and pull primitives (Sec. IV-D, Alg. 4;
//! evaluation settings from Sec. VI-E: at most 4 corrections per object,
//! `tau = 5 mm`).
//!
//! One call of [`fine_correction_step`] is one pass of Alg. 4's `repeat`
//! body: segment the top faces in the goal bin's point cloud
//! ([`crate::perception::top_faces`]), order them by distance to the pivot
//! corner, and return the first correction found (a tilted face first, then
//! a horizontal offset), or `None` when the cloud agrees with the target
//! arrangement. The caller executes the action, takes a new snapshot and
//! calls again, until `None` or its timeout (counted in ticks);
//! [`FineCorrection`] keeps the per-object budget.
//!
//! ## How actions are executed (contract with the pipeline)
//! * [`CorrectionKind::Tilt`] — a side push, suction off: the tool tip is
//!   placed at [`CorrectionAction::start`] (beside the raised edge of the
//!   tilted face, below that edge, above anything under it), then moved in a
//!   straight line by [`CorrectionAction::push_m`] (planar, along the XY
//!   projection of the face normal times `alpha`, Alg. 4 line 7), then lifted
//!   straight up. The cup strikes the object's raised end face and slides it
//!   off whatever it leans on.
//! * [`CorrectionKind::Pull`] — a suction drag (PULLTOWARDS, line 12): the
//!   tool descends onto the top face centre at [`CorrectionAction::start`],
//!   turns suction on, moves by `push_m` (planar, the segment centre to the
//!   slot centre) while turning by [`CorrectionAction::yaw_rad`] about its
//!   axis (the turn that lines the face's long axis up with the slot's; for
//!   a near-square slot, [`SQUARE_SLOT_RATIO`], its edges modulo a quarter
//!   turn), turns suction off and lifts. The object stays on its support; the
//!   vacuum only provides the grip (a flat top face is within the cup's
//!   alignment tolerance, a tilted one is not: tilted faces are pushed).
//!
//! ## Deviations, stated
//! * Line 5 tests "∃ x ∈ X^i: normal(x)·N_s ≤ 1 − ε". Per-point normals of a
//!   depth image are noisy at edges, so the test uses the normal of the
//!   least-squares plane of the segment (trimmed of outliers); for a planar
//!   face the two agree.
//! * HAUSDORFF(p̂^i, X^i) is computed in the support plane, between the slot's
//!   footprint rectangle (sampled at the voxel size) and the planar
//!   projection of the segment.
//! * Segments are associated with slots greedily by planar distance (the
//!   arrangement is unlabelled, Sec. III); slots without a segment (not yet
//!   filled) are never corrected.
//!
//! ## Additions, not in the paper
//! * A slot moved after its budget was spent gets one fresh budget
//!   ([`CorrectionParams::refresh_growth_m`]).
//! * A part no push or pull can turn (on the wrong face, on top of another)
//!   shows as a top face standing too high for the slots under it
//!   ([`find_misplaced`], [`CorrectionParams::repick_rise_fraction`]); the
//!   pipeline picks it up and puts it back into B_init, and its slot is
//!   filled again from there.

use crate::geometry::{pose_is_finite, tool_at, wrap_half_pi, wrap_quarter_pi};
use crate::perception::top_faces::SlotRect;
pub use crate::perception::top_faces::{top_face_segments, TopFaceSegment};
use nalgebra::{Point3, Vector2, Vector3};
// FxHash: the Hausdorff grid hashes small integer keys many times per
// correction; no result depends on iteration order.
use rustc_hash::FxHashMap as HashMap;
use std::f64::consts::PI;
use tightpack_env::arrangement::TargetArrangement;
use tightpack_env::geom::{MASK_NONE, MASK_TOOL};
use tightpack_env::{PointCloud, Pose};

/// Which corner of the arrangement is the pivot `x_pivot` (in the bin frame).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum PivotCorner {
    /// Smallest x, smallest y.
    #[default]
    MinXMinY,
    /// Largest x, smallest y.
    MaxXMinY,
    /// Smallest x, largest y.
    MinXMaxY,
    /// Largest x, largest y.
    MaxXMaxY,
}

/// Parameters of FINECORRECTION (Alg. 4).
#[derive(Debug, Clone, PartialEq)]
pub struct CorrectionParams {
    /// Offset threshold `tau` on the Hausdorff distance (m). Paper: 5 mm.
    pub tau_m: f64,
    /// Tilt threshold `eps` of line 5: a face is tilted when
    /// `n · N_s <= 1 - normal_eps`. Default `1 - cos 3°`.
    pub normal_eps: f64,
    /// Push length per unit of projected normal `alpha` (m). Default 0.06 m:
    /// a bar tilted 22° (one end on a neighbour) is pushed 22 mm.
    pub alpha_m: f64,
    /// Shortest tilt push (m).
    pub min_push_m: f64,
    /// Corrections allowed per slot (Sec. VI-E: 4).
    pub max_per_object: usize,
    /// The pivot corner.
    pub pivot: PivotCorner,
    /// Voxel size of the down-sampled cloud (m).
    pub voxel_m: f64,
    /// Neighbourhood radius of the per-point normals (m).
    pub normal_radius_m: f64,
    /// Points whose normal has `n_z` below this are side faces (cos 60°).
    pub side_face_min_nz: f64,
    /// Points less than this above a slot's bottom are floor (m).
    pub floor_margin_m: f64,
    /// How far above the highest slot top a top face may lie (m).
    pub max_rise_m: f64,
    /// Margin around the arrangement's footprint kept as the region of
    /// interest (m); everything outside is background or bin.
    pub region_margin_m: f64,
    /// Smallest segment (voxels).
    pub min_segment_voxels: usize,
    /// Largest planar distance from a segment centre to its slot (m).
    pub assoc_radius_m: f64,
    /// Plane-fit residual above which a point is trimmed (m).
    pub plane_trim_m: f64,
    /// In each planar cell, points lower than the cell's top by more than
    /// this are hidden surfaces (side faces) and dropped (m).
    pub top_band_m: f64,
    /// Segments narrower than this across their narrow axis are edge debris
    /// (m).
    pub min_segment_width_m: f64,
    /// Clearance between the tool cup and the object before a side push (m).
    pub push_clearance_m: f64,
    /// Radius of the tool cup (m), for placing side pushes.
    pub cup_radius_m: f64,
    /// Pull yaw corrections smaller than this are dropped (rad).
    pub min_yaw_rad: f64,
    /// Least decrease of a slot's Hausdorff error `beta` that a pull must
    /// bring for the slot to be pulled again (m); 0, the default, turns the
    /// rule off (the paper's Alg. 4, bounded by `max_per_object` only). A
    /// slot whose pull left `beta` within this of its value before the pull
    /// is *settled*: not pulled again until its error grows by more than
    /// this (a later placement moved it) or its face tilts. It trades
    /// accuracy for corrections: on 20 V1 piles at low noise, 1 mm gave
    /// 8.7 corrections per bin instead of 10.9 but a pose recall at 5 mm of
    /// 0.91 instead of 0.99 (the pulls at a `beta` just above `tau` still
    /// bring the object closer).
    pub min_progress_m: f64,
    /// How far a pull drags past its end before coming back to it (m); 0,
    /// the default, drags straight to the end (Alg. 4 line 12). The cup is
    /// compliant (a spring, Sec. VI-A's model): while static friction holds
    /// the object the spring stretches, so a drag of a few millimetres can
    /// leave the object where it was; dragging past and back moves it by
    /// about the commanded distance when the overshoot is about that lag.
    pub pull_overshoot_m: f64,
    /// How far a pull's turn goes past its end yaw before coming back to it,
    /// as a fraction of the slot's cup twist lag
    /// ([`SlotGoal::twist_lag_rad`]). Not in the paper: 0 turns straight to
    /// the end (Alg. 4 line 12). Default 1. The cup is a torsion spring too
    /// (Sec. VI-A's compliant cup): while static friction holds the object,
    /// the first part of a turn only winds the spring, so a turn smaller
    /// than the lag leaves the object where it was (pulls of 5 deg left a
    /// toothpaste box 5 deg off, pull after pull: its lag is 6 deg). Turning
    /// past by the lag and back turns the object by the commanded angle;
    /// the way back unwinds the spring without turning the object back.
    /// Beyond 1 every turn overshoots by the excess, and a pull after a
    /// pull swings the object to and fro.
    pub pull_yaw_overshoot_fraction: f64,
    /// A slot that has used its `max_per_object` corrections gets a fresh
    /// budget, once, when its error `beta` has grown by more than this
    /// since its last pull (m): something else (a later placement, another
    /// slot's correction) moved its object after its corrections were
    /// spent. 0 turns the rule off (the paper's Alg. 4, bounded by
    /// `max_per_object` only). Default 5 mm (`tau`).
    pub refresh_growth_m: f64,
    /// Re-pick (not in the paper): a top face in the goal bin that stands
    /// higher than the top of the slots under it by more than this fraction
    /// of their object's smallest side is a part on the wrong face, on top
    /// of another, or lying across a neighbour, which no push or pull turns
    /// ([`find_misplaced`]); the pipeline picks it up and puts it back into
    /// B_init. 0 turns the check off (the paper's Alg. 4). Default 0.4
    /// (14 mm for the soap bar; a bar on its narrow face stands 32 mm
    /// higher, one on its end 58 mm). The bound is lowered to half the gap
    /// between the slot's height and the nearest other height of its
    /// object, but not below [`REPICK_MIN_RISE_M`], so that a face standing
    /// nearer another face's height than its own counts: a toothpaste box
    /// (19 x 4.5 x 3.5 cm) on its narrow face stands only 10 mm higher
    /// (bound 5 mm).
    pub repick_rise_fraction: f64,
    /// Re-pick attempts (sealed or not) allowed per goal bin and run
    /// ([`Self::repick_rise_fraction`]). Default 4.
    pub max_repicks: usize,
    /// Presses allowed per goal bin and run of a raised part whose top face
    /// is tilted beyond what the cup seals on (3/4 of the tool's alignment
    /// tolerance), so that it cannot be re-picked: the cup, vacuum off,
    /// pushes its raised end down ([`Misplaced::press_m`]) and the part,
    /// resting on a neighbour's edge or leaning on a wall, slides off and
    /// lies flat. Each place is pressed once per run. 0 turns it off (as
    /// before; the paper has neither the re-pick nor this). Default 4. Not
    /// in the paper.
    pub max_presses: usize,
    /// How far below the flat top height ([`Misplaced::flat_top_z_m`]) a
    /// press drives the cup's tip (m): within the cup's 5 mm axial travel,
    /// so that a part already flat is pressed by the cup's spring only.
    /// Default 0.003.
    pub press_depth_m: f64,
}

impl Default for CorrectionParams {
    fn default() -> Self {
        Self {
            tau_m: 0.005,
            normal_eps: 1.0 - 3.0_f64.to_radians().cos(),
            alpha_m: 0.06,
            min_push_m: 0.005,
            max_per_object: 4,
            pivot: PivotCorner::MinXMinY,
            voxel_m: 0.0025,
            normal_radius_m: 0.006,
            side_face_min_nz: 0.5,
            floor_margin_m: 0.005,
            max_rise_m: 0.06,
            region_margin_m: 0.03,
            min_segment_voxels: 25,
            assoc_radius_m: 0.045,
            plane_trim_m: 0.0012,
            top_band_m: 0.002,
            min_segment_width_m: 0.01,
            push_clearance_m: 0.004,
            cup_radius_m: 0.01,
            min_yaw_rad: 0.5_f64.to_radians(),
            min_progress_m: 0.0,
            pull_overshoot_m: 0.0,
            pull_yaw_overshoot_fraction: 1.0,
            refresh_growth_m: 0.005,
            repick_rise_fraction: 0.4,
            max_repicks: 4,
            max_presses: 4,
            press_depth_m: 0.003,
        }
    }
}

impl CorrectionParams {
    /// Whether every parameter is in range (finite, positive where a size).
    pub(crate) fn valid(&self) -> bool {
        let pos = [
            self.tau_m,
            self.alpha_m,
            self.voxel_m,
            self.normal_radius_m,
            self.assoc_radius_m,
            self.plane_trim_m,
            self.top_band_m,
        ];
        let nonneg = [
            self.normal_eps,
            self.min_push_m,
            self.floor_margin_m,
            self.max_rise_m,
            self.region_margin_m,
            self.push_clearance_m,
            self.cup_radius_m,
            self.min_yaw_rad,
            self.min_segment_width_m,
            self.min_progress_m,
            self.pull_overshoot_m,
            self.pull_yaw_overshoot_fraction,
            self.refresh_growth_m,
            self.repick_rise_fraction,
            self.press_depth_m,
        ];
        pos.iter().all(|v| v.is_finite() && *v > 0.0)
            && nonneg.iter().all(|v| v.is_finite() && *v >= 0.0)
            && self.side_face_min_nz.is_finite()
            && (0.0..1.0).contains(&self.side_face_min_nz)
            && self.min_segment_voxels >= 3
    }
}

/// One slot as the correction sees it: the goal pose and full extents.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SlotGoal {
    /// Goal pose of the object's centre (world).
    pub pose: Pose,
    /// Full extents in the object's frame (m).
    pub size_m: Vector3<f64>,
    /// How far a pull's turn winds the compliant cup before static friction
    /// lets the slot's object turn (rad; 0: unknown, no yaw overshoot):
    /// [`crate::pipeline::cup_twist_lag_rad`] of its product
    /// ([`CorrectionParams::pull_yaw_overshoot_fraction`]).
    pub twist_lag_rad: f64,
}

/// What a correction does (see the module docs for the execution contract).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum CorrectionKind {
    /// Side push of a tilted object (Alg. 4 lines 5-9).
    Tilt,
    /// Suction drag of an offset object towards its slot (lines 10-13).
    Pull,
}

impl CorrectionKind {
    /// Stable lower-case name.
    pub fn name(self) -> &'static str {
        match self {
            CorrectionKind::Tilt => "tilt",
            CorrectionKind::Pull => "pull",
        }
    }
}

/// One corrective action.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CorrectionAction {
    /// Tilt push or pull.
    pub kind: CorrectionKind,
    /// Index of the slot being corrected, among the goals FINECORRECTION was
    /// given (the pipeline gives it the slots of the goal bin it checks).
    pub slot: usize,
    /// Tool pose (cup tip, top-down, yaw only) to start from.
    pub start: Pose,
    /// Planar tool motion from `start` (m, z = 0).
    pub push_m: Vector3<f64>,
    /// Tool yaw change during the motion (rad; 0 for Tilt).
    pub yaw_rad: f64,
    /// Whether suction is on during the motion.
    pub suction: bool,
    /// The detected error: tilt angle (rad) for Tilt, Hausdorff distance
    /// `beta` (m) for Pull.
    pub error: f64,
    /// A pull's drag past its end and back (m; 0 for Tilt and by default,
    /// [`CorrectionParams::pull_overshoot_m`]).
    pub overshoot_m: f64,
    /// A pull's turn past its end yaw and back (rad, >= 0, applied in the
    /// turn's direction; 0 for Tilt and for a pull without a turn):
    /// [`CorrectionParams::pull_yaw_overshoot_fraction`] of the slot's
    /// [`SlotGoal::twist_lag_rad`].
    pub yaw_overshoot_rad: f64,
}

/// Result of [`FineCorrection::next_action`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum CorrectionDecision {
    /// Execute this action, then snapshot and ask again.
    Act(CorrectionAction),
    /// The cloud agrees with the arrangement (NoError).
    Done,
    /// Errors remain, but every erroneous slot has used its budget.
    BudgetExhausted,
    /// Errors remain, but every erroneous slot has either used its budget
    /// or is settled: its last pull did not lower its error by
    /// [`CorrectionParams::min_progress_m`] (at least one is settled).
    NoProgress,
}

/// Alg. 4's outer loop state: per-slot correction counts (at most
/// `max_per_object` each, Sec. VI-E).
#[derive(Debug, Clone)]
pub struct FineCorrection {
    params: CorrectionParams,
    counts: Vec<usize>,
    /// Per slot: the error `beta` (m) seen when its last pull was issued
    /// (`None` before any, or after a tilt push).
    last_pull_beta: Vec<Option<f64>>,
    /// Per slot: the error at which it was settled (no progress), if it is.
    settled_beta: Vec<Option<f64>>,
    /// Per slot: whether its budget was refreshed
    /// ([`CorrectionParams::refresh_growth_m`]).
    refreshed: Vec<bool>,
}

impl FineCorrection {
    /// A fresh budget for `num_slots` slots.
    pub fn new(params: CorrectionParams, num_slots: usize) -> Self {
        Self {
            params,
            counts: vec![0; num_slots],
            last_pull_beta: vec![None; num_slots],
            settled_beta: vec![None; num_slots],
            refreshed: vec![false; num_slots],
        }
    }

    /// Slots settled by the no-progress rule
    /// ([`CorrectionParams::min_progress_m`]).
    pub fn settled(&self) -> Vec<usize> {
        (0..self.settled_beta.len())
            .filter(|&s| self.settled_beta[s].is_some())
            .collect()
    }

    /// The parameters.
    pub fn params(&self) -> &CorrectionParams {
        &self.params
    }

    /// Corrections issued so far, per slot.
    pub fn counts(&self) -> &[usize] {
        &self.counts
    }

    /// Corrections issued so far in total.
    pub fn total(&self) -> usize {
        self.counts.iter().sum()
    }

    /// The next action for slots that still have budget (the action is
    /// counted), or why there is none.
    pub fn next_action(
        &mut self,
        cloud: &PointCloud,
        target: &TargetArrangement,
    ) -> CorrectionDecision {
        let goals = goals_of(target);
        self.next_action_goals(cloud, &goals, &target.bin_pose)
    }

    /// [`FineCorrection::next_action`] on explicit slot goals.
    pub fn next_action_goals(
        &mut self,
        cloud: &PointCloud,
        goals: &[SlotGoal],
        bin_pose: &Pose,
    ) -> CorrectionDecision {
        // TOPFACESEGMENTS once; every pass reads the same segments.
        let segs = top_face_segments(cloud, goals, bin_pose, &self.params);
        self.next_action_on(cloud, &segs, goals, bin_pose)
    }

    /// [`FineCorrection::next_action_goals`] on the segments `segs`
    /// ([`top_face_segments`] of `cloud` with these parameters), computed
    /// once by a caller that reads them for [`find_misplaced`] too.
    pub fn next_action_on(
        &mut self,
        cloud: &PointCloud,
        segs: &[TopFaceSegment],
        goals: &[SlotGoal],
        bin_pose: &Pose,
    ) -> CorrectionDecision {
        if self.counts.len() < goals.len() {
            self.counts.resize(goals.len(), 0);
            self.last_pull_beta.resize(goals.len(), None);
            self.settled_beta.resize(goals.len(), None);
        }
        if self.refreshed.len() < goals.len() {
            self.refreshed.resize(goals.len(), false);
        }
        let max = self.params.max_per_object;
        let margin = self.params.min_progress_m;
        let free = correction_pass_on(cloud, segs, goals, bin_pose, &self.params, &|_| true);
        if free.is_none() {
            return CorrectionDecision::Done;
        }
        // Slots passed over in this decision: settled ones whose error has
        // not grown, and ones settled now.
        let mut skip = vec![false; goals.len()];
        let mut any_settled = false;
        loop {
            let counts = &self.counts;
            let pass = correction_pass_on(cloud, segs, goals, bin_pose, &self.params, &|s| {
                counts[s] < max && !skip[s]
            });
            let Some(a) = pass else {
                if self.refresh_disturbed(cloud, segs, goals, bin_pose) {
                    continue;
                }
                return if any_settled {
                    CorrectionDecision::NoProgress
                } else {
                    CorrectionDecision::BudgetExhausted
                };
            };
            let s = a.slot;
            if margin > 0.0 && a.kind == CorrectionKind::Pull {
                if let Some(at) = self.settled_beta[s] {
                    if a.error <= at + margin {
                        skip[s] = true;
                        any_settled = true;
                        continue;
                    }
                    // moved since it was settled: correct it again
                    self.settled_beta[s] = None;
                } else if let Some(prev) = self.last_pull_beta[s] {
                    if a.error > prev - margin {
                        self.settled_beta[s] = Some(a.error);
                        skip[s] = true;
                        any_settled = true;
                        continue;
                    }
                }
            }
            if a.kind == CorrectionKind::Tilt {
                self.settled_beta[s] = None;
            }
            self.last_pull_beta[s] = (a.kind == CorrectionKind::Pull).then_some(a.error);
            self.counts[s] += 1;
            return CorrectionDecision::Act(a);
        }
    }
}

impl FineCorrection {
    /// Give a fresh budget to the slots that have used theirs, not been
    /// refreshed yet, and whose error has grown by more than
    /// [`CorrectionParams::refresh_growth_m`] since their last pull (every
    /// erroneous slot is visited once, in pivot order). Returns whether any
    /// was refreshed.
    fn refresh_disturbed(
        &mut self,
        cloud: &PointCloud,
        segs: &[TopFaceSegment],
        goals: &[SlotGoal],
        bin_pose: &Pose,
    ) -> bool {
        let growth = self.params.refresh_growth_m;
        if growth <= 0.0 {
            return false;
        }
        let max = self.params.max_per_object;
        let mut seen = vec![false; goals.len()];
        let mut any = false;
        loop {
            let candidates = |t: usize| {
                !seen[t]
                    && !self.refreshed[t]
                    && self.counts[t] >= max
                    && self.last_pull_beta[t].is_some()
            };
            let Some(a) =
                correction_pass_on(cloud, segs, goals, bin_pose, &self.params, &candidates)
            else {
                return any;
            };
            let s = a.slot;
            seen[s] = true;
            if a.kind == CorrectionKind::Pull
                && self.last_pull_beta[s].is_some_and(|b| a.error > b + growth)
            {
                self.counts[s] = 0;
                self.refreshed[s] = true;
                self.last_pull_beta[s] = None;
                self.settled_beta[s] = None;
                any = true;
            }
        }
    }
}

impl FineCorrection {
    /// Forget slot `slot`'s corrections (its object was taken out again,
    /// [`find_misplaced`]): the next object placed there starts with a
    /// fresh budget.
    pub fn forget_slot(&mut self, slot: usize) {
        if let Some(c) = self.counts.get_mut(slot) {
            *c = 0;
        }
        if let Some(b) = self.last_pull_beta.get_mut(slot) {
            *b = None;
        }
        if let Some(b) = self.settled_beta.get_mut(slot) {
            *b = None;
        }
        if let Some(r) = self.refreshed.get_mut(slot) {
            *r = false;
        }
    }
}

/// A part in the goal bin that fine correction cannot fix: its top face
/// stands higher than the slots under it by more than
/// [`CorrectionParams::repick_rise_fraction`] of their object's smallest
/// side, or than half the gap to the object's nearest other height (it
/// lies on the wrong face, on top of another part, or across a
/// neighbour). Not in the paper; the pipeline picks it at
/// [`Misplaced::pick_m`] and puts it back into B_init.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Misplaced {
    /// The slot to free, among the goals given: of the filled slots that
    /// show no top face at their own height, the one placed last (the part
    /// most likely knocked off its cup; a part on top of another hides
    /// that one's face too). `None` when every filled slot shows one: the
    /// part is one more than the slots filled (e.g. it fell off the cup on
    /// its way), and taking it out frees nothing.
    pub slot: Option<usize>,
    /// Pick point: the centroid of the raised top face (world, m).
    pub pick_m: Point3<f64>,
    /// Tool yaw for the pick: the face's long axis (rad; 0 when square).
    pub yaw_rad: f64,
    /// Height of the face's centroid above the highest slot top under it
    /// (m).
    pub rise_m: f64,
    /// Angle of the face's normal from vertical (rad): a face tilted beyond
    /// the cup's alignment tolerance cannot be picked top-down.
    pub tilt_rad: f64,
    /// Where to press a tilted face down (world, m): the face's highest
    /// point moved [`PRESS_INSET_M`] towards its centroid, so that the cup
    /// lands on the part rather than past its raised edge.
    pub press_m: Point3<f64>,
    /// The height the face's top would have lying flat in its slot (m):
    /// the top of the slots under it.
    pub flat_top_z_m: f64,
    /// Whether the face runs the length of the slot nearest it (its longer
    /// in-plane extent at least [`PRESS_FACE_FRACTION`] of the slot
    /// footprint's longer side): the part lies along its slot with one end
    /// raised, on the slot's face or on a side face, and pressing that end
    /// lays it down in the slot (a bar on its narrow side tips onto its
    /// wide face, which the slot wants). A shorter face belongs to a part
    /// standing on its end, which a press tips over onto its neighbours.
    pub face_fits_slot: bool,
}

/// How much of a slot footprint's longer side a tilted face must span for
/// [`Misplaced::face_fits_slot`].
pub const PRESS_FACE_FRACTION: f64 = 0.75;

/// How far inside a tilted face's highest point [`Misplaced::press_m`] lies
/// (m): the cup's radius plus 5 mm.
pub const PRESS_INSET_M: f64 = 0.015;

/// The raised top faces among `segs` ([`top_face_segments`] of the goal
/// bin), highest rise first ([`Misplaced`]). `placed[i]`: when goal `i`'s
/// object was placed (a larger number later; `None`: the slot is empty); a
/// raised face frees one of the placed slots. None when no goal is placed
/// or the check is off (`repick_rise_fraction` 0).
///
/// A face's "slots under it" are the goals whose footprint centre lies
/// within `assoc_radius_m` of the face's centre (every goal of a column in
/// a layered arrangement; the highest top counts), else the nearest goal.
/// Only faces with most of their points within the slots' footprints
/// count (a bin wall's rim, seen in a cloud without masks, lies outside).
pub fn find_misplaced(
    segs: &[TopFaceSegment],
    goals: &[SlotGoal],
    placed: &[Option<usize>],
    params: &CorrectionParams,
) -> Vec<Misplaced> {
    let frac = params.repick_rise_fraction;
    if frac <= 0.0 || !params.valid() {
        return Vec::new();
    }
    let rects: Vec<Option<SlotRect>> = goals.iter().map(SlotRect::of).collect();
    let order = |i: usize| placed.get(i).copied().flatten();
    let is_filled = |i: usize| order(i).is_some();
    if !(0..goals.len()).any(is_filled) {
        return Vec::new();
    }
    // Per segment: the rise above the slots under it, if over the bound.
    let rise_of = |s: &TopFaceSegment| -> Option<f64> {
        let c = Vector2::new(s.centre_m.x, s.centre_m.y);
        let mut top = f64::NEG_INFINITY;
        let mut bound = f64::INFINITY;
        let mut nearest: Option<(f64, usize)> = None;
        for (i, r) in rects.iter().enumerate() {
            let Some(r) = r else { continue };
            let d = (c - r.c).norm();
            if nearest.is_none_or(|(bd, _)| d < bd) {
                nearest = Some((d, i));
            }
            if d <= params.assoc_radius_m {
                top = top.max(r.top_z);
                bound = bound.min(rise_bound(&goals[i], r, frac));
            }
        }
        if top == f64::NEG_INFINITY {
            let (_, i) = nearest?;
            let r = rects[i]?;
            top = r.top_z;
            bound = rise_bound(&goals[i], &r, frac);
        }
        let rise = s.centre_m.z - top;
        (bound.is_finite() && rise > bound).then_some(rise)
    };
    let rises: Vec<Option<f64>> = segs.iter().map(rise_of).collect();
    // Filled slots that show a top face at their own height.
    let level: Vec<TopFaceSegment> = segs
        .iter()
        .zip(&rises)
        .filter(|(_, r)| r.is_none())
        .map(|(s, _)| s.clone())
        .collect();
    let mut shown = vec![false; goals.len()];
    for (_, ti) in associate(&level, &rects, params) {
        shown[ti] = true;
    }
    let mut out: Vec<Misplaced> = Vec::new();
    for (s, rise) in segs.iter().zip(&rises) {
        let Some(rise) = *rise else { continue };
        // a part stands within the slots' footprints; a bin wall's rim (in
        // a cloud without masks) lies outside every one, however central
        // the centroid of its ring
        let inside = s
            .points_m
            .iter()
            .filter(|p| {
                let q = Vector2::new(p.x, p.y);
                rects.iter().flatten().any(|r| r.dist(&q) <= 0.003)
            })
            .count();
        if 2 * inside < s.points_m.len() {
            continue;
        }
        let slot = (0..goals.len())
            .filter(|&i| rects[i].is_some() && is_filled(i) && !shown[i])
            .max_by_key(|&i| (order(i), std::cmp::Reverse(i)));
        let high = s
            .points_m
            .iter()
            .copied()
            .max_by(|a, b| a.z.total_cmp(&b.z))
            .unwrap_or(s.centre_m);
        let inward = Vector2::new(s.centre_m.x - high.x, s.centre_m.y - high.y);
        let n = inward.norm();
        let step = if n > 1e-9 {
            inward * (PRESS_INSET_M.min(n) / n)
        } else {
            Vector2::zeros()
        };
        // the face's extents in its own plane: uphill and across
        let up = Vector3::z() - s.normal * s.normal.z;
        let face_fits_slot = match (up.try_normalize(1e-6), nearest_rect(&rects, &s.centre_m)) {
            (Some(u), Some(r)) => {
                let v = s.normal.cross(&u);
                let span = |d: &Vector3<f64>| {
                    let (lo, hi) = s.points_m.iter().fold(
                        (f64::INFINITY, f64::NEG_INFINITY),
                        |(lo, hi), p| {
                            let x = p.coords.dot(d);
                            (lo.min(x), hi.max(x))
                        },
                    );
                    hi - lo
                };
                let face_long = span(&u).max(span(&v));
                let slot_long = 2.0 * r.half[0].max(r.half[1]);
                face_long >= PRESS_FACE_FRACTION * slot_long
            }
            // a level face (no uphill) is not pressed
            _ => false,
        };
        out.push(Misplaced {
            face_fits_slot,
            press_m: Point3::new(high.x + step.x, high.y + step.y, high.z),
            flat_top_z_m: s.centre_m.z - rise,
            slot,
            pick_m: s.centre_m,
            yaw_rad: s.yaw_rad.unwrap_or(0.0),
            rise_m: rise,
            tilt_rad: s.normal.z.clamp(-1.0, 1.0).acos(),
        });
    }
    out.sort_by(|a, b| b.rise_m.total_cmp(&a.rise_m).then(a.slot.cmp(&b.slot)));
    out
}

/// The slot rectangle whose centre is nearest `p` in the plane.
fn nearest_rect(rects: &[Option<SlotRect>], p: &Point3<f64>) -> Option<SlotRect> {
    let c = Vector2::new(p.x, p.y);
    rects
        .iter()
        .flatten()
        .min_by(|a, b| (c - a.c).norm().total_cmp(&(c - b.c).norm()))
        .copied()
}

/// The smallest rise of a face above a slot's top that [`find_misplaced`]
/// counts, whatever the object's sides (m). A choice: twice the
/// correction's default voxel (2.5 mm), so that a near-cube (6.5 x 6 x 5.5
/// cm, whose heights differ by 5 mm) is not re-picked for depth noise.
pub const REPICK_MIN_RISE_M: f64 = 0.005;

/// The rise above slot `goal` (rectangle `r`) beyond which a top face is a
/// misplaced part ([`CorrectionParams::repick_rise_fraction`]): `frac` of
/// the object's smallest side, or half the gap from the slot's height to
/// the nearest other side of the object if that is smaller (a face nearer
/// another face's height than the slot's), but at least
/// [`REPICK_MIN_RISE_M`] for the latter.
fn rise_bound(goal: &SlotGoal, r: &SlotRect, frac: f64) -> f64 {
    let h = r.top_z - r.bottom_z;
    let gap = goal
        .size_m
        .iter()
        .map(|d| (d - h).abs())
        .filter(|g| *g > 1e-4)
        .fold(f64::INFINITY, f64::min);
    (frac * goal.size_m.min()).min((0.5 * gap).max(REPICK_MIN_RISE_M))
}

/// The slots of an arrangement as [`SlotGoal`]s.
pub fn goals_of(target: &TargetArrangement) -> Vec<SlotGoal> {
    target
        .slots
        .iter()
        .map(|s| SlotGoal {
            pose: s.pose,
            size_m: s.size_m,
            twist_lag_rad: 0.0,
        })
        .collect()
}

/// One pass of Alg. 4 (lines 2-13) against `target`: the first correction in
/// pivot order, or `None` when every segment matched to a slot is flat and
/// within `tau` of it. Invalid parameters or non-finite slot poses give
/// `None` (nothing safe to do).
pub fn fine_correction_step(
    cloud: &PointCloud,
    target: &TargetArrangement,
    params: &CorrectionParams,
) -> Option<CorrectionAction> {
    let goals = goals_of(target);
    correction_pass(cloud, &goals, &target.bin_pose, params, &|_| true)
}

/// [`fine_correction_step`] on explicit slot goals and the bin pose (whose z
/// axis is the support normal `N_s`).
pub fn fine_correction_step_goals(
    cloud: &PointCloud,
    goals: &[SlotGoal],
    bin_pose: &Pose,
    params: &CorrectionParams,
) -> Option<CorrectionAction> {
    correction_pass(cloud, goals, bin_pose, params, &|_| true)
}

/// HAUSDORFF(p̂, X): symmetric Hausdorff distance, in the plane, between the
/// slot's footprint rectangle (sampled every `step` m) and the planar
/// projection of the segment's points.
fn hausdorff(rect: &SlotRect, pts: &[Point3<f64>], step: f64) -> f64 {
    let xy: Vec<Vector2<f64>> = pts.iter().map(|p| Vector2::new(p.x, p.y)).collect();
    let mut h = xy.iter().map(|p| rect.dist(p)).fold(0.0, f64::max);
    // Directed footprint -> points, with a planar grid of the points.
    let cell = (4.0 * step).max(1e-4);
    let mut map: HashMap<(i64, i64), Vec<usize>> = HashMap::default();
    for (i, p) in xy.iter().enumerate() {
        map.entry(((p.x / cell).floor() as i64, (p.y / cell).floor() as i64))
            .or_default()
            .push(i);
    }
    let nx = ((2.0 * rect.half[0]) / step).ceil().max(1.0) as i64;
    let ny = ((2.0 * rect.half[1]) / step).ceil().max(1.0) as i64;
    for i in 0..=nx {
        for j in 0..=ny {
            let l = Vector2::new(
                -rect.half[0] + 2.0 * rect.half[0] * i as f64 / nx as f64,
                -rect.half[1] + 2.0 * rect.half[1] * j as f64 / ny as f64,
            );
            let q = rect.world(&l);
            let d = nearest(&map, &xy, &q, cell);
            h = h.max(d);
        }
    }
    h
}

/// Distance from `q` to the nearest of `xy` (ring search in the planar grid).
fn nearest(
    map: &HashMap<(i64, i64), Vec<usize>>,
    xy: &[Vector2<f64>],
    q: &Vector2<f64>,
    cell: f64,
) -> f64 {
    if xy.is_empty() {
        return f64::INFINITY;
    }
    let k = ((q.x / cell).floor() as i64, (q.y / cell).floor() as i64);
    let mut best = f64::INFINITY;
    let mut ring = 0i64;
    loop {
        for dx in -ring..=ring {
            for dy in -ring..=ring {
                if dx.abs() != ring && dy.abs() != ring {
                    continue;
                }
                if let Some(v) = map.get(&(k.0 + dx, k.1 + dy)) {
                    for &j in v {
                        best = best.min((xy[j] - q).norm());
                    }
                }
            }
        }
        // Every point outside the searched square is farther than ring * cell.
        if best <= ring as f64 * cell || ring > 4096 {
            return best;
        }
        ring += 1;
    }
}

/// Greedy unique association of segments with slots by planar centre
/// distance (below `assoc_radius_m`, and the segment above the slot's
/// bottom and below its top + `max_rise_m`). Returns `(segment, slot)`.
fn associate(
    segs: &[TopFaceSegment],
    rects: &[Option<SlotRect>],
    params: &CorrectionParams,
) -> Vec<(usize, usize)> {
    let mut pairs = Vec::new();
    for (si, s) in segs.iter().enumerate() {
        let c = Vector2::new(s.centre_m.x, s.centre_m.y);
        for (ti, r) in rects.iter().enumerate() {
            let Some(r) = r else { continue };
            let d = (c - r.c).norm();
            if d <= params.assoc_radius_m
                && s.centre_m.z > r.bottom_z
                && s.centre_m.z < r.top_z + params.max_rise_m
            {
                pairs.push((d, si, ti));
            }
        }
    }
    pairs.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)).then(a.2.cmp(&b.2)));
    let mut seg_used = vec![false; segs.len()];
    let mut slot_used = vec![false; rects.len()];
    let mut out = Vec::new();
    for (_, si, ti) in pairs {
        if !seg_used[si] && !slot_used[ti] {
            seg_used[si] = true;
            slot_used[ti] = true;
            out.push((si, ti));
        }
    }
    out
}

/// The pivot point `x_pivot`: the chosen corner of the slots' bounding
/// rectangle in the bin frame, in world coordinates.
fn pivot_point(rects: &[Option<SlotRect>], bin_pose: &Pose, corner: PivotCorner) -> Point3<f64> {
    let inv = bin_pose.inverse();
    let mut lo = Vector2::new(f64::INFINITY, f64::INFINITY);
    let mut hi = Vector2::new(f64::NEG_INFINITY, f64::NEG_INFINITY);
    let mut z = 0.0;
    for r in rects.iter().flatten() {
        for (sx, sy) in [(1.0, 1.0), (-1.0, 1.0), (-1.0, -1.0), (1.0, -1.0)] {
            let w = r.world(&Vector2::new(sx * r.half[0], sy * r.half[1]));
            let b = inv * Point3::new(w.x, w.y, r.top_z);
            lo = lo.inf(&Vector2::new(b.x, b.y));
            hi = hi.sup(&Vector2::new(b.x, b.y));
            z = b.z;
        }
    }
    let (x, y) = match corner {
        PivotCorner::MinXMinY => (lo.x, lo.y),
        PivotCorner::MaxXMinY => (hi.x, lo.y),
        PivotCorner::MinXMaxY => (lo.x, hi.y),
        PivotCorner::MaxXMaxY => (hi.x, hi.y),
    };
    bin_pose * Point3::new(x, y, z)
}

fn correction_pass(
    cloud: &PointCloud,
    goals: &[SlotGoal],
    bin_pose: &Pose,
    params: &CorrectionParams,
    allowed: &dyn Fn(usize) -> bool,
) -> Option<CorrectionAction> {
    // Line 2: TOPFACESEGMENTS.
    let segs = top_face_segments(cloud, goals, bin_pose, params);
    correction_pass_on(cloud, &segs, goals, bin_pose, params, allowed)
}

/// Alg. 4 lines 3-13 on already computed top-face segments.
fn correction_pass_on(
    cloud: &PointCloud,
    segs: &[TopFaceSegment],
    goals: &[SlotGoal],
    bin_pose: &Pose,
    params: &CorrectionParams,
    allowed: &dyn Fn(usize) -> bool,
) -> Option<CorrectionAction> {
    if !params.valid() || !pose_is_finite(bin_pose) {
        return None;
    }
    let rects: Vec<Option<SlotRect>> = goals.iter().map(SlotRect::of).collect();
    let mut pairs = associate(segs, &rects, params);
    // Line 3: SORTBYDISTANCE to x_pivot.
    let pivot = pivot_point(&rects, bin_pose, params.pivot);
    pairs.sort_by(|a, b| {
        let da = (segs[a.0].centre_m.xy() - pivot.xy()).norm();
        let db = (segs[b.0].centre_m.xy() - pivot.xy()).norm();
        da.total_cmp(&db).then(a.1.cmp(&b.1))
    });
    let ns = (bin_pose.rotation * Vector3::z()).normalize();
    for (si, ti) in pairs {
        if !allowed(ti) {
            continue;
        }
        let seg = &segs[si];
        let rect = rects[ti]?;
        // Line 5: tilted face?
        let cos_tilt = seg.normal.dot(&ns);
        if cos_tilt <= 1.0 - params.normal_eps {
            return Some(tilt_action(cloud, seg, ti, &ns, cos_tilt, params));
        }
        // Line 10-13: horizontal offset.
        let beta = hausdorff(&rect, &seg.points_m, params.voxel_m);
        if beta > params.tau_m {
            return Some(pull_action(
                seg,
                &rect,
                ti,
                beta,
                goals[ti].twist_lag_rad,
                params,
            ));
        }
    }
    None
}

/// Alg. 4 lines 6-8 as a side push (see the module docs).
fn tilt_action(
    cloud: &PointCloud,
    seg: &TopFaceSegment,
    slot: usize,
    ns: &Vector3<f64>,
    cos_tilt: f64,
    params: &CorrectionParams,
) -> CorrectionAction {
    // PROJECTXY(normal(x_c), N_s) * alpha.
    let proj = seg.normal - ns * seg.normal.dot(ns);
    let mut push = proj * params.alpha_m;
    push.z = 0.0;
    let len = push.norm();
    let dir = if len > 1e-12 {
        push / len
    } else {
        Vector3::x()
    };
    if len < params.min_push_m {
        push = dir * params.min_push_m;
    }
    // The raised edge: the face points farthest against the push direction.
    let c = seg.centre_m;
    let back = seg
        .points_m
        .iter()
        .map(|p| (p - c).dot(&dir))
        .fold(f64::INFINITY, f64::min);
    let edge: Vec<&Point3<f64>> = seg
        .points_m
        .iter()
        .filter(|p| (*p - c).dot(&dir) <= back + 2.0 * params.voxel_m)
        .collect();
    let edge_z = edge.iter().map(|p| p.z).fold(f64::NEG_INFINITY, f64::max);
    let edge_c = edge.iter().fold(Vector3::zeros(), |a, p| a + p.coords) / edge.len().max(1) as f64;
    // Start beside the raised edge, behind it by the cup radius and a
    // clearance, a third of the object's thickness below the edge, but above
    // anything under the cup.
    let standoff = params.cup_radius_m + params.push_clearance_m;
    let sx = edge_c.x - dir.x * standoff;
    let sy = edge_c.y - dir.y * standoff;
    let under = cloud
        .points_m
        .iter()
        .enumerate()
        .filter(|(i, p)| {
            let id = cloud.mask.get(*i).copied().unwrap_or(MASK_NONE);
            id != MASK_TOOL
                && p.z.is_finite()
                && (p.x - sx).hypot(p.y - sy) <= params.cup_radius_m
                && seg.mask.is_none_or(|m| m != id)
        })
        .map(|(_, p)| p.z)
        .fold(f64::NEG_INFINITY, f64::max);
    let tilt = cos_tilt.clamp(-1.0, 1.0).acos();
    let drop = (0.4 * (edge_z - c.z).abs()).max(0.006);
    let mut z = edge_z - drop;
    if under.is_finite() {
        z = z.max(under + 0.003);
    }
    let yaw = dir.y.atan2(dir.x);
    CorrectionAction {
        kind: CorrectionKind::Tilt,
        slot,
        start: tool_at(&Point3::new(sx, sy, z), yaw),
        push_m: push + dir * params.push_clearance_m,
        yaw_rad: 0.0,
        suction: false,
        error: tilt,
        overshoot_m: 0.0,
        yaw_overshoot_rad: 0.0,
    }
}

/// A slot whose short side is at least this fraction of its long side is
/// near-square: a pull turns a face in it by the face's edges, modulo a
/// quarter turn ([`TopFaceSegment::edge_yaw_rad`]), not by its long axis.
/// The near-cube's 6.5 x 6 cm face (0.92) is; the soap bar's 9.5 x 6.8 cm
/// face (0.72) is not.
pub const SQUARE_SLOT_RATIO: f64 = 0.85;

/// Alg. 4 line 12 as a suction drag (see the module docs); a turn goes past
/// its end by `params.pull_yaw_overshoot_fraction` of the slot's cup twist
/// lag `twist_lag_rad` and back.
fn pull_action(
    seg: &TopFaceSegment,
    rect: &SlotRect,
    slot: usize,
    beta: f64,
    twist_lag_rad: f64,
    params: &CorrectionParams,
) -> CorrectionAction {
    let c = seg.centre_m;
    let d = rect.c - Vector2::new(c.x, c.y);
    let mut yaw = 0.0;
    let (short, long_half) = (
        rect.half[0].min(rect.half[1]),
        rect.half[0].max(rect.half[1]),
    );
    // the turn that lines the face up with the slot: for a near-square slot
    // by the face's edges, modulo a quarter turn (the long axis of a
    // near-square face is noise, and a quarter turn more or less hardly
    // changes its footprint); otherwise by its long axis
    let e = if short >= SQUARE_SLOT_RATIO * long_half {
        seg.edge_yaw_rad
            .map(|ey| wrap_quarter_pi(wrap_quarter_pi(rect.yaw) - ey))
    } else {
        seg.yaw_rad.map(|sy| {
            // Long axis of the slot as a yaw in (-pi/2, pi/2].
            let long = if rect.half[0] >= rect.half[1] {
                rect.yaw
            } else {
                rect.yaw + PI / 2.0
            };
            wrap_half_pi(wrap_half_pi(long) - sy)
        })
    };
    if let Some(e) = e {
        if e.abs() >= params.min_yaw_rad {
            yaw = e;
        }
    }
    CorrectionAction {
        kind: CorrectionKind::Pull,
        slot,
        start: tool_at(&c, 0.0),
        push_m: Vector3::new(d.x, d.y, 0.0),
        yaw_rad: yaw,
        suction: true,
        error: beta,
        overshoot_m: params.pull_overshoot_m,
        yaw_overshoot_rad: if yaw != 0.0 && twist_lag_rad.is_finite() {
            params.pull_yaw_overshoot_fraction * twist_lag_rad.max(0.0)
        } else {
            0.0
        },
    }
}
