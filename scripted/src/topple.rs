//! TOPPLE (Sec. IV-B, Alg. 1): reorient an object that does not expose the
//! face needed for the target placement, using the compliance of the suction
//! cup: the object, held top-down, is lowered until its bottom touches a
//! toppling plane found in the point cloud, then the cup moves laterally (and
//! slightly vertically) by GETOFFSET's (Δx, Δz), which tips the object over
//! its bottom edge; on release it falls onto the desired face.
//!
//! GETOFFSET: with `z` the height of the picked face above the support and
//! `s` the dimension of the object along the toppling direction (the edge
//! that is not adjacent to the desired face),
//! `θ = atan(s / z)`, `Δx = s/2 + z sin θ - (s/2) cos θ + ε`,
//! `Δz = z cos θ + (s/2) sin θ - z`: the pick point rotated by θ about the
//! support edge, i.e. until the centre of mass is above the edge, plus ε.
//!
//! APPLYOFFSET: the paper moves the cup by (Δx, Δz) and lets the cup's
//! bending compliance take up the object's rotation θ. Measured in this
//! world (`examples/topple_direct.rs`): a straight lateral move slides the
//! bar instead of tipping it (the cup's bending spring resists more than the
//! friction at the bottom edge can hold), and the cup's ±0.5 rad travel is
//! barely above the wide-face balance angle (0.487 rad) and far below the
//! narrow-face one (1.084 rad). So the cup here follows the *arc* whose chord
//! is (Δx, Δz): the pick point rotated about the support edge by
//! `θ + ε / r` (`r` the edge-to-pick-point distance, so that ε is still the
//! distance travelled past the balance point), in `arc_steps` waypoints, and
//! the tool itself turns by `tool_tilt_fraction` of that rotation about the
//! same edge axis. With `tool_tilt_fraction = 0` this is the paper's pure
//! translation (the cup bends by the whole θ); with the default 1 the tool
//! turns with the object and the cup's compliance only absorbs the error of
//! the estimated edge. The end point of the arc with ε = 0 is exactly
//! GETOFFSET's (Δx, Δz) (tested).

use crate::perception::{axis_by_rank, vertical_axis, FaceUp};
use nalgebra::{Point3, Translation3, UnitQuaternion, Vector3};
use tightpack_env::geom::Pose;

/// GETOFFSET's output.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ToppleOffset {
    /// Rotation about the support edge at which the centre of mass is above it (rad).
    pub theta_rad: f64,
    /// Lateral motion of the cup along the toppling direction (m).
    pub dx_m: f64,
    /// Vertical motion of the cup (m, up positive).
    pub dz_m: f64,
    /// The ε included in `dx_m` (m).
    pub eps_m: f64,
}

/// GETOFFSET (Alg. 1 line 6, Sec. IV-B), exactly as in the paper.
pub fn get_offset(s_m: f64, z_m: f64, eps_m: f64) -> ToppleOffset {
    let theta = (s_m / z_m).atan();
    let dx = s_m / 2.0 + z_m * theta.sin() - (s_m / 2.0) * theta.cos() + eps_m;
    let dz = z_m * theta.cos() + (s_m / 2.0) * theta.sin() - z_m;
    ToppleOffset {
        theta_rad: theta,
        dx_m: dx,
        dz_m: dz,
        eps_m,
    }
}

/// Parameters of TOPPLE.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ToppleParams {
    /// GETOFFSET's ε (m): how far past the balance point the cup moves.
    /// Default 0.008.
    pub eps_m: f64,
    /// Height map cell of the toppling-plane search (m). Default 0.005.
    pub cell_m: f64,
    /// Largest height spread inside the footprint for a plane (m). Default 0.004.
    pub flatness_m: f64,
    /// Clearance around the footprint (m). Default 0.01.
    pub margin_m: f64,
    /// Step of the candidate positions (m). Default 0.01.
    pub search_step_m: f64,
    /// Height of the object's bottom above the plane when lowered (m);
    /// negative presses the bottom onto the plane, the cup's compliance
    /// absorbing it, so that the bottom edge grips and becomes the pivot.
    /// Default -0.003.
    pub touch_gap_m: f64,
    /// Waypoints along the toppling arc (APPLYOFFSET). Default 6.
    pub arc_steps: usize,
    /// Fraction of the object's rotation the tool's own orientation follows
    /// along the arc (0 = pure translation, the cup bends by all of it;
    /// 1 = the tool turns with the object). Default 1.
    pub tool_tilt_fraction: f64,
}

