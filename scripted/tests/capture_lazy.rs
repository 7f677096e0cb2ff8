//! The simulator's captures build their world point cloud only when it is
//! read (issue 13): the deferred cloud must be the camera's own
//! deprojection of the frame, bit for bit, and the lazy perception paths
//! (normals on demand, the near-axis window) must return what the
//! whole-frame computations do, on rendered 9-bar piles with sensor noise.

mod pile_support;

use nalgebra::{Point3, Vector3};
use tightpack_env::camera::DepthCamera;
use tightpack_env::config::CellConfig;
use tightpack_scripted::cell::{CameraId, Capture, Cell};
use tightpack_scripted::perception::pose::plane_basis;
use tightpack_scripted::perception::{mask_segments, OrganizedCloud};
use tightpack_scripted::sim_cell::{SimCell, SimCellOptions};

fn cell(seed: u64) -> SimCell {
    let cfg = CellConfig::default();
    let world = pile_support::random_pile(&cfg, 9, 2000 + seed);
    SimCell::new(
        world,
        SimCellOptions {
            seed,
            ..SimCellOptions::default()
        },
    )
    .unwrap()
}

#[test]
fn a_deferred_cloud_is_the_cameras_deprojection_bit_for_bit() {
    let cfg = CellConfig::default();
    for seed in 0..3 {
        let mut c = cell(seed);
        for (id, cam_cfg) in [
            (CameraId::Init, &cfg.init_camera),
            (CameraId::Goal, &cfg.goal_camera),
        ] {
            let cap = c.capture(id).unwrap();
            assert!(cap.has_returns());
            let cam = DepthCamera::new(cam_cfg).unwrap();
            let want = cam.point_cloud(&cap.frame);
            let got = cap.cloud();
            assert_eq!(got.points_m.len(), want.points_m.len());
            assert!(got.points_m.len() > 100_000, "{}", got.points_m.len());
            assert_eq!(got.mask, want.mask);
            for (a, b) in got.points_m.iter().zip(&want.points_m) {
                assert_eq!(a.coords.map(f64::to_bits), b.coords.map(f64::to_bits));
            }
            // equal to the same capture with its cloud given up front
            let eager = Capture::new(
                cap.camera,
                cap.frame.clone(),
                want,
                cap.has_mask,
                cap.intrinsics,
                cap.world_from_camera,
            );
            assert_eq!(eager, cap);
            assert_eq!(eager.into_cloud(), cap.clone().into_cloud());
        }
    }
}

#[test]
fn a_frame_without_returns_has_none_and_an_empty_cloud() {
    let mut c = cell(0);
    let mut cap = c.capture(CameraId::Init).unwrap();
    cap.frame.depth_m.iter_mut().for_each(|z| *z = 0.0);
    // a fresh deferred capture of that frame (the cloud not read yet)
    assert!(!cap.has_returns());
    assert!(cap.cloud().points_m.is_empty());
}

#[test]
fn the_near_axis_window_finds_what_the_whole_frame_scan_finds_on_noisy_piles() {
    let mut checked = 0;
    for seed in 0..3 {
        let mut c = cell(seed);
        let cap = c.capture(CameraId::Init).unwrap();
        let oc = OrganizedCloud::from_capture(&cap);
        // axes through the segments' centroids: vertical, tilted, and
        // upside down, of the radii pose estimation uses (up to 7 cm)
        for (k, seg) in mask_segments(&oc, 200).iter().enumerate() {
            for (tilt, radius) in [(0.0, 0.07), (0.3, 0.05), (0.9, 0.03), (2.8, 0.06)] {
                let az = 0.7 * k as f64;
                let axis = Vector3::new(
                    f64::sin(tilt) * f64::cos(az),
                    f64::sin(tilt) * f64::sin(az),
                    f64::cos(tilt),
                );
                let centre = Point3::from(seg.centroid_m.coords);
                let (e1, e2) = plane_basis(&axis);
                let got = oc.pixels_near_axis(&centre, &axis, &e1, &e2, radius);
                let want: Vec<usize> = (0..oc.points.len())
                    .filter(|&i| {
                        let d = oc.points[i] - centre;
                        let (a, b) = (d.dot(&e1), d.dot(&e2));
                        oc.valid[i] && a * a + b * b <= radius * radius
                    })
                    .collect();
                assert_eq!(got, want, "seed {seed} segment {k} tilt {tilt}");
                checked += want.len();
            }
        }
    }
    assert!(checked > 100_000, "{checked}");
}
