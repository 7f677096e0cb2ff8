//! The paper's primitives as functions over a [`Cell`] (Sec. IV): each one
//! executes one manipulation with explicit parameters and returns a typed
//! outcome; none keeps state. What to do next, and with which parameters, is
//! decided by an oracle (the scripted pipelines V1-V5 in
//! [`crate::pipeline`], a learned policy through the gym ids in
//! [`crate::gym`]) from sensor data only, as the task oracles of ravens do.
//!
//! | primitive | paper | function |
//! |---|---|---|
//! | move out of both views | Sec. IV-A | [`go_home`] |
//! | top-down suction pick | Sec. IV-A | [`pick`] |
//! | post-pick pose check | Sec. IV-B | [`check_held`], [`held_pose`], [`set_down`] |
//! | TOPPLE | Alg. 1 | [`plan_topple_on`] (the reachability-filtered plane choice, pure), [`execute_topple`] (the arc about the support edge) |
//! | rigid push topple | fallback after a failed cup topple | [`push_topple`] |
//! | placement (ADAPTIVEPUSH / TIGHTPUSHPLACE) | Alg. 2-3 | [`placement_geometry`], [`place`] with a [`PlacementPlan`] |
//! | V5's drop over the slot | Sec. VI-C | [`drop_over_slot`] |
//! | FINECORRECTION tilt push and pull | Alg. 4 | [`correct`] |
//! | drop back, put back, nudge | V4's naive topple; recovery | [`drop_back`], [`put_back`], [`nudge`] |
//! | pull inwards: an off-centre pick of an object beyond reach, low, dropped back over B_init's centre | recovery (a real cell's bin corners) | [`reachable_off_centre_pick`], [`pull_inwards`] |
//!
//! **Refusals.** A cell plans a whole [`Cell::move_through`] before moving
//! and refuses an unreachable one with [`CellError::Unreachable`] having
//! moved nothing. A primitive whose *first* motion is refused returns its
//! `Refused` outcome and leaves the cell as it was (suction and tool pose
//! unchanged; a refused placement still holds the object at the transit
//! height). Any other cell error is returned as is.
//!
//! **Residuals.** [`Residual`] is a bounded offset on a primitive's
//! waypoints (`PackResidual-v0`'s action). Each primitive says which of its
//! waypoints it shifts; a zero residual leaves every waypoint bit for bit
//! as it is (components are only added when non-zero).

use crate::cell::{CameraId, Capture, Cell, CellError, Waypoint};
use crate::correction::CorrectionAction;
use crate::perception::pose::PoseParams;
use crate::perception::{CuboidEstimate, OrganizedCloud, Segment};
use crate::pick::{
    at_height, estimate_held, pick_at, rise_from_current, tool_at, tool_for_object, yaw_of,
    MotionParams, MovedOnly,
};
use crate::pipeline::{vertical_extent_m, PackingTask};
use crate::push::PushPlan;
use crate::topple::{plan_topple_where, HeightMap, ToppleFailure, ToppleParams, TopplePlan};
use nalgebra::{Point3, Translation3, UnitQuaternion, Vector3};
use tightpack_env::geom::{Pose, MASK_TOOL};

/// How the primitives move and wait: the speeds and clearances of
/// [`MotionParams`] and the settling time after a release.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ExecParams {
    /// Speeds and clearances.
    pub motion: MotionParams,
    /// Time objects are given to settle after a release or a push (s, >= 0).
    /// Default 0.4.
    pub settle_s: f64,
}

impl Default for ExecParams {
    fn default() -> Self {
        Self {
            motion: MotionParams::default(),
            settle_s: 0.4,
        }
    }
}

/// Whether the tool is still at `before` (a refused motion moved nothing).
pub fn unmoved(cell: &dyn Cell, before: &Pose) -> bool {
    let now = cell.tool_pose();
    (now.translation.vector - before.translation.vector).norm() <= 1e-9
        && now.rotation.angle_to(&before.rotation) <= 1e-9
}

/// Rise straight up to the transit height (keeping a tilted cup's
/// orientation where the arm can, [`rise_from_current`]), then go to the
/// home pose at that height: out of both cameras' views (Sec. IV-A: the
/// source bin is sensed with the arm away).
pub fn go_home(cell: &mut dyn Cell, task: &PackingTask, m: &MotionParams) -> Result<(), CellError> {
    let z = task.transit_z_m();
    let up = rise_from_current(cell, z);
    let home_high = at_height(&task.home, z.max(task.home.translation.z));
    cell.move_through(&[
        Waypoint::new(up, m.approach_speed_mps.max(0.1)),
        Waypoint::new(home_high, m.transit_speed_mps),
    ])?;
    Ok(())
}

/// What [`pick`] did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PickOutcome {
    /// The vacuum sealed; the object is held at the transit height.
    Sealed,
    /// The cup touched but did not seal (suction is off again; the tool is
    /// lifted).
    Missed,
    /// The cell refused the approach before moving (out of the arm's
    /// reach): nothing changed.
    Refused,
}

/// Pick at `point_m` (a pick point on a face, world frame) with the tool at
/// `yaw_rad`: rise, over the point, down onto it, suction on, lift to the
/// transit height ([`pick_at`]). `shift_xy_m` (a residual, world frame) is
/// added to the point's x and y when non-zero.
pub fn pick(
    cell: &mut dyn Cell,
    task: &PackingTask,
    point_m: &Point3<f64>,
    yaw_rad: f64,
    shift_xy_m: [f64; 2],
    m: &MotionParams,
) -> Result<PickOutcome, CellError> {
    let mut p = *point_m;
    if shift_xy_m != [0.0; 2] {
        p.x += shift_xy_m[0];
        p.y += shift_xy_m[1];
    }
    let before = cell.tool_pose();
    match pick_at(cell, &p, yaw_rad, task.transit_z_m(), m) {
        Ok(true) => Ok(PickOutcome::Sealed),
        Ok(false) => Ok(PickOutcome::Missed),
        Err(CellError::Unreachable(_)) if unmoved(cell, &before) => Ok(PickOutcome::Refused),
        Err(e) => Err(e),
    }
}

/// Parameters of the post-pick check (Sec. IV-B).
#[derive(Debug, Clone, PartialEq)]
pub struct HeldCheckParams {
    /// Pose estimation of the held object.
    pub pose: PoseParams,
    /// Above this fraction of the held segment outside the estimated box, a
    /// second object was lifted along (0..1). Default 0.15.
    pub max_outside_fraction: f64,
}

/// What [`check_held`] saw.
#[derive(Debug, Clone)]
pub enum HeldCheck {
    /// The vacuum no longer holds anything.
    Lost,
    /// A second object came up with the held one (it rests on it): the
    /// caller sets the held one down ([`set_down`]) and picks the one on top
    /// first.
    DoubleLift,
    /// One object is held.
    Held {
        /// Its estimated pose, if its segment was found (without the
        /// pipeline's perception noise: the oracle adds it).
        estimate: Option<CuboidEstimate>,
        /// The capture of B_init it was estimated from (TOPPLE plans on it).
        capture: Box<Capture>,
    },
}

