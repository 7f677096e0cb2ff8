//! Sense, pick and transfer (Sec. IV-A): the baseline motions shared by all
//! pipeline versions — approach and pick at a pick point, lift, the
//! post-pick pose check (Sec. IV-B), and the tool pose that puts a held
//! object at a desired pose.

use crate::cell::{CameraId, Capture, Cell, CellError, Waypoint};
use crate::perception::pose::PoseParams;
use crate::perception::{
    estimate_cuboid_pose, geometric_segments, mask_segments, CuboidEstimate,
    GeometricSegmentParams, OrganizedCloud, Segment,
};
use nalgebra::{Point3, Translation3, UnitQuaternion, Vector3};
use tightpack_env::geom::Pose;

/// The pose helpers moved to [`crate::geometry`], here under their old
/// paths.
pub use crate::geometry::{at_height, tool_at, wrap_pi, yaw_of};

/// Motion speeds and clearances of the scripted primitives.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotionParams {
    /// Free-space speed (m/s). Default 0.25.
    pub transit_speed_mps: f64,
    /// Speed close to objects: final approach, lift, lowering (m/s). Default 0.05.
    pub approach_speed_mps: f64,
    /// Speed of pushes and toppling (m/s). Default 0.03.
    pub push_speed_mps: f64,
    /// Height of the approach pose above a contact (m). Default 0.06.
    pub approach_height_m: f64,
    /// How far the cup is commanded past the sensed surface to seal (m).
    /// Default 0: the cup stops on the sensed surface (the world attaches
    /// within its contact tolerance; pressing would shove the pile).
    pub press_m: f64,
    /// Gap between the object's bottom and its support when placing (m). Default 0.002.
    pub place_gap_m: f64,
}

impl Default for MotionParams {
    fn default() -> Self {
        Self {
            transit_speed_mps: 0.25,
            approach_speed_mps: 0.05,
            push_speed_mps: 0.03,
            approach_height_m: 0.06,
            press_m: 0.0,
            place_gap_m: 0.002,
        }
    }
}

/// The tool pose that puts a held object (with `tool_from_obj`, measured
/// while held) at `obj_target`, for a top-down tool that can only yaw. The
/// object's yaw relative to the tool is kept; the object's target is chosen
/// among the 180° yaw symmetric variants of `obj_target` so that the tool
/// turns least from `current_tool_yaw`. Returns (tool pose, the chosen object
/// target variant).
pub fn tool_for_object(
    obj_target: &Pose,
    tool_from_obj: &Pose,
    current_tool_yaw: f64,
) -> (Pose, Pose) {
    // object yaw in the tool frame: yaw of the object's axis that should end
    // up along the target's x axis; use the rotation that maps obj -> tool.
    // The target's x axis expressed in the object frame is x; the object's
    // x axis in the tool frame, projected:
    let rel_yaw = yaw_of(tool_from_obj);
    let mut best: Option<(f64, Pose, Pose)> = None;
    for k in 0..2 {
        let variant = Pose::from_parts(
            obj_target.translation,
            obj_target.rotation
                * UnitQuaternion::from_axis_angle(
                    &Vector3::z_axis(),
                    k as f64 * std::f64::consts::PI,
                ),
        );
        let yaw = yaw_of(&variant) - rel_yaw;
        let turn = wrap_pi(yaw - current_tool_yaw);
        let yaw = current_tool_yaw + turn;
        let rot = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw);
        // tool position so that the object's centre lands at the target centre
        let off = rot * tool_from_obj.translation.vector;
        let pos = variant.translation.vector - off;
        let tool = Pose::from_parts(Translation3::from(pos), rot);
        if best.as_ref().is_none_or(|b| turn.abs() < b.0) {
            best = Some((turn.abs(), tool, variant));
        }
    }
    let (_, t, v) = best.expect("two variants");
    (t, v)
}

/// Segments of a capture: from the mask where the capture has one, else from
/// the geometric segmenter restricted to `region_xy` above `floor_z_m`.
pub fn segments_of(
    cap: &Capture,
    oc: &OrganizedCloud,
    floor_z_m: f64,
    region_xy: [f64; 4],
    min_pixels: usize,
) -> Vec<Segment> {
    if cap.has_mask {
        let mut s = mask_segments(oc, min_pixels);
        s.retain(|seg| {
            let c = seg.centroid_m;
            c.x >= region_xy[0] && c.x <= region_xy[2] && c.y >= region_xy[1] && c.y <= region_xy[3]
        });
        s
    } else {
        let mut p = GeometricSegmentParams::for_region(floor_z_m, region_xy);
        p.min_pixels = min_pixels;
        geometric_segments(oc, &p)
    }
}

