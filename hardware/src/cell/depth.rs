//! Depth cameras of a [`super::HardwareCell`]: anything that returns a depth
//! image with its intrinsics and extrinsics for a named camera. The real
//! SR300 lives on the Python side (pyrealsense2) and plugs in through the
//! bindings; the emulated camera renders the simulator
//! ([`crate::emulated::SimDepthSource`]).

use nalgebra::Point3;
use tightpack_cell::{CameraId, CameraIntrinsics, Capture, CellError};
use tightpack_env::geom::{DepthFrame, PointCloud, Pose};

/// One depth image as a source delivers it.
#[derive(Debug, Clone, PartialEq)]
pub struct DepthImage {
    /// The frame: depth along the optical axis (m, 0 = no return) and an
    /// instance mask (all zero without a segmenter).
    pub frame: DepthFrame,
    /// Intrinsics at the frame's resolution.
    pub intrinsics: CameraIntrinsics,
    /// Camera pose in the world (OpenCV camera frame), from calibration.
    pub world_from_camera: Pose,
    /// Whether `frame.mask` carries instance ids.
    pub has_mask: bool,
    /// A world-frame cloud of the valid pixels in pixel order, when the
    /// source computes its own (the simulator); else the cell deprojects.
    pub cloud: Option<PointCloud>,
}

/// A source of depth images for the cell's cameras.
pub trait DepthSource {
    /// Grab one image of `camera`; `stamp_s` is the cell's clock (s).
    fn grab(&mut self, camera: CameraId, stamp_s: f64) -> Result<DepthImage, CellError>;
}

/// Check an image and turn it into a [`Capture`]: sizes must agree,
/// intrinsics must be finite and positive, and every depth that is not a
/// finite positive number becomes 0 (no return), so that no NaN reaches a
/// policy. The cloud is the source's or the deprojection of the valid pixels.
pub fn to_capture(camera: CameraId, img: DepthImage) -> Result<Capture, CellError> {
    let DepthImage {
        mut frame,
        intrinsics: k,
        world_from_camera,
        has_mask,
        cloud,
    } = img;
    let bad = |what: String| CellError::Device(format!("camera {camera:?}: {what}"));
    let n = frame.width * frame.height;
    if n == 0 || frame.depth_m.len() != n {
        return Err(bad(format!(
            "frame {}x{} with {} depth values",
            frame.width,
            frame.height,
            frame.depth_m.len()
        )));
    }
    if frame.mask.is_empty() {
        frame.mask = vec![0; n];
    }
    if frame.mask.len() != n {
        return Err(bad(format!(
            "{} mask values for {n} pixels",
            frame.mask.len()
        )));
    }
    if k.width != frame.width || k.height != frame.height {
        return Err(bad(format!(
            "intrinsics {}x{} for a {}x{} frame",
            k.width, k.height, frame.width, frame.height
        )));
    }
    for (name, v) in [("fx", k.fx), ("fy", k.fy)] {
        if !(v.is_finite() && v > 0.0) {
            return Err(bad(format!("intrinsics.{name} = {v}, allowed (0, inf)")));
        }
    }
    if !(k.cx.is_finite() && k.cy.is_finite()) {
        return Err(bad("principal point not finite".into()));
    }
    let t = world_from_camera.translation.vector;
    let q = world_from_camera.rotation.coords;
    if !(t.iter().all(|x| x.is_finite()) && q.iter().all(|x| x.is_finite())) {
        return Err(bad("extrinsics not finite".into()));
    }
    for (d, m) in frame.depth_m.iter_mut().zip(frame.mask.iter_mut()) {
        if !(d.is_finite() && *d > 0.0) {
            *d = 0.0;
            *m = 0;
        }
    }
    let cloud = match cloud {
        Some(c)
            if c.points_m.len() == c.mask.len()
                && c.points_m
                    .iter()
                    .all(|p| p.coords.iter().all(|x| x.is_finite())) =>
        {
            c
        }
        Some(_) => return Err(bad("source cloud malformed or not finite".into())),
        None => deproject(&frame, &k, &world_from_camera),
    };
    if cloud.points_m.is_empty() {
        return Err(CellError::CameraUnavailable(camera));
    }
    Ok(Capture::new(
        camera,
        frame,
        cloud,
        has_mask,
        k,
        world_from_camera,
    ))
}

/// World-frame points of the pixels with a return, in pixel order (pixel
/// centres at integer coordinates, as the simulated camera).
pub fn deproject(frame: &DepthFrame, k: &CameraIntrinsics, world_from_camera: &Pose) -> PointCloud {
    let mut out = PointCloud::default();
    let w = frame.width;
    for (i, (&z, &m)) in frame.depth_m.iter().zip(frame.mask.iter()).enumerate() {
        if z > 0.0 && z.is_finite() {
            let d = z as f64;
            let (u, v) = ((i % w) as f64, (i / w) as f64);
            let pc = Point3::new((u - k.cx) / k.fx * d, (v - k.cy) / k.fy * d, d);
            out.points_m.push(world_from_camera * pc);
            out.mask.push(m);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use tightpack_env::geom::pose_xyz_rpy;

    fn img(depth: Vec<f32>) -> DepthImage {
        DepthImage {
            frame: DepthFrame {
                width: 3,
                height: 2,
                depth_m: depth,
                mask: Vec::new(),
                stamp_s: 0.0,
            },
            intrinsics: CameraIntrinsics {
                width: 3,
                height: 2,
                fx: 100.0,
                fy: 100.0,
                cx: 1.0,
                cy: 0.5,
            },
            world_from_camera: pose_xyz_rpy([0.0, 0.0, 1.0], [std::f64::consts::PI, 0.0, 0.0]),
            has_mask: false,
            cloud: None,
        }
    }

    #[test]
    fn capture_scrubs_bad_depths_and_deprojects() {
        let cap = to_capture(
            CameraId::Goal,
            img(vec![0.5, f32::NAN, -1.0, f32::INFINITY, 0.0, 0.25]),
        )
        .unwrap();
        assert_eq!(cap.frame.depth_m, vec![0.5, 0.0, 0.0, 0.0, 0.0, 0.25]);
        assert_eq!(cap.cloud().points_m.len(), 2);
        // pixel (0,0) at 0.5 m: camera (-0.005, -0.0025, 0.5) -> world
        // (x, -y, 1 - z)
        let p = cap.cloud().points_m[0];
        assert!((p.x + 0.005).abs() < 1e-12 && (p.y - 0.0025).abs() < 1e-12);
        assert!((p.z - 0.5).abs() < 1e-12);
        // agrees with the Capture's own pixel deprojection
        let q = cap.pixel_point(2, 1).unwrap();
        assert!((q - cap.cloud().points_m[1]).norm() < 1e-12);
    }

    #[test]
    fn capture_rejects_inconsistent_images() {
        let mut i = img(vec![0.5; 5]);
        assert!(matches!(
            to_capture(CameraId::Init, i.clone()),
            Err(CellError::Device(_))
        ));
        i.frame.depth_m = vec![0.5; 6];
        i.intrinsics.fx = f64::NAN;
        assert!(to_capture(CameraId::Init, i.clone()).is_err());
        i.intrinsics.fx = 100.0;
        i.frame.depth_m = vec![0.0; 6];
        assert_eq!(
            to_capture(CameraId::Init, i),
            Err(CellError::CameraUnavailable(CameraId::Init))
        );
    }
}
