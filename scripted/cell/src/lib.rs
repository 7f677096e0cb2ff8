//! # tightpack-cell
//!
//! The Cell contract: what a packing cell offers a policy (Sec. III "robot
//! operations": (i) moving the arm, (ii) picking / releasing, (iii) sensing).
//!
//! The simulator (`tightpack_scripted::sim_cell::SimCell`) and the hardware
//! adapter (`tightpack_hardware::cell::HardwareCell`: iiwa + SR300 + suction
//! IO, real or emulated) implement it. Every scripted primitive and every
//! pipeline is written against this trait only: a
//! primitive never reads simulator ground truth, it sees depth frames, point
//! clouds, masks (where a segmenter provides them), the tool pose, the object
//! dimensions and the target arrangement.
//!
//! Tool frame (shared with the world): origin at the suction-cup tip; for a
//! top-down tool the rotation is a pure yaw about world z (tool z = world up,
//! the cup sucks along -z).

#![warn(missing_docs)]

use nalgebra::Point3;
use thiserror::Error;
use tightpack_env::camera::Deprojection;
use tightpack_env::geom::{DepthFrame, PointCloud, Pose};

/// One Cartesian waypoint of a tool motion.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Waypoint {
    /// Commanded tool pose (world frame, cup tip).
    pub pose: Pose,
    /// Speed cap for the segment that ends at this waypoint (m/s, > 0).
    pub speed_mps: f64,
}

impl Waypoint {
    /// Shorthand constructor.
    pub fn new(pose: Pose, speed_mps: f64) -> Self {
        Self { pose, speed_mps }
    }
}

/// The two cameras of the cell (Sec. VI-A: one SR300 above each bin).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub enum CameraId {
    /// The camera above the source bin B_init.
    Init,
    /// The camera above the target bin B_goal (goal bin 0).
    Goal,
    /// The camera above goal bin `i + 1` (the cell's `extra_goal_bins[i]`).
    ExtraGoal(usize),
}

impl CameraId {
    /// The camera above goal bin `k` (0: [`CameraId::Goal`]).
    pub fn goal(k: usize) -> Self {
        match k {
            0 => Self::Goal,
            _ => Self::ExtraGoal(k - 1),
        }
    }
}

/// Pinhole intrinsics of a capture (pixels; OpenCV convention: x right, y
/// down, z forward; principal point in the pixel-centre convention): the
/// one intrinsics type of the project, the simulator camera's.
pub use tightpack_env::camera::Intrinsics as CameraIntrinsics;

/// One capture of a named camera.
///
/// Its world point cloud is built on the first [`Capture::cloud`] where the
/// capture was made with [`Capture::deferred`] (the simulator's: most of the
/// scripted pipeline's captures only read the frame), or given up front
/// ([`Capture::new`], the hardware adapter's).
#[derive(Debug, Clone)]
pub struct Capture {
    /// Which camera took it.
    pub camera: CameraId,
    /// The depth frame (and the renderer's instance mask in simulation).
    pub frame: DepthFrame,
    /// Whether `frame.mask` / the cloud's mask carry instance ids
    /// (simulation with a mask, or a segmenter on the robot). When false
    /// the masks are all zero and the geometric segmenter must be used.
    pub has_mask: bool,
    /// Camera intrinsics at the frame's resolution.
    pub intrinsics: CameraIntrinsics,
    /// Camera pose in the world (camera frame: OpenCV).
    pub world_from_camera: Pose,
    cloud: std::sync::OnceLock<PointCloud>,
    deproject: Option<Deprojection>,
}

impl PartialEq for Capture {
    fn eq(&self, other: &Self) -> bool {
        self.camera == other.camera
            && self.frame == other.frame
            && self.has_mask == other.has_mask
            && self.intrinsics == other.intrinsics
            && self.world_from_camera == other.world_from_camera
            && self.cloud() == other.cloud()
    }
}

