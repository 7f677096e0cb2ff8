//! Perception from depth (Sec. IV-A): instance segments, 6D cuboid pose
//! estimation by registering the known box model, which face is up, ordering
//! by mean height, pick-point selection, the post-pick wrong-face check
//! (Sec. IV-B), and the top faces in the goal bin that the fine correction
//! compares with its slots ([`top_faces`], Sec. IV-D).
//!
//! Everything here consumes a [`Capture`] (depth, intrinsics, extrinsics and,
//! where available, a mask) or, for the top faces, the goal bin's point
//! cloud, and the objects' dimensions; nothing reads simulator ground truth.

pub mod pick_point;
pub mod pose;
pub mod segment;
pub mod top_faces;

use crate::cell::Capture;
use nalgebra::{Point3, Vector3};

pub use pick_point::{select_pick_point, PickPoint, PickPointParams};
pub use pose::{estimate_cuboid_pose, estimate_product_pose, CuboidEstimate, PoseParams};
pub use segment::{
    geometric_segments, mask_segments, order_by_height, GeometricSegmentParams, Segment,
};

/// A depth frame turned into world points on its pixel grid, with per-pixel
/// normals (unit, pointing towards the camera) where the neighbourhood allows.
///
/// Normals are computed on demand ([`OrganizedCloud::normal`]): perception
/// reads them only at the pixels of the segments it estimates, a few
/// thousand of the frame's 307,200, so building every normal up front was
/// most of the cloud's cost (issue 13). A normal is a pure function of the
/// points, so computing it late gives the same bits.
#[derive(Debug, Clone)]
pub struct OrganizedCloud {
    /// Image width (px).
    pub width: usize,
    /// Image height (px).
    pub height: usize,
    /// World point per pixel (meaningless where `valid` is false).
    pub points: Vec<Point3<f64>>,
    /// Whether the pixel has a return.
    pub valid: Vec<bool>,
    /// Instance mask per pixel (all zero when the capture has none).
    pub mask: Vec<u16>,
    /// Camera centre in the world (m).
    pub eye: Point3<f64>,
    /// Whether a normal may be estimated at each pixel (the `keep` of
    /// [`OrganizedCloud::from_capture_where`], and `valid`).
    normal_ok: Vec<bool>,
    /// The capture's intrinsics and pose, and the least and greatest depth
    /// of a valid pixel (m): what bounds where a region of space can appear
    /// in the image ([`OrganizedCloud::pixels_near_axis`]).
    view: Option<(
        crate::cell::CameraIntrinsics,
        tightpack_env::geom::Pose,
        f64,
        f64,
    )>,
}

/// Depth jump (relative to depth) above which two neighbouring pixels are
/// considered to lie on different surfaces.
const RELATIVE_JUMP: f64 = 0.006;

impl OrganizedCloud {
    /// Deproject a capture and estimate normals from 2-pixel central
    /// differences (skipping depth discontinuities).
    pub fn from_capture(cap: &Capture) -> Self {
        Self::from_capture_where(cap, |_, _| true)
    }

