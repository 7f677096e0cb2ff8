//! Point-cloud driven adaptive pushing (Sec. IV-C): ADAPTIVEPUSH (Alg. 2) and
//! TIGHTPUSHPLACE (Alg. 3).
//!
//! All poses here are poses of the *object* (its centre, world frame), not of
//! the tool: the caller maps them through its grasp offset. A plan is executed
//! as: bring the held object above [`PushPlan::pre_push`], lower it to that
//! pose (collision-free by construction), slide it by [`PushPlan::push_m`]
//! (planar) so that it ends at the raised target, release.
//!
//! ## Collision model
//! The planner only sees the point cloud `X` of the target bin (snapshot taken
//! before the held object enters the view). From a camera above the bin,
//! whatever lies under a visible point is occluded, so a point is treated as
//! the top of a solid column down to the floor: it collides with the (expanded,
//! raised) object box `B_box` when its planar projection lies inside the box's
//! footprint and it is higher than the box bottom (plus
//! [`PushParams::floor_margin_m`] when `h` is below that margin, so the floor
//! under a box lowered right onto it never counts). Points of the tool
//! ([`MASK_TOOL`]) never count. This makes floor points, and the points of the
//! layer below, non-colliding, and neighbours that lean above the box top
//! still colliding.
//!
//! ## Walls in TIGHTPUSHPLACE
//! Alg. 3 first plans at the target raised by the container height `H` with
//! `h = 0`, "clear of the surrounding objects, but still alongside the
//! container wall". Here `H` is the height that clears the placed objects
//! near the slot, from the cloud (the highest non-wall point within reach of
//! the expanded box, plus [`PushParams::high_clearance_m`]), capped at the
//! container height. (At the full container height the box would hang level
//! with the rim: with walls that have a flat rim, an object that noise puts
//! a few mm over a wall then lands on the rim when lowered and is knocked off
//! the cup, measured once per V1 episode before this change.) Alongside the
//! walls, the only points that can meet the box are those of the walls. Wall points
//! (mask [`MASK_BIN`], or points in a column whose top reaches the rim, see
//! [`classify_wall_points`]) are rigid obstacles there from
//! [`PushParams::wall_rim_tolerance_m`] below the box bottom upwards (the rim
//! is level with or above the box bottom): the expanded box is pushed off the walls towards the bin centre and the
//! returned push vector points *into* the walls, which is the first push of
//! Alg. 3 (the compliant walls yield where the object meets them). The second
//! plan, at the target with `h`, treats the walls as compliant: a wall point
//! above the box bottom blocks only if it lies deeper than [`PushParams::wall_yield_m`] inside the
//! object's true (unexpanded) footprint, so the pre-push pose may lean into a
//! wall by up to that much to stay clear of neighbours.

use crate::geometry::pose_is_finite;
use nalgebra::{Point3, Translation3, Vector2, Vector3};
use rustc_hash::{FxHashMap as HashMap, FxHashSet as HashSet};
use tightpack_env::geom::{MASK_BIN, MASK_TOOL};
use tightpack_env::{PointCloud, Pose, TpError};

