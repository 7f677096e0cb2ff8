//! Fine correction with push and pull primitives (Sec. IV-D, Alg. 4;
//! evaluation settings from Sec. VI-E: at most 4 corrections per object,
//! `tau = 5 mm`).
//!
//! One call of [`fine_correction_step`] is one pass of Alg. 4's `repeat`
//! body: segment the top faces in the goal bin's point cloud, order them by
//! distance to the pivot corner, and return the first correction found (a
//! tilted face first, then a horizontal offset), or `None` when the cloud
//! agrees with the target arrangement. The caller executes the action, takes
//! a new snapshot and calls again, until `None` or its timeout (counted in
//! ticks); [`FineCorrection`] keeps the per-object budget.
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
//!   axis, turns suction off and lifts. The object stays on its support; the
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

use crate::push::footprint;
use nalgebra::{Matrix3, Point3, SymmetricEigen, Translation3, UnitQuaternion, Vector2, Vector3};
// FxHash: the grids below hash small integer keys millions of times per
// correction; SipHash's DoS resistance buys nothing here, and no result
// depends on iteration order (keys are sorted where order matters).
use rustc_hash::FxHashMap as HashMap;
use std::f64::consts::PI;
use tightpack_env::arrangement::TargetArrangement;
use tightpack_env::geom::{MASK_BIN, MASK_NONE, MASK_TOOL};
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
        }
    }
}

