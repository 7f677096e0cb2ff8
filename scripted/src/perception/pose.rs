//! 6D pose estimation of a known cuboid from one segment's points (Sec. IV-A:
//! "6D pose estimation is performed for the highest-order instance").
//!
//! Registration of the box model to the segment: (1) the dominant planar face
//! by normal voting and a least-squares plane fit; (2) the face outline as the
//! minimum-area rectangle of its projected points; (3) which box face it is,
//! from the rectangle's dimensions; (4) occlusion-aware extension of the
//! outline (an edge next to something higher is an occlusion, not the face
//! border), which also decides which outline side is which face edge; (5) ICP refinement of the whole box surface against all the
//! segment's points (visible side faces constrain what the top face cannot).

use super::{face_up, FaceUp, OrganizedCloud, Segment};
use nalgebra::{Matrix3, Point2, Point3, Rotation3, UnitQuaternion, Vector2, Vector3};
use tightpack_env::geom::Pose;

/// Parameters of the pose estimator.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseParams {
    /// Normal agreement for the face vote (rad). Default 0.2.
    pub face_normal_tol_rad: f64,
    /// Plane inlier distance (m). Default 0.002.
    pub plane_tol_m: f64,
    /// How much an observed outline may exceed a face's dimension (m) before
    /// the face is rejected. Default 0.008.
    pub oversize_tol_m: f64,
    /// ICP iterations. Default 10.
    pub icp_iters: usize,
    /// Minimum number of face inliers. Default 40.
    pub min_face_points: usize,
}

impl Default for PoseParams {
    fn default() -> Self {
        Self {
            face_normal_tol_rad: 0.2,
            plane_tol_m: 0.002,
            oversize_tol_m: 0.008,
            icp_iters: 10,
            min_face_points: 40,
        }
    }
}

/// Why a segment yields no pose.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PoseFailure {
    /// Too few points with normals.
    #[error("too few points ({0})")]
    TooFewPoints(usize),
    /// No box face matches the observed outline.
    #[error("no face of the model matches an outline of {0:.3} x {1:.3} m")]
    NoFaceMatch(f64, f64),
    /// The object dimensions are not positive and finite.
    #[error("invalid object dimensions")]
    BadModel,
}

/// The estimated pose of a cuboid and what it says about the pick.
#[derive(Debug, Clone, PartialEq)]
pub struct CuboidEstimate {
    /// World pose of the box centre; the box frame's axes carry the model's
    /// `size_m` x, y, z.
    pub pose: Pose,
    /// Which face is up.
    pub face_up: FaceUp,
    /// Tilt of the vertical box axis from world z (rad).
    pub tilt_rad: f64,
    /// Pixels of the segment on the upward box face (within the plane
    /// tolerance), the candidates for a pick point.
    pub top_pixels: Vec<usize>,
    /// Outward normal of the upward box face (world).
    pub top_normal: Vector3<f64>,
    /// Centre of the upward box face (world, m).
    pub top_center_m: Point3<f64>,
    /// RMS distance of the segment's points to the model surface (m).
    pub rms_m: f64,
    /// Number of segment points used.
    pub num_points: usize,
    /// How badly the observed top-face outline fits the chosen model face
    /// (m): un-occluded shortfalls and overshoots of its two sides.
    pub outline_cost_m: f64,
    /// Index of the model (object size) the estimate uses, in the list given
    /// to [`estimate_product_pose`]; 0 from [`estimate_cuboid_pose`].
    pub model: usize,
}

/// Least-squares plane through points: (centroid, unit normal). The normal is
/// the eigenvector of the smallest eigenvalue of the scatter matrix.
pub fn fit_plane(pts: &[Point3<f64>]) -> Option<(Point3<f64>, Vector3<f64>)> {
    if pts.len() < 3 {
        return None;
    }
    let n = pts.len() as f64;
    let c = pts.iter().fold(Vector3::zeros(), |a, p| a + p.coords) / n;
    let mut m = Matrix3::zeros();
    for p in pts {
        let d = p.coords - c;
        m += d * d.transpose();
    }
    let e = m.symmetric_eigen();
    let mut k = 0;
    for i in 1..3 {
        if e.eigenvalues[i] < e.eigenvalues[k] {
            k = i;
        }
    }
    let nrm: Vector3<f64> = e.eigenvectors.column(k).into_owned();
    let len = nrm.norm();
    (len > 0.0 && len.is_finite()).then(|| (Point3::from(c), nrm / len))
}

