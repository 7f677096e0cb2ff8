//! The motion planner of [`HardwareCell`](super::HardwareCell): a whole
//! `move_through` planned before any of it is commanded, with no device I/O.
//!
//! **Inputs.** The joints the motion starts from (the robot's commanded
//! joints), the waypoints (world frame, each with its tool speed), the
//! cell's [`HardwareCellOptions`] (robot base pose, the half-turned twin,
//! the height a held part may be swung round at, the joint-space fallback)
//! and whether a part is held; from the adapter's controller its
//! configuration (kinematic model, Cartesian interpolation and its margins,
//! planning limits, safety envelope, Cartesian speed cap) and the robot's
//! command period, copied through [`RobotLink::read_adapter`] once per
//! segment (`Controller::planning_copy`): on a [`super::link::RealtimeLink`]
//! the FRI thread's lock is held for the copy only, never while planning
//! (the realtime rehearsal measured replies a period late when it was held
//! for a planning attempt).
//!
//! **Outputs.** One [`Segment`] per waypoint: the target actually planned
//! (base frame; maybe the half-turned twin), the joint setpoints sampled at
//! the command period, and the speed it was planned at (the waypoint's,
//! capped at the adapter's). Each segment starts at the joints the previous
//! one ends at; the first at the given start. Per segment the planner tries,
//! in order: the straight Cartesian line (IK at the planner's steps,
//! [`crate::trajectory::cartesian_path`]) to the target and, where allowed,
//! to its half-turned twin (the twin needing less wrist turn first; with a
//! part held only where both ends are high enough to swing it); the same on
//! an arc around the base ([`base_arc`]); the straight line in joint space,
//! kept only where the tool (FK at 64 points) stays near the segment, above
//! its lower end and inside the envelope's workspace box.
//!
//! **Guarantees.** Every segment returned stays inside the joint limits and
//! passes the safety envelope sample by sample, streamed from rest at its
//! start ([`crate::lifecycle::Controller::check_plan`]). Where a waypoint
//! has no such plan the whole motion is refused with
//! [`HwError::Unreachable`] and the index of that waypoint; the planner
//! holds the link by shared reference and never commands, cycles or writes
//! anything, so nothing has moved then. The same inputs give the same plan.
//!
//! [`Planner::can_reach`] runs the planner's first stage only (IK of the
//! first pose nearest to the commanded joints, then the Cartesian path
//! through the rest; no twin, arc or joint-space fallback, no envelope
//! check): what [`tightpack_cell::Cell::can_reach`] answers.

use super::link::RobotLink;
use super::HardwareCellOptions;
use crate::error::{HwError, HwResult};
use crate::lifecycle::{Controller, PlannedMotion};
use crate::Joints;
use tightpack_cell::Waypoint;
use tightpack_env::geom::Pose;

/// Largest distance of the tool from the straight segment on a joint-space
/// fallback motion (m).
const JOINT_FALLBACK_MAX_DEVIATION_M: f64 = 0.03;

/// Largest deviation of the tool orientation from the interpolated one on a
/// joint-space fallback motion (rad, 3°).
const JOINT_FALLBACK_MAX_TURN_RAD: f64 = 0.052;

/// Why a segment has no plan.
#[derive(Debug, Clone, PartialEq)]
pub enum PlanError {
    /// The adapter has no controller (it is not configured).
    NotConfigured,
    /// [`HwError::Unreachable`] when no way to the target stays inside the
    /// joint limits and the envelope; another error when planning could not
    /// run (no command period from the robot yet, a speed out of range).
    Failed(HwError),
}

/// One planned segment of a motion.
#[derive(Debug, Clone, PartialEq)]
pub struct Segment {
    /// The target actually planned (base frame; maybe the half-turned twin).
    pub target_b: Pose,
    /// The joint setpoints, from the segment's start joints.
    pub plan: PlannedMotion,
    /// The tool speed planned with (m/s): the waypoint's, capped at the
    /// adapter's Cartesian speed.
    pub speed_mps: f64,
}

/// The planner over a link's adapter (see the module docs).
pub struct Planner<'a, L: RobotLink> {
    link: &'a L,
    opts: &'a HardwareCellOptions,
    base_from_world: Pose,
    holding: bool,
}

impl<'a, L: RobotLink> Planner<'a, L> {
    /// A planner reading `link`'s adapter, with the cell's options; `holding`:
    /// whether a part is held (the vacuum reads ok).
    pub fn new(link: &'a L, opts: &'a HardwareCellOptions, holding: bool) -> Self {
        Planner {
            link,
            opts,
            base_from_world: opts.world_from_base.inverse(),
            holding,
        }
    }