/// Parameters of ADAPTIVEPUSH (Alg. 2). Defaults follow the paper: expansion
/// `eps = 1.25 x` the low noise level (1 cm), `h = 0.25 x` the soap bar's
/// height (Fig. 9), 5 mm steps (Sec. IV-C).
#[derive(Debug, Clone, PartialEq)]
pub struct PushParams {
    /// Planar expansion `eps` of the object's footprint on every side (m).
    pub expansion_m: f64,
    /// Raise `h` of the pre-push pose above the target (m).
    pub raise_m: f64,
    /// Length of one displacement step `u` (m). Paper: 5 mm.
    pub step_m: f64,
    /// Iteration budget of the while loop (MaxIters), counted over all
    /// expansion levels.
    pub max_iters: usize,
    /// Local-minimum check: if the total penetration has not decreased by
    /// [`Self::min_progress_fraction`] of its best value for this many
    /// consecutive steps, `eps` is shrunk.
    pub stall_iters: usize,
    /// What counts as progress for the local-minimum check: a step whose
    /// total penetration is below `(1 - min_progress_fraction)` times the
    /// best so far (in `[0, 1)`). Default 0.02. At 0 any decrease counts;
    /// then a box wedged between two obstacles can creep by a fraction of a
    /// millimetre per step, each step a hair better than the last, and spend
    /// the whole iteration budget at the first expansion level (measured at
    /// the noise level high: the middle slot along a wall failed that way in
    /// most 9-bar bins).
    pub min_progress_fraction: f64,
    /// Factor applied to `eps` at a local minimum (0 < f < 1).
    pub shrink_factor: f64,
    /// Smallest expansion the local-minimum check may shrink to (m). Below
    /// 0.5 mm the expansion snaps to this value.
    pub min_expansion_m: f64,
    /// Largest planar distance of the pre-push pose from the target (m); a
    /// step beyond it counts as no progress.
    pub max_offset_m: f64,
    /// Points lower than `box bottom + floor_margin_m` never collide when the
    /// raise is below this margin (sensor noise on the floor, m).
    pub floor_margin_m: f64,
    /// Points higher than `box top + this` are ignored (m); infinite by
    /// default (take the snapshot without the held object in view).
    pub max_height_above_box_m: f64,
    /// How far a compliant wall may be pressed into the object's footprint in
    /// the second step of TIGHTPUSHPLACE (m).
    pub wall_yield_m: f64,
    /// A point column whose top is within this of the rim is a wall column
    /// ([`classify_wall_points`], m).
    pub wall_rim_tolerance_m: f64,
    /// TIGHTPUSHPLACE's first plan hangs the box this far above the highest
    /// placed object near the slot (m, capped at the container height).
    /// Default 0.01.
    pub high_clearance_m: f64,
}

impl Default for PushParams {
    fn default() -> Self {
        Self {
            expansion_m: 1.25 * 0.01,
            raise_m: 0.25 * 0.036,
            step_m: 0.005,
            max_iters: 120,
            stall_iters: 4,
            min_progress_fraction: 0.02,
            shrink_factor: 0.5,
            min_expansion_m: 0.0,
            max_offset_m: 0.08,
            floor_margin_m: 0.003,
            max_height_above_box_m: f64::INFINITY,
            wall_yield_m: 0.006,
            wall_rim_tolerance_m: 0.01,
            high_clearance_m: 0.01,
        }
    }
}

impl PushParams {
    /// The paper's setting for an object of vertical extent `height_m` under
    /// a translation noise bound `noise_m`: `eps = 1.25 noise`, `h = 0.25
    /// height` (Sec. VI-E, Fig. 9); other fields default.
    pub fn paper(height_m: f64, noise_m: f64) -> Self {
        Self {
            expansion_m: 1.25 * noise_m,
            raise_m: 0.25 * height_m,
            ..Self::default()
        }
    }