/// Post-pick pose check (Sec. IV-B): capture the source bin with the object
/// held at `tool`, find the held object's segment (the highest segment near
/// the tool's xy, above `above_z_m`; points in the tool body's column of
/// radius `tool_body_radius_m` above the cup are the tool's) and estimate its pose; also report how
/// much of that segment lies outside the estimated box (a second object
/// lifted along).
#[allow(clippy::too_many_arguments)]
pub fn estimate_held(
    cell: &mut dyn Cell,
    camera: CameraId,
    size_m: &Vector3<f64>,
    region_xy: [f64; 4],
    above_z_m: f64,
    tool_body_radius_m: f64,
    pose_params: &PoseParams,
    moved: Option<MovedOnly<'_>>,
) -> Result<HeldView, CellError> {
    let cap = cell.capture(camera)?;
    let tool = cell.tool_pose();
    let reach = size_m.norm();
    // the held object is above everything else: take all points above
    // `above_z_m` near the tool as one segment (robust to missing masks),
    // up to an object's size above the cup (an object riding on the held
    // one is then in it), except the tool's own column above the cup
    let tool_clear = tool_body_radius_m + 0.005;
    let held = |p: &Point3<f64>| {
        let dxy = ((p.x - tool.translation.x).powi(2) + (p.y - tool.translation.y).powi(2)).sqrt();
        let tool_column = p.z >= tool.translation.z + 0.005 && dxy < tool_clear;
        p.z > above_z_m && p.z < tool.translation.z + reach && dxy < reach && !tool_column
    };
    // normals only where the held segment can be
    let oc = OrganizedCloud::from_capture_where(&cap, |_, p| held(p));
    let mut pixels = Vec::new();
    for i in 0..oc.points.len() {
        if !oc.valid[i] || oc.mask[i] == tightpack_env::geom::MASK_TOOL {
            continue;
        }
        if held(&oc.points[i]) {
            pixels.push(i);
        }
    }
    let _ = region_xy;
    if pixels.len() < 50 {
        return Ok(HeldView {
            estimate: None,
            capture: cap,
            outside_fraction: 0.0,
            static_pixels: 0,
        });
    }
    let n = pixels.len() as f64;
    let c = pixels
        .iter()
        .fold(Vector3::zeros(), |a, &i| a + oc.points[i].coords)
        / n;
    let seg = Segment {
        label: 1,
        pixels,
        mean_z_m: c.z,
        centroid_m: Point3::from(c),
    };
    let (est, outside_fraction) = held_box(&oc, &seg, size_m, pose_params);
    let mut view = HeldView {
        estimate: est,
        capture: cap,
        outside_fraction,
        static_pixels: 0,
    };
    if let Some(m) = moved {
        if outside_fraction > m.max_outside_fraction && m.before.depth_m.len() == oc.points.len() {
            // Too much outside one box. Before taking it for a second object
            // lifted along, drop the pixels that read the same depth as
            // before the pick: a bystander that did not move (e.g. a bar
            // leaning on the rim, its upper end above it, near the tool) is
            // not riding on the held object; a rider rose with it.
            let moved_px: Vec<usize> = seg
                .pixels
                .iter()
                .copied()
                .filter(|&i| {
                    let (a, b) = (view.capture.frame.depth_m[i], m.before.depth_m[i]);
                    b <= 0.0 || (a - b).abs() as f64 > STATIC_DEPTH_TOLERANCE_M
                })
                .collect();
            let n_static = seg.pixels.len() - moved_px.len();
            if n_static > 0 && moved_px.len() >= 50 {
                let n = moved_px.len() as f64;
                let c = moved_px
                    .iter()
                    .fold(Vector3::zeros(), |a, &i| a + oc.points[i].coords)
                    / n;
                let seg = Segment {
                    label: 1,
                    pixels: moved_px,
                    mean_z_m: c.z,
                    centroid_m: Point3::from(c),
                };
                let (est, frac) = held_box(&oc, &seg, size_m, pose_params);
                view.estimate = est;
                view.outside_fraction = frac;
                view.static_pixels = n_static;
            }
        }
    }
    Ok(view)
}

/// The held segment's box estimate and the fraction of its pixels outside
/// it by more than [`HELD_OUTSIDE_MARGIN_M`] (1 when no box fits).
fn held_box(
    oc: &OrganizedCloud,
    seg: &Segment,
    size_m: &Vector3<f64>,
    pose_params: &PoseParams,
) -> (Option<CuboidEstimate>, f64) {
    let est = estimate_cuboid_pose(oc, seg, size_m, pose_params).ok();
    // no single box explains the points: count them all as outside
    let outside_fraction = est.as_ref().map_or(1.0, |e| {
        let half = size_m / 2.0;
        let inv = e.pose.inverse();
        let out = seg
            .pixels
            .iter()
            .filter(|&&i| {
                let q = inv * oc.points[i];
                (0..3).any(|k| q[k].abs() > half[k] + HELD_OUTSIDE_MARGIN_M)
            })
            .count();
        out as f64 / seg.pixels.len() as f64
    });
    (est, outside_fraction)
}

/// The second look of [`estimate_held`] at a held segment with too much
/// outside one box: only the pixels whose depth changed since `before`.
#[derive(Debug, Clone, Copy)]
pub struct MovedOnly<'a> {
    /// The depth frame of the same camera before the pick (the pick's
    /// sensing capture).
    pub before: &'a tightpack_env::geom::DepthFrame,
    /// Above this outside fraction the second look is taken (the caller's
    /// double-lift threshold): below it, nothing changes.
    pub max_outside_fraction: f64,
}