    /// A planning copy of the adapter's controller
    /// ([`crate::lifecycle::Controller::planning_copy`]): the link's lock
    /// is held for the copy only, never while planning.
    fn controller(&self) -> HwResult<Controller> {
        self.link
            .read_adapter(|a| a.controller().map(|c| c.planning_copy()))
    }

    /// Plan a whole motion from the joints `q0`: each segment from the
    /// joints the previous one ends at. On failure, the index (0-based) of
    /// the waypoint whose segment has no plan, and why.
    pub fn plan_motion(
        &self,
        q0: &Joints,
        waypoints: &[Waypoint],
    ) -> Result<Vec<Segment>, (usize, PlanError)> {
        let mut q = *q0;
        let mut out = Vec::with_capacity(waypoints.len());
        for (i, w) in waypoints.iter().enumerate() {
            let target_b = self.base_from_world * w.pose;
            let seg = self
                .plan_segment(&q, &target_b, w.speed_mps)
                .map_err(|e| (i, e))?;
            q = seg.plan.end();
            out.push(seg);
        }
        Ok(out)
    }

    /// Plan one segment from the joints `q0`, or its half-turned twin when
    /// allowed and needed, by a straight line, an arc around the base or
    /// the joint-space fallback; the plan must pass the envelope.
    pub fn plan_segment(
        &self,
        q0: &Joints,
        target_b: &Pose,
        speed_mps: f64,
    ) -> Result<Segment, PlanError> {
        let Ok(ctl) = self.controller() else {
            return Err(PlanError::NotConfigured);
        };
        let (cap, model) = (
            ctl.config().cartesian_speed_mps,
            ctl.config().envelope.model,
        );
        let v = speed_mps.min(cap);
        let tool0 = model.fk_tool(q0);
        let half = |p: &Pose| {
            let up = self.base_from_world.rotation * nalgebra::Vector3::z_axis();
            Pose::from_parts(
                p.translation,
                nalgebra::UnitQuaternion::from_axis_angle(&up, std::f64::consts::PI) * p.rotation,
            )
        };
        let mut order = vec![*target_b];
        if self.opts.half_turn_yaw {
            // The twin needing less wrist turn goes first. A held part is
            // swung round by the extra half turn only clear of the bins (it
            // may hit a wall); the empty round cup is the same after one.
            let other = half(target_b);
            let turn = |t: &Pose| tool0.rotation.angle_to(&t.rotation);
            let high =
                |p: &Pose| (self.opts.world_from_base * p).translation.z >= self.opts.swing_min_z_m;
            let closer = turn(&other) + 1e-9 < turn(target_b);
            let clear = !self.holding || (high(&tool0) && high(target_b));
            if closer {
                order.insert(0, other);
                if !clear {
                    // a held part is not swung round at all here
                    order.truncate(1);
                }
            } else if clear {
                order.push(other);
            }
        }
        let mut first_err = None;
        // straight lines first, then arcs around the base (a straight line
        // between the bins passes inside the inner radius of the annulus)
        for arc in [false, true] {
            for t in &order {
                let wps = if arc {
                    match base_arc(&tool0, t) {
                        Some(w) => w,
                        None => continue,
                    }
                } else {
                    vec![*t]
                };
                let r = checked_cartesian(&ctl, q0, &wps, v);
                match r {
                    Ok(plan) => {
                        return Ok(Segment {
                            target_b: *t,
                            plan,
                            speed_mps: v,
                        })
                    }
                    Err(e @ HwError::Unreachable(_)) => {
                        first_err.get_or_insert(e);
                    }
                    Err(e) => return Err(PlanError::Failed(e)),
                }
            }
        }
        if let Some(dip) = self.opts.joint_fallback_max_dip_m {
            for t in &order {
                match self.joint_line(&ctl, q0, t, v, dip) {
                    Some(Ok(plan)) => {
                        return Ok(Segment {
                            target_b: *t,
                            plan,
                            speed_mps: v,
                        })
                    }
                    Some(Err(e @ HwError::Unreachable(_))) => {
                        first_err.get_or_insert(e);
                    }
                    Some(Err(e)) => return Err(PlanError::Failed(e)),
                    None => {}
                }
            }
        }
        Err(PlanError::Failed(
            first_err.unwrap_or_else(|| HwError::Unreachable("no plan".into())),
        ))
    }