    fn validate(&self) -> Result<(), PushFailure> {
        let checks: [(&str, f64, bool); 11] = [
            (
                "min_progress_fraction",
                self.min_progress_fraction,
                (0.0..1.0).contains(&self.min_progress_fraction),
            ),
            ("expansion_m", self.expansion_m, self.expansion_m >= 0.0),
            ("raise_m", self.raise_m, self.raise_m >= 0.0),
            ("step_m", self.step_m, self.step_m > 0.0),
            (
                "shrink_factor",
                self.shrink_factor,
                self.shrink_factor > 0.0 && self.shrink_factor < 1.0,
            ),
            (
                "min_expansion_m",
                self.min_expansion_m,
                self.min_expansion_m >= 0.0,
            ),
            ("max_offset_m", self.max_offset_m, self.max_offset_m > 0.0),
            (
                "floor_margin_m",
                self.floor_margin_m,
                self.floor_margin_m >= 0.0,
            ),
            ("wall_yield_m", self.wall_yield_m, self.wall_yield_m >= 0.0),
            (
                "wall_rim_tolerance_m",
                self.wall_rim_tolerance_m,
                self.wall_rim_tolerance_m >= 0.0,
            ),
            (
                "max_height_above_box_m",
                self.max_height_above_box_m,
                self.max_height_above_box_m >= 0.0,
            ),
        ];
        for (name, v, ok) in checks {
            let finite = v.is_finite() || (name == "max_height_above_box_m" && v == f64::INFINITY);
            if !finite || !ok {
                return Err(PushFailure::InvalidInput(format!(
                    "PushParams::{name} = {v} is out of range"
                )));
            }
        }
        if self.max_iters == 0 || self.stall_iters == 0 {
            return Err(PushFailure::InvalidInput(
                "PushParams::max_iters and stall_iters must be >= 1".into(),
            ));
        }
        Ok(())
    }
}

/// One push-to-place primitive: lower the object to `pre_push`, then slide it
/// by `push_m`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PushPlan {
    /// Collision-free pose of the object to lower to (world frame).
    pub pre_push: Pose,
    /// Planar push `d = RAISE(target, h) - p_pre` (m, z = 0).
    pub push_m: Vector3<f64>,
    /// The pose the push ends at: the target raised by `h`.
    pub end: Pose,
    /// Expansion actually used (smaller than requested after a local
    /// minimum, m).
    pub expansion_m: f64,
    /// Loop iterations spent (collision checks).
    pub iterations: usize,
}

/// Why ADAPTIVEPUSH found no collision-free pre-push pose.
#[derive(Debug, Clone, PartialEq)]
pub enum PushFailure {
    /// A pose, size or parameter is not finite or out of range, or the target
    /// does not rest flat.
    InvalidInput(String),
    /// The iteration budget ran out with points still in the box.
    MaxIters {
        /// Iterations spent.
        iterations: usize,
        /// Points inside the box at the last check.
        colliding_points: usize,
        /// Expansion at the last check (m).
        expansion_m: f64,
    },
    /// No progress at the smallest allowed expansion: the free space around
    /// the target is smaller than the object.
    LocalMinimum {
        /// Iterations spent.
        iterations: usize,
        /// Points inside the box at the last check.
        colliding_points: usize,
    },
}

impl std::fmt::Display for PushFailure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            PushFailure::InvalidInput(s) => write!(f, "adaptive push: invalid input: {s}"),
            PushFailure::MaxIters {
                iterations,
                colliding_points,
                expansion_m,
            } => write!(
                f,
                "adaptive push: {colliding_points} points still collide after {iterations} \
                 iterations (expansion {expansion_m} m)"
            ),
            PushFailure::LocalMinimum {
                iterations,
                colliding_points,
            } => write!(
                f,
                "adaptive push: local minimum at the smallest expansion after {iterations} \
                 iterations ({colliding_points} points collide)"
            ),
        }
    }
}

impl std::error::Error for PushFailure {}

impl PushFailure {
    /// A short stable name for failure counting (`eval`'s `failures`).
    pub fn reason(&self) -> &'static str {
        match self {
            PushFailure::InvalidInput(_) => "push_invalid_input",
            PushFailure::MaxIters { .. } => "push_max_iters",
            PushFailure::LocalMinimum { .. } => "push_local_minimum",
        }
    }
}

impl From<PushFailure> for TpError {
    fn from(f: PushFailure) -> Self {
        match f {
            PushFailure::InvalidInput(s) => TpError::Command(s),
            other => TpError::Scenario(other.to_string()),
        }
    }
}

/// The planar footprint of an upright cuboid: yaw of its first horizontal
/// axis, half extents along its two horizontal axes, vertical extent.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Footprint {
    /// Yaw of the footprint's first axis (rad).
    pub yaw_rad: f64,
    /// Half extents along the footprint's axes (m).
    pub half_m: [f64; 2],
    /// Vertical extent of the object (m).
    pub height_m: f64,
}