/// The post-pick check (Sec. IV-B): capture B_init with the object held
/// above it and estimate the held object's pose ([`estimate_held`]).
/// `before`: B_init's capture the pick was decided on. With it, a held
/// segment with too much outside one box is looked at again without the
/// pixels that did not move since ([`MovedOnly`]: a bystander near the tool
/// is not a second object lifted along); without it (`None`), every pixel
/// of the segment counts, as the paper's check has it.
pub fn check_held(
    cell: &mut dyn Cell,
    task: &PackingTask,
    params: &HeldCheckParams,
    before: Option<&Capture>,
) -> Result<HeldCheck, CellError> {
    let (region, _floor) = PackingTask::bin_region(&task.init_bin, 0.0);
    let wall_top = task.init_bin.pose.xyz_m[2] + task.init_bin.wall_height_m;
    let view = estimate_held(
        cell,
        CameraId::Init,
        &task.size_m,
        region,
        wall_top + 0.005,
        task.tool_body_radius_m,
        &params.pose,
        before
            .filter(|b| b.camera == CameraId::Init)
            .map(|b| MovedOnly {
                before: &b.frame,
                max_outside_fraction: params.max_outside_fraction,
            }),
    )?;
    if !cell.vacuum_ok() {
        return Ok(HeldCheck::Lost);
    }
    if view.outside_fraction > params.max_outside_fraction {
        return Ok(HeldCheck::DoubleLift);
    }
    Ok(HeldCheck::Held {
        estimate: view.estimate,
        capture: Box::new(view.capture),
    })
}

/// The held object's pose: the post-pick estimate where there is one, else
/// the pre-pick estimate `pre` moved rigidly with the tool (pick point at
/// the tool tip) to `tool`.
pub fn held_pose(estimate: Option<&CuboidEstimate>, pre: &CuboidEstimate, tool: &Pose) -> Pose {
    match estimate {
        Some(h) => h.pose,
        None => {
            let lift = tool.translation.vector - pre.top_center_m.coords;
            Pose::from_parts(
                Translation3::from(pre.pose.translation.vector + lift),
                pre.pose.rotation,
            )
        }
    }
}

/// Set a held object back down where it was picked (its top at
/// `top_z_m`), release it and return to the current pose (after a double
/// lift).
pub fn set_down(cell: &mut dyn Cell, top_z_m: f64, m: &MotionParams) -> Result<(), CellError> {
    let cur = cell.tool_pose();
    let down = at_height(&cur, top_z_m + 0.003);
    cell.move_through(&[Waypoint::new(down, m.approach_speed_mps)])?;
    cell.suction(false)?;
    cell.move_through(&[Waypoint::new(cur, m.approach_speed_mps)])?;
    Ok(())
}

/// Lower a held object to half its longest side above B_init's rim and
/// release it (V4's naive topple; a failed TOPPLE).
pub fn drop_back(
    cell: &mut dyn Cell,
    task: &PackingTask,
    ex: &ExecParams,
) -> Result<(), CellError> {
    let wall_top = task.init_bin.pose.xyz_m[2] + task.init_bin.wall_height_m;
    let cur = cell.tool_pose();
    let low = at_height(&cur, wall_top + task.size_m.max() * 0.5);
    cell.move_through(&[Waypoint::new(low, ex.motion.approach_speed_mps)])?;
    cell.suction(false)?;
    cell.hold(ex.settle_s)?;
    Ok(())
}

/// Carry the held object back over B_init's centre at the transit height
/// and drop it there ([`drop_back`]).
pub fn put_back(cell: &mut dyn Cell, task: &PackingTask, ex: &ExecParams) -> Result<(), CellError> {
    let m = &ex.motion;
    let transit = task.transit_z_m();
    let c = task.init_bin.pose.xyz_m;
    let cur = cell.tool_pose();
    let over = tool_at(&Point3::new(c[0], c[1], transit), yaw_of(&cur));
    cell.move_through(&[
        Waypoint::new(at_height(&cur, transit), m.approach_speed_mps.max(0.1)),
        Waypoint::new(over, m.transit_speed_mps),
    ])?;
    drop_back(cell, task, ex)
}

/// The height (m) at which [`pull_inwards`] moves: B_init's rim plus the
/// largest object side plus 2 cm (clear of the pile), at most the transit
/// height. Lower than the transit height, where the arm's top-down reach
/// is shorter (on the iiwa model, about 0.72 m at the 0.35 m transit height
/// against 0.80 m at 0.25 m).
pub fn pull_height_m(task: &PackingTask) -> f64 {
    let rim = task.init_bin.pose.xyz_m[2] + task.init_bin.wall_height_m;
    (rim + task.size_m.max() + 0.02).min(task.transit_z_m())
}

/// Where [`pull_inwards`] can pick an object whose centre the arm cannot
/// reach: points of the estimated top face of `est` away from its centre
/// along its long horizontal axis (yaw `yaw_rad`), nearest the centre
/// first, both ways, the cup kept `margin_m` inside the face's edge, each
/// with the tool at `yaw_rad` or turned half a turn (the cup is round); the
/// first `(point, yaw)` whose motion (over the point at [`pull_height_m`],
/// down to it) `cell` can reach, if any. Moves nothing.
pub fn reachable_off_centre_pick(
    cell: &dyn Cell,
    task: &PackingTask,
    est: &CuboidEstimate,
    yaw_rad: f64,
    m: &MotionParams,
    margin_m: f64,
) -> Option<(Point3<f64>, f64)> {
    let d = Vector3::new(yaw_rad.cos(), yaw_rad.sin(), 0.0);
    // the top face's half extent along d: the box's support along d
    let r = est.pose.rotation.to_rotation_matrix();
    let half: f64 = (0..3)
        .map(|i| d.dot(&r.matrix().column(i).into_owned()).abs() * 0.5 * task.size_m[i])
        .sum();
    let reach = half - task.cup_radius_m - margin_m;
    if reach <= 0.0 {
        return None;
    }
    let low = pull_height_m(task);
    let c = est.top_center_m;
    for frac in [0.5, 0.75, 1.0] {
        for sign in [1.0, -1.0] {
            let p = c + d * (sign * frac * reach);
            for yaw in [
                yaw_rad,
                crate::pick::wrap_pi(yaw_rad + std::f64::consts::PI),
            ] {
                let (over, above, contact) = pull_poses(&p, yaw, low, m);
                if cell.can_reach(&[over, above, contact]) {
                    return Some((p, yaw));
                }
            }
        }
    }
    None
}

