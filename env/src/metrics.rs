//! The paper's evaluation metrics (Sec. III Eq. 1, Sec. VI-B).
//!
//! * [`volumetric_error_pct`]: % of the ideal target volume left unoccupied,
//!   from the *sensed* points of the goal camera projected down to the bin
//!   floor into voxels.
//! * [`adi_m`]: the pose distance `D` of Eq. 1, which "considers the 3-axis
//!   symmetry of the cuboid objects, i.e. if two poses result into an object
//!   occupying the same volume, their distance is 0": the mean distance
//!   between corresponding model points, minimised over the box's proper
//!   symmetry rotations. [`adi_closest_point_m`] is the classic ADI of
//!   Hinterstoisser et al. (mean closest-point distance).
//! * [`pose_recall`], [`transfer_success`] and the bundle [`EpisodeMetrics`].
//!
//! Ground-truth object poses feed the pose metrics; the volumetric error
//! uses sensed points only, as on the real cell.

use crate::arrangement::TargetArrangement;
use crate::error::{TpError, TpResult};
use crate::geom::{PointCloud, Pose};
use nalgebra::{Matrix3, Point3, Rotation3, Vector3};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// Most voxels [`volumetric_error_pct`] allocates (a guard against a voxel
/// size far too small for the target).
pub const MAX_VOXELS: usize = 50_000_000;

/// Points closer than this share of a voxel (and at most 1 mm) to the
/// boundary of the target's vertical prism are ignored by
/// [`volumetric_error_pct`].
const PRISM_MARGIN_VOXELS: f64 = 0.25;
/// Cap of the prism margin (m).
const PRISM_MARGIN_MAX_M: f64 = 0.001;

/// Per-face sample count along the box's largest dimension for
/// [`model_points`].
const SAMPLES_ALONG_LARGEST: f64 = 16.0;

/// The ideal target volume (the union of the slot boxes) voxelized at
/// `voxel_m`, and the share of it (in %) that the sensed `cloud` leaves
/// unoccupied (Sec. VI-B).
///
/// Method, exactly as the paper: voxels are cubes of side `voxel_m` in the
/// bin frame, the grid anchored at the minimum corner of the slots'
/// bin-frame bounding box and rising from the bin floor (z = 0). A voxel is
/// *ideal* when its centre lies inside some slot box. Every finite sensed
/// point is projected down to the floor, and every voxel of its column from
/// the floor up to the point's height (voxel centre at or below the point)
/// is marked occupied. Points outside the target's vertical prism (outside
/// every slot's bin-frame footprint rectangle, e.g. the tops of the bin
/// walls) and points below the floor are ignored: they cannot occupy
/// target volume. The prism is shrunk by `min(voxel_m / 4, 1 mm)` so that
/// the inner edge of a bin wall made exactly the grid size (no clearance)
/// does not claim the boundary columns. The instance mask is not used (a
/// real camera has none).
///
/// The cloud must be denser than the voxel grid (point spacing below
/// `voxel_m`, better half of it): a column that no point falls into counts
/// as empty. The SR300 at 640×480 from 0.65 m samples about every 1.1 mm,
/// so the default 5 mm voxels are safe; a 64×64 learning camera is not a
/// metrics camera.
///
/// Errors: `voxel_m` not finite and > 0, an empty target, or more than
/// [`MAX_VOXELS`] voxels.
pub fn volumetric_error_pct(
    cloud: &PointCloud,
    target: &TargetArrangement,
    voxel_m: f64,
) -> TpResult<f64> {
    if target.spans_bins() {
        return Err(TpError::Scenario(format!(
            "the target arrangement spans goal bins {:?}: its volumetric error needs a cloud \
             per bin (volumetric_error_pct_bins)",
            target.bins()
        )));
    }
    let (n_empty, n_ideal) = volumetric_counts(cloud, target, voxel_m)?;
    Ok(100.0 * n_empty as f64 / n_ideal as f64)
}