impl Capture {
    /// A capture with its world point cloud (`cloud`: the valid pixels' world
    /// points in pixel order, with their mask ids).
    pub fn new(
        camera: CameraId,
        frame: DepthFrame,
        cloud: PointCloud,
        has_mask: bool,
        intrinsics: CameraIntrinsics,
        world_from_camera: Pose,
    ) -> Self {
        let c = std::sync::OnceLock::from(cloud);
        Self::with(
            camera,
            frame,
            c,
            None,
            has_mask,
            intrinsics,
            world_from_camera,
        )
    }

    /// A capture whose cloud `deproject` builds from the frame when it is
    /// first read. The frame must have the deprojection's image size (a
    /// frame of another size reads as an empty cloud).
    pub fn deferred(
        camera: CameraId,
        frame: DepthFrame,
        deproject: Deprojection,
        has_mask: bool,
        intrinsics: CameraIntrinsics,
        world_from_camera: Pose,
    ) -> Self {
        let c = std::sync::OnceLock::new();
        let d = Some(deproject);
        Self::with(camera, frame, c, d, has_mask, intrinsics, world_from_camera)
    }

    fn with(
        camera: CameraId,
        frame: DepthFrame,
        cloud: std::sync::OnceLock<PointCloud>,
        deproject: Option<Deprojection>,
        has_mask: bool,
        intrinsics: CameraIntrinsics,
        world_from_camera: Pose,
    ) -> Self {
        Self {
            camera,
            frame,
            has_mask,
            intrinsics,
            world_from_camera,
            cloud,
            deproject,
        }
    }

    /// World-frame point cloud of the valid pixels (pixel order), with the
    /// mask id of each.
    pub fn cloud(&self) -> &PointCloud {
        self.cloud.get_or_init(|| {
            self.deproject
                .and_then(|d| d.try_point_cloud(&self.frame).ok())
                .unwrap_or_default()
        })
    }

    /// The cloud, taken out of the capture.
    pub fn into_cloud(self) -> PointCloud {
        self.cloud();
        self.cloud.into_inner().unwrap_or_default()
    }

    /// Whether any pixel has a return (the cloud is not empty), without
    /// building the cloud.
    pub fn has_returns(&self) -> bool {
        match self.cloud.get() {
            Some(c) => !c.points_m.is_empty(),
            None => self.frame.depth_m.iter().any(|z| *z > 0.0 && z.is_finite()),
        }
    }

    /// World point of pixel `(u, v)`, or `None` where the pixel has no return.
    pub fn pixel_point(&self, u: usize, v: usize) -> Option<Point3<f64>> {
        if u >= self.frame.width || v >= self.frame.height {
            return None;
        }
        let d = self.frame.depth_m[v * self.frame.width + u] as f64;
        if !(d.is_finite() && d > 0.0) {
            return None;
        }
        let k = &self.intrinsics;
        let pc = Point3::new(
            (u as f64 - k.cx) / k.fx * d,
            (v as f64 - k.cy) / k.fy * d,
            d,
        );
        Some(self.world_from_camera * pc)
    }
}

/// What happened during a [`Cell::move_through`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotionOutcome {
    /// The tool reached the last waypoint (within the cell's tolerance).
    pub reached: bool,
    /// Control ticks the motion took.
    pub ticks: u64,
    /// Tool pose at the end of the motion.
    pub final_pose: Pose,
    /// Path length actually travelled by the tool (m).
    pub path_length_m: f64,
    /// Whether an attached object was lost during the motion.
    pub lost_object: bool,
}

/// Typed errors of a cell. A pipeline turns them into failure reasons, it
/// never panics on them.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum CellError {
    /// A waypoint or parameter was not finite or out of range; nothing moved.
    #[error("invalid command: {0}")]
    InvalidCommand(String),
    /// A commanded pose is out of the arm's reach, or no motion through the
    /// waypoints stays within the joint limits and the safety envelope: the
    /// cell found no feasible plan. Raised before anything moves (a cell
    /// plans a whole [`Cell::move_through`] before commanding any of it), so
    /// a policy may try another target; not a fault.
    #[error("unreachable pose: {0}")]
    Unreachable(String),
    /// The motion did not converge within its tick budget.
    #[error("motion timed out after {ticks} ticks")]
    MotionTimeout {
        /// Ticks spent before giving up.
        ticks: u64,
    },
    /// The camera returned no usable frame.
    #[error("camera {0:?} unavailable")]
    CameraUnavailable(CameraId),
    /// The cell was stopped (safety stop or [`Cell::stop`]).
    #[error("cell stopped")]
    Stopped,
    /// A device-level failure (communication, driver).
    #[error("device error: {0}")]
    Device(String),
    /// The real cell (or its emulator) stopped on a fault: a safety stop, a
    /// lost connection, lost vacuum, the watchdog. The arm was braked in the
    /// cycle the fault was detected; nothing moves until it is cleared.
    #[error("cell fault: {0}")]
    Fault(CellFault),
}