fn pull_poses(p: &Point3<f64>, yaw: f64, low_z_m: f64, m: &MotionParams) -> (Pose, Pose, Pose) {
    (
        tool_at(&Point3::new(p.x, p.y, low_z_m), yaw),
        tool_at(&Point3::new(p.x, p.y, p.z + m.approach_height_m), yaw),
        tool_at(&Point3::new(p.x, p.y, p.z - m.press_m), yaw),
    )
}

/// Pull an object whose centre lies beyond the arm's reach inwards (not in
/// the paper, whose bins lie inside the arm's reach, Sec. VI-A; a real
/// cell's bin corners may not): over `point` (from
/// [`reachable_off_centre_pick`]) at [`pull_height_m`], down, suction on,
/// back up, over B_init's centre at that height, and [`drop_back`] there,
/// where the arm reaches it. `Refused` when the first motion is refused
/// (nothing moved), `Missed` when the cup did not seal (released, back up).
pub fn pull_inwards(
    cell: &mut dyn Cell,
    task: &PackingTask,
    point: &Point3<f64>,
    yaw_rad: f64,
    ex: &ExecParams,
) -> Result<PickOutcome, CellError> {
    let m = &ex.motion;
    let low = pull_height_m(task);
    let (over, above, contact) = pull_poses(point, yaw_rad, low, m);
    let before = cell.tool_pose();
    match cell.move_through(&[
        Waypoint::new(over, m.transit_speed_mps),
        Waypoint::new(above, m.transit_speed_mps),
        Waypoint::new(contact, m.approach_speed_mps),
    ]) {
        Ok(_) => {}
        Err(CellError::Unreachable(_)) if unmoved(cell, &before) => {
            return Ok(PickOutcome::Refused)
        }
        Err(e) => return Err(e),
    }
    let ok = cell.suction(true)?;
    if !ok {
        cell.suction(false)?;
    }
    cell.move_through(&[Waypoint::new(over, m.approach_speed_mps)])?;
    if !(ok && cell.vacuum_ok()) {
        return Ok(PickOutcome::Missed);
    }
    let c = task.init_bin.pose.xyz_m;
    let centre = tool_at(&Point3::new(c[0], c[1], low), yaw_rad);
    cell.move_through(&[Waypoint::new(centre, m.transit_speed_mps)])?;
    drop_back(cell, task, ex)?;
    Ok(PickOutcome::Sealed)
}

/// Press down on the highest point of `seg` (an object leaning on a wall
/// or on another one slides down and lies flatter). Not in the paper, whose
/// pipeline has no answer for piles without a top-down pickable face; it
/// keeps a run going. `shift_xy_m` (a residual) moves the press point.
pub fn nudge(
    cell: &mut dyn Cell,
    task: &PackingTask,
    oc: &OrganizedCloud,
    seg: &Segment,
    shift_xy_m: [f64; 2],
    ex: &ExecParams,
) -> Result<(), CellError> {
    let m = &ex.motion;
    let mut top = seg.centroid_m;
    for q in seg.points(oc) {
        if q.z > top.z {
            top = q;
        }
    }
    if shift_xy_m != [0.0; 2] {
        top.x += shift_xy_m[0];
        top.y += shift_xy_m[1];
    }
    let floor = task.init_bin.pose.xyz_m[2];
    let low = (top.z - 0.03).max(floor + task.size_m.min() + 0.005);
    let near = Waypoint::new(tool_at(&top, 0.0), m.approach_speed_mps);
    press_down(cell, task, near, top.z + 0.01, low, ex)
}

/// Press a part that leans tilted in the goal bin down at `point` (its
/// raised end, [`crate::correction::Misplaced::press_m`]) until the cup's
/// tip is `depth_m` below `flat_top_z_m` (where its top face lies when flat),
/// vacuum off, then back up to the transit height. A part resting with one
/// end on a neighbour's edge slides off it and lies flat; the cup's axial
/// compliance takes up the depth where it is flat already. Not in the
/// paper, whose re-pick needs a face the cup can seal on.
pub fn press_flat(
    cell: &mut dyn Cell,
    task: &PackingTask,
    point: &Point3<f64>,
    flat_top_z_m: f64,
    depth_m: f64,
    ex: &ExecParams,
) -> Result<(), CellError> {
    let m = &ex.motion;
    let near = Waypoint::new(tool_at(point, 0.0), m.transit_speed_mps);
    press_down(
        cell,
        task,
        near,
        point.z + m.approach_height_m,
        flat_top_z_m - depth_m,
        ex,
    )
}

/// The motion of [`nudge`] and [`press_flat`], tool yaw 0: up to the
/// transit height, over `near`'s xy, down to `near_z_m` at `near`'s speed,
/// pressed down to `low_z_m` at the push speed, back up over the point,
/// then settle.
fn press_down(
    cell: &mut dyn Cell,
    task: &PackingTask,
    near: Waypoint,
    near_z_m: f64,
    low_z_m: f64,
    ex: &ExecParams,
) -> Result<(), CellError> {
    let m = &ex.motion;
    let transit = task.transit_z_m();
    let above = at_height(&near.pose, transit);
    cell.move_through(&[
        Waypoint::new(at_height(&cell.tool_pose(), transit), m.transit_speed_mps),
        Waypoint::new(above, m.transit_speed_mps),
        Waypoint::new(at_height(&above, near_z_m), near.speed_mps),
        Waypoint::new(at_height(&above, low_z_m), m.push_speed_mps),
        Waypoint::new(above, m.approach_speed_mps),
    ])?;
    cell.hold(ex.settle_s)?;
    Ok(())
}

/// The tool pose after TOPPLE's release: straight up by the approach height,
/// keeping the tilt.
fn lift_tilted(plan: &TopplePlan, m: &MotionParams) -> Pose {
    at_height(
        &plan.tool_offset,
        plan.tool_offset.translation.z + m.approach_height_m,
    )
}

/// The same lift turned back to the orientation the object was held in at
/// the plane (for an arm that cannot rise with a tilted tool).
fn lift_upright(plan: &TopplePlan, m: &MotionParams) -> Pose {
    Pose::from_parts(lift_tilted(plan, m).translation, plan.tool_plane.rotation)
}