/// [`volumetric_error_pct`] of an arrangement over one or several goal
/// bins: `clouds[i]` is the cloud of the camera above goal bin
/// `target.bins()[i]`; the error is the empty share of the ideal voxels of
/// all bins together. With one bin it equals [`volumetric_error_pct`].
pub fn volumetric_error_pct_bins(
    clouds: &[&PointCloud],
    target: &TargetArrangement,
    voxel_m: f64,
) -> TpResult<f64> {
    let bins = target.bins();
    if clouds.len() != bins.len() {
        return Err(TpError::Command(format!(
            "{} clouds for a target arrangement over {} goal bin(s) {bins:?}: one per bin",
            clouds.len(),
            bins.len()
        )));
    }
    if !target.spans_bins() {
        return volumetric_error_pct(clouds[0], target, voxel_m);
    }
    let (mut e, mut n) = (0usize, 0usize);
    for (k, cloud) in bins.iter().zip(clouds) {
        let (part, _) = target.only_bin(*k).expect("a bin of bins()");
        let (pe, pn) = volumetric_counts(cloud, &part, voxel_m)?;
        e += pe;
        n += pn;
    }
    Ok(100.0 * e as f64 / n as f64)
}

/// Empty and ideal voxel counts of a one-bin arrangement (see
/// [`volumetric_error_pct`]).
fn volumetric_counts(
    cloud: &PointCloud,
    target: &TargetArrangement,
    voxel_m: f64,
) -> TpResult<(usize, usize)> {
    if !(voxel_m.is_finite() && voxel_m > 0.0) {
        return Err(TpError::Command(format!(
            "voxel_m = {voxel_m}: must be finite and > 0"
        )));
    }
    if target.slots.is_empty() {
        return Err(TpError::Scenario(
            "volumetric error of an empty target arrangement".into(),
        ));
    }
    let bin_inv = target.bin_pose.inverse();
    // Slots in the bin frame and their bounding rectangles / boxes.
    let slots: Vec<(Pose, Vector3<f64>, [f64; 6])> = target
        .slots
        .iter()
        .map(|s| {
            let p = bin_inv * s.pose;
            let h = 0.5 * s.size_m.map(f64::abs);
            let (mut lo, mut hi) = (
                Vector3::repeat(f64::INFINITY),
                Vector3::repeat(-f64::INFINITY),
            );
            for c in box_corners(&h) {
                let w = p * c;
                lo = lo.inf(&w.coords);
                hi = hi.sup(&w.coords);
            }
            (p, h, [lo.x, lo.y, lo.z, hi.x, hi.y, hi.z])
        })
        .collect();
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for (_, _, bb) in &slots {
        for k in 0..3 {
            lo[k] = lo[k].min(bb[k]);
            hi[k] = hi[k].max(bb[k + 3]);
        }
    }
    if lo.iter().chain(hi.iter()).any(|v| !v.is_finite()) {
        return Err(TpError::Scenario("target slot poses are not finite".into()));
    }
    lo[2] = 0.0; // columns rise from the bin floor
    let n: Vec<usize> = (0..3)
        .map(|k| (((hi[k] - lo[k]) / voxel_m).ceil().max(1.0)) as usize)
        .collect();
    let total = n[0]
        .checked_mul(n[1])
        .and_then(|v| v.checked_mul(n[2]))
        .filter(|&v| v <= MAX_VOXELS)
        .ok_or_else(|| {
            TpError::Command(format!(
                "voxel_m = {voxel_m} gives {}x{}x{} voxels, more than {MAX_VOXELS}",
                n[0], n[1], n[2]
            ))
        })?;
    let idx = |ix: usize, iy: usize, iz: usize| (iz * n[1] + iy) * n[0] + ix;
    let centre = |i: usize, k: usize| lo[k] + (i as f64 + 0.5) * voxel_m;
    let range = |a: f64, b: f64, k: usize| {
        let i0 = ((a - lo[k]) / voxel_m - 0.5).ceil().max(0.0) as usize;
        let i1 = (((b - lo[k]) / voxel_m - 0.5).floor().max(-1.0) + 1.0) as usize;
        i0..i1.min(n[k])
    };
    let mut ideal = vec![false; total];
    const TOL: f64 = 1e-12;
    for (p, h, bb) in &slots {
        let inv = p.inverse();
        for iz in range(bb[2], bb[5], 2) {
            for iy in range(bb[1], bb[4], 1) {
                for ix in range(bb[0], bb[3], 0) {
                    let q = inv * Point3::new(centre(ix, 0), centre(iy, 1), centre(iz, 2));
                    if q.x.abs() <= h.x + TOL && q.y.abs() <= h.y + TOL && q.z.abs() <= h.z + TOL {
                        ideal[idx(ix, iy, iz)] = true;
                    }
                }
            }
        }
    }
    // Highest sensed point of every column.
    let margin = (PRISM_MARGIN_VOXELS * voxel_m).min(PRISM_MARGIN_MAX_M);
    let mut top = vec![f64::NEG_INFINITY; n[0] * n[1]];
    for pw in &cloud.points_m {
        if !(pw.x.is_finite() && pw.y.is_finite() && pw.z.is_finite()) {
            continue;
        }
        let q = bin_inv * pw;
        if q.z < 0.0 {
            continue;
        }
        let inside = slots.iter().any(|(_, _, bb)| {
            q.x > bb[0] + margin
                && q.x < bb[3] - margin
                && q.y > bb[1] + margin
                && q.y < bb[4] - margin
        });
        if !inside {
            continue;
        }
        let fx = ((q.x - lo[0]) / voxel_m).floor();
        let fy = ((q.y - lo[1]) / voxel_m).floor();
        if fx < 0.0 || fy < 0.0 {
            continue;
        }
        let (ix, iy) = ((fx as usize).min(n[0] - 1), (fy as usize).min(n[1] - 1));
        let t = &mut top[iy * n[0] + ix];
        *t = t.max(q.z);
    }
    let (mut n_ideal, mut n_empty) = (0usize, 0usize);
    for iz in 0..n[2] {
        let zc = centre(iz, 2);
        for iy in 0..n[1] {
            for ix in 0..n[0] {
                if ideal[idx(ix, iy, iz)] {
                    n_ideal += 1;
                    if zc > top[iy * n[0] + ix] {
                        n_empty += 1;
                    }
                }
            }
        }
    }
    if n_ideal == 0 {
        return Err(TpError::Command(format!(
            "voxel_m = {voxel_m} is too coarse: no voxel centre falls inside the target volume"
        )));
    }
    Ok((n_empty, n_ideal))
}