/// What kind of fault stopped a real cell (see [`CellError::Fault`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FaultKind {
    /// The robot controller reported a safety stop.
    SafetyStop,
    /// No datagram from the robot for the client's timeout.
    ConnectionLost,
    /// The vacuum broke down while a part was held.
    VacuumLost,
    /// The setpoint stream starved for the watchdog's cycles.
    Watchdog,
    /// The link degraded (connection quality, reply lag) or the session left
    /// commanding.
    LinkDegraded,
    /// A command was refused by the safety envelope.
    Envelope,
    /// A stop requested by the operator or the caller.
    Operator,
}

impl FaultKind {
    /// A short stable name (`safety_stop`, `vacuum_lost`, ...).
    pub fn name(self) -> &'static str {
        match self {
            Self::SafetyStop => "safety_stop",
            Self::ConnectionLost => "connection_lost",
            Self::VacuumLost => "vacuum_lost",
            Self::Watchdog => "watchdog",
            Self::LinkDegraded => "link_degraded",
            Self::Envelope => "envelope",
            Self::Operator => "operator",
        }
    }
}

/// A fault of a real cell: its kind, the control cycle at which it was
/// detected and a human-readable detail.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct CellFault {
    /// The kind.
    pub kind: FaultKind,
    /// Control cycle (tick) at which it was detected.
    pub cycle: u64,
    /// What the device reported.
    pub detail: String,
}

impl std::fmt::Display for CellFault {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} at cycle {}: {}",
            self.kind.name(),
            self.cycle,
            self.detail
        )
    }
}

/// The contract between policies and a packing cell (simulated or real).
pub trait Cell {
    /// Move the tool through the waypoints, in order, each segment at most at
    /// its waypoint's speed. Returns how the motion went; a motion that does
    /// not converge within the cell's tick budget returns
    /// [`CellError::MotionTimeout`]. A motion during which the attached
    /// object comes off the cup stops there: the tool brakes to rest, the
    /// remaining waypoints are skipped, and the outcome has `lost_object`
    /// set and `reached` false (a real cell's vacuum switch trips a stop).
    fn move_through(&mut self, waypoints: &[Waypoint]) -> Result<MotionOutcome, CellError>;
    /// Switch the vacuum on (`true`) or off. Returns whether the vacuum is ok
    /// afterwards, i.e. an object is attached (always `false` after off).
    fn suction(&mut self, on: bool) -> Result<bool, CellError>;
    /// The vacuum sensor: true while an object seals the cup.
    fn vacuum_ok(&self) -> bool;
    /// Capture a depth frame and point cloud from a camera.
    fn capture(&mut self, camera: CameraId) -> Result<Capture, CellError>;
    /// Hold still for a duration (s, >= 0), e.g. to let objects settle.
    fn hold(&mut self, duration_s: f64) -> Result<(), CellError>;
    /// Stop all motion now (suction state unchanged).
    fn stop(&mut self);
    /// Current tool pose (cup tip, world frame).
    fn tool_pose(&self) -> Pose;
    /// Control ticks elapsed since the cell was created.
    fn elapsed_ticks(&self) -> u64;
    /// Seconds per control tick (used to turn tick budgets into durations).
    fn tick_s(&self) -> f64;
    /// Whether the cell could move the tool from its current state through
    /// these poses (world frame, in order) within its arm's limits; moves
    /// nothing. Policies use it to choose among alternative plans (e.g. the
    /// toppling direction). Default `true`: the simulator's free-floating
    /// tool reaches every pose.
    fn can_reach(&self, _poses: &[Pose]) -> bool {
        true
    }
    /// Whether suction is commanded on (the valve), whatever the vacuum
    /// sensor reads. Default: [`Cell::vacuum_ok`] (a cell that cannot tell).
    fn suction_commanded(&self) -> bool {
        self.vacuum_ok()
    }
    /// A capture of `camera` for a policy's observation: the scene with the
    /// arm out of view. The default is [`Cell::capture`], for a caller that
    /// has moved the arm out of both views first (a real cell must;
    /// [`Cell::observes_without_moving`] is false). A cell that can leave
    /// the arm out without moving it (the simulator renders the scene
    /// without the tool) overrides both, and draws such captures from a
    /// stream of their own, so that observing never changes what the cell's
    /// own captures return.
    fn observe(&mut self, camera: CameraId) -> Result<Capture, CellError> {
        self.capture(camera)
    }
    /// Whether [`Cell::observe`] leaves the arm out of view by itself (no
    /// motion needed before it). Default false.
    fn observes_without_moving(&self) -> bool {
        false
    }
}

