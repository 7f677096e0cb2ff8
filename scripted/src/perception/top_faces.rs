//! TOPFACESEGMENTS of the fine correction (Sec. IV-D, Alg. 4 line 2): the
//! top faces of the objects in the goal bin, found in its point cloud, one
//! segment per object.
//!
//! The cloud is cut to the region of interest around the slots' footprints
//! and the height band of their layers (background, bin and tool removed, by
//! mask where the cloud has one), reduced to what a camera above sees as the
//! top surface, down-sampled to voxels; normals come from a PCA over each
//! voxel's neighbours, side faces are dropped. The voxels are grouped by
//! instance id where the cloud carries ids, otherwise by region growing
//! (touching coplanar faces split again by slot); each group is fitted with
//! a least-squares plane, trimmed of outliers and fitted again.
//!
//! The knobs are the segmentation fields of [`CorrectionParams`] (`voxel_m`,
//! `normal_radius_m`, `side_face_min_nz`, `floor_margin_m`, `max_rise_m`
//! (raised to the longest object side + 2 cm while `repick_rise_fraction`
//! is on), `region_margin_m`, `min_segment_voxels`, `plane_trim_m`,
//! `top_band_m`, `min_segment_width_m`), set in one place with the rest of
//! Alg. 4's.
//! [`crate::correction`] associates the segments with the slots and decides
//! the correction.

use super::pose::fit_plane;
use crate::correction::{CorrectionParams, SlotGoal};
use crate::geometry::{pose_is_finite, wrap_half_pi, wrap_quarter_pi};
use crate::push::footprint;
use nalgebra::{Point3, Vector2, Vector3};
// FxHash: the grids below hash small integer keys millions of times per
// correction; SipHash's DoS resistance buys nothing here, and no result
// depends on iteration order (keys are sorted where order matters).
use rustc_hash::FxHashMap as HashMap;
use tightpack_env::geom::{MASK_BIN, MASK_NONE, MASK_TOOL};
use tightpack_env::{PointCloud, Pose};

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
    /// Direction of the face's edges modulo a quarter turn (rad, in
    /// `(-pi/4, pi/4]`): the first axis of the points' minimum-area
    /// bounding rectangle. Defined for square faces too, where
    /// [`Self::yaw_rad`] is not (or is noise); `None` for a degenerate face.
    pub edge_yaw_rad: Option<f64>,
}

/// Planar rectangle of a slot in the world x-y plane: its footprint
/// ([`footprint`]) and the height band it spans.
#[derive(Debug, Clone, Copy)]
pub(crate) struct SlotRect {
    /// Centre (world x, y; m).
    pub(crate) c: Vector2<f64>,
    /// Cosine and sine of `yaw`.
    pub(crate) cos: f64,
    /// See `cos`.
    pub(crate) sin: f64,
    /// Half extents along the rectangle's own x and y axes (m).
    pub(crate) half: [f64; 2],
    /// World z of the slot's bottom and top (m).
    pub(crate) bottom_z: f64,
    /// See `bottom_z`.
    pub(crate) top_z: f64,
    /// Yaw of the rectangle's x axis (rad).
    pub(crate) yaw: f64,
}