impl Default for ToppleParams {
    fn default() -> Self {
        Self {
            eps_m: 0.008,
            cell_m: 0.005,
            flatness_m: 0.004,
            margin_m: 0.01,
            search_step_m: 0.01,
            touch_gap_m: -0.003,
            arc_steps: 6,
            tool_tilt_fraction: 1.0,
        }
    }
}

/// Why no toppling plan exists.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ToppleFailure {
    /// The object already shows the target face (Alg. 1 line 2).
    #[error("no reorientation needed")]
    NotNeeded,
    /// No flat free area large enough for the toppling footprint.
    #[error("no toppling plane in the point cloud")]
    NoPlane,
    /// Invalid input (non-finite pose or dimensions).
    #[error("invalid input: {0}")]
    BadInput(String),
}

/// The toppling primitive Π of Alg. 1 and its geometry.
#[derive(Debug, Clone, PartialEq)]
pub struct TopplePlan {
    /// Object pose with its bottom just above the toppling plane (`p_plane`).
    pub p_plane: Pose,
    /// Tool pose at `p_plane` (the held object's tool transform applied).
    pub tool_plane: Pose,
    /// Tool pose after APPLYOFFSET (the last waypoint of `tool_arc`).
    pub tool_offset: Pose,
    /// APPLYOFFSET's waypoints: the tool along the arc about the support
    /// edge, from just after `tool_plane` to `tool_offset`.
    pub tool_arc: Vec<Pose>,
    /// The support edge's midpoint (world, on the plane): the pivot.
    pub pivot_m: Point3<f64>,
    /// Total rotation about the edge, `θ + ε / r` (rad).
    pub rotation_rad: f64,
    /// Unit horizontal toppling direction (world).
    pub direction: Vector3<f64>,
    /// GETOFFSET's values.
    pub offset: ToppleOffset,
    /// World z of the toppling plane (m).
    pub plane_z_m: f64,
    /// The face that will be up after toppling.
    pub result_face: FaceUp,
}

/// A max-height map over an axis-aligned xy region.
#[derive(Debug, Clone)]
pub struct HeightMap {
    origin: [f64; 2],
    cell: f64,
    nx: usize,
    ny: usize,
    h: Vec<f64>,
}

impl HeightMap {
    /// Build from points inside `region_xy = [xmin, ymin, xmax, ymax]`,
    /// ignoring points above `max_z_m`. Cells without points are NaN.
    pub fn from_points(
        pts: impl Iterator<Item = Point3<f64>>,
        region_xy: [f64; 4],
        cell: f64,
        max_z_m: f64,
    ) -> Self {
        let nx = (((region_xy[2] - region_xy[0]) / cell).ceil().max(1.0) as usize).min(4000);
        let ny = (((region_xy[3] - region_xy[1]) / cell).ceil().max(1.0) as usize).min(4000);
        let mut h = vec![f64::NAN; nx * ny];
        for p in pts {
            if p.z.is_nan() || p.z > max_z_m || p.x < region_xy[0] || p.y < region_xy[1] {
                continue;
            }
            let ix = ((p.x - region_xy[0]) / cell) as usize;
            let iy = ((p.y - region_xy[1]) / cell) as usize;
            if ix >= nx || iy >= ny {
                continue;
            }
            let c = &mut h[iy * nx + ix];
            if c.is_nan() || p.z > *c {
                *c = p.z;
            }
        }
        Self {
            origin: [region_xy[0], region_xy[1]],
            cell,
            nx,
            ny,
            h,
        }
    }