/// Maximum tilt of a target from upright for which its footprint is defined.
const MAX_TARGET_TILT_RAD: f64 = 0.2;

/// The footprint of an object of full extents `size_m` (object frame) at
/// `pose`: the object axis closest to the world vertical is the height, the
/// other two span the footprint. Fails if `pose` or `size_m` is not finite,
/// a size is not positive, or the object is tilted more than 0.2 rad.
pub fn footprint(pose: &Pose, size_m: &Vector3<f64>) -> Result<Footprint, PushFailure> {
    if !pose_is_finite(pose) {
        return Err(PushFailure::InvalidInput(
            "target pose is not finite".into(),
        ));
    }
    if !size_m.iter().all(|s| s.is_finite() && *s > 0.0) {
        return Err(PushFailure::InvalidInput(format!(
            "object size {size_m:?} must be finite and positive"
        )));
    }
    let r = pose.rotation.to_rotation_matrix();
    let m = r.matrix();
    let mut k = 0;
    for i in 1..3 {
        if m[(2, i)].abs() > m[(2, k)].abs() {
            k = i;
        }
    }
    if m[(2, k)].abs() < MAX_TARGET_TILT_RAD.cos() {
        return Err(PushFailure::InvalidInput(format!(
            "target is tilted {:.3} rad from upright",
            m[(2, k)].abs().min(1.0).acos()
        )));
    }
    let (i, j) = match k {
        0 => (1, 2),
        1 => (0, 2),
        _ => (0, 1),
    };
    let yaw = m[(1, i)].atan2(m[(0, i)]);
    Ok(Footprint {
        yaw_rad: yaw,
        half_m: [size_m[i] / 2.0, size_m[j] / 2.0],
        height_m: size_m[k],
    })
}

/// How wall points are treated by one ADAPTIVEPUSH call.
#[derive(Debug, Clone, Copy, PartialEq)]
enum WallMode {
    /// No wall classification: every point follows the column rule.
    Plain,
    /// Wall points are rigid obstacles (expanded footprint) from the rim
    /// tolerance below the box bottom upwards.
    Rigid,
    /// Wall points above the box bottom block only deeper than `yield_m`
    /// inside the unexpanded footprint.
    Compliant { yield_m: f64 },
}

/// A candidate point, planar, relative to the target centre.
#[derive(Debug, Clone, Copy)]
struct Cand {
    xy: Vector2<f64>,
    wall: bool,
}

/// Result of one collision check.
struct Check {
    count: usize,
    cost: f64,
    push: Vector2<f64>,
    /// The minimum-translation vectors, to size the step.
    exits: Vec<Vector2<f64>>,
}

struct Planner<'a> {
    cands: &'a [Cand],
    cos: f64,
    sin: f64,
    half: [f64; 2],
    mode: WallMode,
}

impl Planner<'_> {
    /// Points inside the box centred at `offset` (planar, relative to the
    /// target) expanded by `eps`, and the summed minimum-translation vectors
    /// that push the box off them (GENERATEPUSHVECTOR's input).
    fn check(&self, offset: &Vector2<f64>, eps: f64) -> Check {
        let mut out = Check {
            count: 0,
            cost: 0.0,
            push: Vector2::zeros(),
            exits: Vec::new(),
        };
        for c in self.cands {
            let d = c.xy - offset;
            // Into the footprint frame.
            let lx = self.cos * d.x + self.sin * d.y;
            let ly = -self.sin * d.x + self.cos * d.y;
            let (ax, ay) = if c.wall {
                match self.mode {
                    WallMode::Compliant { yield_m } => {
                        (self.half[0] - yield_m, self.half[1] - yield_m)
                    }
                    _ => (self.half[0] + eps, self.half[1] + eps),
                }
            } else {
                (self.half[0] + eps, self.half[1] + eps)
            };
            let ex = ax - lx.abs();
            let ey = ay - ly.abs();
            if ex <= 0.0 || ey <= 0.0 {
                continue;
            }
            out.count += 1;
            // Minimum translation of the box that frees this point, in the
            // footprint frame: away from the point along the shallower axis.
            let (mx, my, depth) = if ex <= ey {
                (-lx.signum() * ex, 0.0, ex)
            } else {
                (0.0, -ly.signum() * ey, ey)
            };
            out.cost += depth;
            let m = Vector2::new(self.cos * mx - self.sin * my, self.sin * mx + self.cos * my);
            out.push += m;
            out.exits.push(m);
        }
        out
    }
}