/// A held-segment pixel whose depth differs from the pre-pick frame's by at
/// most this much did not move with the tool (m). Far above the sensor's
/// depth noise at the source bin's range, far below the lift.
pub const STATIC_DEPTH_TOLERANCE_M: f64 = 0.01;

/// A held-segment point farther than this outside the estimated box counts
/// as not belonging to the held object (m).
pub const HELD_OUTSIDE_MARGIN_M: f64 = 0.008;

/// What the post-pick check saw.
#[derive(Debug, Clone)]
pub struct HeldView {
    /// The held object's estimated pose, if its segment was found.
    pub estimate: Option<CuboidEstimate>,
    /// The capture it was estimated from.
    pub capture: Capture,
    /// Fraction of the held segment's points lying more than
    /// [`HELD_OUTSIDE_MARGIN_M`] outside the estimated box: near 0 for one
    /// object, large when a second object was lifted with it (e.g. one that
    /// leaned on it and rides along). 1 when the segment has points but no
    /// single box fits them; 0 when there is no segment. After a second
    /// look ([`MovedOnly`]), over the pixels that moved.
    pub outside_fraction: f64,
    /// How many pixels of the held segment the second look dropped as
    /// static (0 when it was not taken).
    pub static_pixels: usize,
}

/// The tool pose straight above the current one at height `z_m` (or the
/// current height, if higher), keeping the tool's orientation (a topple
/// leaves the empty cup tilted) where the cell can reach it, else turned
/// back to top-down with the same yaw: a real arm rising far out with a
/// tilted tool reaches its wrist limit. The simulator reaches every pose,
/// so there the orientation is always kept.
pub fn rise_from_current(cell: &dyn Cell, z_m: f64) -> Pose {
    let cur = cell.tool_pose();
    let up = at_height(&cur, z_m.max(cur.translation.z));
    if cell.can_reach(&[cur, up]) {
        up
    } else {
        tool_at(&Point3::from(up.translation.vector), yaw_of(&cur))
    }
}

/// Approach a pick point from above, press, switch suction on and lift to
/// `lift_z_m`. Returns whether the vacuum sealed (the tool is lifted either
/// way; suction is switched off again on failure).
pub fn pick_at(
    cell: &mut dyn Cell,
    point: &Point3<f64>,
    yaw_rad: f64,
    lift_z_m: f64,
    m: &MotionParams,
) -> Result<bool, CellError> {
    let above = tool_at(
        &Point3::new(point.x, point.y, point.z + m.approach_height_m),
        yaw_rad,
    );
    let contact = tool_at(&Point3::new(point.x, point.y, point.z - m.press_m), yaw_rad);
    let lift = tool_at(&Point3::new(point.x, point.y, lift_z_m), yaw_rad);
    let cur = cell.tool_pose();
    let high = rise_from_current(cell, lift_z_m);
    cell.move_through(&[
        Waypoint::new(high, m.transit_speed_mps),
        Waypoint::new(
            at_height(&above, lift_z_m.max(cur.translation.z)),
            m.transit_speed_mps,
        ),
        Waypoint::new(above, m.transit_speed_mps),
        Waypoint::new(contact, m.approach_speed_mps),
    ])?;
    let ok = cell.suction(true)?;
    if !ok {
        cell.suction(false)?;
    }
    cell.move_through(&[Waypoint::new(lift, m.approach_speed_mps)])?;
    Ok(ok && cell.vacuum_ok())
}

#[cfg(test)]
mod tests {
    use super::*;
    use tightpack_env::geom::pose_xyz_rpy;

    #[test]
    fn tool_for_object_places_object_centre_and_yaw() {
        // object held 2 cm off the cup axis, yawed 0.3 rad relative to the tool
        let tool_from_obj = pose_xyz_rpy([0.02, 0.0, -0.018], [0.0, 0.0, 0.3]);
        let target = pose_xyz_rpy([0.5, -0.2, 0.018], [0.0, 0.0, 0.1]);
        let (tool, variant) = tool_for_object(&target, &tool_from_obj, 0.0);
        let obj = tool * tool_from_obj;
        assert!((obj.translation.vector - variant.translation.vector).norm() < 1e-12);
        // the object's yaw equals the target's modulo pi
        let d = wrap_pi(yaw_of(&obj) - yaw_of(&target));
        assert!(d.abs() < 1e-9 || (d.abs() - std::f64::consts::PI).abs() < 1e-9);
        // the chosen variant needs the smaller tool turn (0.1 - 0.3 = -0.2)
        assert!((yaw_of(&tool) + 0.2).abs() < 1e-9);
        let (tool2, _) = tool_for_object(&target, &tool_from_obj, 3.0);
        assert!(wrap_pi(yaw_of(&tool2) - 3.0).abs() <= std::f64::consts::FRAC_PI_2 + 1e-9);
    }
}