    /// [`OrganizedCloud::from_capture`] with normals estimated only at the
    /// pixels where `keep(pixel, world point)` holds (`None` elsewhere):
    /// every point is deprojected, so the normals that are estimated equal
    /// those of `from_capture` exactly. Perception that reads normals only
    /// inside a region (the source bin, the held object) uses this to skip
    /// the rest of the 640x480 frame.
    pub fn from_capture_where(cap: &Capture, keep: impl Fn(usize, &Point3<f64>) -> bool) -> Self {
        let (w, h) = (cap.frame.width, cap.frame.height);
        let n = w * h;
        let mut points = vec![Point3::origin(); n];
        let mut valid = vec![false; n];
        // `Capture::pixel_point` with its per-column and per-row factors
        // computed once (the same expressions, so the same points bit for
        // bit)
        let k = &cap.intrinsics;
        let fx: Vec<f64> = (0..w).map(|u| (u as f64 - k.cx) / k.fx).collect();
        let (mut d_min, mut d_max) = (f64::INFINITY, f64::NEG_INFINITY);
        if cap.frame.depth_m.len() == n {
            for v in 0..h {
                let fy = (v as f64 - k.cy) / k.fy;
                for u in 0..w {
                    let d = cap.frame.depth_m[v * w + u] as f64;
                    if d.is_finite() && d > 0.0 {
                        let pc = Point3::new(fx[u] * d, fy * d, d);
                        points[v * w + u] = cap.world_from_camera * pc;
                        valid[v * w + u] = true;
                        d_min = d_min.min(d);
                        d_max = d_max.max(d);
                    }
                }
            }
        }
        let mask = if cap.frame.mask.len() == n {
            cap.frame.mask.clone()
        } else {
            vec![0; n]
        };
        let eye = Point3::from(cap.world_from_camera.translation.vector);
        let normal_ok = (0..n).map(|i| valid[i] && keep(i, &points[i])).collect();
        Self {
            width: w,
            height: h,
            points,
            valid,
            mask,
            eye,
            normal_ok,
            view: (d_min <= d_max && k.width == w && k.height == h).then_some((
                *k,
                cap.world_from_camera,
                d_min,
                d_max,
            )),
        }
    }

    /// The valid pixels whose points lie within `radius_m` of the line
    /// through `centre` along the unit vector `axis`, the distance taken in
    /// the plane of `e1`, `e2` (an orthonormal basis normal to `axis`):
    /// `a * a + b * b <= radius_m * radius_m` for the offset's components
    /// `a`, `b` along them. In pixel order. The same pixels as that test over
    /// the whole frame, found in the image window where the cylinder can
    /// appear: every point lies on a pixel's ray between the frame's least
    /// and greatest depth, and over the cylinder cut by those two depth
    /// planes a ray's image coordinate is extreme on one of the two end
    /// ellipses (it is monotone along each line of the cylinder), so the
    /// window is the box of the two ellipses' images, grown by a pixel and
    /// the radius by a micrometre. An axis within 60 degrees of the image
    /// plane (long, thin ellipses) is answered by the whole-frame scan.
    pub fn pixels_near_axis(
        &self,
        centre: &Point3<f64>,
        axis: &Vector3<f64>,
        e1: &Vector3<f64>,
        e2: &Vector3<f64>,
        radius_m: f64,
    ) -> Vec<usize> {
        let test = |i: usize| {
            if !self.valid[i] {
                return false;
            }
            let d = self.points[i] - centre;
            let (a, b) = (d.dot(e1), d.dot(e2));
            a * a + b * b <= radius_m * radius_m
        };
        let (w, h) = (self.width, self.height);
        let scan = || (0..self.points.len()).filter(|&i| test(i)).collect();
        let Some((k, pose, d_min, d_max)) = self.view else {
            return scan();
        };
        // the cylinder in the camera frame
        let inv = pose.inverse();
        let (c, a) = (inv * centre, inv.rotation * axis);
        let (f1, f2) = (inv.rotation * e1, inv.rotation * e2);
        if !(a.z.abs() >= 0.5 && radius_m.is_finite() && c.coords.iter().all(|x| x.is_finite())) {
            return scan();
        }
        let r = radius_m + 1e-6;
        // image coordinate bounds (x/z or y/z) over the end ellipse at depth z
        let bounds = |z: f64, comp: usize| {
            let t0 = (z - c.z) / a.z;
            let mid = c[comp] + a[comp] * t0;
            let g1 = f1[comp] - a[comp] * f1.z / a.z;
            let g2 = f2[comp] - a[comp] * f2.z / a.z;
            let half = r * g1.hypot(g2);
            ((mid - half) / z, (mid + half) / z)
        };
        let (mut u_lo, mut u_hi, mut v_lo, mut v_hi) = (
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
        );
        for z in [d_min, d_max] {
            let (x0, x1) = bounds(z, 0);
            let (y0, y1) = bounds(z, 1);
            u_lo = u_lo.min(x0 * k.fx + k.cx);
            u_hi = u_hi.max(x1 * k.fx + k.cx);
            v_lo = v_lo.min(y0 * k.fy + k.cy);
            v_hi = v_hi.max(y1 * k.fy + k.cy);
        }
        if !(u_lo.is_finite() && u_hi.is_finite() && v_lo.is_finite() && v_hi.is_finite()) {
            return scan();
        }
        if u_hi < -1.0 || v_hi < -1.0 || u_lo > w as f64 || v_lo > h as f64 {
            return Vec::new();
        }
        let px = |x: f64, n: usize| (x.max(0.0) as usize).min(n.saturating_sub(1));
        let (u0, u1) = (px(u_lo.floor() - 1.0, w), px(u_hi.ceil() + 1.0, w));
        let (v0, v1) = (px(v_lo.floor() - 1.0, h), px(v_hi.ceil() + 1.0, h));
        let mut out = Vec::new();
        for v in v0..=v1 {
            out.extend((v * w + u0..=v * w + u1).filter(|&i| test(i)));
        }
        out
    }