/// ADAPTIVEPUSH (Alg. 2): a collision-free pre-push pose near `target` and
/// the planar push from it to the target raised by `h`.
///
/// `target` is the object's goal pose (centre, world), `size_m` its full
/// extents in its own frame. See the module docs for the collision model.
/// Errors: [`PushFailure::InvalidInput`] for non-finite input or a tilted
/// target, [`PushFailure::MaxIters`] when the budget runs out,
/// [`PushFailure::LocalMinimum`] when no progress is possible even at the
/// smallest expansion.
pub fn adaptive_push(
    cloud: &PointCloud,
    target: &Pose,
    size_m: &Vector3<f64>,
    params: &PushParams,
) -> Result<PushPlan, PushFailure> {
    adaptive_push_walls(cloud, None, target, size_m, params, WallMode::Plain)
}

fn adaptive_push_walls(
    cloud: &PointCloud,
    walls: Option<&[bool]>,
    target: &Pose,
    size_m: &Vector3<f64>,
    params: &PushParams,
    mode: WallMode,
) -> Result<PushPlan, PushFailure> {
    params.validate()?;
    let fp = footprint(target, size_m)?;
    let centre = target.translation.vector;
    let bottom = centre.z - fp.height_m / 2.0;
    // Line 1: p_pre <- RAISE(target, h); line 2-3: the expanded box there.
    let h = params.raise_m;
    let box_bottom = bottom + h;
    let z_min = bottom + h.max(params.floor_margin_m);
    let z_max = box_bottom + fp.height_m + params.max_height_above_box_m;
    let reach =
        fp.half_m[0].hypot(fp.half_m[1]) + params.expansion_m + params.max_offset_m + params.step_m;
    let mut cands = Vec::new();
    for (idx, p) in cloud.points_m.iter().enumerate() {
        if !(p.x.is_finite() && p.y.is_finite() && p.z.is_finite()) {
            continue;
        }
        let mask = cloud.mask.get(idx).copied().unwrap_or(0);
        if mask == MASK_TOOL {
            continue;
        }
        let xy = Vector2::new(p.x - centre.x, p.y - centre.y);
        if xy.norm() > reach {
            continue;
        }
        let wall =
            walls.is_some_and(|w| w.get(idx).copied().unwrap_or(false)) && mode != WallMode::Plain;
        // Rigid walls count from just below the box bottom (the rim is level
        // with it in Alg. 3 line 2); everything else only above the bottom.
        let lo = if wall && mode == WallMode::Rigid {
            box_bottom - params.wall_rim_tolerance_m
        } else {
            z_min
        };
        if !(p.z > lo && p.z <= z_max) {
            continue;
        }
        cands.push(Cand { xy, wall });
    }
    let planner = Planner {
        cands: &cands,
        cos: fp.yaw_rad.cos(),
        sin: fp.yaw_rad.sin(),
        half: fp.half_m,
        mode,
    };

    let mut eps = params.expansion_m;
    let mut offset = Vector2::zeros();
    let mut best = f64::INFINITY;
    let mut stalled = 0usize;
    let mut last_count = 0usize;
    for iter in 1..=params.max_iters {
        // Line 4-5: X_collision <- B_box ∩ X.
        let c = planner.check(&offset, eps);
        last_count = c.count;
        if c.count == 0 {
            // Line 9: d <- RAISE(target, h) - p_pre.
            let end = Pose::from_parts(
                Translation3::new(centre.x, centre.y, centre.z + h),
                target.rotation,
            );
            let pre = Pose::from_parts(
                Translation3::new(centre.x + offset.x, centre.y + offset.y, centre.z + h),
                target.rotation,
            );
            return Ok(PushPlan {
                pre_push: pre,
                push_m: Vector3::new(-offset.x, -offset.y, 0.0),
                end,
                expansion_m: eps,
                iterations: iter,
            });
        }
        if c.cost < best * (1.0 - params.min_progress_fraction) - 1e-9 {
            best = c.cost;
            stalled = 0;
        } else {
            stalled += 1;
        }
        // Line 6: u <- GENERATEPUSHVECTOR(X_collision, p_pre): a planar step
        // along the summed minimum-translation vectors, of `step_m` (5 mm) or
        // less when every colliding point is freed sooner (the deepest
        // penetration along the step direction, plus 0.1 mm), so that narrow
        // free windows are not stepped over.
        let norm = c.push.norm();
        let degenerate = norm <= 1e-9 * (c.count as f64).max(1.0);
        let next = if degenerate {
            offset
        } else {
            let dir = c.push / norm;
            let need = c
                .exits
                .iter()
                .map(|m| m.norm_squared() / m.dot(&dir).max(1e-12))
                .filter(|v| v.is_finite())
                .fold(0.0, f64::max);
            let len = params.step_m.min(need + 1e-4);
            offset + dir * len
        };
        let too_far = next.norm() > params.max_offset_m;
        if degenerate || too_far || stalled >= params.stall_iters {
            // Local minimum: shrink eps and restart from the raised target.
            if eps > params.min_expansion_m {
                eps *= params.shrink_factor;
                if eps < params.min_expansion_m || eps < 5e-4 {
                    eps = params.min_expansion_m;
                }
                offset = Vector2::zeros();
                best = f64::INFINITY;
                stalled = 0;
                continue;
            }
            return Err(PushFailure::LocalMinimum {
                iterations: iter,
                colliding_points: c.count,
            });
        }
        // Line 7-8: p_pre <- p_pre + u; the box follows.
        offset = next;
    }
    Err(PushFailure::MaxIters {
        iterations: params.max_iters,
        colliding_points: last_count,
        expansion_m: eps,
    })
}