    /// Height statistics (min, max, known fraction) over the oriented
    /// rectangle centred at `c` with unit axis `a` (half lengths `ha` along
    /// `a`, `hb` across). `None` if it leaves the map.
    pub fn rect_stats(
        &self,
        c: [f64; 2],
        a: [f64; 2],
        ha: [f64; 2],
        hb: f64,
    ) -> Option<(f64, f64, f64)> {
        let b = [-a[1], a[0]];
        let step = self.cell * 0.7;
        let (mut lo, mut hi) = (f64::MAX, f64::MIN);
        let (mut known, mut tot) = (0usize, 0usize);
        let mut s = -ha[0];
        while s <= ha[1] + 1e-12 {
            let mut t = -hb;
            while t <= hb + 1e-12 {
                let x = c[0] + a[0] * s + b[0] * t;
                let y = c[1] + a[1] * s + b[1] * t;
                let fx = (x - self.origin[0]) / self.cell;
                let fy = (y - self.origin[1]) / self.cell;
                if fx < 0.0 || fy < 0.0 || fx as usize >= self.nx || fy as usize >= self.ny {
                    return None;
                }
                let v = self.h[fy as usize * self.nx + fx as usize];
                tot += 1;
                if !v.is_nan() {
                    known += 1;
                    lo = lo.min(v);
                    hi = hi.max(v);
                }
                t += step;
            }
            s += step;
        }
        (known > 0).then_some((lo, hi, known as f64 / tot.max(1) as f64))
    }
}

/// APPLYOFFSET: the tool waypoints that rotate the held object about the
/// horizontal edge through `pivot` (axis `z × dir`, so the top moves along
/// `dir`) by `θ + ε / r`, starting from `tool_plane`; returns them and the
/// total rotation (rad). See the module docs.
pub fn apply_offset(
    tool_plane: &Pose,
    pivot: &Point3<f64>,
    dir: &Vector3<f64>,
    off: &ToppleOffset,
    p: &ToppleParams,
) -> (Vec<Pose>, f64) {
    let axis = nalgebra::Unit::new_normalize(Vector3::z().cross(dir));
    let arm = tool_plane.translation.vector - pivot.coords;
    let r = arm.norm().max(1e-6);
    // ε in GETOFFSET is a distance past the balance point: as an angle
    let total = off.theta_rad + off.eps_m / r;
    let n = p.arc_steps.max(1);
    let tilt = p.tool_tilt_fraction.clamp(0.0, 1.0);
    let waypoints = (1..=n)
        .map(|k| {
            let f = k as f64 / n as f64;
            let turn = UnitQuaternion::from_axis_angle(&axis, total * f);
            let pos = pivot.coords + turn * arm;
            let rot =
                UnitQuaternion::from_axis_angle(&axis, total * f * tilt) * tool_plane.rotation;
            Pose::from_parts(Translation3::from(pos), rot)
        })
        .collect();
    (waypoints, total)
}

/// Plan a topple (Alg. 1) for a held object.
///
/// * `cloud_pts`: point cloud of the source bin taken while the object is
///   held above it (points above `hold_exclude_z_m` — the held object and the
///   tool — are ignored);
/// * `held_pose`: estimated object pose while held; `tool_pose`: the tool pose
///   at that moment (so that `tool_from_object` is known);
/// * `region_xy`: the bin interior `[xmin, ymin, xmax, ymax]`;
/// * `target`: the face that must be up.
#[allow(clippy::too_many_arguments)]
pub fn plan_topple(
    cloud_pts: &[Point3<f64>],
    held_pose: &Pose,
    tool_pose: &Pose,
    size_m: &Vector3<f64>,
    target: FaceUp,
    region_xy: [f64; 4],
    hold_exclude_z_m: f64,
    p: &ToppleParams,
) -> Result<TopplePlan, ToppleFailure> {
    plan_topple_where(
        cloud_pts,
        held_pose,
        tool_pose,
        size_m,
        target,
        region_xy,
        hold_exclude_z_m,
        p,
        &mut |_| true,
    )
}

