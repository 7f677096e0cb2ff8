//! Pick-point selection (Sec. IV-A): the suction cup needs a continuous
//! neighbourhood of planar pickable points; the score prefers points close
//! to the object's centre (pick stability); a local search around the best
//! scoring point then maximizes the pickable surface.

use super::pose::{dominant_face, plane_basis, PoseFailure, PoseParams};
use super::{CuboidEstimate, OrganizedCloud, Segment};
use nalgebra::{Point3, Vector3};

/// Parameters of pick-point selection.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PickPointParams {
    /// Suction cup radius (m).
    pub cup_radius_m: f64,
    /// Occupancy grid cell (m). Default 0.002.
    pub cell_m: f64,
    /// Fraction of the cup disc that must be covered by face points. Default 0.95.
    pub min_coverage: f64,
    /// Radius of the local search around the best-scoring point (m). Default 0.01.
    pub local_search_m: f64,
    /// Disc radius, as a multiple of the cup radius, whose coverage the local
    /// search maximizes. Default 1.6.
    pub support_factor: f64,
}

impl PickPointParams {
    /// Defaults for a cup of radius `cup_radius_m`.
    pub fn for_cup(cup_radius_m: f64) -> Self {
        Self {
            cup_radius_m,
            cell_m: 0.002,
            min_coverage: 0.95,
            local_search_m: 0.01,
            support_factor: 1.6,
        }
    }
}

/// A chosen pick point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PickPoint {
    /// Contact point on the face (world, m).
    pub position_m: Point3<f64>,
    /// Face normal at the contact (unit, world).
    pub normal: Vector3<f64>,
    /// Fraction of the cup disc covered by face points.
    pub coverage: f64,
    /// Distance of the pick point from the reference centre (m).
    pub offset_from_center_m: f64,
}

/// Why no pick point was found.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PickPointFailure {
    /// The face has no disc of the cup's size covered by points.
    #[error("no planar neighbourhood large enough for the cup")]
    NoPickableArea,
    /// Invalid parameters.
    #[error("invalid pick-point parameters")]
    BadParams,
    /// The segment has no usable face.
    #[error("no face: {0}")]
    NoFace(#[from] PoseFailure),
}

struct Grid {
    origin: [f64; 2],
    cell: f64,
    nx: usize,
    ny: usize,
    occ: Vec<bool>,
}

impl Grid {
    fn coverage(&self, cx: f64, cy: f64, r: f64) -> f64 {
        let rc = (r / self.cell).ceil() as isize;
        let ix = ((cx - self.origin[0]) / self.cell).floor() as isize;
        let iy = ((cy - self.origin[1]) / self.cell).floor() as isize;
        let (mut tot, mut hit) = (0usize, 0usize);
        for dy in -rc..=rc {
            for dx in -rc..=rc {
                let (x, y) = (ix + dx, iy + dy);
                let px = self.origin[0] + (x as f64 + 0.5) * self.cell;
                let py = self.origin[1] + (y as f64 + 0.5) * self.cell;
                if (px - cx).powi(2) + (py - cy).powi(2) > r * r {
                    continue;
                }
                tot += 1;
                if x >= 0
                    && y >= 0
                    && (x as usize) < self.nx
                    && (y as usize) < self.ny
                    && self.occ[y as usize * self.nx + x as usize]
                {
                    hit += 1;
                }
            }
        }
        if tot == 0 {
            0.0
        } else {
            hit as f64 / tot as f64
        }
    }
}

