//! Instance segments of a depth capture (Sec. IV-A): from the renderer's mask
//! in simulation (standing in for the paper's Mask R-CNN), or from a
//! geometric segmenter of cuboid piles that needs no learned weights (depth
//! discontinuities + normal-coherent region growing, usable on real depth).
//! Segments below a pixel threshold are ignored; the rest are ordered by
//! descending mean world z.

use super::OrganizedCloud;
use nalgebra::{Point3, Vector3};
use std::collections::BTreeMap;
use tightpack_env::geom::{MASK_BIN, MASK_NONE, MASK_TOOL};

/// One instance segment.
#[derive(Debug, Clone, PartialEq)]
pub struct Segment {
    /// Label: the mask id for mask segments, a running number for geometric ones.
    pub label: u16,
    /// Pixel indices (`v * width + u`) of the segment.
    pub pixels: Vec<usize>,
    /// Mean world z of the segment's points (m).
    pub mean_z_m: f64,
    /// Centroid of the segment's points (m).
    pub centroid_m: Point3<f64>,
}

impl Segment {
    fn from_pixels(label: u16, pixels: Vec<usize>, oc: &OrganizedCloud) -> Self {
        let n = pixels.len().max(1) as f64;
        let mut c = Vector3::zeros();
        for &i in &pixels {
            c += oc.points[i].coords;
        }
        c /= n;
        Self {
            label,
            pixels,
            mean_z_m: c.z,
            centroid_m: Point3::from(c),
        }
    }

    /// The segment's world points.
    pub fn points<'a>(&'a self, oc: &'a OrganizedCloud) -> impl Iterator<Item = Point3<f64>> + 'a {
        self.pixels.iter().map(move |&i| oc.points[i])
    }
}

/// Segments from the instance mask: one per object id (`1..MASK_BIN`), with at
/// least `min_pixels` valid pixels, ordered by descending mean z.
pub fn mask_segments(oc: &OrganizedCloud, min_pixels: usize) -> Vec<Segment> {
    let mut by_id: BTreeMap<u16, Vec<usize>> = BTreeMap::new();
    for i in 0..oc.points.len() {
        let m = oc.mask[i];
        if oc.valid[i] && m != MASK_NONE && m != MASK_BIN && m != MASK_TOOL {
            by_id.entry(m).or_default().push(i);
        }
    }
    let mut segs: Vec<Segment> = by_id
        .into_iter()
        .filter(|(_, px)| px.len() >= min_pixels)
        .map(|(id, px)| Segment::from_pixels(id, px, oc))
        .collect();
    order_by_height(&mut segs);
    segs
}

/// Drop the pixels of a grown region that lie off its least-squares plane by
/// more than three robust standard deviations (1.4826 x the median absolute
/// residual) or 0.5 mm, whichever is larger; two rounds of refitting.
fn trim_to_plane(oc: &OrganizedCloud, px: &mut Vec<usize>) {
    for _ in 0..2 {
        let pts: Vec<Point3<f64>> = px.iter().map(|&i| oc.points[i]).collect();
        let Some((c, n)) = super::pose::fit_plane(&pts) else {
            return;
        };
        let res: Vec<f64> = pts.iter().map(|q| (q - c).dot(&n).abs()).collect();
        let mut sorted = res.clone();
        sorted.sort_by(f64::total_cmp);
        let mad = sorted[sorted.len() / 2];
        let tol = (3.0 * 1.4826 * mad).max(0.0005);
        let before = px.len();
        let mut k = 0;
        px.retain(|_| {
            let keep = res[k] <= tol;
            k += 1;
            keep
        });
        if px.len() == before || px.len() < 3 {
            return;
        }
    }
}

/// Sort segments by descending mean z (ties by label, for determinism).
pub fn order_by_height(segs: &mut [Segment]) {
    segs.sort_by(|a, b| {
        b.mean_z_m
            .partial_cmp(&a.mean_z_m)
            .unwrap_or(std::cmp::Ordering::Equal)
            .then(a.label.cmp(&b.label))
    });
}

/// Parameters of the geometric segmenter.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GeometricSegmentParams {
    /// Points below this world z are background (the bin floor; m).
    pub floor_z_m: f64,
    /// Height above the floor under which points are background (m). Default 0.004.
    pub floor_margin_m: f64,
    /// Axis-aligned region (world x/y min and max, m) of the bin interior;
    /// points outside are ignored (walls, other bins).
    pub region_xy_m: [f64; 4],
    /// Maximum normal angle between neighbours in one region (rad). Default 0.25.
    pub max_normal_angle_rad: f64,
    /// Minimum segment size (px). Default 150.
    pub min_pixels: usize,
    /// Baseline (px) of the central differences behind the normals the
    /// segmenter compares. Default 4: with the SR300's axial noise the
    /// 2-pixel normals of [`OrganizedCloud`] scatter by more than
    /// `max_normal_angle_rad` on a flat face, and a pile's top faces break
    /// into thousands of fragments (seen as 0 transfers in `eval --no-mask`).
    pub normal_step_px: usize,
}

impl GeometricSegmentParams {
    /// Defaults for a bin whose floor is at `floor_z_m` and whose interior is
    /// `region_xy_m = [xmin, ymin, xmax, ymax]`.
    pub fn for_region(floor_z_m: f64, region_xy_m: [f64; 4]) -> Self {
        Self {
            floor_z_m,
            floor_margin_m: 0.004,
            region_xy_m,
            max_normal_angle_rad: 0.25,
            min_pixels: 150,
            normal_step_px: 4,
        }
    }
}