    /// The unit normal at pixel `i` (2-pixel central differences, towards
    /// the camera), `None` where it cannot be estimated or where the cloud
    /// was built not to (outside `keep`).
    pub fn normal(&self, i: usize) -> Option<Vector3<f64>> {
        if self.normal_ok[i] {
            self.estimate_normal(i, 2)
        } else {
            None
        }
    }

    /// Depth of pixel `i` from the camera (distance to the eye).
    fn range(&self, i: usize) -> f64 {
        (self.points[i] - self.eye).norm()
    }

    /// Whether pixels `a` and `b` are both valid and on a continuous surface.
    pub fn continuous(&self, a: usize, b: usize) -> bool {
        if !(self.valid[a] && self.valid[b]) {
            return false;
        }
        let ra = self.range(a);
        let rb = self.range(b);
        (ra - rb).abs() <= RELATIVE_JUMP * ra.max(0.1)
    }

    /// The normal at pixel `i` from central differences over `k` pixels
    /// (towards the camera), `None` at a discontinuity or an invalid pixel.
    pub fn normal_at(&self, i: usize, k: usize) -> Option<Vector3<f64>> {
        self.estimate_normal(i, k)
    }

    fn estimate_normal(&self, i: usize, k: usize) -> Option<Vector3<f64>> {
        if !self.valid[i] {
            return None;
        }
        let (u, v) = (i % self.width, i / self.width);
        let pick = |du: isize, dv: isize| -> Option<usize> {
            let uu = u as isize + du;
            let vv = v as isize + dv;
            if uu < 0 || vv < 0 || uu >= self.width as isize || vv >= self.height as isize {
                return None;
            }
            let j = vv as usize * self.width + uu as usize;
            (self.continuous(i, j) && self.mask[j] == self.mask[i]).then_some(j)
        };
        let k = k as isize;
        let dx = match (pick(k, 0), pick(-k, 0)) {
            (Some(a), Some(b)) => self.points[a] - self.points[b],
            (Some(a), None) => self.points[a] - self.points[i],
            (None, Some(b)) => self.points[i] - self.points[b],
            _ => return None,
        };
        let dy = match (pick(0, k), pick(0, -k)) {
            (Some(a), Some(b)) => self.points[a] - self.points[b],
            (Some(a), None) => self.points[a] - self.points[i],
            (None, Some(b)) => self.points[i] - self.points[b],
            _ => return None,
        };
        let mut nrm = dx.cross(&dy);
        let len = nrm.norm();
        if !(len.is_finite() && len > 1e-12) {
            return None;
        }
        nrm /= len;
        // orient towards the camera
        if nrm.dot(&(self.eye - self.points[i])) < 0.0 {
            nrm = -nrm;
        }
        Some(nrm)
    }
}

/// Index of the object axis (0 = x, 1 = y, 2 = z of the box frame) whose
/// dimension is the smallest / middle / largest of `size_m`.
pub fn axis_by_rank(size_m: &Vector3<f64>) -> [usize; 3] {
    let mut idx = [0usize, 1, 2];
    idx.sort_by(|&a, &b| {
        size_m[a]
            .partial_cmp(&size_m[b])
            .unwrap_or(std::cmp::Ordering::Equal)
            .then(a.cmp(&b))
    });
    idx
}