fn box_corners(h: &Vector3<f64>) -> [Point3<f64>; 8] {
    let mut out = [Point3::origin(); 8];
    for (i, c) in out.iter_mut().enumerate() {
        *c = Point3::new(
            if i & 1 == 0 { -h.x } else { h.x },
            if i & 2 == 0 { -h.y } else { h.y },
            if i & 4 == 0 { -h.z } else { h.z },
        );
    }
    out
}

/// The proper rotations (det +1) that map an axis-aligned box of full
/// extents `size_m` onto itself: the identity and the three half turns
/// about the box axes when the dimensions differ (4), 8 when two are equal,
/// 24 for a cube. Dimensions count as equal within a relative 1e-9.
pub fn box_symmetries(size_m: &Vector3<f64>) -> Vec<Rotation3<f64>> {
    let s = size_m.map(f64::abs);
    let eq = |a: f64, b: f64| (a - b).abs() <= 1e-9 * a.max(b).max(1e-300);
    let perms = [
        [0, 1, 2],
        [0, 2, 1],
        [1, 0, 2],
        [1, 2, 0],
        [2, 0, 1],
        [2, 1, 0],
    ];
    let mut out = Vec::new();
    for p in perms {
        // Row i picks source axis p[i]: the rotated box's axis i extent is s[p[i]].
        if !(0..3).all(|i| eq(s[i], s[p[i]])) {
            continue;
        }
        for signs in 0..8u32 {
            let mut m = Matrix3::zeros();
            for i in 0..3 {
                m[(i, p[i])] = if signs & (1 << i) == 0 { 1.0 } else { -1.0 };
            }
            if m.determinant() > 0.0 {
                out.push(Rotation3::from_matrix_unchecked(m));
            }
        }
    }
    out
}