impl SlotRect {
    /// The rectangle of a slot; `None` for a non-finite pose or size.
    pub(crate) fn of(goal: &SlotGoal) -> Option<SlotRect> {
        let fp = footprint(&goal.pose, &goal.size_m).ok()?;
        let t = goal.pose.translation.vector;
        Some(SlotRect {
            c: Vector2::new(t.x, t.y),
            cos: fp.yaw_rad.cos(),
            sin: fp.yaw_rad.sin(),
            half: fp.half_m,
            bottom_z: t.z - fp.height_m / 2.0,
            top_z: t.z + fp.height_m / 2.0,
            yaw: fp.yaw_rad,
        })
    }
    /// A world planar point in the rectangle's frame.
    pub(crate) fn local(&self, p: &Vector2<f64>) -> Vector2<f64> {
        let d = p - self.c;
        Vector2::new(
            self.cos * d.x + self.sin * d.y,
            -self.sin * d.x + self.cos * d.y,
        )
    }
    /// A point of the rectangle's frame in world x, y.
    pub(crate) fn world(&self, l: &Vector2<f64>) -> Vector2<f64> {
        self.c
            + Vector2::new(
                self.cos * l.x - self.sin * l.y,
                self.sin * l.x + self.cos * l.y,
            )
    }
    /// Distance from a planar point to the rectangle (0 inside).
    pub(crate) fn dist(&self, p: &Vector2<f64>) -> f64 {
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
    if !params.valid() || !pose_is_finite(bin_pose) {
        return Vec::new();
    }
    let rects: Vec<SlotRect> = goals.iter().filter_map(SlotRect::of).collect();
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
    // With the re-pick check on, high enough for a part standing on its
    // end on top of another ([`crate::correction::find_misplaced`]); the
    // association with slots keeps `max_rise_m`.
    let rise = if params.repick_rise_fraction > 0.0 {
        let longest = goals.iter().map(|g| g.size_m.max()).fold(0.0_f64, f64::max);
        params.max_rise_m.max(longest + 0.02)
    } else {
        params.max_rise_m
    };
    let z_hi = rects
        .iter()
        .map(|r| r.top_z)
        .fold(f64::NEG_INFINITY, f64::max)
        + rise;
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
        let Some((_, n)) = fit_plane_up(&scratch) else {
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
        let Some((c, n)) = fit_plane_up(&ps) else {
            continue;
        };
        ps.retain(|p| (p - c).dot(&n).abs() <= params.plane_trim_m);
        if ps.len() < params.min_segment_voxels {
            continue;
        }
        let Some((c, n)) = fit_plane_up(&ps) else {
            continue;
        };
        if planar_width(&ps, &c) < params.min_segment_width_m {
            continue;
        }
        let yaw = principal_yaw(&ps, &c);
        let edge_yaw = edge_yaw(&ps);
        out.push(TopFaceSegment {
            mask,
            points_m: ps,
            centre_m: c,
            normal: n,
            yaw_rad: yaw,
            edge_yaw_rad: edge_yaw,
        });
    }
    out
}

/// Uniform grid over points for radius queries: a dense array of cells over
/// the points' bounding box (CSR: `start[c]..start[c + 1]` indexes `idx`,
/// each cell's points in ascending order), with cells of at least `cell`
/// (larger where the box would need more than [`Grid::MAX_CELLS`]).
struct Grid {
    pts: Vec<Point3<f64>>,
    cell: f64,
    lo: Key,
    dims: [i64; 3],
    start: Vec<u32>,
    idx: Vec<u32>,
}

impl Grid {
    /// Upper bound on the number of cells (the goal bin at the correction's
    /// normal radius needs about 10^4).
    const MAX_CELLS: usize = 1 << 20;

    fn new(pts: Vec<Point3<f64>>, cell: f64) -> Self {
        let mut cell = if cell.is_finite() && cell > 0.0 {
            cell
        } else {
            1.0
        };
        // cell-index box of the points; `None` when it does not fit an i64
        let extent = |cell: f64| -> Option<(Key, [i64; 3])> {
            let (mut lo, mut hi) = ([i64::MAX; 3], [i64::MIN; 3]);
            for p in &pts {
                let k = key(p, cell);
                for (a, kk) in [k.0, k.1, k.2].into_iter().enumerate() {
                    lo[a] = lo[a].min(kk);
                    hi[a] = hi[a].max(kk);
                }
            }
            let d = |a: usize| hi[a].checked_sub(lo[a])?.checked_add(1);
            Some(((lo[0], lo[1], lo[2]), [d(0)?, d(1)?, d(2)?]))
        };
        let cells = |dims: &[i64; 3]| {
            dims.iter()
                .try_fold(1usize, |a, &d| a.checked_mul(usize::try_from(d).ok()?))
        };
        let mut dense = None;
        if !pts.is_empty() && pts.iter().all(|p| p.iter().all(|x| x.is_finite())) {
            // coarser cells until the box fits (a few doublings at most for
            // points in a bin; bounded for pathological input)
            for _ in 0..64 {
                match extent(cell) {
                    Some(e) if cells(&e.1).is_some_and(|n| n <= Self::MAX_CELLS) => {
                        dense = Some(e);
                        break;
                    }
                    _ => cell *= 2.0,
                }
            }
        }
        // without a dense box (no points, non-finite or absurd coordinates):
        // one cell holding every point, scanned whole by `within`
        let (lo, dims) = dense.unwrap_or(((0, 0, 0), [1; 3]));
        let finite = dense.is_some();
        let n_cells = (dims[0] * dims[1] * dims[2]) as usize;
        let cell_of = |p: &Point3<f64>| -> usize {
            if !finite {
                return 0;
            }
            let k = key(p, cell);
            (((k.2 - lo.2) * dims[1] + (k.1 - lo.1)) * dims[0] + (k.0 - lo.0)) as usize
        };
        let mut start = vec![0u32; n_cells + 1];
        for p in &pts {
            start[cell_of(p) + 1] += 1;
        }
        for c in 0..n_cells {
            start[c + 1] += start[c];
        }
        let mut fill = start.clone();
        let mut idx = vec![0u32; pts.len()];
        for (i, p) in pts.iter().enumerate() {
            let c = cell_of(p);
            idx[fill[c] as usize] = i as u32;
            fill[c] += 1;
        }
        Self {
            pts,
            cell,
            lo,
            dims,
            start,
            idx,
        }
    }