    /// The joint-space fallback from `q0`: `None` when there is no IK
    /// solution for `target_b` or the joint line would dip or leave the
    /// workspace box.
    fn joint_line(
        &self,
        c: &Controller,
        q0: &Joints,
        target_b: &Pose,
        v: f64,
        max_dip_m: f64,
    ) -> Option<Result<PlannedMotion, HwError>> {
        let q0 = *q0;
        let cfg = c.config();
        let (model, env, margin) = (cfg.envelope.model, cfg.envelope, cfg.cartesian.margin_rad);
        let sol = model
            .ik_nearest(target_b, &q0, model.arm_angle(&q0), margin)
            .ok()?;
        let p0 = model.fk_tool(&q0).translation.vector;
        let p1 = target_b.translation.vector;
        let low = p0.z.min(p1.z) - max_dip_m;
        let seg = p1 - p0;
        let r0 = model.fk_tool(&q0).rotation;
        for k in 0..=64 {
            let f = k as f64 / 64.0;
            let q: Joints = std::array::from_fn(|i| q0[i] + f * (sol.q[i] - q0[i]));
            let pose = model.fk_tool(&q);
            let p = pose.translation.vector;
            // the tool keeps to the interpolated orientation (a held part
            // is not tilted or swung)
            let r = r0
                .try_slerp(&target_b.rotation, f, 1e-9)
                .unwrap_or(target_b.rotation);
            if pose.rotation.angle_to(&r) > JOINT_FALLBACK_MAX_TURN_RAD {
                return None;
            }
            // distance from the straight segment
            let u = if seg.norm() > 1e-9 {
                ((p - p0).dot(&seg) / seg.norm_squared()).clamp(0.0, 1.0)
            } else {
                0.0
            };
            let off = (p - (p0 + seg * u)).norm();
            if p.z < low
                || off > JOINT_FALLBACK_MAX_DEVIATION_M
                || (0..3).any(|i| p[i] < env.workspace_min_m[i] || p[i] > env.workspace_max_m[i])
            {
                return None;
            }
        }
        Some(
            c.plan_joint_line_from(&q0, &sol.q, v)
                .and_then(|plan| match c.check_plan(&plan)? {
                    Ok(()) => Ok(plan),
                    Err(viol) => Err(HwError::Unreachable(format!(
                        "the joint-space fallback leaves the safety envelope: {viol}"
                    ))),
                }),
        )
    }

    /// The first pose (world) by IK nearest to the robot's commanded
    /// joints, then the Cartesian path through the rest (the planner's
    /// interpolation, arm angle and margins; no fallbacks): `false` when
    /// either leaves the joint limits or jumps, or there is no robot state.
    /// `true` for no poses.
    pub fn can_reach(&self, poses: &[Pose]) -> bool {
        let Some((first, rest)) = poses.split_first() else {
            return true;
        };
        let b = |p: &Pose| self.base_from_world * p;
        let Ok(c) = self.controller() else {
            return false;
        };
        let Some(q0) = c.commanded() else {
            return false;
        };
        let cfg = c.config();
        let model = cfg.envelope.model;
        let Ok(sol) = model.ik_nearest(
            &b(first),
            &q0,
            model.arm_angle(&q0),
            cfg.cartesian.margin_rad,
        ) else {
            return false;
        };
        let rest: Vec<Pose> = rest.iter().map(b).collect();
        crate::trajectory::cartesian_path(&model, &sol.q, &rest, &cfg.cartesian).is_ok()
    }
}

/// The Cartesian path from `q0` through `wps` at `v`, refused
/// ([`HwError::Unreachable`]) where it leaves the safety envelope.
fn checked_cartesian(
    ctl: &Controller,
    q0: &Joints,
    wps: &[Pose],
    v: f64,
) -> HwResult<PlannedMotion> {
    let plan = ctl.plan_cartesian_from(q0, wps, v)?;
    match ctl.check_plan(&plan)? {
        Ok(()) => Ok(plan),
        Err(viol) => Err(HwError::Unreachable(format!(
            "the planned path leaves the safety envelope: {viol}"
        ))),
    }
}