/// Convex hull (Andrew's monotone chain), counter-clockwise, no duplicates.
pub fn convex_hull(pts: &[Point2<f64>]) -> Vec<Point2<f64>> {
    let mut p: Vec<Point2<f64>> = pts
        .iter()
        .copied()
        .filter(|q| q.x.is_finite() && q.y.is_finite())
        .collect();
    p.sort_by(|a, b| {
        a.x.partial_cmp(&b.x)
            .unwrap_or(std::cmp::Ordering::Equal)
            .then(a.y.partial_cmp(&b.y).unwrap_or(std::cmp::Ordering::Equal))
    });
    p.dedup();
    if p.len() < 3 {
        return p;
    }
    let cross = |o: &Point2<f64>, a: &Point2<f64>, b: &Point2<f64>| {
        (a.x - o.x) * (b.y - o.y) - (a.y - o.y) * (b.x - o.x)
    };
    let mut lower: Vec<Point2<f64>> = Vec::new();
    for q in &p {
        while lower.len() >= 2 && cross(&lower[lower.len() - 2], &lower[lower.len() - 1], q) <= 0.0
        {
            lower.pop();
        }
        lower.push(*q);
    }
    let mut upper: Vec<Point2<f64>> = Vec::new();
    for q in p.iter().rev() {
        while upper.len() >= 2 && cross(&upper[upper.len() - 2], &upper[upper.len() - 1], q) <= 0.0
        {
            upper.pop();
        }
        upper.push(*q);
    }
    lower.pop();
    upper.pop();
    lower.extend(upper);
    lower
}

/// A rectangle in 2D: centre, unit direction of its first side, and its side
/// lengths (`size[0]` along `dir`, `size[1]` across; `size[0] >= size[1]`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rect2 {
    /// Centre.
    pub center: Point2<f64>,
    /// Unit direction of the long side.
    pub dir: Vector2<f64>,
    /// Long and short side lengths.
    pub size: [f64; 2],
}