/// Most candidate plans [`plan_topple_where`] offers to `accept` before it
/// returns the best one regardless.
pub const MAX_REJECTED_TOPPLE_PLANS: usize = 64;

/// As [`plan_topple`], taking the best-scoring plan that `accept` accepts
/// (e.g. one the cell's arm can execute, [`crate::cell::Cell::can_reach`]).
/// The candidates are tried best first; when `accept` refuses
/// [`MAX_REJECTED_TOPPLE_PLANS`] of them, or all, the best one is returned
/// (what [`plan_topple`] returns). With an `accept` that takes every plan
/// this is [`plan_topple`].
#[allow(clippy::too_many_arguments)]
pub fn plan_topple_where(
    cloud_pts: &[Point3<f64>],
    held_pose: &Pose,
    tool_pose: &Pose,
    size_m: &Vector3<f64>,
    target: FaceUp,
    region_xy: [f64; 4],
    hold_exclude_z_m: f64,
    p: &ToppleParams,
    accept: &mut dyn FnMut(&TopplePlan) -> bool,
) -> Result<TopplePlan, ToppleFailure> {
    let finite = |q: &Pose| {
        q.translation.vector.iter().all(|x| x.is_finite())
            && q.rotation.coords.iter().all(|x| x.is_finite())
    };
    if !finite(held_pose) || !finite(tool_pose) || !size_m.iter().all(|x| x.is_finite() && *x > 0.0)
    {
        return Err(ToppleFailure::BadInput("pose or size".into()));
    }
    let ranks = axis_by_rank(size_m);
    let (kv, _) = vertical_axis(held_pose);
    let kt = ranks[target.rank()];
    // Alg. 1 line 2: D(p_start, (t, r_target)) > eps  <=>  another axis is vertical
    if kv == kt {
        return Err(ToppleFailure::NotNeeded);
    }
    let ka = 3 - kv - kt; // rotation axis (stays horizontal)
    let rm = held_pose.rotation.to_rotation_matrix();
    let col = |k: usize| -> Vector3<f64> { rm.matrix().column(k).into_owned() };
    let mut d = col(kt);
    d.z = 0.0;
    if d.norm() < 1e-6 {
        return Err(ToppleFailure::BadInput("toppling axis is vertical".into()));
    }
    d = d.normalize();
    let z = size_m[kv];
    let s = size_m[kt];
    let w = size_m[ka];
    let off = get_offset(s, z, p.eps_m);
    let hm = HeightMap::from_points(
        cloud_pts.iter().copied(),
        region_xy,
        p.cell_m,
        hold_exclude_z_m,
    );
    let tool_from_obj = tool_pose.inverse() * held_pose;
    let cur = held_pose.translation.vector;
    // candidate centres over the region, both toppling signs:
    // (score, xy, sign, plane z)
    let mut cands: Vec<(f64, [f64; 2], f64, f64)> = Vec::new();
    let nxs = ((region_xy[2] - region_xy[0]) / p.search_step_m).floor() as usize;
    let nys = ((region_xy[3] - region_xy[1]) / p.search_step_m).floor() as usize;
    for iy in 0..=nys {
        for ix in 0..=nxs {
            let c = [
                region_xy[0] + ix as f64 * p.search_step_m,
                region_xy[1] + iy as f64 * p.search_step_m,
            ];
            for sign in [1.0, -1.0] {
                let a = [d.x * sign, d.y * sign];
                // current footprint [-s/2, s/2] plus the landing footprint up
                // to s/2 + z along the toppling direction
                let ha = [s / 2.0 + p.margin_m, s / 2.0 + z + p.margin_m];
                let Some((lo, hi, known)) = hm.rect_stats(c, a, ha, w / 2.0 + p.margin_m) else {
                    continue;
                };
                if known < 0.5 || hi - lo > p.flatness_m {
                    continue;
                }
                // prefer low planes (the floor), then short travel
                let dist = ((c[0] - cur.x).powi(2) + (c[1] - cur.y).powi(2)).sqrt();
                let score = hi * 10.0 + dist;
                cands.push((score, c, sign, 0.5 * (lo + hi)));
            }
        }
    }
    let build = |(_, c, sign, plane_z): (f64, [f64; 2], f64, f64)| -> TopplePlan {
        let dir = d * sign;
        // p_plane: same rotation, bottom just above the plane (Alg. 1 lines 3-4)
        let p_plane = Pose::from_parts(
            Translation3::new(c[0], c[1], plane_z + z / 2.0 + p.touch_gap_m),
            held_pose.rotation,
        );
        let tool_plane = p_plane * tool_from_obj.inverse();
        // APPLYOFFSET (Alg. 1 line 7): along the arc about the support edge
        let pivot = Point3::from(Vector3::new(c[0], c[1], plane_z) + dir * (s / 2.0));
        let (tool_arc, rotation) = apply_offset(&tool_plane, &pivot, &dir, &off, p);
        let tool_offset = *tool_arc.last().unwrap_or(&tool_plane);
        TopplePlan {
            p_plane,
            tool_plane,
            tool_offset,
            tool_arc,
            pivot_m: pivot,
            rotation_rad: rotation,
            direction: dir,
            offset: off,
            plane_z_m: plane_z,
            result_face: target,
        }
    };
    // the lowest score first, the earliest candidate among equal ones
    let best_of = |cands: &[(f64, [f64; 2], f64, f64)]| -> Option<usize> {
        let mut best: Option<usize> = None;
        for (k, cand) in cands.iter().enumerate() {
            if best.is_none_or(|b| cand.0 < cands[b].0) {
                best = Some(k);
            }
        }
        best
    };
    let first = best_of(&cands).ok_or(ToppleFailure::NoPlane)?;
    let first_plan = build(cands[first]);
    if accept(&first_plan) {
        return Ok(first_plan);
    }
    cands.remove(first);
    for _ in 1..MAX_REJECTED_TOPPLE_PLANS {
        let Some(k) = best_of(&cands) else { break };
        let plan = build(cands.remove(k));
        if accept(&plan) {
            return Ok(plan);
        }
    }
    Ok(first_plan)
}