/// Which points of `cloud` belong to the container's walls: mask
/// [`MASK_BIN`], or (for clouds without masks) a point in a 5 mm planar cell
/// whose column, or a neighbouring cell's column, rises to within
/// `rim_tolerance_m` of `rim_z_m` (the walls are the only things that reach
/// the rim; the wall faces below the rim share their planar cells).
pub fn classify_wall_points(cloud: &PointCloud, rim_z_m: f64, rim_tolerance_m: f64) -> Vec<bool> {
    const CELL: f64 = 0.005;
    let key = |p: &Point3<f64>| ((p.x / CELL).floor() as i64, (p.y / CELL).floor() as i64);
    let mut rim_cells: HashSet<(i64, i64)> = HashSet::default();
    let mut finite = vec![false; cloud.points_m.len()];
    for (i, p) in cloud.points_m.iter().enumerate() {
        if !(p.x.is_finite() && p.y.is_finite() && p.z.is_finite()) {
            continue;
        }
        finite[i] = true;
        if rim_z_m.is_finite() && p.z >= rim_z_m - rim_tolerance_m {
            rim_cells.insert(key(p));
        }
    }
    let mut near: HashMap<(i64, i64), bool> = HashMap::default();
    cloud
        .points_m
        .iter()
        .enumerate()
        .map(|(i, p)| {
            if cloud.mask.get(i).copied() == Some(MASK_BIN) {
                return true;
            }
            if !finite[i] {
                return false;
            }
            let k = key(p);
            *near.entry(k).or_insert_with(|| {
                (-1..=1).any(|dx| (-1..=1).any(|dy| rim_cells.contains(&(k.0 + dx, k.1 + dy))))
            })
        })
        .collect()
}