/// Intermediate tool poses (base frame) from `a` to `b` on a cylindrical
/// arc around the base z axis: radius, azimuth, height and the tool yaw
/// relative to the azimuth change linearly (2 cm or 0.02 rad apart). `None`
/// when an end is within 5 cm of the axis.
pub fn base_arc(a: &Pose, b: &Pose) -> Option<Vec<Pose>> {
    use crate::kinematics::wrap_angle;
    use nalgebra::{Translation3, UnitQuaternion, Vector3};
    let (pa, pb) = (a.translation.vector, b.translation.vector);
    let (ra, rb) = (pa.xy().norm(), pb.xy().norm());
    if ra < 0.05 || rb < 0.05 {
        return None;
    }
    let (aa, ab) = (pa.y.atan2(pa.x), pb.y.atan2(pb.x));
    let daz = wrap_angle(ab - aa);
    // the rotation left after removing the azimuth turn, interpolated
    let za = Vector3::z_axis();
    let rel_a = UnitQuaternion::from_axis_angle(&za, -aa) * a.rotation;
    let rel_b = UnitQuaternion::from_axis_angle(&za, -ab) * b.rotation;
    let len = (daz.abs() * ra.max(rb))
        .max((rb - ra).abs())
        .max((pb.z - pa.z).abs());
    let n = ((len / 0.02).max(rel_a.angle_to(&rel_b) / 0.02).ceil() as usize).clamp(1, 10_000);
    let mut out = Vec::with_capacity(n);
    for k in 1..=n {
        let f = k as f64 / n as f64;
        let (r, az, z) = (ra + f * (rb - ra), aa + f * daz, pa.z + f * (pb.z - pa.z));
        let rel = rel_a.try_slerp(&rel_b, f, 1e-12).unwrap_or(rel_b);
        out.push(Pose::from_parts(
            Translation3::new(r * az.cos(), r * az.sin(), z),
            UnitQuaternion::from_axis_angle(&za, az) * rel,
        ));
    }
    if let Some(l) = out.last_mut() {
        *l = *b;
    }
    Some(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::emulated::{emulated_cell, EmulatedCell, EmulationOptions};
    use crate::lifecycle::AdapterConfig;
    use tightpack_cell::Cell;
    use tightpack_env::config::CellConfig;
    use tightpack_env::geom::pose_xyz_rpy;
    use tightpack_env::scenario::{build_scenario, ScenarioConfig};

    fn cell() -> EmulatedCell {
        let sc = build_scenario(&CellConfig::default(), &ScenarioConfig::default(), 3).unwrap();
        let opts = HardwareCellOptions::default();
        emulated_cell(
            sc.world,
            AdapterConfig::default(),
            opts,
            &EmulationOptions::default(),
        )
        .unwrap()
        .0
    }

    /// The commanded joints and how many motions the controller was given.
    fn state(cell: &EmulatedCell) -> (Joints, usize) {
        cell.link().read_adapter(|a| {
            let c = a.controller().unwrap();
            (c.commanded().unwrap(), c.planned().len())
        })
    }

    #[test]
    fn a_reachable_motion_plans_segment_by_segment() {
        let cell = cell();
        let (q0, planned0) = state(&cell);
        let ticks0 = cell.elapsed_ticks();
        let opts = HardwareCellOptions::default();
        let planner = Planner::new(cell.link(), &opts, false);
        let a = pose_xyz_rpy([0.5, 0.2, 0.25], [0.0; 3]);
        let b = pose_xyz_rpy([0.5, -0.1, 0.3], [0.0, 0.0, 0.4]);
        let segs = planner
            .plan_motion(&q0, &[Waypoint::new(a, 0.2), Waypoint::new(b, 0.1)])
            .unwrap();
        assert_eq!(segs.len(), 2);
        assert_eq!(segs[0].plan.start, q0);
        assert_eq!(segs[1].plan.start, segs[0].plan.end());
        let model = AdapterConfig::default().envelope.model;
        for (s, t) in segs.iter().zip([a, b]) {
            // the base is at the world origin: the planned target is the
            // waypoint (or its half-turned twin), and the plan ends on it
            let (dp, _) = crate::kinematics::pose_error(&model.fk_tool(&s.plan.end()), &s.target_b);
            assert!(dp < 1e-6, "{dp} m");
            assert!((s.target_b.translation.vector - t.translation.vector).norm() < 1e-12);
            assert!(!s.plan.samples.is_empty() && s.plan.duration_s > 0.0);
        }
        assert!(segs[1].speed_mps <= 0.1);
        assert!(planner.can_reach(&[a, b]));
        // planning commanded nothing and took no robot cycle
        assert_eq!(state(&cell), (q0, planned0));
        assert_eq!(cell.elapsed_ticks(), ticks0);
    }

    #[test]
    fn an_out_of_reach_waypoint_is_refused_before_anything_moves() {
        let cell = cell();
        let (q0, planned0) = state(&cell);
        let opts = HardwareCellOptions::default();
        let planner = Planner::new(cell.link(), &opts, false);
        let near = pose_xyz_rpy([0.5, 0.2, 0.25], [0.0; 3]);
        let far = pose_xyz_rpy([1.3, 0.0, 0.25], [0.0; 3]); // beyond the arm
        let r = planner.plan_motion(&q0, &[Waypoint::new(near, 0.2), Waypoint::new(far, 0.2)]);
        match r {
            Err((1, PlanError::Failed(HwError::Unreachable(_)))) => {}
            other => panic!("{other:?}"),
        }
        assert!(!planner.can_reach(&[near, far]));
        assert!(planner.can_reach(&[]));
        assert_eq!(state(&cell), (q0, planned0), "nothing was commanded");
    }
}