/// Minimum-area enclosing rectangle of a point set (rotating calipers over
/// the hull edges).
pub fn min_area_rect(pts: &[Point2<f64>]) -> Option<Rect2> {
    let hull = convex_hull(pts);
    if hull.len() < 3 {
        return None;
    }
    let mut best: Option<(f64, Rect2)> = None;
    for i in 0..hull.len() {
        let a = hull[i];
        let b = hull[(i + 1) % hull.len()];
        let e = b - a;
        let l = e.norm();
        if l < 1e-12 {
            continue;
        }
        let d = e / l;
        let nrm = Vector2::new(-d.y, d.x);
        let (mut s0, mut s1, mut t0, mut t1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
        for q in &hull {
            let s = q.coords.dot(&d);
            let t = q.coords.dot(&nrm);
            s0 = s0.min(s);
            s1 = s1.max(s);
            t0 = t0.min(t);
            t1 = t1.max(t);
        }
        let area = (s1 - s0) * (t1 - t0);
        if best.as_ref().is_none_or(|(ba, _)| area < *ba) {
            let c = d * (s0 + s1) / 2.0 + nrm * (t0 + t1) / 2.0;
            let (w, h) = (s1 - s0, t1 - t0);
            let r = if w >= h {
                Rect2 {
                    center: Point2::from(c),
                    dir: d,
                    size: [w, h],
                }
            } else {
                Rect2 {
                    center: Point2::from(c),
                    dir: nrm,
                    size: [h, w],
                }
            };
            best = Some((area, r));
        }
    }
    best.map(|(_, r)| r)
}

/// Enclosing rectangle whose orientation is supported by the most hull
/// boundary: each hull edge votes, with its length, for every candidate
/// direction it is parallel or perpendicular to (within 1.5°). The true
/// borders of a partly occluded face outvote a slanted occlusion cut, where
/// the minimum-area rectangle would tilt towards it. Ties (a clean
/// rectangle) fall back to the smaller area.
pub fn dominant_edge_rect(pts: &[Point2<f64>]) -> Option<Rect2> {
    let hull = convex_hull(pts);
    if hull.len() < 3 {
        return None;
    }
    let edges: Vec<(f64, f64)> = (0..hull.len())
        .filter_map(|i| {
            let e = hull[(i + 1) % hull.len()] - hull[i];
            let l = e.norm();
            (l > 1e-12).then(|| (e.y.atan2(e.x), l))
        })
        .collect();
    let tol = 1.5f64.to_radians();
    let quarter = std::f64::consts::FRAC_PI_2;
    let mut best: Option<(f64, f64, Rect2)> = None; // (support, -area, rect)
    for &(ang, _) in &edges {
        let support: f64 = edges
            .iter()
            .filter(|(a, _)| {
                let d = (a - ang).rem_euclid(quarter);
                d.min(quarter - d) < tol
            })
            .map(|(_, l)| l)
            .sum();
        let d = Vector2::new(ang.cos(), ang.sin());
        let nrm = Vector2::new(-d.y, d.x);
        let (mut s0, mut s1, mut t0, mut t1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
        for q in &hull {
            let s = q.coords.dot(&d);
            let t = q.coords.dot(&nrm);
            s0 = s0.min(s);
            s1 = s1.max(s);
            t0 = t0.min(t);
            t1 = t1.max(t);
        }
        let area = (s1 - s0) * (t1 - t0);
        let c = d * (s0 + s1) / 2.0 + nrm * (t0 + t1) / 2.0;
        let (w, h) = (s1 - s0, t1 - t0);
        let r = if w >= h {
            Rect2 {
                center: Point2::from(c),
                dir: d,
                size: [w, h],
            }
        } else {
            Rect2 {
                center: Point2::from(c),
                dir: nrm,
                size: [h, w],
            }
        };
        let better = match &best {
            None => true,
            Some((bs, ba, _)) => {
                support > bs + 1e-9 || ((support - bs).abs() <= 1e-9 && -area > *ba)
            }
        };
        if better {
            best = Some((support, -area, r));
        }
    }
    best.map(|(_, _, r)| r)
}

/// An orthonormal basis (e1, e2) of the plane with normal `n`.
pub fn plane_basis(n: &Vector3<f64>) -> (Vector3<f64>, Vector3<f64>) {
    let a = if n.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    let e1 = (a - n * a.dot(n)).normalize();
    let e2 = n.cross(&e1);
    (e1, e2)
}

/// Rotation whose column `k` is `n`, column `i1` is `e_long` (unit, ⟂ n), and
/// column `i2` completes a right-handed frame.
fn frame_from_face(
    k: usize,
    i1: usize,
    i2: usize,
    n: &Vector3<f64>,
    e_long: &Vector3<f64>,
) -> UnitQuaternion<f64> {
    let cyclic = (i1 + 1) % 3 == i2; // (i1, i2, k) cyclic
    let c_i2 = if cyclic {
        n.cross(e_long)
    } else {
        e_long.cross(n)
    };
    let mut m = Matrix3::zeros();
    m.set_column(k, n);
    m.set_column(i1, e_long);
    m.set_column(i2, &c_i2);
    UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(m))
}

/// Closest point on the surface of an axis-aligned box of half extents `h`
/// to `q` (box frame).
fn closest_on_box_surface(q: &Point3<f64>, h: &Vector3<f64>) -> Point3<f64> {
    let mut c = Point3::new(
        q.x.clamp(-h.x, h.x),
        q.y.clamp(-h.y, h.y),
        q.z.clamp(-h.z, h.z),
    );
    let inside = (0..3).all(|k| q[k].abs() < h[k]);
    if inside {
        // push to the nearest face
        let mut k = 0;
        let mut best = f64::MAX;
        for i in 0..3 {
            let d = h[i] - q[i].abs();
            if d < best {
                best = d;
                k = i;
            }
        }
        c[k] = h[k] * q[k].signum();
        if q[k] == 0.0 {
            c[k] = h[k];
        }
    }
    c
}

/// Rigid transform (Kabsch) minimizing sum |T a_i - b_i|².
fn kabsch(a: &[Point3<f64>], b: &[Point3<f64>]) -> Option<Pose> {
    if a.len() < 3 || a.len() != b.len() {
        return None;
    }
    let n = a.len() as f64;
    let ca = a.iter().fold(Vector3::zeros(), |s, p| s + p.coords) / n;
    let cb = b.iter().fold(Vector3::zeros(), |s, p| s + p.coords) / n;
    let mut h = Matrix3::zeros();
    for (p, q) in a.iter().zip(b) {
        h += (p.coords - ca) * (q.coords - cb).transpose();
    }
    let svd = h.svd(true, true);
    let (u, vt) = (svd.u?, svd.v_t?);
    let mut d = Matrix3::identity();
    if (vt.transpose() * u.transpose()).determinant() < 0.0 {
        d[(2, 2)] = -1.0;
    }
    let r = vt.transpose() * d * u.transpose();
    let rot = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
    let t = cb - rot * ca;
    if !(t.iter().all(|x| x.is_finite())) {
        return None;
    }
    Some(Pose::from_parts(t.into(), rot))
}

/// A planar face: its pixels, a point on it, its unit normal.
pub type PlanarFace = (Vec<usize>, Point3<f64>, Vector3<f64>);

/// The dominant planar face of a segment: its pixels, a point on it (the
/// inliers' centroid) and its unit normal (towards the camera). Normal voting
/// over a deterministic subsample, then three rounds of least-squares plane
/// fitting with inlier re-selection.
pub fn dominant_face(
    oc: &OrganizedCloud,
    seg: &Segment,
    p: &PoseParams,
) -> Result<PlanarFace, PoseFailure> {
    // each pixel's normal once (the plane rounds below read them again)
    let normals: Vec<Option<Vector3<f64>>> = seg.pixels.iter().map(|&i| oc.normal(i)).collect();
    let with_n: Vec<(usize, Vector3<f64>)> = seg
        .pixels
        .iter()
        .zip(&normals)
        .filter_map(|(&i, n)| n.map(|n| (i, n)))
        .collect();
    if with_n.len() < p.min_face_points {
        return Err(PoseFailure::TooFewPoints(with_n.len()));
    }
    // (1) normal vote over a deterministic subsample of candidate normals
    let cos_tol = p.face_normal_tol_rad.cos();
    let stride = (with_n.len() / 64).max(1);
    let mut best_n = with_n[0].1;
    let mut best_count = 0usize;
    for (_, cand) in with_n.iter().step_by(stride) {
        let count = with_n
            .iter()
            .filter(|(_, n)| n.dot(cand) >= cos_tol)
            .count();
        if count > best_count {
            best_count = count;
            best_n = *cand;
        }
    }
    let mut face_px: Vec<usize> = with_n
        .iter()
        .filter(|(_, n)| n.dot(&best_n) >= cos_tol)
        .map(|(i, _)| *i)
        .collect();
    let mut plane = None;
    for _ in 0..3 {
        let pts: Vec<Point3<f64>> = face_px.iter().map(|&i| oc.points[i]).collect();
        let Some((c, mut n)) = fit_plane(&pts) else {
            return Err(PoseFailure::TooFewPoints(pts.len()));
        };
        if n.dot(&best_n) < 0.0 {
            n = -n;
        }
        plane = Some((c, n));
        face_px = seg
            .pixels
            .iter()
            .zip(&normals)
            .filter(|&(&i, m)| {
                (oc.points[i] - c).dot(&n).abs() <= p.plane_tol_m
                    && m.is_none_or(|m| m.dot(&n) >= cos_tol)
            })
            .map(|(&i, _)| i)
            .collect();
        if face_px.len() < p.min_face_points {
            return Err(PoseFailure::TooFewPoints(face_px.len()));
        }
    }
    let (c, n) = plane.ok_or(PoseFailure::TooFewPoints(0))?;
    Ok((face_px, c, n))
}

/// Estimate the pose of a cuboid of full size `size_m` from a segment.
pub fn estimate_cuboid_pose(
    oc: &OrganizedCloud,
    seg: &Segment,
    size_m: &Vector3<f64>,
    p: &PoseParams,
) -> Result<CuboidEstimate, PoseFailure> {
    if !size_m.iter().all(|x| x.is_finite() && *x > 0.0) {
        return Err(PoseFailure::BadModel);
    }
    let (face_px, c, n) = dominant_face(oc, seg, p)?;
    // (2) outline
    let (e1, e2) = plane_basis(&n);
    let pts2: Vec<Point2<f64>> = face_px
        .iter()
        .map(|&i| {
            let d = oc.points[i] - c;
            Point2::new(d.dot(&e1), d.dot(&e2))
        })
        .collect();
    let rect = dominant_edge_rect(&pts2).ok_or(PoseFailure::TooFewPoints(pts2.len()))?;
    // (3) occlusion evidence at the outline's four edges: points just beyond
    // an edge, within the face's span, that are not lower than the face
    // plane (closer to the camera) mean the edge is an occlusion boundary,
    // not the face's border
    let dir2 = rect.dir;
    let across2 = Vector2::new(-dir2.y, dir2.x);
    let cc = c + e1 * rect.center.x + e2 * rect.center.y;
    let mut occ = [[false; 2]; 2]; // [axis][0: +side, 1: -side]
                                   // Only points whose projection on the face plane lies within the
                                   // outline grown by the 15 mm band can count below: one pass over the
                                   // frame collects them (a superset, with slack for rounding), and the
                                   // four side tests run on that short list.
    let reach = {
        let r = rect.size[0].max(rect.size[1]) / 2.0 + 0.015;
        (2.0 * r * r).sqrt() + 1e-6
    };
    let near = oc.pixels_near_axis(&cc, &n, &e1, &e2, reach);
    for (axis, d2) in [(0usize, dir2), (1usize, across2)] {
        let other = if axis == 0 { across2 } else { dir2 };
        let half = rect.size[axis] / 2.0;
        let other_half = rect.size[1 - axis] / 2.0;
        let e3_dir = e1 * d2.x + e2 * d2.y;
        let e3_other = e1 * other.x + e2 * other.y;
        for (si, sign) in [(0usize, 1.0f64), (1usize, -1.0f64)] {
            let (mut higher, mut lower) = (0usize, 0usize);
            for &i in &near {
                let d = oc.points[i] - cc;
                let s = d.dot(&e3_dir) * sign - half;
                if !(0.001..=0.015).contains(&s) || d.dot(&e3_other).abs() > other_half {
                    continue;
                }
                if seg.pixels.binary_search(&i).is_ok() {
                    continue;
                }
                if d.dot(&n) > -0.003 {
                    higher += 1;
                } else {
                    lower += 1;
                }
            }
            occ[axis][si] = higher > lower && higher >= 5;
        }
    }
    // (4) which face, and which outline side is which face edge: the
    // observed sides may not exceed the face's, and a shortfall must be
    // explained by an occluded edge
    let mut best: Option<(f64, usize, usize, usize)> = None; // (cost, k, dim along dir, dim across)
    for k in 0..3 {
        for (a_dir, a_across) in [((k + 1) % 3, (k + 2) % 3), ((k + 2) % 3, (k + 1) % 3)] {
            let dims = [size_m[a_dir], size_m[a_across]];
            if rect.size[0] > dims[0] + p.oversize_tol_m
                || rect.size[1] > dims[1] + p.oversize_tol_m
            {
                continue;
            }
            let mut cost = 0.0;
            for axis in 0..2 {
                let short = (dims[axis] - rect.size[axis]).max(0.0);
                let explained = occ[axis][0] || occ[axis][1];
                cost += if short > 0.003 && !explained {
                    short
                } else {
                    0.2 * short
                };
                cost += (rect.size[axis] - dims[axis]).max(0.0);
            }
            if best.is_none_or(|b| cost < b.0 - 1e-9) {
                best = Some((cost, k, a_dir, a_across));
            }
        }
    }
    let (outline_cost_m, k, i_dir, i_across) =
        best.ok_or(PoseFailure::NoFaceMatch(rect.size[0], rect.size[1]))?;
    // (5) extend the outline towards its occluded side
    let mut center2 = rect.center;
    let full = [size_m[i_dir], size_m[i_across]];
    for (axis, d2) in [(0usize, dir2), (1usize, across2)] {
        let missing = full[axis] - rect.size[axis];
        if missing <= 0.003 {
            continue;
        }
        let shift = match (occ[axis][0], occ[axis][1]) {
            (true, false) => missing / 2.0,
            (false, true) => -missing / 2.0,
            _ => 0.0,
        };
        center2 += d2 * shift;
    }
    let (i1, i2) = (i_dir, i_across);
    let e_long = (e1 * dir2.x + e2 * dir2.y).normalize();
    let rot = frame_from_face(k, i1, i2, &n, &e_long);
    let face_c = c + e1 * center2.x + e2 * center2.y;
    let centre = face_c - n * (size_m[k] / 2.0);
    let mut pose = Pose::from_parts(centre.coords.into(), rot);
    // (6) ICP of the box surface against all the segment's points
    let all: Vec<Point3<f64>> = seg.points(oc).collect();
    let h = size_m / 2.0;
    for _ in 0..p.icp_iters {
        let inv = pose.inverse();
        let model: Vec<Point3<f64>> = all
            .iter()
            .map(|q| pose * closest_on_box_surface(&(inv * q), &h))
            .collect();
        let Some(t) = kabsch(&model, &all) else { break };
        pose = t * pose;
        let step = t.translation.vector.norm() + t.rotation.angle() * 0.05;
        if step < 1e-6 {
            break;
        }
    }
    let inv = pose.inverse();
    let mut sse = 0.0;
    for q in &all {
        let ql = inv * q;
        sse += (closest_on_box_surface(&ql, &h) - ql).norm_squared();
    }
    let rms_m = (sse / all.len().max(1) as f64).sqrt();
    // the upward box face and its pixels
    let rm = pose.rotation.to_rotation_matrix();
    let (ku, _) = super::vertical_axis(&pose);
    let mut top_normal: Vector3<f64> = rm.matrix().column(ku).into_owned();
    if top_normal.z < 0.0 {
        top_normal = -top_normal;
    }
    let top_center_m = pose * Point3::origin() + top_normal * (size_m[ku] / 2.0);
    let top_pixels: Vec<usize> = seg
        .pixels
        .iter()
        .copied()
        .filter(|&i| (oc.points[i] - top_center_m).dot(&top_normal).abs() <= p.plane_tol_m * 1.5)
        .collect();
    let (fu, tilt) = face_up(size_m, &pose);
    Ok(CuboidEstimate {
        pose,
        face_up: fu,
        tilt_rad: tilt,
        top_pixels,
        top_normal,
        top_center_m,
        rms_m,
        num_points: all.len(),
        outline_cost_m,
        model: 0,
    })
}

/// [`estimate_cuboid_pose`] with each of several object sizes (a mixed
/// pile, Sec. VI's demonstration): the estimate of the model that explains
/// the segment best, the smallest outline cost plus surface RMS (both m;
/// the first model on a tie), with [`CuboidEstimate::model`] its index.
/// Models for which the estimate fails are skipped; when all fail, the
/// first model's error.
pub fn estimate_product_pose(
    oc: &OrganizedCloud,
    seg: &Segment,
    models: &[Vector3<f64>],
    p: &PoseParams,
) -> Result<CuboidEstimate, PoseFailure> {
    let mut best: Option<CuboidEstimate> = None;
    let mut first_err = None;
    for (m, size) in models.iter().enumerate() {
        match estimate_cuboid_pose(oc, seg, size, p) {
            Ok(mut e) => {
                e.model = m;
                let score = e.outline_cost_m + e.rms_m;
                if best
                    .as_ref()
                    .is_none_or(|b| score < b.outline_cost_m + b.rms_m - 1e-9)
                {
                    best = Some(e);
                }
            }
            Err(e) => {
                first_err.get_or_insert(e);
            }
        }
    }
    best.ok_or_else(|| first_err.unwrap_or(PoseFailure::BadModel))
}

/// Pose error between two cuboid poses modulo the box's symmetries: the
/// translation error (m) and the smallest rotation angle (rad) between `a`
/// and `b * S` over the 4 proper symmetries `S` of a box with distinct sides
/// (identity and the three half turns about the box axes).
pub fn symmetric_pose_error(a: &Pose, b: &Pose) -> (f64, f64) {
    let t = (a.translation.vector - b.translation.vector).norm();
    let mut best = f64::MAX;
    let half_turns = [
        UnitQuaternion::identity(),
        UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI),
        UnitQuaternion::from_axis_angle(&Vector3::y_axis(), std::f64::consts::PI),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::PI),
    ];
    for s in half_turns {
        let ang = a.rotation.angle_to(&(b.rotation * s));
        best = best.min(ang);
    }
    (t, best)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::perception::synth::{render, SynthBox};
    use crate::perception::{mask_segments, OrganizedCloud};
    use tightpack_env::geom::pose_xyz_rpy;

    #[test]
    fn min_area_rect_of_rotated_rectangle() {
        let a = 0.4f64;
        let (ca, sa) = (a.cos(), a.sin());
        let mut pts = Vec::new();
        for i in 0..=20 {
            for j in 0..=10 {
                let x = -0.05 + 0.1 * i as f64 / 20.0;
                let y = -0.02 + 0.04 * j as f64 / 10.0;
                pts.push(Point2::new(1.0 + ca * x - sa * y, 2.0 + sa * x + ca * y));
            }
        }
        let r = min_area_rect(&pts).unwrap();
        assert!((r.size[0] - 0.1).abs() < 1e-9 && (r.size[1] - 0.04).abs() < 1e-9);
        assert!((r.center - Point2::new(1.0, 2.0)).norm() < 1e-9);
        assert!((r.dir.y.atan2(r.dir.x).rem_euclid(std::f64::consts::PI) - a).abs() < 1e-9);
        let d = dominant_edge_rect(&pts).unwrap();
        assert!((d.size[0] - 0.1).abs() < 1e-9 && (d.size[1] - 0.04).abs() < 1e-9);
        assert!((d.center - Point2::new(1.0, 2.0)).norm() < 1e-9);
        // cut one end off along a slanted line: the dominant-edge rectangle
        // keeps the true orientation, the minimum-area one may not
        let cut: Vec<Point2<f64>> = pts
            .iter()
            .copied()
            .filter(|q| {
                let (x, y) = (q.x - 1.0, q.y - 2.0);
                let (lx, ly) = (ca * x + sa * y, -sa * x + ca * y);
                lx < 0.02 + 0.3 * ly
            })
            .collect();
        let d = dominant_edge_rect(&cut).unwrap();
        assert!((d.dir.y.atan2(d.dir.x).rem_euclid(std::f64::consts::PI) - a).abs() < 1e-9);
    }

    #[test]
    fn kabsch_recovers_transform() {
        let t = pose_xyz_rpy([0.1, -0.2, 0.3], [0.3, -0.2, 1.1]);
        let a: Vec<Point3<f64>> = (0..20)
            .map(|i| Point3::new((i as f64).sin(), (i as f64 * 0.7).cos(), i as f64 * 0.1))
            .collect();
        let b: Vec<Point3<f64>> = a.iter().map(|p| t * p).collect();
        let r = kabsch(&a, &b).unwrap();
        let (dt, dr) = symmetric_pose_error(&r, &t);
        assert!(dt < 1e-9 && dr < 1e-9);
    }

    fn check(pose: Pose, other: Vec<SynthBox>, expect_face: FaceUp) {
        let size = Vector3::new(0.095, 0.068, 0.036);
        let mut boxes = vec![SynthBox {
            pose,
            size_m: size,
            id: 1,
        }];
        boxes.extend(other);
        let cap = render(&boxes, [0.03, 0.0, 0.6], 320, 240, 308.0);
        let oc = OrganizedCloud::from_capture(&cap);
        let segs = mask_segments(&oc, 50);
        let seg = segs.iter().find(|s| s.label == 1).unwrap();
        let est = estimate_cuboid_pose(&oc, seg, &size, &PoseParams::default()).unwrap();
        let (dt, dr) = symmetric_pose_error(&est.pose, &pose);
        assert!(dt < 0.003, "translation error {dt}");
        assert!(dr < 2f64.to_radians(), "rotation error {}", dr.to_degrees());
        assert_eq!(est.face_up, expect_face);
        assert!(est.rms_m < 0.002);
    }

    #[test]
    fn pose_of_flat_bar() {
        check(
            pose_xyz_rpy([0.01, 0.02, 0.018], [0.0, 0.0, 0.6]),
            vec![],
            FaceUp::Wide,
        );
    }

    #[test]
    fn pose_of_tilted_bar_on_narrow_face() {
        check(
            pose_xyz_rpy(
                [-0.02, 0.01, 0.04],
                [std::f64::consts::FRAC_PI_2 + 0.1, 0.05, -0.4],
            ),
            vec![],
            FaceUp::Narrow,
        );
    }

    #[test]
    fn pose_of_partly_occluded_bar() {
        // a second bar lies across the first one's -x end
        let size = Vector3::new(0.095, 0.068, 0.036);
        let occ = SynthBox {
            pose: pose_xyz_rpy([-0.045, 0.0, 0.036 + 0.018 + 0.002], [0.0, 0.0, 1.5]),
            size_m: size,
            id: 2,
        };
        check(
            pose_xyz_rpy([0.0, 0.0, 0.018], [0.0, 0.0, 0.05]),
            vec![occ],
            FaceUp::Wide,
        );
    }
}