#[cfg(test)]
mod tests {
    use super::*;
    use tightpack_env::geom::pose_xyz_rpy;

    #[test]
    fn get_offset_golden_and_geometry() {
        // soap bar on its narrow face, toppled onto its wide face: z = 68 mm, s = 36 mm
        let (s, z) = (0.036, 0.068);
        let o = get_offset(s, z, 0.0);
        assert!((o.theta_rad - (s / z).atan()).abs() < 1e-15);
        // the offset is the pick point (0, z) rotated by theta about the support
        // edge (s/2, 0): analytic check
        let (px, pz) = (-s / 2.0, z);
        let rx = px * o.theta_rad.cos() + pz * o.theta_rad.sin() + s / 2.0;
        let rz = -px * o.theta_rad.sin() + pz * o.theta_rad.cos();
        assert!((o.dx_m - rx).abs() < 1e-12);
        assert!((o.dz_m - (rz - z)).abs() < 1e-12);
        // at theta the centre of mass (0, z/2) is right above the edge
        let (cx, cz) = (-s / 2.0, z / 2.0);
        let com_x = cx * o.theta_rad.cos() + cz * o.theta_rad.sin();
        assert!(com_x.abs() < 1e-12);
        // eps only moves dx
        let e = get_offset(s, z, 0.005);
        assert!((e.dx_m - o.dx_m - 0.005).abs() < 1e-15 && e.dz_m == o.dz_m);
        // golden numbers
        assert!((o.dx_m - 0.033_908_18).abs() < 1e-8, "{}", o.dx_m);
        assert!((o.dz_m - 0.000_519_56).abs() < 1e-8, "{}", o.dz_m);
    }