/// Core search over the points `pixels` of a plane (point `origin`, normal
/// `n`, in-plane axes `e1, e2`), scored by distance to `center`.
#[allow(clippy::too_many_arguments)]
fn search(
    oc: &OrganizedCloud,
    pixels: &[usize],
    origin: &Point3<f64>,
    n: &Vector3<f64>,
    e1: &Vector3<f64>,
    e2: &Vector3<f64>,
    center: &Point3<f64>,
    p: &PickPointParams,
) -> Result<PickPoint, PickPointFailure> {
    if !(p.cup_radius_m > 0.0
        && p.cell_m > 0.0
        && p.cup_radius_m.is_finite()
        && p.cell_m.is_finite())
    {
        return Err(PickPointFailure::BadParams);
    }
    if pixels.is_empty() {
        return Err(PickPointFailure::NoPickableArea);
    }
    let to2 = |q: &Point3<f64>| {
        let d = q - origin;
        [d.dot(e1), d.dot(e2)]
    };
    let pts: Vec<[f64; 2]> = pixels.iter().map(|&i| to2(&oc.points[i])).collect();
    let (mut x0, mut y0, mut x1, mut y1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
    for q in &pts {
        x0 = x0.min(q[0]);
        y0 = y0.min(q[1]);
        x1 = x1.max(q[0]);
        y1 = y1.max(q[1]);
    }
    let cell = p.cell_m;
    let nx = (((x1 - x0) / cell).ceil() as usize + 1).min(2000);
    let ny = (((y1 - y0) / cell).ceil() as usize + 1).min(2000);
    let mut occ = vec![false; nx * ny];
    for q in &pts {
        let ix = (((q[0] - x0) / cell).floor() as usize).min(nx - 1);
        let iy = (((q[1] - y0) / cell).floor() as usize).min(ny - 1);
        occ[iy * nx + ix] = true;
    }
    // closing (dilate then erode, 1 cell) fills holes left by the pixel
    // sampling being coarser than the grid, without growing the outline
    let get = |o: &Vec<bool>, x: isize, y: isize| -> bool {
        x >= 0
            && y >= 0
            && (x as usize) < nx
            && (y as usize) < ny
            && o[y as usize * nx + x as usize]
    };
    let mut dil = occ.clone();
    for y in 0..ny as isize {
        for x in 0..nx as isize {
            if !occ[y as usize * nx + x as usize]
                && (get(&occ, x - 1, y)
                    || get(&occ, x + 1, y)
                    || get(&occ, x, y - 1)
                    || get(&occ, x, y + 1))
            {
                dil[y as usize * nx + x as usize] = true;
            }
        }
    }
    let mut closed = dil.clone();
    for y in 0..ny as isize {
        for x in 0..nx as isize {
            if dil[y as usize * nx + x as usize]
                && !(get(&dil, x - 1, y)
                    && get(&dil, x + 1, y)
                    && get(&dil, x, y - 1)
                    && get(&dil, x, y + 1))
            {
                closed[y as usize * nx + x as usize] = occ[y as usize * nx + x as usize];
            }
        }
    }
    let grid = Grid {
        origin: [x0, y0],
        cell,
        nx,
        ny,
        occ: closed,
    };
    let c2 = to2(center);
    // best score: nearest to the centre among pickable cells
    let mut best: Option<(f64, f64, f64, f64)> = None; // (dist, x, y, cov)
    for iy in 0..ny {
        for ix in 0..nx {
            let x = x0 + (ix as f64 + 0.5) * cell;
            let y = y0 + (iy as f64 + 0.5) * cell;
            let d = ((x - c2[0]).powi(2) + (y - c2[1]).powi(2)).sqrt();
            if best.is_some_and(|b| d >= b.0) {
                continue;
            }
            let cov = grid.coverage(x, y, p.cup_radius_m);
            if cov >= p.min_coverage {
                best = Some((d, x, y, cov));
            }
        }
    }
    let (_, bx, by, _) = best.ok_or(PickPointFailure::NoPickableArea)?;
    // local search: maximize the supported surface around the best point
    let steps = (p.local_search_m / cell).round() as isize;
    let mut sel = (
        bx,
        by,
        grid.coverage(bx, by, p.cup_radius_m * p.support_factor),
    );
    for dy in -steps..=steps {
        for dx in -steps..=steps {
            let x = bx + dx as f64 * cell;
            let y = by + dy as f64 * cell;
            if ((x - bx).powi(2) + (y - by).powi(2)).sqrt() > p.local_search_m + 1e-12 {
                continue;
            }
            if grid.coverage(x, y, p.cup_radius_m) < p.min_coverage {
                continue;
            }
            let s = grid.coverage(x, y, p.cup_radius_m * p.support_factor);
            if s > sel.2 + 1e-9 {
                sel = (x, y, s);
            }
        }
    }
    let (x, y) = (sel.0, sel.1);
    let pos = origin + e1 * x + e2 * y;
    Ok(PickPoint {
        position_m: pos,
        normal: *n,
        coverage: grid.coverage(x, y, p.cup_radius_m),
        offset_from_center_m: ((x - c2[0]).powi(2) + (y - c2[1]).powi(2)).sqrt(),
    })
}

/// Pose-aware pick point on the upward face of an estimated cuboid (Sec.
/// IV-A): score = distance to the model's face centre.
pub fn select_pick_point(
    oc: &OrganizedCloud,
    est: &CuboidEstimate,
    p: &PickPointParams,
) -> Result<PickPoint, PickPointFailure> {
    let n = est.top_normal;
    let (e1, e2) = plane_basis(&n);
    search(
        oc,
        &est.top_pixels,
        &est.top_center_m,
        &n,
        &e1,
        &e2,
        &est.top_center_m,
        p,
    )
}

/// Pose-unaware pick point (the V5 baseline's "locally graspable point"):
/// the segment's dominant planar patch, scored by distance to the patch's
/// centroid; no object model involved.
pub fn select_pick_point_unaware(
    oc: &OrganizedCloud,
    seg: &Segment,
    p: &PickPointParams,
) -> Result<PickPoint, PickPointFailure> {
    let (px, c, n) = dominant_face(oc, seg, &PoseParams::default())?;
    let (e1, e2) = plane_basis(&n);
    search(oc, &px, &c, &n, &e1, &e2, &c, p)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::perception::pose::{estimate_cuboid_pose, PoseParams};
    use crate::perception::synth::{render, SynthBox};
    use crate::perception::{mask_segments, OrganizedCloud};
    use tightpack_env::geom::pose_xyz_rpy;

    #[test]
    fn pick_at_centre_of_free_face_and_off_centre_when_covered() {
        let size = Vector3::new(0.095, 0.068, 0.036);
        let pose = pose_xyz_rpy([0.0, 0.0, 0.018], [0.0, 0.0, 0.3]);
        let free = vec![SynthBox {
            pose,
            size_m: size,
            id: 1,
        }];
        let cap = render(&free, [0.0, 0.0, 0.6], 320, 240, 308.0);
        let oc = OrganizedCloud::from_capture(&cap);
        let seg = &mask_segments(&oc, 50)[0];
        let est = estimate_cuboid_pose(&oc, seg, &size, &PoseParams::default()).unwrap();
        let pp = select_pick_point(&oc, &est, &PickPointParams::for_cup(0.01)).unwrap();
        assert!(
            (pp.position_m.coords.xy()).norm() < 0.004,
            "{:?}",
            pp.position_m
        );
        assert!((pp.position_m.z - 0.036).abs() < 0.001);
        assert!(pp.coverage >= 0.95);

        // a thin strip lying over the centre forces the pick aside
        let strip = SynthBox {
            pose: pose_xyz_rpy(
                [0.0, 0.0, 0.040],
                [0.0, 0.0, 0.3 + std::f64::consts::FRAC_PI_2],
            ),
            size_m: Vector3::new(0.2, 0.012, 0.006),
            id: 2,
        };
        let boxes = vec![
            SynthBox {
                pose,
                size_m: size,
                id: 1,
            },
            strip,
        ];
        let cap = render(&boxes, [0.0, 0.0, 0.6], 320, 240, 308.0);
        let oc = OrganizedCloud::from_capture(&cap);
        let segs = mask_segments(&oc, 50);
        let seg = segs.iter().find(|s| s.label == 1).unwrap();
        let est = estimate_cuboid_pose(&oc, seg, &size, &PoseParams::default()).unwrap();
        let pp = select_pick_point(&oc, &est, &PickPointParams::for_cup(0.01)).unwrap();
        // the cup disc (r = 10 mm) must clear the 12 mm strip: >= 16 mm away
        let d = pp.position_m.coords.xy().norm();
        assert!(d > 0.015, "pick {d} m from centre");
        assert!(pp.coverage >= 0.95);
        // the pick is on the bar's face, inside its outline
        let local = pose.inverse() * pp.position_m;
        assert!(
            local.x.abs() < 0.0475 - 0.009 && local.y.abs() < 0.034 - 0.009,
            "{local:?}"
        );
    }

    #[test]
    fn face_too_small_for_the_cup_has_no_pick() {
        let size = Vector3::new(0.095, 0.068, 0.036);
        let pose = pose_xyz_rpy([0.0, 0.0, 0.034], [std::f64::consts::FRAC_PI_2, 0.0, 0.0]);
        let cap = render(
            &[SynthBox {
                pose,
                size_m: size,
                id: 1,
            }],
            [0.0, 0.0, 0.6],
            320,
            240,
            308.0,
        );
        let oc = OrganizedCloud::from_capture(&cap);
        let seg = &mask_segments(&oc, 50)[0];
        // a 40 mm cup cannot fit on the 36 mm wide narrow face
        let r = select_pick_point_unaware(&oc, seg, &PickPointParams::for_cup(0.02));
        assert_eq!(r, Err(PickPointFailure::NoPickableArea));
        assert!(select_pick_point_unaware(&oc, seg, &PickPointParams::for_cup(0.01)).is_ok());
    }
}