/// The fixed dense surface sample of a box of full extents `size_m` used as
/// the model points of [`adi_m`]: on each of the 6 faces the centres of a
/// regular grid of cells, `max(2, round(16 size_i / size_max))` cells along
/// box axis `i`. The sample is invariant under [`box_symmetries`] and its
/// mean is the box centre.
pub fn model_points(size_m: &Vector3<f64>) -> Vec<Point3<f64>> {
    let s = size_m.map(f64::abs);
    let smax = s.max().max(1e-300);
    let cells: Vec<usize> = (0..3)
        .map(|i| ((SAMPLES_ALONG_LARGEST * s[i] / smax).round() as usize).max(2))
        .collect();
    let mut out = Vec::new();
    for k in 0..3 {
        let (i, j) = ((k + 1) % 3, (k + 2) % 3);
        for sign in [-1.0, 1.0] {
            for a in 0..cells[i] {
                for b in 0..cells[j] {
                    let mut p = Point3::origin();
                    p[k] = sign * 0.5 * s[k];
                    p[i] = ((a as f64 + 0.5) / cells[i] as f64 - 0.5) * s[i];
                    p[j] = ((b as f64 + 0.5) / cells[j] as f64 - 0.5) * s[j];
                    out.push(p);
                }
            }
        }
    }
    out
}

fn pose_finite(p: &Pose) -> bool {
    p.translation.vector.iter().all(|v| v.is_finite())
        && p.rotation.coords.iter().all(|v| v.is_finite())
}

/// The symmetry-aware pose distance `D` of Eq. 1 (m): the mean distance
/// between corresponding [`model_points`] of a box of full extents `size_m`
/// at poses `a` and `b`, minimised over the box's [`box_symmetries`]. It is
/// 0 exactly when both poses make the box occupy the same volume, equals
/// `|t|` for two poses that differ by a pure translation `t`, is symmetric,
/// and satisfies the triangle inequality (a pseudo-metric on SE(3)).
/// Non-finite poses or sizes give `f64::INFINITY` (never NaN).
pub fn adi_m(size_m: &Vector3<f64>, a: &Pose, b: &Pose) -> f64 {
    if !pose_finite(a) || !pose_finite(b) || size_m.iter().any(|v| !v.is_finite()) {
        return f64::INFINITY;
    }
    adi_with(&model_points(size_m), &box_symmetries(size_m), a, b)
}

fn adi_with(pts: &[Point3<f64>], syms: &[Rotation3<f64>], a: &Pose, b: &Pose) -> f64 {
    let ra = a.rotation.to_rotation_matrix();
    let rb = b.rotation.to_rotation_matrix();
    let t = a.translation.vector - b.translation.vector;
    let mut best = f64::INFINITY;
    for s in syms {
        let m = ra.matrix() - rb.matrix() * s.matrix();
        let mut sum = 0.0;
        for p in pts {
            sum += (m * p.coords + t).norm();
        }
        best = best.min(sum / pts.len() as f64);
    }
    best
}

/// The classic ADI ("ADD-S") of Hinterstoisser et al. (m): for every model
/// point at pose `a`, the distance to the closest model point at pose `b`,
/// averaged. It is 0 for poses related by a box symmetry and never exceeds
/// [`adi_m`], but it is not symmetric in `a`, `b` in general. Quadratic in
/// the sample size (about 10⁶ distance evaluations). Non-finite input gives
/// `f64::INFINITY`.
pub fn adi_closest_point_m(size_m: &Vector3<f64>, a: &Pose, b: &Pose) -> f64 {
    if !pose_finite(a) || !pose_finite(b) || size_m.iter().any(|v| !v.is_finite()) {
        return f64::INFINITY;
    }
    let pts = model_points(size_m);
    let pa: Vec<Point3<f64>> = pts.iter().map(|p| a * p).collect();
    let pb: Vec<Point3<f64>> = pts.iter().map(|p| b * p).collect();
    let mut sum = 0.0;
    for x in &pa {
        let mut d2 = f64::INFINITY;
        for y in &pb {
            d2 = d2.min((x - y).norm_squared());
        }
        sum += d2.sqrt();
    }
    sum / pa.len() as f64
}

/// An object as the pose metrics see it (ground truth).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlacedObject {
    /// Catalog name (matched against [`crate::arrangement::Slot::object`]).
    pub catalog: String,
    /// Full extents along the object's own axes (m).
    pub size_m: Vector3<f64>,
    /// World pose of the object's centre.
    pub pose: Pose,
}

/// The object assigned to one slot and its [`adi_m`] distance.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SlotMatch {
    /// Index into the `objects` slice.
    pub object: usize,
    /// [`adi_m`] between the slot and the object (m).
    pub adi_m: f64,
}