/// TOPPLE's plan (Alg. 1) for the held object at `held_pose` (tool at
/// `tool`) on the B_init capture `cap` of the post-pick check: the best
/// toppling plane whose motion, the lift after the release included, the
/// cell's arm can execute ([`Cell::can_reach`]; a real arm tilting the tool
/// towards its base reaches its elbow limit). Pure: moves nothing.
/// [`ToppleFailure::NotNeeded`] when the face is right after all.
pub fn plan_topple_on(
    cell: &dyn Cell,
    task: &PackingTask,
    cap: &Capture,
    held_pose: &Pose,
    tool: &Pose,
    params: &ToppleParams,
    m: &MotionParams,
) -> Result<TopplePlan, ToppleFailure> {
    let (region, _floor) = PackingTask::bin_region(&task.init_bin, 0.005);
    let wall_top = task.init_bin.pose.xyz_m[2] + task.init_bin.wall_height_m;
    let pts: Vec<Point3<f64>> = cap
        .cloud()
        .points_m
        .iter()
        .zip(&cap.cloud().mask)
        .filter(|(_, &k)| k != MASK_TOOL)
        .map(|(p, _)| *p)
        .collect();
    // after the release the cup rises straight up keeping the tilt; a cell
    // whose arm cannot (a tilted tool rising far out reaches the wrist
    // limit) turns it back to the orientation it held the object in at the
    // plane while rising (the tip rises, so only the tool body swings above
    // the fallen object). Un-tilting always would change the simulated
    // episodes (V1 lost a slot in the 20-episode eval).
    plan_topple_where(
        &pts,
        held_pose,
        tool,
        &task.size_m,
        task.target_face(),
        region,
        wall_top,
        params,
        &mut |plan| {
            let mut poses = Vec::with_capacity(plan.tool_arc.len() + 2);
            poses.push(plan.tool_plane);
            poses.extend_from_slice(&plan.tool_arc);
            poses.push(lift_tilted(plan, m));
            cell.can_reach(&poses) || {
                poses.pop();
                poses.push(lift_upright(plan, m));
                cell.can_reach(&poses)
            }
        },
    )
}

/// What [`execute_topple`] did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ToppleOutcome {
    /// The object was toppled and released; the cup rose.
    Toppled,
    /// The cell refused the motion to the plane before moving: the object
    /// was dropped back into B_init instead ([`drop_back`]).
    Refused,
}

/// Execute a TOPPLE plan (Alg. 1 lines 4-7): over `p_plane` at the current
/// height, down until the bottom touches the plane, APPLYOFFSET along the
/// arc about the support edge, release, lift (tilted where the arm can,
/// else upright), settle.
pub fn execute_topple(
    cell: &mut dyn Cell,
    task: &PackingTask,
    plan: &TopplePlan,
    ex: &ExecParams,
) -> Result<ToppleOutcome, CellError> {
    let m = &ex.motion;
    let z = cell.tool_pose().translation.z;
    let mut wps = vec![
        Waypoint::new(at_height(&plan.tool_plane, z), m.transit_speed_mps),
        Waypoint::new(plan.tool_plane, m.approach_speed_mps),
    ];
    wps.extend(
        plan.tool_arc
            .iter()
            .map(|p| Waypoint::new(*p, m.push_speed_mps)),
    );
    match cell.move_through(&wps) {
        Ok(_) => {}
        Err(CellError::Unreachable(_)) => {
            drop_back(cell, task, ex)?;
            return Ok(ToppleOutcome::Refused);
        }
        Err(e) => return Err(e),
    }
    cell.suction(false)?;
    let mut up = lift_tilted(plan, m);
    if !cell.can_reach(&[cell.tool_pose(), up]) {
        up = lift_upright(plan, m);
    }
    cell.move_through(&[Waypoint::new(up, m.approach_speed_mps)])?;
    cell.hold(ex.settle_s)?;
    Ok(ToppleOutcome::Toppled)
}

/// The rigid push topple, the fallback after a failed cup topple: with
/// suction off, strike the upper third of the face opposite the landing side
/// (the lower of the two strips beside the object in the point cloud `cap`)
/// and move past the balance point. False (nothing moved) when the object
/// already shows the target face or no side can be assessed. `shift_xy_m`
/// (a residual) moves the strike.
pub fn push_topple(
    cell: &mut dyn Cell,
    task: &PackingTask,
    cap: &Capture,
    est: &CuboidEstimate,
    shift_xy_m: [f64; 2],
    ex: &ExecParams,
) -> Result<bool, CellError> {
    let m = &ex.motion;
    let (region, _) = PackingTask::bin_region(&task.init_bin, 0.0);
    let wall_top = task.init_bin.pose.xyz_m[2] + task.init_bin.wall_height_m;
    let ranks = crate::perception::axis_by_rank(&task.size_m);
    let (kv, _) = crate::perception::vertical_axis(&est.pose);
    let kt = ranks[task.target_face().rank()];
    if kv == kt {
        return Ok(false);
    }
    let s_dim = task.size_m[kt];
    let z_dim = task.size_m[kv];
    let w_dim = task.size_m[3 - kv - kt];
    let rm = est.pose.rotation.to_rotation_matrix();
    let mut d: Vector3<f64> = rm.matrix().column(kt).into_owned();
    d.z = 0.0;
    if d.norm() < 1e-6 {
        return Ok(false);
    }
    d = d.normalize();
    // landing side: the lower of the two strips beside the object
    let hm = HeightMap::from_points(
        cap.cloud().points_m.iter().copied(),
        region,
        0.005,
        wall_top,
    );
    let c = est.pose.translation.vector;
    let strip = |sign: f64| -> f64 {
        let mid = c + d * sign * (s_dim / 2.0 + 0.005 + z_dim / 2.0);
        match hm.rect_stats(
            [mid.x, mid.y],
            [d.x * sign, d.y * sign],
            [z_dim / 2.0, z_dim / 2.0],
            w_dim / 2.0,
        ) {
            Some((_, hi, known)) if known > 0.3 => hi,
            _ => f64::INFINITY,
        }
    };
    let (hp, hn) = (strip(1.0), strip(-1.0));
    if !hp.is_finite() && !hn.is_finite() {
        return Ok(false);
    }
    if hn < hp {
        d = -d;
    }
    let tool_half = 0.015 + 0.005;
    let h = est.top_center_m.z - z_dim / 3.0;
    let sv = c - d * (s_dim / 2.0 + tool_half + 0.01);
    let mut start = Point3::new(sv.x, sv.y, h);
    if shift_xy_m != [0.0; 2] {
        start.x += shift_xy_m[0];
        start.y += shift_xy_m[1];
    }
    let end = start + d * (tool_half + 0.01 + s_dim);
    let transit = task.transit_z_m();
    let (a, b) = (tool_at(&start, 0.0), tool_at(&end, 0.0));
    cell.move_through(&[
        Waypoint::new(at_height(&cell.tool_pose(), transit), m.transit_speed_mps),
        Waypoint::new(at_height(&a, transit), m.transit_speed_mps),
        Waypoint::new(a, m.approach_speed_mps),
        Waypoint::new(b, m.push_speed_mps),
        Waypoint::new(at_height(&b, transit), m.approach_speed_mps),
    ])?;
    cell.hold(ex.settle_s)?;
    Ok(true)
}