/// Validate a waypoint list: non-empty, finite poses, positive finite speeds.
pub fn validate_waypoints(waypoints: &[Waypoint]) -> Result<(), CellError> {
    if waypoints.is_empty() {
        return Err(CellError::InvalidCommand("empty waypoint list".into()));
    }
    for (i, w) in waypoints.iter().enumerate() {
        let t = w.pose.translation.vector;
        let q = w.pose.rotation.coords;
        if !(t.iter().all(|x| x.is_finite()) && q.iter().all(|x| x.is_finite())) {
            return Err(CellError::InvalidCommand(format!(
                "waypoint {i}: non-finite pose"
            )));
        }
        if !(w.speed_mps.is_finite() && w.speed_mps > 0.0) {
            return Err(CellError::InvalidCommand(format!(
                "waypoint {i}: speed {} not in (0, inf)",
                w.speed_mps
            )));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use tightpack_env::geom::pose_xyz_rpy;

    #[test]
    fn waypoint_validation() {
        let p = pose_xyz_rpy([0.5, 0.0, 0.3], [0.0, 0.0, 0.2]);
        assert!(validate_waypoints(&[Waypoint::new(p, 0.1)]).is_ok());
        assert!(validate_waypoints(&[]).is_err());
        assert!(validate_waypoints(&[Waypoint::new(p, 0.0)]).is_err());
        assert!(validate_waypoints(&[Waypoint::new(p, f64::NAN)]).is_err());
        let bad = pose_xyz_rpy([f64::INFINITY, 0.0, 0.3], [0.0; 3]);
        assert!(validate_waypoints(&[Waypoint::new(bad, 0.1)]).is_err());
    }

    #[test]
    fn pixel_point_deprojects_through_extrinsics() {
        let k = CameraIntrinsics {
            width: 4,
            height: 3,
            fx: 100.0,
            fy: 100.0,
            cx: 1.5,
            cy: 1.0,
        };
        let mut depth = vec![0.5f32; 12];
        depth[0] = 0.0;
        let cap = Capture::new(
            CameraId::Init,
            DepthFrame {
                width: 4,
                height: 3,
                depth_m: depth,
                mask: vec![0; 12],
                stamp_s: 0.0,
            },
            PointCloud::default(),
            false,
            k,
            pose_xyz_rpy([0.0, 0.0, 1.0], [std::f64::consts::PI, 0.0, 0.0]),
        );
        assert!(cap.pixel_point(0, 0).is_none());
        assert!(cap.pixel_point(9, 0).is_none());
        let p = cap.pixel_point(3, 2).unwrap();
        // camera x = (3-1.5)/100*0.5 = 0.0075, y = 0.005, z = 0.5; rotated by
        // pi about x: (x, -y, -z) + (0, 0, 1).
        assert!((p.x - 0.0075).abs() < 1e-12);
        assert!((p.y + 0.005).abs() < 1e-12);
        assert!((p.z - 0.5).abs() < 1e-12);
    }
}