    /// The points within `r` of `p` (ascending indices).
    fn within(&self, p: &Point3<f64>, r: f64, out: &mut Vec<usize>) {
        out.clear();
        if self.pts.is_empty() {
            return;
        }
        if self.dims == [1; 3] || !p.iter().all(|x| x.is_finite()) || !self.cell.is_finite() {
            out.extend((0..self.pts.len()).filter(|&j| (self.pts[j] - p).norm_squared() <= r * r));
            return;
        }
        let k = key(p, self.cell);
        let reach = (r / self.cell).ceil() as i64;
        // saturating: a far query (a huge coordinate's key saturates) finds
        // no cell instead of overflowing
        let range = |c: i64, lo: i64, d: i64| {
            (
                c.saturating_sub(reach).saturating_sub(lo).max(0),
                c.saturating_add(reach).saturating_sub(lo).min(d - 1),
            )
        };
        let (x0, x1) = range(k.0, self.lo.0, self.dims[0]);
        let (y0, y1) = range(k.1, self.lo.1, self.dims[1]);
        let (z0, z1) = range(k.2, self.lo.2, self.dims[2]);
        for z in z0..=z1 {
            for y in y0..=y1 {
                if x0 > x1 {
                    continue;
                }
                // the cells x0..=x1 of one row are contiguous in `idx`
                let row = (z * self.dims[1] + y) * self.dims[0];
                let (a, b) = (
                    self.start[(row + x0) as usize],
                    self.start[(row + x1 + 1) as usize],
                );
                for &j in &self.idx[a as usize..b as usize] {
                    let j = j as usize;
                    if (self.pts[j] - p).norm_squared() <= r * r {
                        out.push(j);
                    }
                }
            }
        }
        out.sort_unstable();
    }
}

/// Centroid and unit up-normal of the least-squares plane: [`fit_plane`]
/// with the normal turned to point up (`n_z >= 0`).
fn fit_plane_up(ps: &[Point3<f64>]) -> Option<(Point3<f64>, Vector3<f64>)> {
    let (c, n) = fit_plane(ps)?;
    Some((c, if n.z < 0.0 { -n } else { n }))
}

/// Sums of the points' planar second moments about `c`: `(Σdx², Σdy², Σdx·dy)`.
fn planar_scatter(ps: &[Point3<f64>], c: &Point3<f64>) -> (f64, f64, f64) {
    let (mut sxx, mut syy, mut sxy) = (0.0, 0.0, 0.0);
    for p in ps {
        let dx = p.x - c.x;
        let dy = p.y - c.y;
        sxx += dx * dx;
        syy += dy * dy;
        sxy += dx * dy;
    }
    (sxx, syy, sxy)
}

/// Width of the points' planar projection across its narrow principal axis
/// (`sqrt(12 var)`, exact for a uniformly covered rectangle).
fn planar_width(ps: &[Point3<f64>], c: &Point3<f64>) -> f64 {
    let (sxx, syy, sxy) = planar_scatter(ps, c);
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
    let (sxx, syy, sxy) = planar_scatter(ps, c);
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

/// The direction of the points' planar edges modulo a quarter turn (rad,
/// in `(-pi/4, pi/4]`): the axis of their minimum-area bounding rectangle,
/// by rotating calipers over the planar convex hull (Andrew's monotone
/// chain). A rectangle's minimum-area bounding box is itself, so for a face
/// this is the direction of its edges, whether or not it is elongated.
/// `None` for fewer than three hull points.
pub(crate) fn edge_yaw(ps: &[Point3<f64>]) -> Option<f64> {
    let mut q: Vec<Vector2<f64>> = ps
        .iter()
        .filter(|p| p.x.is_finite() && p.y.is_finite())
        .map(|p| Vector2::new(p.x, p.y))
        .collect();
    q.sort_by(|a, b| a.x.total_cmp(&b.x).then(a.y.total_cmp(&b.y)));
    q.dedup();
    if q.len() < 3 {
        return None;
    }
    let cross = |o: &Vector2<f64>, a: &Vector2<f64>, b: &Vector2<f64>| {
        (a.x - o.x) * (b.y - o.y) - (a.y - o.y) * (b.x - o.x)
    };
    let mut hull: Vec<Vector2<f64>> = Vec::with_capacity(2 * q.len());
    for pass in 0..2 {
        let start = hull.len();
        let pts: Box<dyn Iterator<Item = &Vector2<f64>>> = if pass == 0 {
            Box::new(q.iter())
        } else {
            Box::new(q.iter().rev())
        };
        for p in pts {
            while hull.len() >= start + 2
                && cross(&hull[hull.len() - 2], &hull[hull.len() - 1], p) <= 0.0
            {
                hull.pop();
            }
            hull.push(*p);
        }
        hull.pop();
    }
    if hull.len() < 3 {
        return None;
    }
    let mut best: Option<(f64, f64)> = None;
    for i in 0..hull.len() {
        let e = hull[(i + 1) % hull.len()] - hull[i];
        let len = e.norm();
        if len <= 0.0 {
            continue;
        }
        let u = e / len;
        let v = Vector2::new(-u.y, u.x);
        let (mut ulo, mut uhi, mut vlo, mut vhi) = (
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
        );
        for h in &hull {
            let (a, b) = (h.dot(&u), h.dot(&v));
            ulo = ulo.min(a);
            uhi = uhi.max(a);
            vlo = vlo.min(b);
            vhi = vhi.max(b);
        }
        let area = (uhi - ulo) * (vhi - vlo);
        if best.is_none_or(|b| area < b.0) {
            best = Some((area, u.y.atan2(u.x)));
        }
    }
    best.map(|(_, a)| wrap_quarter_pi(a))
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
            planes[k] = fit_plane_up(&ps);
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
/// grow into one region. A region with parts of at least
/// [`SPLIT_MIN_FACE_FRACTION`] of a face near two or more slots is split
/// between those slots; a region over one slot stays whole (so a single
/// object's offset stays visible).
///
/// Not by the slots' cells: an object off its slot and touching a
/// neighbour would be cut at the cell boundary and each part's centre
/// pulled towards its slot's, hiding the offset fine correction must see.
/// Each part is explained by a rectangle of the slot's size anchored on the
/// object's visible edges: along each slot axis, a side of the part that no
/// other part touches is a true edge (the region ends there), so the centre
/// lies half the extent inside it; where both sides touch, the part's
/// mid-extent. Points go to the nearest rectangle; [`SPLIT_ROUNDS`] rounds.
/// The region is split into at most as many parts as its size holds faces.
fn split_by_slot(
    group: Vec<usize>,
    voxels: &[Vox],
    rects: &[SlotRect],
    params: &CorrectionParams,
) -> Vec<Vec<usize>> {
    let assign = |est: &[Option<SlotRect>]| -> Vec<Vec<usize>> {
        let mut parts: Vec<Vec<usize>> = vec![Vec::new(); est.len()];
        for &i in &group {
            let q = Vector2::new(voxels[i].p.x, voxels[i].p.y);
            let mut best = (f64::INFINITY, usize::MAX);
            for (k, r) in est.iter().enumerate() {
                let Some(r) = r else { continue };
                let d = r.dist(&q) + 1e-6 * (q - r.c).norm();
                if d < best.0 {
                    best = (d, k);
                }
            }
            if best.1 != usize::MAX {
                parts[best.1].push(i);
            }
        }
        parts
    };
    let all: Vec<Option<SlotRect>> = rects.iter().copied().map(Some).collect();
    let mut parts = assign(&all);
    // planar cells of a face of the slot's size: about (L / v + 1) (W / v + 1)
    let face_cells = |r: &SlotRect| {
        (2.0 * r.half[0] / params.voxel_m + 1.0) * (2.0 * r.half[1] / params.voxel_m + 1.0)
    };
    // sizes in planar cells: the voxels are 3D, and where the depth noise
    // spreads a face over two voxel layers (noise high) it has about twice
    // as many voxels as cells, so a sliver of a neighbour counted in voxels
    // passed for a face of its own and an object was cut in two
    let cells = |p: &[usize]| planar_cells(p, voxels, params.voxel_m) as f64;
    let size: Vec<f64> = parts.iter().map(|p| cells(p)).collect();
    let mut big: Vec<bool> = parts
        .iter()
        .zip(rects)
        .zip(&size)
        .map(|((p, r), &c)| {
            p.len() >= params.min_segment_voxels && c >= SPLIT_MIN_FACE_FRACTION * face_cells(r)
        })
        .collect();
    let nbig = big.iter().filter(|b| **b).count();
    if nbig <= 1 {
        return vec![group];
    }
    // How many faces the region holds: the big parts, largest first, as
    // long as the faces of their slots (less half of the last one) fit in
    // the region's cells. For slots of one size this is the region's cells
    // over a face's, rounded; in a mixed block (soap beside toothpaste)
    // each slot counts its own face, where one median face size miscounted.
    // A face shows only part of its cells (edges lost to the side faces'
    // normals, tight gaps): the region's cells are scaled by the largest
    // part's share of its face ([`SPLIT_MIN_VISIBLE`, 1]); unscaled, eight
    // faces 93 % visible counted as seven (soap-no-clearance).
    let mut order: Vec<usize> = (0..rects.len()).filter(|&k| big[k]).collect();
    order.sort_by(|&a, &b| size[b].total_cmp(&size[a]).then(a.cmp(&b)));
    let visible = order
        .iter()
        .map(|&k| size[k] / face_cells(&rects[k]))
        .fold(SPLIT_MIN_VISIBLE, f64::max)
        .min(1.0);
    let area = cells(&group) / visible;
    let mut faces = 0;
    let mut fill = 0.0;
    for &k in &order {
        let f = face_cells(&rects[k]);
        if fill + 0.5 * f > area {
            break;
        }
        fill += f;
        faces += 1;
    }
    if faces <= 1 {
        return vec![group];
    }
    if faces < nbig {
        for &k in &order[faces..] {
            big[k] = false;
        }
    }
    // the slots that keep a part, at their rectangles to start with
    let mut est: Vec<Option<SlotRect>> = rects
        .iter()
        .zip(&big)
        .map(|(r, b)| b.then_some(*r))
        .collect();
    if faces < nbig {
        parts = assign(&est);
    }
    let mut part_of = vec![usize::MAX; voxels.len()];
    let touch = 2.0 * params.voxel_m;
    for _ in 0..SPLIT_ROUNDS {
        for (k, p) in parts.iter().enumerate() {
            for &i in p {
                part_of[i] = k;
            }
        }
        let mut next = est.clone();
        for (k, p) in parts.iter().enumerate() {
            let Some(slot) = est[k].map(|_| rects[k]) else {
                continue;
            };
            if p.len() < params.min_segment_voxels {
                continue;
            }
            let local = |i: usize| slot.local(&Vector2::new(voxels[i].p.x, voxels[i].p.y));
            let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
            for &i in p {
                let l = local(i);
                for a in 0..2 {
                    lo[a] = lo[a].min(l[a]);
                    hi[a] = hi[a].max(l[a]);
                }
            }
            let (mut t_lo, mut t_hi) = ([false; 2], [false; 2]);
            for &j in &group {
                if part_of[j] == k {
                    continue;
                }
                let l = local(j);
                for a in 0..2 {
                    let b = 1 - a;
                    if l[b] < lo[b] - touch || l[b] > hi[b] + touch {
                        continue;
                    }
                    if l[a] < lo[a] && l[a] >= lo[a] - touch {
                        t_lo[a] = true;
                    }
                    if l[a] > hi[a] && l[a] <= hi[a] + touch {
                        t_hi[a] = true;
                    }
                }
            }
            let mut c = [0.0; 2];
            for a in 0..2 {
                let h = slot.half[a];
                c[a] = match (t_lo[a], t_hi[a]) {
                    (false, false) | (true, true) => 0.5 * (lo[a] + hi[a]),
                    (true, false) => hi[a] - h,
                    (false, true) => lo[a] + h,
                };
            }
            let mut r = slot;
            r.c = slot.world(&Vector2::new(c[0], c[1]));
            next[k] = Some(r);
        }
        est = next;
        parts = assign(&est);
    }
    parts.into_iter().filter(|p| !p.is_empty()).collect()
}

/// The number of distinct planar cells (`voxel_m` squares of the world x-y
/// grid) that voxels `idx` cover: a face's area in cells, whatever the
/// number of voxel layers its depth noise spreads it over.
fn planar_cells(idx: &[usize], voxels: &[Vox], voxel_m: f64) -> usize {
    let mut c: Vec<(i64, i64)> = idx
        .iter()
        .map(|&i| {
            let p = voxels[i].p;
            (
                (p.x / voxel_m).floor() as i64,
                (p.y / voxel_m).floor() as i64,
            )
        })
        .collect();
    c.sort_unstable();
    c.dedup();
    c.len()
}

/// Rounds of [`split_by_slot`]'s refinement (fit, then reassign).
const SPLIT_ROUNDS: usize = 3;

/// The least share of its face's cells a face of a merged region is taken
/// to show, when [`split_by_slot`] counts the faces the region holds (the
/// largest part's share, if more). Below it, one object across two slots
/// (two parts of about half a face) would count as two.
const SPLIT_MIN_VISIBLE: f64 = 0.85;

/// A part of a merged region smaller than this fraction of a face's cells
/// is a sliver of a neighbour, not an object of its own (a 68-voxel sliver
/// kept as a part was anchored 6 cm away and took half of a bar).
const SPLIT_MIN_FACE_FRACTION: f64 = 0.35;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_plane_fit_is_fit_plane_with_the_normal_up() {
        // a plane tilted 0.3 rad about y, listed so that fit_plane's
        // eigenvector may come out either way
        let pts: Vec<Point3<f64>> = (0..5)
            .flat_map(|i| (0..4).map(move |j| (i as f64 * 0.01, j as f64 * 0.01)))
            .map(|(x, y)| Point3::new(x, y, 0.02 + 0.3f64.tan() * x))
            .collect();
        let (c, n) = fit_plane_up(&pts).unwrap();
        let (c0, n0) = fit_plane(&pts).unwrap();
        assert_eq!(c, c0);
        assert!(n == n0 || n == -n0);
        assert!(n.z > 0.0);
        assert!(
            (n.x + 0.3f64.sin()).abs() < 1e-12 && n.y.abs() < 1e-12,
            "{n:?}"
        );
        let flipped: Vec<Point3<f64>> = pts.iter().map(|p| Point3::new(p.x, p.y, -p.z)).collect();
        assert!(fit_plane_up(&flipped).unwrap().1.z > 0.0);
        assert_eq!(fit_plane_up(&pts[..2]), None);
    }

    /// A 6.5 x 6 cm face (the near-cube's) turned by `yaw` about (0.44,
    /// -0.26), sampled every 0.5 mm and reduced to 2.5 mm world-grid voxel
    /// means, as [`top_face_segments`] reduces a capture.
    fn voxel_face(yaw: f64) -> Vec<Point3<f64>> {
        let (c, s) = (yaw.cos(), yaw.sin());
        let mut acc: HashMap<(i64, i64), (f64, f64, usize)> = HashMap::default();
        for i in 0..=130 {
            for j in 0..=120 {
                let (u, v) = (i as f64 * 0.0005 - 0.0325, j as f64 * 0.0005 - 0.03);
                let (x, y) = (0.44 + c * u - s * v, -0.26 + s * u + c * v);
                let e = acc
                    .entry(((x / 0.0025).floor() as i64, (y / 0.0025).floor() as i64))
                    .or_insert((0.0, 0.0, 0));
                e.0 += x;
                e.1 += y;
                e.2 += 1;
            }
        }
        let mut keys: Vec<_> = acc.keys().copied().collect();
        keys.sort_unstable();
        keys.iter()
            .map(|k| {
                let (x, y, n) = acc[k];
                Point3::new(x / n as f64, y / n as f64, 0.055)
            })
            .collect()
    }

    #[test]
    fn the_edge_yaw_of_a_near_square_face_is_its_turn_modulo_a_quarter_turn() {
        // every turn in (-pi, pi] in 7.5 deg steps (past the quarter-turn
        // wrap both ways), the face's long side first along either axis
        for k in -24..=24 {
            let yaw = (k as f64 * 7.5 + 1.3).to_radians();
            let got = edge_yaw(&voxel_face(yaw)).expect("a face");
            let err = wrap_quarter_pi(got - yaw).abs();
            assert!(
                err < 1.5_f64.to_radians(),
                "turn {:.1} deg: edge yaw {:.2} deg",
                yaw.to_degrees(),
                got.to_degrees()
            );
            assert!(
                got > -std::f64::consts::FRAC_PI_4 - 1e-12 && got <= std::f64::consts::FRAC_PI_4
            );
        }
        // (the principal axis of the same voxel faces, `principal_yaw`, is
        // up to 8 deg off at these turns, e.g. 35.8 deg for a 38.8 deg turn:
        // second moments 17 % apart turn with the voxel grid's anisotropy)
    }

    #[test]
    fn the_edge_yaw_needs_a_face() {
        let p = |x: f64, y: f64| Point3::new(x, y, 0.0);
        assert_eq!(edge_yaw(&[]), None);
        assert_eq!(edge_yaw(&[p(0.0, 0.0), p(0.01, 0.0)]), None);
        // collinear points have no area to minimise
        assert_eq!(edge_yaw(&[p(0.0, 0.0), p(0.01, 0.01), p(0.02, 0.02)]), None);
        assert_eq!(
            edge_yaw(&[p(f64::NAN, 0.0), p(0.0, 0.0), p(0.01, 0.0)]),
            None
        );
        // a right triangle's minimum-area box lies along its legs
        let t = edge_yaw(&[p(0.0, 0.0), p(0.03, 0.0), p(0.0, 0.02)]).unwrap();
        assert!(wrap_quarter_pi(t).abs() < 1e-12, "{t}");
    }

    /// The brute-force answer `Grid::within` must equal.
    fn brute(pts: &[Point3<f64>], p: &Point3<f64>, r: f64) -> Vec<usize> {
        (0..pts.len())
            .filter(|&j| (pts[j] - p).norm_squared() <= r * r)
            .collect()
    }

    #[test]
    fn the_grid_finds_exactly_the_points_within_the_radius() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        // a goal-bin-like cloud, a wide one that needs coarser cells than
        // asked (more than MAX_CELLS at 3 mm), and one with a far outlier
        let bin: Vec<Point3<f64>> = (0..3000)
            .map(|_| {
                Point3::new(
                    rng.random_range(0.35..0.65),
                    rng.random_range(-0.31..-0.09),
                    rng.random_range(0.0..0.05),
                )
            })
            .collect();
        let wide: Vec<Point3<f64>> = (0..3000)
            .map(|_| {
                Point3::new(
                    rng.random_range(-5.0..5.0),
                    rng.random_range(-5.0..5.0),
                    rng.random_range(-5.0..5.0),
                )
            })
            .collect();
        let mut outlier = bin.clone();
        outlier.push(Point3::new(1e9, -1e9, 3.0));
        for (pts, r) in [
            (&bin, 0.006),
            (&bin, 0.02),
            (&wide, 0.003),
            (&wide, 0.5),
            (&outlier, 0.006),
        ] {
            let grid = Grid::new(pts.clone(), r);
            let mut out = Vec::new();
            for q in pts
                .iter()
                .step_by(37)
                .chain([Point3::new(0.5, -0.2, 0.02), Point3::new(-40.0, 0.0, 0.0)].iter())
            {
                grid.within(q, r, &mut out);
                assert_eq!(out, brute(pts, q, r), "query {q:?} r {r}");
            }
        }
    }

    #[test]
    fn the_grid_handles_empty_and_non_finite_clouds() {
        let mut out = vec![3];
        Grid::new(Vec::new(), 0.01).within(&Point3::origin(), 0.01, &mut out);
        assert!(out.is_empty());
        let pts = vec![
            Point3::new(0.0, 0.0, 0.0),
            Point3::new(f64::NAN, 0.0, 0.0),
            Point3::new(0.005, 0.0, 0.0),
        ];
        let grid = Grid::new(pts.clone(), 0.01);
        grid.within(&Point3::origin(), 0.01, &mut out);
        assert_eq!(out, brute(&pts, &Point3::origin(), 0.01));
        assert_eq!(out, vec![0, 2]);
        grid.within(&Point3::new(f64::INFINITY, 0.0, 0.0), 0.01, &mut out);
        assert!(out.is_empty());
    }
}