/// Which face of a cuboid faces up, named like the stable faces of
/// `tightpack_env::arrangement::StableFace` (Wide: the smallest dimension is
/// vertical, i.e. the largest face is up/down; Narrow: the middle dimension
/// is vertical; End: the largest dimension is vertical).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub enum FaceUp {
    /// The smallest dimension is vertical.
    Wide,
    /// The middle dimension is vertical.
    Narrow,
    /// The largest dimension is vertical.
    End,
}

impl FaceUp {
    /// Rank (0 smallest .. 2 largest) of the vertical dimension.
    pub fn rank(self) -> usize {
        match self {
            FaceUp::Wide => 0,
            FaceUp::Narrow => 1,
            FaceUp::End => 2,
        }
    }
    /// From the rank of the vertical dimension.
    pub fn from_rank(r: usize) -> Option<Self> {
        match r {
            0 => Some(FaceUp::Wide),
            1 => Some(FaceUp::Narrow),
            2 => Some(FaceUp::End),
            _ => None,
        }
    }
}

/// The object axis that is most vertical in `pose`, with the cosine of its
/// angle to world z (absolute value).
pub fn vertical_axis(pose: &tightpack_env::geom::Pose) -> (usize, f64) {
    let r = pose.rotation.to_rotation_matrix();
    let m = r.matrix();
    let mut best = (0usize, 0.0f64);
    for k in 0..3 {
        let c = m[(2, k)].abs();
        if c > best.1 {
            best = (k, c);
        }
    }
    best
}

/// Which face is up for a box of `size_m` at `pose`, and the tilt of the
/// vertical axis from world z (rad).
pub fn face_up(size_m: &Vector3<f64>, pose: &tightpack_env::geom::Pose) -> (FaceUp, f64) {
    let (k, c) = vertical_axis(pose);
    let ranks = axis_by_rank(size_m);
    let r = ranks.iter().position(|&a| a == k).unwrap_or(0);
    (
        FaceUp::from_rank(r).unwrap_or(FaceUp::Wide),
        c.clamp(-1.0, 1.0).acos(),
    )
}

#[cfg(test)]
pub(crate) mod synth;

#[cfg(test)]
mod tests {
    use super::*;
    use tightpack_env::geom::pose_xyz_rpy;

    #[test]
    fn the_organized_points_are_the_captures_pixel_points_bit_for_bit() {
        let boxes = [synth::SynthBox {
            pose: pose_xyz_rpy([0.02, -0.01, 0.018], [0.0, 0.0, 0.4]),
            size_m: Vector3::new(0.095, 0.068, 0.036),
            id: 1,
        }];
        let cap = synth::render(&boxes, [0.05, 0.0, 0.6], 96, 72, 80.0);
        let oc = OrganizedCloud::from_capture(&cap);
        let mut n_valid = 0;
        for v in 0..cap.frame.height {
            for u in 0..cap.frame.width {
                let i = v * cap.frame.width + u;
                match cap.pixel_point(u, v) {
                    Some(p) => {
                        n_valid += 1;
                        assert!(oc.valid[i]);
                        assert_eq!(
                            oc.points[i].coords.map(f64::to_bits),
                            p.coords.map(f64::to_bits)
                        );
                    }
                    None => assert!(!oc.valid[i]),
                }
            }
        }
        assert!(n_valid > 1000, "{n_valid}");
    }