/// One push stage of a placement (one ADAPTIVEPUSH plan, Alg. 2), relative
/// to the slot: where the held object's centre is lowered to and how it is
/// pushed from there (SI units, the slot's frame: `x` along the slot's
/// longest horizontal axis, [`slot_yaw`]).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PushStage {
    /// Pre-push position of the object's centre from the slot's centre,
    /// slot frame (m).
    pub offset_m: [f64; 2],
    /// Height of the object's centre above the slot's centre at the
    /// pre-push pose (m).
    pub raise_m: f64,
    /// Planar push from the pre-push pose, slot frame (m).
    pub push_m: [f64; 2],
}

/// The placement decision in parameters: TIGHTPUSHPLACE's two push stages
/// (Alg. 3 over ADAPTIVEPUSH, Alg. 2) and a yaw correction. The held object
/// is carried over B_goal, lowered to the `high` stage's pre-push pose and
/// pushed (the push into the walls above the placed objects), then to the
/// `low` stage's and pushed (the push into the slot at `h` above it), then
/// lowered at the last push's end onto the slot and released
/// ([`place`] with [`PlacementPlan::Params`]). `PackPlace-v0`'s and
/// `PackPrimitive-v1`'s placement action ([`PlaceParams::from_action`],
/// [`PLACE_ACTION_NAMES`]); the pipelines' own TIGHTPUSHPLACE plans encode
/// into it without loss beyond rounding ([`PlaceParams::from_pushes`]).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PlaceParams {
    /// The first stage (TIGHTPUSHPLACE line 2: from high above the slot).
    pub high: PushStage,
    /// The second stage (line 3: at `h` above the slot).
    pub low: PushStage,
    /// Tool yaw added to the placement's, about the world's vertical
    /// through the held object's centre (rad).
    pub yaw_correction_rad: f64,
}

/// Components of the placement action ([`PlaceParams::from_action`]).
pub const PLACE_ACTION_LEN: usize = 11;

/// Names of the placement action's components, in order.
pub const PLACE_ACTION_NAMES: [&str; PLACE_ACTION_LEN] = [
    "high_offset_x",
    "high_offset_y",
    "high_raise",
    "high_push_x",
    "high_push_y",
    "low_offset_x",
    "low_offset_y",
    "low_raise",
    "low_push_x",
    "low_push_y",
    "yaw_correction",
];

/// Scales of [`PlaceParams::from_action`]: offsets ±6 cm, raises 0..12 cm
/// (the goal bin's walls are 11 cm high), pushes ±8 cm, yaw ±0.2 rad. They
/// cover the pipeline's own TIGHTPUSHPLACE plans on the default task
/// (ADAPTIVEPUSH moves the pre-push pose at most `max_offset_m` = 8 cm,
/// typically under 3 cm).
pub const PLACE_SCALE: [f64; 4] = [0.06, 0.06, 0.08, 0.2];

impl PushStage {
    fn from_action(a: &[f64]) -> Self {
        let [o, r, p, _] = PLACE_SCALE;
        Self {
            offset_m: [o * a[0], o * a[1]],
            raise_m: r * (a[2] + 1.0),
            push_m: [p * a[3], p * a[4]],
        }
    }

    fn to_action(self, out: &mut [f32]) {
        let [o, r, p, _] = PLACE_SCALE;
        let c = |v: f64| v.clamp(-1.0, 1.0) as f32;
        out[0] = c(self.offset_m[0] / o);
        out[1] = c(self.offset_m[1] / o);
        out[2] = c(self.raise_m / r - 1.0);
        out[3] = c(self.push_m[0] / p);
        out[4] = c(self.push_m[1] / p);
    }

    /// This stage as a push plan in the world frame for a slot at
    /// `slot_pose` whose frame has yaw `slot_yaw_rad`.
    pub fn to_push(&self, slot_pose: &Pose, slot_yaw_rad: f64) -> PushPlan {
        let (c, s) = (slot_yaw_rad.cos(), slot_yaw_rad.sin());
        let rot = |v: [f64; 2]| Vector3::new(c * v[0] - s * v[1], s * v[0] + c * v[1], 0.0);
        let pre = slot_pose.translation.vector + rot(self.offset_m) + Vector3::z() * self.raise_m;
        let push = rot(self.push_m);
        PushPlan {
            pre_push: Pose::from_parts(Translation3::from(pre), slot_pose.rotation),
            push_m: push,
            end: Pose::from_parts(Translation3::from(pre + push), slot_pose.rotation),
            expansion_m: 0.0,
            iterations: 0,
        }
    }

    /// The stage of a world-frame push plan for a slot at `slot_pose`
    /// whose frame has yaw `slot_yaw_rad` (the inverse of [`Self::to_push`]).
    pub fn of_push(plan: &PushPlan, slot_pose: &Pose, slot_yaw_rad: f64) -> Self {
        let (c, s) = (slot_yaw_rad.cos(), slot_yaw_rad.sin());
        let to_slot = |v: Vector3<f64>| [c * v.x + s * v.y, -s * v.x + c * v.y];
        let d = plan.pre_push.translation.vector - slot_pose.translation.vector;
        Self {
            offset_m: to_slot(d),
            raise_m: d.z,
            push_m: to_slot(plan.push_m),
        }
    }
}

impl PlaceParams {
    /// Scale [`PLACE_ACTION_LEN`] validated action components in [-1, 1]
    /// ([`PLACE_ACTION_NAMES`]).
    pub fn from_action(a: &[f32]) -> Self {
        let a: Vec<f64> = a.iter().map(|&x| x as f64).collect();
        Self {
            high: PushStage::from_action(&a[0..5]),
            low: PushStage::from_action(&a[5..10]),
            yaw_correction_rad: PLACE_SCALE[3] * a[10],
        }
    }

    /// The action components (clipped to [-1, 1]) of these parameters.
    pub fn to_action(&self, out: &mut [f32]) {
        self.high.to_action(&mut out[0..5]);
        self.low.to_action(&mut out[5..10]);
        out[10] = (self.yaw_correction_rad / PLACE_SCALE[3]).clamp(-1.0, 1.0) as f32;
    }

    /// The stages as world-frame push plans, in order, for a slot at
    /// `slot_pose` whose frame has yaw `slot_yaw_rad`.
    pub fn pushes(&self, slot_pose: &Pose, slot_yaw_rad: f64) -> Vec<PushPlan> {
        vec![
            self.high.to_push(slot_pose, slot_yaw_rad),
            self.low.to_push(slot_pose, slot_yaw_rad),
        ]
    }

    /// The parameters of a placement plan for a slot at `slot_pose` whose
    /// frame has yaw `slot_yaw_rad`: TIGHTPUSHPLACE's two plans as the two
    /// stages (one plan: a `high` stage that only lowers to its pre-push
    /// pose, two from the end: the last two); the straight lowering
    /// ([`PlacementPlan::Lower`]) as two stages at the slot without a push
    /// (the object lowered onto the slot, then released).
    pub fn from_plan(plan: &PlacementPlan, slot_pose: &Pose, slot_yaw_rad: f64) -> Self {
        match plan {
            PlacementPlan::Params(p) => *p,
            PlacementPlan::Lower => Self::default(),
            PlacementPlan::Pushes(plans) => Self::from_pushes(plans, slot_pose, slot_yaw_rad),
        }
    }

