//! Plain geometric types shared by the world, the camera, the metrics and the
//! scripted primitives. Public APIs use nalgebra in f64 and SI units; the
//! rapier world converts to its own f32 glam types internally.

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

/// A rigid transform, world from body (metres, radians).
pub type Pose = Isometry3<f64>;

/// Build a pose from a translation (m) and roll-pitch-yaw (rad, extrinsic XYZ,
/// i.e. `R = Rz(yaw) * Ry(pitch) * Rx(roll)`).
pub fn pose_xyz_rpy(xyz_m: [f64; 3], rpy_rad: [f64; 3]) -> Pose {
    Isometry3::from_parts(
        Translation3::new(xyz_m[0], xyz_m[1], xyz_m[2]),
        UnitQuaternion::from_euler_angles(rpy_rad[0], rpy_rad[1], rpy_rad[2]),
    )
}

/// What a box in the scene is, for the renderer's instance mask and for
/// recordings.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum BoxKind {
    /// A movable product; the mask value is `object index + 1`.
    Object,
    /// A bin wall or floor slab.
    Bin,
    /// The suction tool.
    Tool,
}

/// An oriented box in the scene: what the depth renderer draws and what the
/// recorder logs as a cube. `mask_id` is the value written to the instance
/// mask (0 = background / floor, `1..=n` objects, [`MASK_BIN`], [`MASK_TOOL`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SceneBox {
    /// World pose of the box centre.
    pub pose: Pose,
    /// Half extents along the box's own axes (m).
    pub half_extents_m: Vector3<f64>,
    /// Instance-mask value.
    pub mask_id: u16,
    /// What the box is.
    pub kind: BoxKind,
}

/// Mask value of bin walls.
pub const MASK_BIN: u16 = u16::MAX - 1;
/// Mask value of the suction tool.
pub const MASK_TOOL: u16 = u16::MAX;
/// Mask value of the floor and of pixels with no return.
pub const MASK_NONE: u16 = 0;

/// One depth frame as a sensor delivers it. Pixel `(u, v)` is at index
/// `v * width + u`, `v = 0` the top row.
#[derive(Debug, Clone, PartialEq)]
pub struct DepthFrame {
    /// Image width in pixels.
    pub width: usize,
    /// Image height in pixels.
    pub height: usize,
    /// Depth along the optical axis (m); 0.0 where there is no return
    /// (out of range, dropout). Never NaN.
    pub depth_m: Vec<f32>,
    /// Instance mask (see [`SceneBox::mask_id`]); [`MASK_NONE`] where no return.
    pub mask: Vec<u16>,
    /// Simulation time of the capture (s).
    pub stamp_s: f64,
}

/// A world-frame point cloud with the instance id of each point (the points of
/// valid pixels only, in pixel order).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PointCloud {
    /// Points in the world frame (m).
    pub points_m: Vec<Point3<f64>>,
    /// Instance mask value of each point.
    pub mask: Vec<u16>,
}