    #[test]
    fn pixels_near_an_axis_are_the_whole_frame_scans() {
        // a flat box and a tilted one, seen top-down from two heights
        let boxes = [
            synth::SynthBox {
                pose: pose_xyz_rpy([0.02, -0.01, 0.018], [0.0, 0.0, 0.4]),
                size_m: Vector3::new(0.095, 0.068, 0.036),
                id: 1,
            },
            synth::SynthBox {
                pose: pose_xyz_rpy([-0.04, 0.03, 0.06], [0.3, -0.2, 1.1]),
                size_m: Vector3::new(0.12, 0.08, 0.025),
                id: 2,
            },
        ];
        let mut checked = 0;
        for (eye, f) in [([0.05, 0.0, 0.6], 80.0), ([0.0, 0.0, 0.35], 60.0)] {
            let cap = synth::render(&boxes, eye, 96, 72, f);
            let oc = OrganizedCloud::from_capture(&cap);
            // a deterministic spread of axes (vertical to 70 degrees off),
            // centres and radii
            let mut state = 12345u64;
            let mut next = || {
                state = state
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                (state >> 11) as f64 / (1u64 << 53) as f64
            };
            for _ in 0..200 {
                let tilt = next() * 1.2;
                let az = next() * std::f64::consts::TAU;
                let axis = Vector3::new(tilt.sin() * az.cos(), tilt.sin() * az.sin(), tilt.cos());
                let axis = if next() < 0.5 { axis } else { -axis };
                let centre = Point3::new(next() * 0.2 - 0.1, next() * 0.2 - 0.1, next() * 0.1);
                let radius = next() * 0.08;
                let (e1, e2) = crate::perception::pose::plane_basis(&axis);
                let got = oc.pixels_near_axis(&centre, &axis, &e1, &e2, radius);
                let want: Vec<usize> = (0..oc.points.len())
                    .filter(|&i| {
                        let d = oc.points[i] - centre;
                        let (a, b) = (d.dot(&e1), d.dot(&e2));
                        oc.valid[i] && a * a + b * b <= radius * radius
                    })
                    .collect();
                assert_eq!(got, want, "axis {axis:?} centre {centre:?} radius {radius}");
                checked += want.len();
            }
        }
        assert!(checked > 10_000, "{checked}");
    }

    #[test]
    fn normals_are_computed_where_kept_and_point_up_on_a_flat_top() {
        let boxes = [synth::SynthBox {
            pose: pose_xyz_rpy([0.0, 0.0, 0.018], [0.0, 0.0, 0.0]),
            size_m: Vector3::new(0.095, 0.068, 0.036),
            id: 1,
        }];
        let cap = synth::render(&boxes, [0.0, 0.0, 0.6], 96, 72, 80.0);
        let all = OrganizedCloud::from_capture(&cap);
        let top = OrganizedCloud::from_capture_where(&cap, |_, p| p.z > 0.03);
        let mut on_top = 0;
        for i in 0..all.points.len() {
            if !all.valid[i] {
                assert!(all.normal(i).is_none());
                continue;
            }
            if all.points[i].z > 0.03 {
                // the top face (z = 0.036): the normal is +z wherever the
                // 2-pixel neighbourhood stays on it
                assert_eq!(top.normal(i), all.normal(i));
                if let Some(n) = all.normal(i) {
                    on_top += 1;
                    assert!((n - Vector3::z()).norm() < 1e-6, "{n:?}");
                }
            } else {
                assert!(top.normal(i).is_none());
            }
        }
        assert!(on_top > 100, "{on_top}");
    }

    #[test]
    fn face_up_names_vertical_dimension() {
        let size = Vector3::new(0.095, 0.068, 0.036);
        assert_eq!(axis_by_rank(&size), [2, 1, 0]);
        let flat = pose_xyz_rpy([0.0; 3], [0.0, 0.0, 0.7]);
        assert_eq!(face_up(&size, &flat).0, FaceUp::Wide);
        let on_side = pose_xyz_rpy([0.0; 3], [std::f64::consts::FRAC_PI_2, 0.0, 0.3]);
        assert_eq!(face_up(&size, &on_side).0, FaceUp::Narrow);
        let on_end = pose_xyz_rpy([0.0; 3], [0.0, std::f64::consts::FRAC_PI_2, 0.0]);
        assert_eq!(face_up(&size, &on_end).0, FaceUp::End);
        let tilted = pose_xyz_rpy([0.0; 3], [0.2, 0.0, 0.0]);
        let (f, t) = face_up(&size, &tilted);
        assert_eq!(f, FaceUp::Wide);
        assert!((t - 0.2).abs() < 1e-9);
    }
}