/// Cost of pairing a slot with an object of another catalog type (or a
/// non-finite pose): such pairs are never reported as a match.
const NO_MATCH: f64 = 1e9;

/// One-to-one assignment of objects to slots minimising the sum of [`adi_m`]
/// distances (the Hungarian method, exact). Only objects of the slot's
/// catalog type can be assigned; with fewer eligible objects than slots
/// some slots stay `None`. The result is indexed by slot.
pub fn assign_slots(
    target: &TargetArrangement,
    objects: &[PlacedObject],
) -> Vec<Option<SlotMatch>> {
    let ns = target.slots.len();
    let no = objects.len();
    if ns == 0 || no == 0 {
        return vec![None; ns];
    }
    let mut cost = vec![vec![NO_MATCH; no]; ns];
    for (i, s) in target.slots.iter().enumerate() {
        let pts = model_points(&s.size_m);
        let syms = box_symmetries(&s.size_m);
        for (j, o) in objects.iter().enumerate() {
            if o.catalog != s.object || !pose_finite(&o.pose) || !pose_finite(&s.pose) {
                continue;
            }
            let d = adi_with(&pts, &syms, &s.pose, &o.pose);
            if d.is_finite() {
                cost[i][j] = d.min(NO_MATCH * 0.5);
            }
        }
    }
    let pairs = if ns <= no {
        hungarian(&cost)
    } else {
        let t: Vec<Vec<f64>> = (0..no)
            .map(|j| (0..ns).map(|i| cost[i][j]).collect())
            .collect();
        let mut back = vec![None; ns];
        for (j, i) in hungarian(&t).into_iter().enumerate() {
            if let Some(i) = i {
                back[i] = Some(j);
            }
        }
        back
    };
    pairs
        .into_iter()
        .enumerate()
        .map(|(i, j)| {
            j.filter(|&j| cost[i][j] < NO_MATCH).map(|j| SlotMatch {
                object: j,
                adi_m: cost[i][j],
            })
        })
        .collect()
}

/// Minimum-cost assignment for an `n × m` cost matrix with `n ≤ m`
/// (Kuhn-Munkres with potentials, O(n² m)): for each row the column it gets.
fn hungarian(cost: &[Vec<f64>]) -> Vec<Option<usize>> {
    let n = cost.len();
    let m = cost.first().map_or(0, |r| r.len());
    // 1-based arrays; p[j] = row matched to column j.
    let mut u = vec![0.0; n + 1];
    let mut v = vec![0.0; m + 1];
    let mut p = vec![0usize; m + 1];
    let mut way = vec![0usize; m + 1];
    for i in 1..=n {
        p[0] = i;
        let mut j0 = 0usize;
        let mut minv = vec![f64::INFINITY; m + 1];
        let mut used = vec![false; m + 1];
        loop {
            used[j0] = true;
            let i0 = p[j0];
            let mut delta = f64::INFINITY;
            let mut j1 = 0usize;
            for j in 1..=m {
                if !used[j] {
                    let cur = cost[i0 - 1][j - 1] - u[i0] - v[j];
                    if cur < minv[j] {
                        minv[j] = cur;
                        way[j] = j0;
                    }
                    if minv[j] < delta {
                        delta = minv[j];
                        j1 = j;
                    }
                }
            }
            for j in 0..=m {
                if used[j] {
                    u[p[j]] += delta;
                    v[j] -= delta;
                } else {
                    minv[j] -= delta;
                }
            }
            j0 = j1;
            if p[j0] == 0 {
                break;
            }
        }
        loop {
            let j1 = way[j0];
            p[j0] = p[j1];
            j0 = j1;
            if j0 == 0 {
                break;
            }
        }
    }
    let mut out = vec![None; n];
    for j in 1..=m {
        if p[j] != 0 {
            out[p[j] - 1] = Some(j - 1);
        }
    }
    out
}