    /// [`Self::from_plan`] of [`PlacementPlan::Pushes`].
    pub fn from_pushes(plans: &[PushPlan], slot_pose: &Pose, slot_yaw_rad: f64) -> Self {
        let stage = |p: &PushPlan| PushStage::of_push(p, slot_pose, slot_yaw_rad);
        match plans {
            [] => Self::default(),
            [only] => {
                let low = stage(only);
                Self {
                    high: PushStage {
                        push_m: [0.0; 2],
                        ..low
                    },
                    low,
                    yaw_correction_rad: 0.0,
                }
            }
            [.., a, b] => Self {
                high: stage(a),
                low: stage(b),
                yaw_correction_rad: 0.0,
            },
        }
    }
}

/// Height of B_goal's container around slot `slot_i`: from the slot's
/// bottom to the rim (m, at least 1 cm).
pub fn container_height_m(task: &PackingTask, slot_i: usize) -> f64 {
    let s = &task.target.slots[slot_i];
    let goal_bottom = task.goal_bin.pose.xyz_m[2];
    let slot_h = vertical_extent_m(&s.pose, &s.size_m);
    let h = task.goal_bin.wall_height_m - (s.pose.translation.z - slot_h / 2.0 - goal_bottom);
    h.max(0.01)
}

/// Yaw (rad) of a slot's frame: the heading of the object's longest
/// horizontal axis, the frame [`PlaceParams`] are expressed in.
pub fn slot_yaw(pose: &Pose, size_m: &Vector3<f64>) -> f64 {
    let r = pose.rotation;
    let mut best = (f64::NEG_INFINITY, 0.0);
    for k in 0..3 {
        let axis = r * Vector3::ith(k, 1.0);
        let horiz = axis.xy().norm();
        if horiz > 0.7 {
            let score = size_m[k];
            if score > best.0 {
                best = (score, axis.y.atan2(axis.x));
            }
        }
    }
    best.1
}

/// A bounded residual on the primitives' waypoints (SI units; see
/// `PackResidual-v0` for the bounds). Which waypoints each component
/// shifts is named per field; a zero component changes nothing.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Residual {
    /// Added to every waypoint of the placement ([`place`]: the transit over
    /// B_goal, the pushes, the lowering), slot frame (m).
    pub place_xy_m: [f64; 2],
    /// Added to the placement waypoints below the transit height (m).
    pub place_z_m: f64,
    /// Tool yaw added on every placement waypoint (rad).
    pub place_yaw_rad: f64,
    /// Added to the contact points over B_init while nothing is held: the
    /// pick point ([`pick`]), the push topple's strike ([`push_topple`]),
    /// the nudge's press point ([`nudge`]), world frame (m).
    pub pick_xy_m: [f64; 2],
    /// Added to the start and end of each fine correction ([`correct`]),
    /// world frame (m).
    pub correct_xy_m: [f64; 2],
}

impl Residual {
    /// True when every component is zero (the waypoints pass unchanged).
    pub fn is_zero(&self) -> bool {
        self.place_xy_m == [0.0; 2]
            && self.place_z_m == 0.0
            && self.place_yaw_rad == 0.0
            && self.pick_xy_m == [0.0; 2]
            && self.correct_xy_m == [0.0; 2]
    }

    /// The placement components applied to `w` (a placement's waypoints):
    /// `slot_yaw_rad` is the frame of `place_xy_m`, `transit_z_m` the height
    /// below which `place_z_m` applies.
    pub fn apply_to_placement(&self, w: &mut [Waypoint], slot_yaw_rad: f64, transit_z_m: f64) {
        if self.place_xy_m == [0.0; 2] && self.place_z_m == 0.0 && self.place_yaw_rad == 0.0 {
            return;
        }
        let (c, s) = (slot_yaw_rad.cos(), slot_yaw_rad.sin());
        let shift = Vector3::new(
            c * self.place_xy_m[0] - s * self.place_xy_m[1],
            s * self.place_xy_m[0] + c * self.place_xy_m[1],
            0.0,
        );
        let turn = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), self.place_yaw_rad);
        for wp in w {
            let low = wp.pose.translation.z < transit_z_m - 0.005;
            if self.place_xy_m != [0.0; 2] {
                wp.pose.translation.vector += shift;
            }
            if self.place_z_m != 0.0 && low {
                wp.pose.translation.vector.z += self.place_z_m;
            }
            if self.place_yaw_rad != 0.0 {
                wp.pose.rotation = turn * wp.pose.rotation;
            }
        }
    }
}

/// Where a held object goes for slot `slot_i` (the first part of the
/// placement, shared by every [`PlacementPlan`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlacementGeometry {
    /// The slot.
    pub slot: usize,
    /// The tool pose that rests the held object in the slot (its centre on
    /// the slot's, the held tilt kept, the tool turning least).
    pub tool_target: Pose,
    /// The slot pose variant (of the two 180° yaw symmetric ones) the
    /// object goes to.
    pub variant: Pose,
    /// Over the slot at the transit height, clamped into B_goal's interior.
    pub above_goal: Pose,
    /// Height of the container around the slot: from the slot's bottom to
    /// B_goal's rim (m, > 0).
    pub container_h_m: f64,
    /// Yaw of the slot's frame (rad; [`slot_yaw`]).
    pub slot_yaw_rad: f64,
}

/// The [`PlacementGeometry`] of slot `slot_i` for an object held with
/// `tool_from_obj`, from the current tool yaw.
pub fn placement_geometry(
    cell: &dyn Cell,
    task: &PackingTask,
    slot_i: usize,
    tool_from_obj: &Pose,
) -> PlacementGeometry {
    let s = &task.target.slots[slot_i];
    let slot = s.pose;
    let transit = task.transit_z_m();
    let cur = cell.tool_pose();
    // the slot target with the same vertical axis as the held object: keep
    // the held rotation's tilt, take the slot's position
    let (tool_target, variant) = tool_for_object(&slot, tool_from_obj, yaw_of(&cur));
    let (goal_region, _) = PackingTask::bin_region(&task.goal_bin, 0.0);
    let above_goal = tool_at(
        &Point3::new(
            tool_target
                .translation
                .x
                .clamp(goal_region[0], goal_region[2]),
            tool_target
                .translation
                .y
                .clamp(goal_region[1], goal_region[3]),
            transit,
        ),
        yaw_of(&tool_target),
    );
    PlacementGeometry {
        slot: slot_i,
        tool_target,
        variant,
        above_goal,
        container_h_m: container_height_m(task, slot_i),
        slot_yaw_rad: slot_yaw(&slot, &s.size_m),
    }
}