    #[test]
    fn arc_end_is_getoffset_without_eps() {
        // pick point at the top-face centre, above the support edge's centre
        let (s, z) = (0.036, 0.068);
        let tool_plane = pose_xyz_rpy([0.0, 0.0, z], [0.0; 3]);
        let pivot = Point3::new(s / 2.0, 0.0, 0.0);
        let off = get_offset(s, z, 0.0);
        for tilt in [0.0, 0.5, 1.0] {
            let p = ToppleParams {
                tool_tilt_fraction: tilt,
                ..ToppleParams::default()
            };
            let (arc, total) = apply_offset(&tool_plane, &pivot, &Vector3::x(), &off, &p);
            assert_eq!(total, off.theta_rad);
            let d = arc.last().unwrap().translation.vector - tool_plane.translation.vector;
            assert!((d.x - off.dx_m).abs() < 1e-12, "{d:?} {off:?}");
            assert!((d.z - off.dz_m).abs() < 1e-12);
            assert!(d.y.abs() < 1e-15);
            let turned = (arc.last().unwrap().rotation * Vector3::z()).x.asin();
            assert!((turned - tilt * total).abs() < 1e-9);
        }
    }

    fn floor_cloud(step: f64) -> Vec<Point3<f64>> {
        let mut v = Vec::new();
        let mut x = -0.15;
        while x <= 0.15 {
            let mut y = -0.2;
            while y <= 0.2 {
                // a pile occupying x > 0.02
                let z = if x > 0.02 { 0.05 } else { 0.0 };
                v.push(Point3::new(x, y, z));
                y += step;
            }
            x += step;
        }
        v
    }

    #[test]
    fn plan_finds_floor_and_offsets_tool() {
        let size = Vector3::new(0.095, 0.068, 0.036);
        // held on its narrow face (y axis vertical), yaw 0
        let held = pose_xyz_rpy([0.05, 0.0, 0.2], [std::f64::consts::FRAC_PI_2, 0.0, 0.0]);
        let tool = pose_xyz_rpy([0.05, 0.0, 0.234], [0.0; 3]);
        let cloud = floor_cloud(0.003);
        let plan = plan_topple(
            &cloud,
            &held,
            &tool,
            &size,
            FaceUp::Wide,
            [-0.15, -0.2, 0.15, 0.2],
            0.15,
            &ToppleParams::default(),
        )
        .unwrap();
        assert!(plan.plane_z_m.abs() < 1e-9, "plane z {}", plan.plane_z_m);
        // the footprint avoids the pile (x > 0.02)
        assert!(plan.p_plane.translation.x < 0.02);
        // bottom pressed onto the plane: centre at z/2 + gap
        assert!(
            (plan.p_plane.translation.z - (0.034 + ToppleParams::default().touch_gap_m)).abs()
                < 1e-9
        );
        // the toppling direction is along the object's z axis (36 mm), horizontal
        assert!(plan.direction.z.abs() < 1e-12 && plan.direction.y.abs() > 0.999);
        // the pivot is the bottom edge on the plane, s/2 ahead of the centre
        let to_pivot = plan.pivot_m.coords - plan.p_plane.translation.vector;
        assert!((to_pivot.dot(&plan.direction) - 0.018).abs() < 1e-12);
        assert!(plan.pivot_m.z.abs() < 1e-9);
        // every arc waypoint keeps its distance to the pivot edge, the last
        // one turned by theta + eps / r; the tool turns with the object
        let arm0 = plan.tool_plane.translation.vector - plan.pivot_m.coords;
        let off = get_offset(0.036, 0.068, ToppleParams::default().eps_m);
        assert!((plan.rotation_rad - (off.theta_rad + off.eps_m / arm0.norm())).abs() < 1e-12);
        assert_eq!(plan.tool_arc.len(), ToppleParams::default().arc_steps);
        for w in &plan.tool_arc {
            let arm = w.translation.vector - plan.pivot_m.coords;
            assert!((arm.norm() - arm0.norm()).abs() < 1e-12);
        }
        let last = plan.tool_arc.last().unwrap();
        assert_eq!(*last, plan.tool_offset);
        let tilt = (plan.tool_plane.rotation.inverse() * last.rotation).angle();
        assert!((tilt - plan.rotation_rad).abs() < 1e-9, "{tilt}");
        // the tool keeps its transform to the object
        let t = plan.tool_plane.inverse() * plan.p_plane;
        let t0 = tool.inverse() * held;
        assert!((t.translation.vector - t0.translation.vector).norm() < 1e-12);
    }