/// Pose recall (Sec. VI-B): for each threshold, the fraction of slots whose
/// assigned object ([`assign_slots`]) is closer than the threshold under
/// [`adi_m`]. Slots without an assigned object count as misses. Errors on a
/// non-finite or negative threshold or an empty target.
pub fn pose_recall(
    target: &TargetArrangement,
    objects: &[PlacedObject],
    thresholds_m: &[f64],
) -> TpResult<Vec<f64>> {
    check_thresholds(thresholds_m)?;
    if target.slots.is_empty() {
        return Err(TpError::Scenario("pose recall of an empty target".into()));
    }
    Ok(recall_from(&assign_slots(target, objects), thresholds_m))
}

fn check_thresholds(thresholds_m: &[f64]) -> TpResult<()> {
    if let Some(t) = thresholds_m.iter().find(|t| !(t.is_finite() && **t >= 0.0)) {
        return Err(TpError::Command(format!(
            "threshold {t} m: thresholds must be finite and >= 0"
        )));
    }
    Ok(())
}

fn recall_from(matches: &[Option<SlotMatch>], thresholds_m: &[f64]) -> Vec<f64> {
    thresholds_m
        .iter()
        .map(|&t| {
            let hit = matches
                .iter()
                .filter(|m| m.is_some_and(|m| m.adi_m < t))
                .count();
            hit as f64 / matches.len().max(1) as f64
        })
        .collect()
}

/// Transfer outcome of an episode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TransferSuccess {
    /// Per object: its centre ended inside the goal bin (inside the inner
    /// footprint, at most the wall height, or the object's largest extent
    /// if that is more, above the floor).
    pub per_object: Vec<bool>,
    /// Per slot, Eq. 1: some object of the slot's type within `eps_m` of it
    /// under [`adi_m`] (existence, not an assignment, exactly as Eq. 1).
    pub per_slot: Vec<bool>,
}

impl TransferSuccess {
    /// Eq. 1 holds for every slot.
    pub fn all_slots(&self) -> bool {
        self.per_slot.iter().all(|&b| b)
    }
}

/// Transfer success per object and per slot (Eq. 1 with threshold
/// `eps_m`). Errors on a non-finite or negative `eps_m`.
pub fn transfer_success(
    target: &TargetArrangement,
    objects: &[PlacedObject],
    eps_m: f64,
) -> TpResult<TransferSuccess> {
    check_thresholds(&[eps_m])?;
    // each goal bin's frame with its inverse pose, once
    let frames: Vec<_> = target
        .bins()
        .into_iter()
        .filter_map(|k| target.frame(k))
        .map(|f| (f.bin_pose.inverse(), f))
        .collect();
    let per_object = objects
        .iter()
        .map(|o| {
            if !pose_finite(&o.pose) {
                return false;
            }
            frames.iter().any(|(inv, f)| {
                let q = inv * Point3::from(o.pose.translation.vector);
                let zmax = f.bin_wall_height_m.max(o.size_m.abs().max());
                q.x.abs() <= 0.5 * f.bin_inner_size_m[0]
                    && q.y.abs() <= 0.5 * f.bin_inner_size_m[1]
                    && q.z >= 0.0
                    && q.z <= zmax
            })
        })
        .collect();
    let per_slot = target
        .slots
        .iter()
        .map(|s| {
            let pts = model_points(&s.size_m);
            let syms = box_symmetries(&s.size_m);
            objects.iter().any(|o| {
                o.catalog == s.object
                    && pose_finite(&o.pose)
                    && adi_with(&pts, &syms, &s.pose, &o.pose) < eps_m
            })
        })
        .collect();
    Ok(TransferSuccess {
        per_object,
        per_slot,
    })
}

/// Settings of [`EpisodeMetrics::compute`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MetricsParams {
    /// Voxel size of the volumetric error (m). Default 0.005: a seventh of
    /// the soap bar's height, finer than the 5 mm correction threshold tau.
    pub voxel_m: f64,
    /// ε of Eq. 1 (m). Default 0.01 (the paper gives no value; 10 mm is the
    /// middle of its recall thresholds).
    pub eps_m: f64,
    /// Pose-recall thresholds (mm), reported under their integer names.
    /// Default 5, 10, 20.
    pub recall_thresholds_mm: Vec<u32>,
}

impl Default for MetricsParams {
    fn default() -> Self {
        Self {
            voxel_m: 0.005,
            eps_m: 0.01,
            recall_thresholds_mm: vec![5, 10, 20],
        }
    }
}