/// Geometric segmentation of a cuboid pile: foreground = valid points above
/// the floor inside the region; 4-connected region growing joins neighbours
/// on a continuous surface (no depth jump) whose normals agree within
/// `max_normal_angle_rad`. The result is one segment per visible planar face
/// patch; small regions are dropped. Ordered by descending mean z.
pub fn geometric_segments(oc: &OrganizedCloud, p: &GeometricSegmentParams) -> Vec<Segment> {
    let n = oc.points.len();
    let step = p.normal_step_px.max(1);
    let normals: Vec<Option<Vector3<f64>>> = (0..n)
        .map(|i| {
            let q = &oc.points[i];
            let inside = oc.valid[i]
                && oc.mask[i] != MASK_TOOL
                && q.z > p.floor_z_m + p.floor_margin_m
                && q.x >= p.region_xy_m[0]
                && q.y >= p.region_xy_m[1]
                && q.x <= p.region_xy_m[2]
                && q.y <= p.region_xy_m[3];
            if inside {
                oc.normal_at(i, step)
            } else {
                None
            }
        })
        .collect();
    let fg: Vec<bool> = normals.iter().map(Option::is_some).collect();
    let cos_max = p.max_normal_angle_rad.cos();
    let mut label = vec![u32::MAX; n];
    let mut segs = Vec::new();
    let mut next: u32 = 0;
    let mut stack = Vec::new();
    for seed in 0..n {
        if !fg[seed] || label[seed] != u32::MAX {
            continue;
        }
        let mut px = Vec::new();
        label[seed] = next;
        stack.push(seed);
        // region mean normal, updated as the region grows
        let mut sum_n = Vector3::zeros();
        while let Some(i) = stack.pop() {
            px.push(i);
            let ni = normals[i].unwrap_or_else(Vector3::z);
            sum_n += ni;
            let mean_n = sum_n.normalize();
            let (u, v) = (i % oc.width, i / oc.width);
            let mut nb = [usize::MAX; 4];
            if u > 0 {
                nb[0] = i - 1;
            }
            if u + 1 < oc.width {
                nb[1] = i + 1;
            }
            if v > 0 {
                nb[2] = i - oc.width;
            }
            if v + 1 < oc.height {
                nb[3] = i + oc.width;
            }
            for j in nb {
                if j == usize::MAX || !fg[j] || label[j] != u32::MAX {
                    continue;
                }
                if !oc.continuous(i, j) {
                    continue;
                }
                let nj = match normals[j] {
                    Some(v) => v,
                    None => continue,
                };
                if nj.dot(&ni) < cos_max || nj.dot(&mean_n) < cos_max {
                    continue;
                }
                label[j] = next;
                stack.push(j);
            }
        }
        if px.len() >= p.min_pixels {
            // The smoothed normals blend across a face's edge, so a band of
            // the adjacent side face can join: keep the pixels on the
            // region's plane (within 3 robust sigmas of the depth noise).
            trim_to_plane(oc, &mut px);
        }
        if px.len() >= p.min_pixels {
            px.sort_unstable();
            let l = (segs.len() + 1).min(MASK_BIN as usize - 1) as u16;
            segs.push(Segment::from_pixels(l, px, oc));
        }
        next += 1;
    }
    order_by_height(&mut segs);
    segs
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::perception::synth::{render, SynthBox};
    use tightpack_env::geom::pose_xyz_rpy;

    fn scene() -> Vec<SynthBox> {
        let s = Vector3::new(0.095, 0.068, 0.036);
        vec![
            SynthBox {
                pose: pose_xyz_rpy([-0.06, 0.0, 0.018], [0.0, 0.0, 0.3]),
                size_m: s,
                id: 1,
            },
            SynthBox {
                pose: pose_xyz_rpy(
                    [0.07, 0.02, 0.034],
                    [std::f64::consts::FRAC_PI_2, 0.0, -0.2],
                ),
                size_m: s,
                id: 2,
            },
        ]
    }

    #[test]
    fn mask_segments_ordered_by_height() {
        let cap = render(&scene(), [0.0, 0.0, 0.6], 240, 180, 231.0);
        let oc = OrganizedCloud::from_capture(&cap);
        let segs = mask_segments(&oc, 50);
        assert_eq!(segs.len(), 2);
        // box 2 stands on its narrow face: top at 0.068 > box 1's 0.036
        assert_eq!(segs[0].label, 2);
        assert!(segs[0].mean_z_m > segs[1].mean_z_m);
        assert!((segs[1].mean_z_m - 0.036).abs() < 0.002);
    }

    #[test]
    fn geometric_segmenter_finds_top_faces_without_mask() {
        let mut cap = render(&scene(), [0.0, 0.0, 0.6], 240, 180, 231.0);
        cap.frame.mask.iter_mut().for_each(|m| *m = 0);
        cap.has_mask = false;
        let oc = OrganizedCloud::from_capture(&cap);
        let p = GeometricSegmentParams::for_region(0.0, [-0.3, -0.3, 0.3, 0.3]);
        let segs = geometric_segments(&oc, &p);
        assert!(segs.len() >= 2, "{} segments", segs.len());
        // the two highest segments are the two top faces, at their heights
        assert!(
            (segs[0].mean_z_m - 0.068).abs() < 0.002,
            "{}",
            segs[0].mean_z_m
        );
        assert!(segs
            .iter()
            .any(|s| (s.mean_z_m - 0.036).abs() < 0.002 && s.centroid_m.x < 0.0));
        // a top face segment is planar and horizontal: no point off its plane
        let top = &segs[0];
        for q in top.points(&oc) {
            assert!((q.z - 0.068).abs() < 1e-3);
        }
    }
}