/// The raise of TIGHTPUSHPLACE's first plan: the highest non-wall, non-tool
/// point within reach of the expanded box above the target's bottom, plus
/// `high_clearance_m`, at most `container_height_m`.
fn high_raise_m(
    cloud: &PointCloud,
    walls: &[bool],
    target: &Pose,
    fp: &Footprint,
    bottom: f64,
    container_height_m: f64,
    params: &PushParams,
) -> f64 {
    let c = target.translation.vector;
    let reach = fp.half_m[0].hypot(fp.half_m[1]) + params.expansion_m + params.max_offset_m;
    let mut top = bottom;
    for (i, p) in cloud.points_m.iter().enumerate() {
        if !(p.x.is_finite() && p.y.is_finite() && p.z.is_finite())
            || walls.get(i).copied().unwrap_or(false)
            || cloud.mask.get(i).copied() == Some(MASK_TOOL)
        {
            continue;
        }
        if (p.x - c.x).hypot(p.y - c.y) <= reach && p.z > top {
            top = p.z;
        }
    }
    ((top - bottom).max(0.0) + params.high_clearance_m).min(container_height_m)
}

/// TIGHTPUSHPLACE (Alg. 3): two push plans for a low-clearance container.
///
/// `container_height_m` is `H`, the height of the container's rim above the
/// target's bottom face (the wall height for the first layer); it is used to
/// find the wall points, and caps the first plan's raise, which clears the
/// placed objects near the slot (module docs). Plan 0 is
/// ADAPTIVEPUSH at that raised target with `h = 0`, the walls rigid:
/// for a slot along the walls its push goes into them. Plan 1 is ADAPTIVEPUSH
/// at the target with `params.raise_m`, the walls compliant (see the module
/// docs). A plan whose push is zero is still returned (the caller may skip
/// it).
pub fn tight_push_place(
    cloud: &PointCloud,
    target: &Pose,
    size_m: &Vector3<f64>,
    container_height_m: f64,
    params: &PushParams,
) -> Result<Vec<PushPlan>, PushFailure> {
    if !(container_height_m.is_finite() && container_height_m > 0.0) {
        return Err(PushFailure::InvalidInput(format!(
            "container height {container_height_m} must be finite and positive"
        )));
    }
    params.validate()?;
    let fp = footprint(target, size_m)?;
    let bottom = target.translation.vector.z - fp.height_m / 2.0;
    let rim_z = bottom + container_height_m;
    let walls = classify_wall_points(cloud, rim_z, params.wall_rim_tolerance_m);
    // Line 1: p_high <- RAISE(target, H), H clearing the placed objects near
    // the slot (module docs); line 2: ADAPTIVEPUSH(X, p_high, eps, 0).
    let raise_high = high_raise_m(
        cloud,
        &walls,
        target,
        &fp,
        bottom,
        container_height_m,
        params,
    );
    let high = Pose::from_parts(
        Translation3::from(target.translation.vector + Vector3::new(0.0, 0.0, raise_high)),
        target.rotation,
    );
    let first_params = PushParams {
        raise_m: 0.0,
        ..params.clone()
    };
    let first = adaptive_push_walls(
        cloud,
        Some(&walls),
        &high,
        size_m,
        &first_params,
        WallMode::Rigid,
    )?;
    // Line 3: ADAPTIVEPUSH(X, target, eps, h), walls compliant.
    let second = adaptive_push_walls(
        cloud,
        Some(&walls),
        target,
        size_m,
        params,
        WallMode::Compliant {
            yield_m: params.wall_yield_m,
        },
    )?;
    Ok(vec![first, second])
}