/// How the held object goes into its slot: the placement decision.
#[derive(Debug, Clone, PartialEq)]
pub enum PlacementPlan {
    /// Lowered straight onto the slot (V3; a TIGHTPUSHPLACE without a plan).
    Lower,
    /// TIGHTPUSHPLACE's pushes (Alg. 3 over ADAPTIVEPUSH, Alg. 2), object
    /// poses in the world frame, in order; then lowered at the last push's
    /// end.
    Pushes(Vec<PushPlan>),
    /// The placement's parameters relative to the slot ([`PlaceParams`]:
    /// two push stages and a yaw correction): the gym ids' placement
    /// action. Executed as [`Self::Pushes`] of [`PlaceParams::pushes`], the
    /// tool turned by the yaw correction.
    Params(PlaceParams),
}

impl PlacementPlan {
    /// The planar length of the pushes this plan commands for a placement
    /// of geometry `g` (m): the sum over its push stages of the horizontal
    /// push vector's length (Fig. 9's push displacement); 0 for the straight
    /// lowering.
    pub fn push_distance_m(&self, g: &PlacementGeometry) -> f64 {
        let planar = |plans: &[PushPlan]| plans.iter().map(|p| p.push_m.xy().norm()).sum::<f64>();
        match self {
            Self::Lower => 0.0,
            Self::Pushes(plans) => planar(plans),
            Self::Params(p) => planar(&p.pushes(&g.variant, g.slot_yaw_rad)),
        }
    }
}

/// What [`place`] (and [`drop_over_slot`]) did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PlaceOutcome {
    /// The object was released into the slot. `knocked_off`: it came off
    /// the cup while being lowered or pushed in B_goal (a collision next to
    /// its slot; counted as placed there, Sec. VI-C).
    Placed {
        /// Lost from the cup in B_goal before the release.
        knocked_off: bool,
    },
    /// The object was lost in transit to B_goal (suction is off).
    Lost,
    /// The cell refused the transit over B_goal or the lowering into the
    /// slot before moving: the object is still held where it was.
    Refused,
}

/// Place the held object (held with `tool_from_obj`) by `plan` into the slot
/// of `g`: transit over B_goal, then the plan's pushes or parameters and the
/// lowering to the release pose (the slot plus the placement gap), release,
/// settle, rise to the transit height. The placement components of
/// `residual` shift every placement waypoint.
pub fn place(
    cell: &mut dyn Cell,
    task: &PackingTask,
    g: &PlacementGeometry,
    tool_from_obj: &Pose,
    plan: &PlacementPlan,
    residual: &Residual,
    ex: &ExecParams,
) -> Result<PlaceOutcome, CellError> {
    let m = &ex.motion;
    let transit = task.transit_z_m();
    // the parameters' stages as world-frame pushes, the tool turned by the
    // yaw correction about the vertical (a zero correction turns nothing)
    let (pushes, yaw) = match plan {
        PlacementPlan::Params(p) => (
            Some(p.pushes(&g.variant, g.slot_yaw_rad)),
            p.yaw_correction_rad,
        ),
        _ => (None, 0.0),
    };
    let tool_target = if yaw != 0.0 {
        let turn = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw);
        let obj = g.tool_target * Point3::from(tool_from_obj.translation.vector);
        let r = turn * g.tool_target.rotation;
        Pose::from_parts(
            Translation3::from(obj.coords - r * tool_from_obj.translation.vector),
            r,
        )
    } else {
        g.tool_target
    };
    let mut waypoints = vec![Waypoint::new(g.above_goal, m.transit_speed_mps)];
    match (plan, &pushes) {
        (PlacementPlan::Pushes(plans), _) | (PlacementPlan::Params(_), Some(plans)) => {
            for plan in plans {
                // same tool yaw as for the slot; object centre at the pre-push pose
                let off = tool_target.rotation * tool_from_obj.translation.vector;
                let pre_tool = Pose::from_parts(
                    Translation3::from(plan.pre_push.translation.vector - off),
                    tool_target.rotation,
                );
                let last_z = waypoints
                    .last()
                    .map(|w| w.pose.translation.z)
                    .unwrap_or(transit);
                waypoints.push(Waypoint::new(
                    at_height(&pre_tool, last_z.max(pre_tool.translation.z)),
                    m.approach_speed_mps,
                ));
                waypoints.push(Waypoint::new(pre_tool, m.approach_speed_mps));
                let end = Pose::from_parts(
                    Translation3::from(pre_tool.translation.vector + plan.push_m),
                    pre_tool.rotation,
                );
                waypoints.push(Waypoint::new(end, m.push_speed_mps));
            }
        }
        _ => {
            waypoints.push(Waypoint::new(
                at_height(&tool_target, transit),
                m.transit_speed_mps,
            ));
        }
    }
    // final lowering onto the slot at the last waypoint's xy
    let final_tool = Pose::from_parts(
        Translation3::from(
            waypoints
                .last()
                .map(|w| w.pose.translation.vector)
                .unwrap_or(tool_target.translation.vector)
                .xy()
                .push(tool_target.translation.z + m.place_gap_m),
        ),
        tool_target.rotation,
    );
    let mut rest = waypoints.split_off(1);
    rest.push(Waypoint::new(final_tool, m.approach_speed_mps));
    residual.apply_to_placement(&mut waypoints, g.slot_yaw_rad, transit);
    residual.apply_to_placement(&mut rest, g.slot_yaw_rad, transit);
    // transit to above the goal bin first: losing the object there is a
    // lost transfer; losing it while lowering or pushing in the goal bin
    // means it was knocked off its cup next to its slot (a collision), and
    // it is counted as placed there (Sec. VI-C, V3)
    let out = match cell.move_through(&waypoints) {
        Err(CellError::Unreachable(_)) => return Ok(PlaceOutcome::Refused),
        r => r?,
    };
    if out.lost_object || !cell.vacuum_ok() {
        cell.suction(false)?;
        return Ok(PlaceOutcome::Lost);
    }
    let out = match cell.move_through(&rest) {
        Err(CellError::Unreachable(_)) => return Ok(PlaceOutcome::Refused),
        r => r?,
    };
    let knocked_off = out.lost_object || !cell.vacuum_ok();
    if out.lost_object && !out.reached {
        // The cell stopped where the object came off its cup (next to its
        // slot): with the vacuum off, finish the planned placement from the
        // segment it stopped on, so the cup presses the part down into the
        // slot as the plan meant to put it there.
        cell.suction(false)?;
        let from = waypoints.last().map_or(g.above_goal, |w| w.pose);
        let k = stopped_segment(&from, &rest, &cell.tool_pose());
        match cell.move_through(&rest[k..]) {
            Ok(_) | Err(CellError::Unreachable(_)) => {}
            Err(e) => return Err(e),
        }
    }
    cell.suction(false)?;
    cell.hold(ex.settle_s)?;
    // straight up from where the tool is (a motion that lost its object
    // stopped there, short of its last waypoint)
    let up = at_height(&cell.tool_pose(), transit);
    cell.move_through(&[Waypoint::new(up, m.approach_speed_mps)])?;
    Ok(PlaceOutcome::Placed { knocked_off })
}