impl CorrectionParams {
    fn valid(&self) -> bool {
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
}

/// A segmented top face.
#[derive(Debug, Clone, PartialEq)]
pub struct TopFaceSegment {
    /// Instance id the segment came from (`None` for geometric segments of a
    /// mask-free cloud).
    pub mask: Option<u16>,
    /// Voxel centres of the face (world, m).
    pub points_m: Vec<Point3<f64>>,
    /// Centroid of the face (world, m).
    pub centre_m: Point3<f64>,
    /// Unit normal of the face's plane, pointing up.
    pub normal: Vector3<f64>,
    /// In-plane direction of the face's long axis as a yaw (rad, in
    /// `(-pi/2, pi/2]`), `None` when the face is too square to tell.
    pub yaw_rad: Option<f64>,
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
    /// Index of the slot being corrected.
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
}

/// Alg. 4's outer loop state: per-slot correction counts (at most
/// `max_per_object` each, Sec. VI-E).
#[derive(Debug, Clone)]
pub struct FineCorrection {
    params: CorrectionParams,
    counts: Vec<usize>,
}

impl FineCorrection {
    /// A fresh budget for `num_slots` slots.
    pub fn new(params: CorrectionParams, num_slots: usize) -> Self {
        Self {
            params,
            counts: vec![0; num_slots],
        }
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
        if self.counts.len() < goals.len() {
            self.counts.resize(goals.len(), 0);
        }
        let max = self.params.max_per_object;
        let counts = self.counts.clone();
        // TOPFACESEGMENTS once; both passes read the same segments.
        let segs = top_face_segments(cloud, goals, bin_pose, &self.params);
        let free = correction_pass_on(cloud, &segs, goals, bin_pose, &self.params, &|_| true);
        if free.is_none() {
            return CorrectionDecision::Done;
        }
        match correction_pass_on(cloud, &segs, goals, bin_pose, &self.params, &|s| {
            counts[s] < max
        }) {
            Some(a) => {
                self.counts[a.slot] += 1;
                CorrectionDecision::Act(a)
            }
            None => CorrectionDecision::BudgetExhausted,
        }
    }
}

/// The slots of an arrangement as [`SlotGoal`]s.
pub fn goals_of(target: &TargetArrangement) -> Vec<SlotGoal> {
    target
        .slots
        .iter()
        .map(|s| SlotGoal {
            pose: s.pose,
            size_m: s.size_m,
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

/// Planar rectangle of a slot in the world x-y plane.
#[derive(Debug, Clone, Copy)]
struct Rect {
    c: Vector2<f64>,
    cos: f64,
    sin: f64,
    half: [f64; 2],
    bottom_z: f64,
    top_z: f64,
    yaw: f64,
}

impl Rect {
    fn of(goal: &SlotGoal) -> Option<Rect> {
        let fp = footprint(&goal.pose, &goal.size_m).ok()?;
        let t = goal.pose.translation.vector;
        Some(Rect {
            c: Vector2::new(t.x, t.y),
            cos: fp.yaw_rad.cos(),
            sin: fp.yaw_rad.sin(),
            half: fp.half_m,
            bottom_z: t.z - fp.height_m / 2.0,
            top_z: t.z + fp.height_m / 2.0,
            yaw: fp.yaw_rad,
        })
    }
    fn local(&self, p: &Vector2<f64>) -> Vector2<f64> {
        let d = p - self.c;
        Vector2::new(
            self.cos * d.x + self.sin * d.y,
            -self.sin * d.x + self.cos * d.y,
        )
    }
    fn world(&self, l: &Vector2<f64>) -> Vector2<f64> {
        self.c
            + Vector2::new(
                self.cos * l.x - self.sin * l.y,
                self.sin * l.x + self.cos * l.y,
            )
    }
    /// Distance from a planar point to the rectangle (0 inside).
    fn dist(&self, p: &Vector2<f64>) -> f64 {
        let l = self.local(p);
        let dx = (l.x.abs() - self.half[0]).max(0.0);
        let dy = (l.y.abs() - self.half[1]).max(0.0);
        dx.hypot(dy)
    }
}

/// A voxel of the down-sampled cloud.
#[derive(Debug, Clone, Copy)]
struct Vox {
    p: Point3<f64>,
    mask: u16,
    n: Vector3<f64>,
}

type Key = (i64, i64, i64);

fn key(p: &Point3<f64>, s: f64) -> Key {
    (
        (p.x / s).floor() as i64,
        (p.y / s).floor() as i64,
        (p.z / s).floor() as i64,
    )
}

/// TOPFACESEGMENTS: the top faces of the objects in the goal bin, one
/// segment per object.
///
/// Removes the background, the bin and the tool (by mask where the cloud
/// has one, and by the region of interest around the arrangement's footprint
/// and the height band of its layers), down-samples to `voxel_m`, estimates
/// normals and drops side faces (`n_z < side_face_min_nz`). The remaining
/// points are grouped by instance id when the cloud carries object ids
/// (simulation's renderer mask, or a learned segmenter's), otherwise by
/// region growing over neighbouring voxels with similar normals.
pub fn top_face_segments(
    cloud: &PointCloud,
    goals: &[SlotGoal],
    bin_pose: &Pose,
    params: &CorrectionParams,
) -> Vec<TopFaceSegment> {
    if !params.valid() || !pose_ok(bin_pose) {
        return Vec::new();
    }
    let rects: Vec<Rect> = goals.iter().filter_map(Rect::of).collect();
    if rects.is_empty() {
        return Vec::new();
    }
    // Region of interest: the slots' rectangles, grown by the margin, in the
    // bin frame; the height band of the layers.
    let inv = bin_pose.inverse();
    let mut lo = Vector2::new(f64::INFINITY, f64::INFINITY);
    let mut hi = Vector2::new(f64::NEG_INFINITY, f64::NEG_INFINITY);
    for r in &rects {
        for (sx, sy) in [(1.0, 1.0), (-1.0, 1.0), (-1.0, -1.0), (1.0, -1.0)] {
            let w = r.world(&Vector2::new(sx * r.half[0], sy * r.half[1]));
            let b = inv * Point3::new(w.x, w.y, r.top_z);
            lo = lo.inf(&Vector2::new(b.x, b.y));
            hi = hi.sup(&Vector2::new(b.x, b.y));
        }
    }
    let m = params.region_margin_m;
    let z_lo = rects
        .iter()
        .map(|r| r.bottom_z)
        .fold(f64::INFINITY, f64::min)
        + params.floor_margin_m;
    let z_hi = rects
        .iter()
        .map(|r| r.top_z)
        .fold(f64::NEG_INFINITY, f64::max)
        + params.max_rise_m;
    let has_ids = cloud
        .mask
        .iter()
        .any(|&k| k != MASK_NONE && k != MASK_BIN && k != MASK_TOOL);

    // Keep what a camera above sees as the top surface: in each planar cell
    // only the points within `top_band_m` of the cell's highest point (side
    // faces lie below the top edge in the same column).
    let s = params.voxel_m;
    let mut kept: Vec<(Point3<f64>, u16)> = Vec::new();
    for (i, p) in cloud.points_m.iter().enumerate() {
        if !(p.x.is_finite() && p.y.is_finite() && p.z.is_finite()) {
            continue;
        }
        let id = cloud.mask.get(i).copied().unwrap_or(MASK_NONE);
        if id == MASK_BIN || id == MASK_TOOL || (has_ids && id == MASK_NONE) {
            continue;
        }
        if p.z < z_lo || p.z > z_hi {
            continue;
        }
        let b = inv * p;
        if b.x < lo.x - m || b.x > hi.x + m || b.y < lo.y - m || b.y > hi.y + m {
            continue;
        }
        kept.push((*p, id));
    }
    let cell2 = |p: &Point3<f64>| ((p.x / s).floor() as i64, (p.y / s).floor() as i64);
    let mut top: HashMap<(i64, i64), f64> = HashMap::default();
    for (p, _) in &kept {
        let e = top.entry(cell2(p)).or_insert(f64::NEG_INFINITY);
        *e = e.max(p.z);
    }
    // Down-sample: mean point per (voxel, id).
    let mut acc: HashMap<(Key, u16), (Vector3<f64>, usize)> = HashMap::default();
    for (p, id) in &kept {
        if p.z < top[&cell2(p)] - params.top_band_m {
            continue;
        }
        let e = acc.entry((key(p, s), *id)).or_insert((Vector3::zeros(), 0));
        e.0 += p.coords;
        e.1 += 1;
    }
    let mut keys: Vec<(Key, u16)> = acc.keys().copied().collect();
    keys.sort_unstable();
    let pts: Vec<(Point3<f64>, u16)> = keys
        .iter()
        .map(|k| {
            let (sum, n) = acc[k];
            (Point3::from(sum / n as f64), k.1)
        })
        .collect();

    // Normals by PCA over neighbours (same id) within the radius.
    let r = params.normal_radius_m;
    let grid = Grid::new(pts.iter().map(|(p, _)| *p).collect(), r);
    let mut voxels: Vec<Vox> = Vec::with_capacity(pts.len());
    let mut nb = Vec::new();
    let mut scratch: Vec<Point3<f64>> = Vec::new();
    for (p, id) in &pts {
        grid.within(p, r, &mut nb);
        nb.retain(|&j| pts[j].1 == *id);
        if nb.len() < 4 {
            continue;
        }
        scratch.clear();
        scratch.extend(nb.iter().map(|&j| pts[j].0));
        let Some((_, n)) = plane_fit(&scratch) else {
            continue;
        };
        if n.z >= params.side_face_min_nz {
            voxels.push(Vox {
                p: *p,
                mask: *id,
                n,
            });
        }
    }

    // Group.
    let groups: Vec<(Option<u16>, Vec<usize>)> = if has_ids {
        let mut by: HashMap<u16, Vec<usize>> = HashMap::default();
        for (i, v) in voxels.iter().enumerate() {
            by.entry(v.mask).or_default().push(i);
        }
        let mut g: Vec<(Option<u16>, Vec<usize>)> =
            by.into_iter().map(|(k, v)| (Some(k), v)).collect();
        g.sort_by_key(|(k, _)| *k);
        g
    } else {
        region_grow(&voxels, params)
            .into_iter()
            .flat_map(|g| split_by_slot(g, &voxels, &rects, params))
            .map(|v| (None, v))
            .collect()
    };

    let mut out = Vec::new();
    for (mask, idx) in groups {
        if idx.len() < params.min_segment_voxels {
            continue;
        }
        let mut ps: Vec<Point3<f64>> = idx.iter().map(|&i| voxels[i].p).collect();
        // Plane fit, trim, refit.
        let Some((c, n)) = plane_fit(&ps) else {
            continue;
        };
        ps.retain(|p| (p - c).dot(&n).abs() <= params.plane_trim_m);
        if ps.len() < params.min_segment_voxels {
            continue;
        }
        let Some((c, n)) = plane_fit(&ps) else {
            continue;
        };
        if planar_width(&ps, &c) < params.min_segment_width_m {
            continue;
        }
        let yaw = principal_yaw(&ps, &c);
        out.push(TopFaceSegment {
            mask,
            points_m: ps,
            centre_m: c,
            normal: n,
            yaw_rad: yaw,
        });
    }
    out
}

fn pose_ok(p: &Pose) -> bool {
    p.translation.vector.iter().all(|v| v.is_finite())
        && p.rotation.coords.iter().all(|v| v.is_finite())
}

/// Uniform hash grid over points for radius queries.
struct Grid {
    pts: Vec<Point3<f64>>,
    cell: f64,
    map: HashMap<Key, Vec<usize>>,
}

impl Grid {
    fn new(pts: Vec<Point3<f64>>, cell: f64) -> Self {
        let mut map: HashMap<Key, Vec<usize>> = HashMap::default();
        for (i, p) in pts.iter().enumerate() {
            map.entry(key(p, cell)).or_default().push(i);
        }
        Self { pts, cell, map }
    }
    fn within(&self, p: &Point3<f64>, r: f64, out: &mut Vec<usize>) {
        out.clear();
        let k = key(p, self.cell);
        let reach = (r / self.cell).ceil() as i64;
        for dx in -reach..=reach {
            for dy in -reach..=reach {
                for dz in -reach..=reach {
                    if let Some(v) = self.map.get(&(k.0 + dx, k.1 + dy, k.2 + dz)) {
                        for &j in v {
                            if (self.pts[j] - p).norm_squared() <= r * r {
                                out.push(j);
                            }
                        }
                    }
                }
            }
        }
        out.sort_unstable();
    }
}

/// Centroid and unit up-normal of the least-squares plane.
fn plane_fit(ps: &[Point3<f64>]) -> Option<(Point3<f64>, Vector3<f64>)> {
    if ps.len() < 3 {
        return None;
    }
    let c = ps.iter().fold(Vector3::zeros(), |a, p| a + p.coords) / ps.len() as f64;
    let mut cov = Matrix3::zeros();
    for p in ps {
        let d = p.coords - c;
        cov += d * d.transpose();
    }
    let eig = SymmetricEigen::new(cov);
    let mut k = 0;
    for i in 1..3 {
        if eig.eigenvalues[i] < eig.eigenvalues[k] {
            k = i;
        }
    }
    let mut n: Vector3<f64> = eig.eigenvectors.column(k).into_owned();
    let norm = n.norm();
    if !(norm.is_finite() && norm > 0.0) {
        return None;
    }
    n /= norm;
    if n.z < 0.0 {
        n = -n;
    }
    Some((Point3::from(c), n))
}

/// Width of the points' planar projection across its narrow principal axis
/// (`sqrt(12 var)`, exact for a uniformly covered rectangle).
fn planar_width(ps: &[Point3<f64>], c: &Point3<f64>) -> f64 {
    let (mut sxx, mut syy, mut sxy) = (0.0, 0.0, 0.0);
    for p in ps {
        let dx = p.x - c.x;
        let dy = p.y - c.y;
        sxx += dx * dx;
        syy += dy * dy;
        sxy += dx * dy;
    }
    let n = ps.len().max(1) as f64;
    let (sxx, syy, sxy) = (sxx / n, syy / n, sxy / n);
    let tr = sxx + syy;
    let det = sxx * syy - sxy * sxy;
    let l2 = tr / 2.0 - (tr * tr / 4.0 - det).max(0.0).sqrt();
    (12.0 * l2.max(0.0)).sqrt()
}

/// Yaw of the long in-plane axis of the points' planar projection, `None`
/// when the two principal spreads differ by less than 10 %.
fn principal_yaw(ps: &[Point3<f64>], c: &Point3<f64>) -> Option<f64> {
    let (mut sxx, mut syy, mut sxy) = (0.0, 0.0, 0.0);
    for p in ps {
        let dx = p.x - c.x;
        let dy = p.y - c.y;
        sxx += dx * dx;
        syy += dy * dy;
        sxy += dx * dy;
    }
    let tr = sxx + syy;
    let det = sxx * syy - sxy * sxy;
    let disc = (tr * tr / 4.0 - det).max(0.0).sqrt();
    let l1 = tr / 2.0 + disc;
    let l2 = tr / 2.0 - disc;
    if l1.is_nan() || l1 <= 0.0 || l1 < 1.1 * l2 {
        return None;
    }
    Some(wrap_half_pi(0.5 * (2.0 * sxy).atan2(sxx - syy)))
}

/// Wrap an angle into `(-pi/2, pi/2]` (a rectangle's axis is symmetric).
fn wrap_half_pi(a: f64) -> f64 {
    let mut a = a % PI;
    if a <= -PI / 2.0 {
        a += PI;
    } else if a > PI / 2.0 {
        a -= PI;
    }
    a
}

/// Region growing over voxels: neighbours within 1.5 voxels whose heights
/// differ by less than `plane_trim_m + voxel` and whose normals are within
/// 10° of the region's running mean normal (a pairwise test would chain
/// through the blended normals where a tilted face meets a flat one).
fn region_grow(voxels: &[Vox], params: &CorrectionParams) -> Vec<Vec<usize>> {
    let reach = 1.5 * params.voxel_m * 3f64.sqrt();
    let grid = Grid::new(voxels.iter().map(|v| v.p).collect(), reach);
    let cos_max = 10.0_f64.to_radians().cos();
    let dz_max = params.plane_trim_m + params.voxel_m;
    let mut label = vec![usize::MAX; voxels.len()];
    let mut out = Vec::new();
    let mut nb = Vec::new();
    for seed in 0..voxels.len() {
        if label[seed] != usize::MAX {
            continue;
        }
        let id = out.len();
        let mut members = vec![seed];
        label[seed] = id;
        let mut sum_n = voxels[seed].n;
        let mut head = 0;
        while head < members.len() {
            let i = members[head];
            head += 1;
            grid.within(&voxels[i].p, reach, &mut nb);
            let mean = sum_n.normalize();
            for &j in &nb {
                if label[j] == usize::MAX
                    && mean.dot(&voxels[j].n) >= cos_max
                    && (voxels[i].p.z - voxels[j].p.z).abs() <= dz_max
                {
                    label[j] = id;
                    members.push(j);
                    sum_n += voxels[j].n;
                }
            }
        }
        out.push(members);
    }
    absorb_small_regions(voxels, out, &grid, reach, params)
}

/// Edge voxels of a face, whose normals blend with the side faces, end up in
/// small or narrow regions of their own: attach each to a neighbouring large
/// region
/// whose plane it lies on (within `plane_trim_m`).
fn absorb_small_regions(
    voxels: &[Vox],
    regions: Vec<Vec<usize>>,
    grid: &Grid,
    reach: f64,
    params: &CorrectionParams,
) -> Vec<Vec<usize>> {
    let big: Vec<bool> = regions
        .iter()
        .map(|r| {
            if r.len() < params.min_segment_voxels {
                return false;
            }
            let ps: Vec<Point3<f64>> = r.iter().map(|&i| voxels[i].p).collect();
            let c = ps.iter().fold(Vector3::zeros(), |a, p| a + p.coords) / ps.len() as f64;
            planar_width(&ps, &Point3::from(c)) >= params.min_segment_width_m
        })
        .collect();
    let mut label = vec![usize::MAX; voxels.len()];
    let mut planes = vec![None; regions.len()];
    for (k, r) in regions.iter().enumerate() {
        for &i in r {
            label[i] = k;
        }
        if big[k] {
            let ps: Vec<Point3<f64>> = r.iter().map(|&i| voxels[i].p).collect();
            planes[k] = plane_fit(&ps);
        }
    }
    let mut out: Vec<Vec<usize>> = regions
        .iter()
        .enumerate()
        .map(|(k, r)| if big[k] { r.clone() } else { Vec::new() })
        .collect();
    let mut nb = Vec::new();
    for (k, r) in regions.iter().enumerate() {
        if big[k] {
            continue;
        }
        for &i in r {
            grid.within(&voxels[i].p, reach, &mut nb);
            let mut best: Option<(f64, usize)> = None;
            for &j in &nb {
                let t = label[j];
                if let Some((c, n)) = planes[t] {
                    let d = (voxels[i].p - c).dot(&n).abs();
                    if d <= params.plane_trim_m && best.is_none_or(|b| d < b.0) {
                        best = Some((d, t));
                    }
                }
            }
            match best {
                Some((_, t)) => out[t].push(i),
                None => out[k].push(i),
            }
        }
    }
    out.into_iter().filter(|r| !r.is_empty()).collect()
}

/// Touching, coplanar top faces (a tight grid seen without instance ids)
/// grow into one region. A region with enough points near two or more slots
/// is split by the nearest slot rectangle; a region over one slot stays whole
/// (so a single object's offset stays visible).
fn split_by_slot(
    group: Vec<usize>,
    voxels: &[Vox],
    rects: &[Rect],
    params: &CorrectionParams,
) -> Vec<Vec<usize>> {
    let mut parts: Vec<Vec<usize>> = vec![Vec::new(); rects.len()];
    for &i in &group {
        let q = Vector2::new(voxels[i].p.x, voxels[i].p.y);
        let mut best = (f64::INFINITY, 0usize);
        for (k, r) in rects.iter().enumerate() {
            let d = r.dist(&q) + 1e-6 * (q - r.c).norm();
            if d < best.0 {
                best = (d, k);
            }
        }
        parts[best.1].push(i);
    }
    let big = parts
        .iter()
        .filter(|p| p.len() >= params.min_segment_voxels)
        .count();
    if big <= 1 {
        vec![group]
    } else {
        parts.into_iter().filter(|p| !p.is_empty()).collect()
    }
}

/// HAUSDORFF(p̂, X): symmetric Hausdorff distance, in the plane, between the
/// slot's footprint rectangle (sampled every `step` m) and the planar
/// projection of the segment's points.
fn hausdorff(rect: &Rect, pts: &[Point3<f64>], step: f64) -> f64 {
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
    rects: &[Option<Rect>],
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
fn pivot_point(rects: &[Option<Rect>], bin_pose: &Pose, corner: PivotCorner) -> Point3<f64> {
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

/// A top-down tool pose (cup tip at `p`, yaw only).
fn tool_pose(p: Point3<f64>, yaw: f64) -> Pose {
    Pose::from_parts(
        Translation3::new(p.x, p.y, p.z),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw),
    )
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
    if !params.valid() || !pose_ok(bin_pose) {
        return None;
    }
    let rects: Vec<Option<Rect>> = goals.iter().map(Rect::of).collect();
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
            return Some(pull_action(seg, &rect, ti, beta, params));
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
        start: tool_pose(Point3::new(sx, sy, z), yaw),
        push_m: push + dir * params.push_clearance_m,
        yaw_rad: 0.0,
        suction: false,
        error: tilt,
    }
}

/// Alg. 4 line 12 as a suction drag (see the module docs).
fn pull_action(
    seg: &TopFaceSegment,
    rect: &Rect,
    slot: usize,
    beta: f64,
    params: &CorrectionParams,
) -> CorrectionAction {
    let c = seg.centre_m;
    let d = rect.c - Vector2::new(c.x, c.y);
    let mut yaw = 0.0;
    if let Some(sy) = seg.yaw_rad {
        // Long axis of the slot as a yaw in (-pi/2, pi/2].
        let long = if rect.half[0] >= rect.half[1] {
            rect.yaw
        } else {
            rect.yaw + PI / 2.0
        };
        let e = wrap_half_pi(wrap_half_pi(long) - sy);
        if e.abs() >= params.min_yaw_rad {
            yaw = e;
        }
    }
    CorrectionAction {
        kind: CorrectionKind::Pull,
        slot,
        start: tool_pose(c, 0.0),
        push_m: Vector3::new(d.x, d.y, 0.0),
        yaw_rad: yaw,
        suction: true,
        error: beta,
    }
}