/// Everything the paper reports about one packed bin (Sec. VI-B), as JSON.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeMetrics {
    /// [`volumetric_error_pct`] of the sensed cloud (%).
    pub volumetric_error_pct: f64,
    /// Mean [`adi_m`] of the placements (mm): over the slots whose assigned
    /// object ended inside the goal bin; `None` when there is none. (An
    /// object left in the source bin is a failed transfer, not a placement
    /// error of half a metre.)
    pub adi_mm_mean: Option<f64>,
    /// Per slot: [`adi_m`] of its assigned object (mm), wherever that
    /// object is; `None` if the slot has none.
    pub adi_mm_per_slot: Vec<Option<f64>>,
    /// Pose recall keyed by threshold in mm (`"5"`, `"10"`, `"20"`).
    pub pose_recall: BTreeMap<String, f64>,
    /// Slots that satisfy Eq. 1 with `eps_m`.
    pub slots_filled: usize,
    /// Number of slots.
    pub num_slots: usize,
    /// Eq. 1 per slot.
    pub slot_success: Vec<bool>,
    /// Objects that ended inside the goal bin.
    pub objects_transferred: usize,
    /// Number of objects.
    pub num_objects: usize,
    /// Per object: ended inside the goal bin.
    pub object_success: Vec<bool>,
    /// Eq. 1 holds for every slot.
    pub success: bool,
    /// ε of Eq. 1 used (m).
    pub eps_m: f64,
    /// Voxel size used (m).
    pub voxel_m: f64,
}

impl EpisodeMetrics {
    /// Compute all metrics: the volumetric error from the goal camera's
    /// world-frame `cloud`, the pose metrics from ground-truth `objects`.
    /// An arrangement over several goal bins needs [`Self::compute_bins`].
    pub fn compute(
        cloud: &PointCloud,
        target: &TargetArrangement,
        objects: &[PlacedObject],
        params: &MetricsParams,
    ) -> TpResult<Self> {
        Self::compute_bins(&[cloud], target, objects, params)
    }

    /// [`Self::compute`] with a cloud per goal bin of the arrangement
    /// (`clouds[i]` from the camera above goal bin `target.bins()[i]`): the
    /// volumetric error over all bins ([`volumetric_error_pct_bins`]); an
    /// object counts as transferred inside any goal bin of the arrangement,
    /// and Eq. 1 holds for a slot when an object of its type is within
    /// `eps_m` of it (so in its bin).
    pub fn compute_bins(
        clouds: &[&PointCloud],
        target: &TargetArrangement,
        objects: &[PlacedObject],
        params: &MetricsParams,
    ) -> TpResult<Self> {
        let vol = volumetric_error_pct_bins(clouds, target, params.voxel_m)?;
        let thr: Vec<f64> = params
            .recall_thresholds_mm
            .iter()
            .map(|&t| t as f64 * 1e-3)
            .collect();
        let matches = assign_slots(target, objects);
        let recall = recall_from(&matches, &thr);
        let ts = transfer_success(target, objects, params.eps_m)?;
        let adi_mm: Vec<Option<f64>> = matches.iter().map(|m| m.map(|m| m.adi_m * 1e3)).collect();
        // The ADI error of the placements: slots whose object was transferred.
        let got: Vec<f64> = matches
            .iter()
            .flatten()
            .filter(|m| ts.per_object[m.object])
            .map(|m| m.adi_m * 1e3)
            .collect();
        Ok(Self {
            volumetric_error_pct: vol,
            adi_mm_mean: (!got.is_empty()).then(|| got.iter().sum::<f64>() / got.len() as f64),
            adi_mm_per_slot: adi_mm,
            pose_recall: params
                .recall_thresholds_mm
                .iter()
                .zip(recall)
                .map(|(t, r)| (t.to_string(), r))
                .collect(),
            slots_filled: ts.per_slot.iter().filter(|&&b| b).count(),
            num_slots: target.slots.len(),
            success: ts.all_slots(),
            objects_transferred: ts.per_object.iter().filter(|&&b| b).count(),
            num_objects: objects.len(),
            slot_success: ts.per_slot,
            object_success: ts.per_object,
            eps_m: params.eps_m,
            voxel_m: params.voxel_m,
        })
    }
}