/// The index of the waypoint that ends the segment of the polyline `from`,
/// `rest[0]`, `rest[1]`, ... nearest to the tool position `at` (the first
/// on a tie): where a motion through `rest` that stopped at `at` was.
fn stopped_segment(from: &Pose, rest: &[Waypoint], at: &Pose) -> usize {
    let q = at.translation.vector;
    let mut a = from.translation.vector;
    let mut best = (f64::INFINITY, 0);
    for (i, w) in rest.iter().enumerate() {
        let b = w.pose.translation.vector;
        let ab = b - a;
        let t = if ab.norm_squared() > 0.0 {
            ((q - a).dot(&ab) / ab.norm_squared()).clamp(0.0, 1.0)
        } else {
            0.0
        };
        let d = (a + ab * t - q).norm();
        if d < best.0 {
            best = (d, i);
        }
        a = b;
    }
    best.1
}

/// V5's placement: carry the held object over slot `slot_i` at the transit
/// height and drop it from a tool pose raised so that whatever hangs below
/// the cup clears the slot, with no orientation adjustment (the tool keeps
/// its yaw).
pub fn drop_over_slot(
    cell: &mut dyn Cell,
    task: &PackingTask,
    slot_i: usize,
    ex: &ExecParams,
) -> Result<PlaceOutcome, CellError> {
    let m = &ex.motion;
    let slot = &task.target.slots[slot_i];
    let transit = task.transit_z_m();
    let top = slot.pose.translation.z + vertical_extent_m(&slot.pose, &slot.size_m) / 2.0;
    let drop_z = top + task.size_m.max() + 0.01;
    let cur = cell.tool_pose();
    let above = tool_at(
        &Point3::new(slot.pose.translation.x, slot.pose.translation.y, transit),
        yaw_of(&cur),
    );
    let drop = at_height(&above, drop_z);
    let out = match cell.move_through(&[
        Waypoint::new(at_height(&cur, transit), m.transit_speed_mps),
        Waypoint::new(above, m.transit_speed_mps),
    ]) {
        Err(CellError::Unreachable(_)) => return Ok(PlaceOutcome::Refused),
        r => r?,
    };
    if out.lost_object || !cell.vacuum_ok() {
        cell.suction(false)?;
        return Ok(PlaceOutcome::Lost);
    }
    let out = match cell.move_through(&[Waypoint::new(drop, m.approach_speed_mps)]) {
        Err(CellError::Unreachable(_)) => return Ok(PlaceOutcome::Refused),
        r => r?,
    };
    let knocked_off = out.lost_object || !cell.vacuum_ok();
    if out.lost_object && !out.reached {
        // stopped where the object came off: finish the descent, vacuum off
        cell.suction(false)?;
        match cell.move_through(&[Waypoint::new(drop, m.approach_speed_mps)]) {
            Ok(_) | Err(CellError::Unreachable(_)) => {}
            Err(e) => return Err(e),
        }
    }
    cell.suction(false)?;
    cell.hold(ex.settle_s)?;
    cell.move_through(&[Waypoint::new(above, m.approach_speed_mps)])?;
    Ok(PlaceOutcome::Placed { knocked_off })
}

/// What [`correct`] did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CorrectionOutcome {
    /// The correction ran and the objects were given time to settle.
    Done,
    /// One of its motions was refused before it moved (suction released if
    /// it was on).
    Refused,
}

/// One FINECORRECTION action (Alg. 4) per the correction module's contract:
/// over the start at the transit height, down to it, (suction on,) the
/// planar motion with the yaw turn, (suction off,) up again, settle. A tilt
/// is a side push with suction off (lines 5-9); a pull is a suction drag
/// with a yaw turn (lines 10-13). `shift_xy_m` (a residual) moves start and
/// end.
pub fn correct(
    cell: &mut dyn Cell,
    task: &PackingTask,
    action: &CorrectionAction,
    shift_xy_m: [f64; 2],
    ex: &ExecParams,
) -> Result<CorrectionOutcome, CellError> {
    let m = &ex.motion;
    let transit = task.transit_z_m();
    let mut start = tool_at(
        &Point3::from(action.start.translation.vector),
        yaw_of(&action.start),
    );
    if shift_xy_m != [0.0; 2] {
        start.translation.vector += Vector3::new(shift_xy_m[0], shift_xy_m[1], 0.0);
    }
    let end_rot =
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw_of(&start) + action.yaw_rad);
    let end = Pose::from_parts(
        Translation3::from(start.translation.vector + action.push_m),
        end_rot,
    );
    let run = |cell: &mut dyn Cell| -> Result<(), CellError> {
        cell.move_through(&[
            Waypoint::new(at_height(&start, transit), m.transit_speed_mps),
            Waypoint::new(start, m.approach_speed_mps),
        ])?;
        if action.suction {
            cell.suction(true)?;
        }
        let len = action.push_m.norm();
        let shift = action.overshoot_m > 0.0 && len > 1e-9;
        let turn = action.yaw_overshoot_rad > 0.0 && action.yaw_rad != 0.0;
        if action.suction && (shift || turn) {
            // drag (and turn) past the end and back: the compliant cup's
            // spring lags the tool while static friction holds the object,
            // and relaxes on the way back
            // ([`crate::correction::CorrectionParams::pull_overshoot_m`],
            // [`crate::correction::CorrectionParams::pull_yaw_overshoot_fraction`])
            let mut past = end;
            if shift {
                past.translation.vector += action.push_m / len * action.overshoot_m;
            }
            if turn {
                let extra = action.yaw_overshoot_rad.copysign(action.yaw_rad);
                past.rotation =
                    UnitQuaternion::from_axis_angle(&Vector3::z_axis(), extra) * end.rotation;
            }
            cell.move_through(&[
                Waypoint::new(past, m.push_speed_mps),
                Waypoint::new(end, m.push_speed_mps),
            ])?;
        } else {
            cell.move_through(&[Waypoint::new(end, m.push_speed_mps)])?;
        }
        if action.suction {
            cell.suction(false)?;
        }
        cell.move_through(&[Waypoint::new(
            at_height(&end, transit),
            m.approach_speed_mps,
        )])?;
        Ok(())
    };
    match run(cell) {
        Ok(()) => {}
        Err(CellError::Unreachable(_)) => {
            if action.suction {
                cell.suction(false)?;
            }
            return Ok(CorrectionOutcome::Refused);
        }
        Err(e) => return Err(e),
    }
    cell.hold(ex.settle_s)?;
    Ok(CorrectionOutcome::Done)
}