    #[test]
    fn not_needed_and_no_plane() {
        let size = Vector3::new(0.095, 0.068, 0.036);
        let flat = pose_xyz_rpy([0.0, 0.0, 0.2], [0.0; 3]);
        let r = plan_topple(
            &floor_cloud(0.003),
            &flat,
            &flat,
            &size,
            FaceUp::Wide,
            [-0.15, -0.2, 0.15, 0.2],
            0.15,
            &ToppleParams::default(),
        );
        assert_eq!(r, Err(ToppleFailure::NotNeeded));
        // target narrow from wide: needs a plane; a bumpy cloud has none
        let bumpy: Vec<Point3<f64>> = floor_cloud(0.003)
            .into_iter()
            .enumerate()
            .map(|(i, p)| Point3::new(p.x, p.y, (i % 7) as f64 * 0.003))
            .collect();
        let r = plan_topple(
            &bumpy,
            &flat,
            &flat,
            &size,
            FaceUp::Narrow,
            [-0.15, -0.2, 0.15, 0.2],
            0.15,
            &ToppleParams::default(),
        );
        assert_eq!(r, Err(ToppleFailure::NoPlane));
    }

    /// `plan_topple_where` takes the best plan its filter accepts: with a
    /// filter that accepts all it is `plan_topple`; refusing one toppling
    /// direction (as a real arm that cannot tilt the tool towards its base
    /// does) gives the best plan in the other direction; refusing all gives
    /// the best plan after `MAX_REJECTED_TOPPLE_PLANS` offers.
    #[test]
    fn plan_where_skips_refused_plans() {
        let size = Vector3::new(0.095, 0.068, 0.036);
        let held = pose_xyz_rpy([0.05, 0.0, 0.2], [std::f64::consts::FRAC_PI_2, 0.0, 0.0]);
        let tool = pose_xyz_rpy([0.05, 0.0, 0.234], [0.0; 3]);
        let cloud = floor_cloud(0.003);
        let region = [-0.15, -0.2, 0.15, 0.2];
        let p = ToppleParams::default();
        let plan_with = |accept: &mut dyn FnMut(&TopplePlan) -> bool| {
            plan_topple_where(
                &cloud,
                &held,
                &tool,
                &size,
                FaceUp::Wide,
                region,
                0.15,
                &p,
                accept,
            )
            .unwrap()
        };
        let best =
            plan_topple(&cloud, &held, &tool, &size, FaceUp::Wide, region, 0.15, &p).unwrap();
        let mut offers = 0;
        assert_eq!(
            plan_with(&mut |_| {
                offers += 1;
                true
            }),
            best
        );
        assert_eq!(offers, 1);
        // refuse the best plan's direction
        let dir = best.direction;
        let other = plan_with(&mut |q| q.direction.dot(&dir) < 0.0);
        assert!(other.direction.dot(&dir) < -0.999);
        assert!(other.plane_z_m.abs() < 1e-9);
        // refuse everything: the best plan after the bounded number of offers
        let mut offers = 0;
        assert_eq!(
            plan_with(&mut |_| {
                offers += 1;
                false
            }),
            best
        );
        assert_eq!(offers, MAX_REJECTED_TOPPLE_PLANS);
    }
}
