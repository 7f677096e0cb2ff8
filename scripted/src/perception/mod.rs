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
    /// Unit normal per pixel, `None` where it could not be estimated.
    pub normals: Vec<Option<Vector3<f64>>>,
    /// Camera centre in the world (m).
    pub eye: Point3<f64>,
    /// Distance of each valid pixel's point from the eye (m), cached for the
    /// continuity test.
    range_m: Vec<f64>,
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
        if cap.frame.depth_m.len() == n {
            for v in 0..h {
                let fy = (v as f64 - k.cy) / k.fy;
                for u in 0..w {
                    let d = cap.frame.depth_m[v * w + u] as f64;
                    if d.is_finite() && d > 0.0 {
                        let pc = Point3::new(fx[u] * d, fy * d, d);
                        points[v * w + u] = cap.world_from_camera * pc;
                        valid[v * w + u] = true;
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
        let range_m = points.iter().map(|p| (p - eye).norm()).collect();
        let mut oc = Self {
            width: w,
            height: h,
            points,
            valid,
            mask,
            normals: Vec::new(),
            eye,
            range_m,
        };
        oc.normals = (0..n)
            .map(|i| {
                if oc.valid[i] && keep(i, &oc.points[i]) {
                    oc.estimate_normal(i, 2)
                } else {
                    None
                }
            })
            .collect();
        oc
    }

    /// Depth of pixel `i` from the camera (distance to the eye).
    fn range(&self, i: usize) -> f64 {
        self.range_m[i]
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
