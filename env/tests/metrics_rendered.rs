//! Volumetric error (Sec. VI-B) from clouds rendered by the goal camera
//! (SR300 model, 640×480): of analytic scenes (the exact target arrangement,
//! one slot empty, with and without the noise model) and of a settled
//! simulated bin.

use nalgebra::{Translation3, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use tightpack_env::arrangement::{grid_footprint_m, plan_grid, StableFace, TargetArrangement};
use tightpack_env::camera::{DepthCamera, RenderOptions};
use tightpack_env::config::{BinConfig, CellConfig};
use tightpack_env::geom::{BoxKind, MASK_BIN};
use tightpack_env::metrics::{volumetric_error_pct, EpisodeMetrics, MetricsParams, PlacedObject};
use tightpack_env::world::SimWorld;
use tightpack_env::{Pose, SceneBox};

/// The four walls of `bin` as scene boxes.
fn walls(bin: &BinConfig) -> Vec<SceneBox> {
    let p = bin.pose.pose();
    let [lx, ly] = bin.inner_size_m;
    let (t, h) = (bin.wall_thickness_m, bin.wall_height_m);
    let w = |x: f64, y: f64, hx: f64, hy: f64| SceneBox {
        pose: p * Pose::from_parts(Translation3::new(x, y, 0.5 * h), Default::default()),
        half_extents_m: Vector3::new(hx, hy, 0.5 * h),
        mask_id: MASK_BIN,
        kind: BoxKind::Bin,
    };
    vec![
        w(0.0, 0.5 * (ly + t), 0.5 * lx + t, 0.5 * t),
        w(0.0, -0.5 * (ly + t), 0.5 * lx + t, 0.5 * t),
        w(0.5 * (lx + t), 0.0, 0.5 * t, 0.5 * ly),
        w(-0.5 * (lx + t), 0.0, 0.5 * t, 0.5 * ly),
    ]
}

/// Slot boxes of `t`, leaving out `skip`.
fn objects(t: &TargetArrangement, skip: Option<usize>) -> Vec<SceneBox> {
    t.slots
        .iter()
        .enumerate()
        .filter(|(i, _)| Some(*i) != skip)
        .map(|(i, s)| SceneBox {
            pose: s.pose,
            half_extents_m: 0.5 * s.size_m,
            mask_id: i as u16 + 1,
            kind: BoxKind::Object,
        })
        .collect()
}

fn error_pct(cell: &CellConfig, t: &TargetArrangement, skip: Option<usize>, noise: bool) -> f64 {
    let cam = DepthCamera::new(&cell.goal_camera).unwrap();
    let mut boxes = objects(t, skip);
    boxes.extend(walls(&cell.goal_bin));
    let opts = if noise {
        RenderOptions::from_config(&cell.goal_camera)
    } else {
        RenderOptions::exact()
    };
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let frame = cam.render(&boxes, &opts, &mut rng, 0.0);
    volumetric_error_pct(&cam.point_cloud(&frame), t, 0.005).unwrap()
}

#[test]
fn rendered_exact_and_one_empty_slot() {
    let mut cell = CellConfig::default();
    for fit in [false, true] {
        if fit {
            // No clearance: the bin is exactly the grid (Sec. VI-D).
            let soap = cell.object("soap").unwrap().clone();
            cell.goal_bin.inner_size_m = grid_footprint_m(&soap, StableFace::Wide, [3, 3]);
        }
        let soap = cell.object("soap").unwrap().clone();
        let t = plan_grid(&cell.goal_bin, &soap, StableFace::Wide, 9).unwrap();
        for noise in [false, true] {
            let e = error_pct(&cell, &t, None, noise);
            assert!(e < 1.0, "fit {fit} noise {noise}: exact arrangement {e} %");
            for skip in [0, 4, 8] {
                let e = error_pct(&cell, &t, Some(skip), noise);
                assert!(
                    (e - 100.0 / 9.0).abs() < 1.0,
                    "fit {fit} noise {noise}: slot {skip} empty gives {e} %"
                );
            }
        }
    }
}

/// End to end on the simulator: soap bars placed in the slots of the goal
/// bin and settled (rapier), the goal camera's cloud of the world's scene
/// boxes (noise on), ground-truth poses: the episode metrics of a perfect
/// bin, then of one with the centre bar missing.
#[test]
fn settled_world_metrics() {
    let cell = CellConfig::default();
    let soap = cell.object("soap").unwrap().clone();
    let t = plan_grid(&cell.goal_bin, &soap, StableFace::Wide, 9).unwrap();
    let cam = DepthCamera::new(&cell.goal_camera).unwrap();
    let opts = RenderOptions::from_config(&cell.goal_camera);
    for skip in [None, Some(4)] {
        let mut world = SimWorld::new(&cell).unwrap();
        for (i, s) in t.slots.iter().enumerate() {
            if Some(i) != skip {
                // 1 mm above the slot, so that nothing starts in contact.
                let lift = Pose::translation(0.0, 0.0, 0.001);
                world.add_object("soap", lift * s.pose).unwrap();
            }
        }
        assert!(world.settle(2400), "the bars did not come to rest");
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let frame = cam.render(&world.scene_boxes(), &opts, &mut rng, world.time_s());
        let objects: Vec<PlacedObject> = (0..world.num_objects())
            .map(|i| PlacedObject {
                catalog: world.object_info(i).catalog.clone(),
                size_m: world.object_info(i).size_m,
                pose: world.object_pose(i),
            })
            .collect();
        let m = EpisodeMetrics::compute(
            &cam.point_cloud(&frame),
            &t,
            &objects,
            &MetricsParams::default(),
        )
        .unwrap();
        match skip {
            None => {
                assert!(m.volumetric_error_pct < 1.0, "{m:?}");
                assert_eq!(m.pose_recall["5"], 1.0, "{m:?}");
                assert!(m.success && m.objects_transferred == 9, "{m:?}");
                assert!(m.adi_mm_mean.unwrap() < 2.0, "{m:?}");
            }
            Some(_) => {
                assert!((m.volumetric_error_pct - 100.0 / 9.0).abs() < 1.0, "{m:?}");
                assert_eq!(m.slots_filled, 8, "{m:?}");
                assert!(!m.success);
                assert_eq!(m.pose_recall["20"], 8.0 / 9.0, "{m:?}");
            }
        }
    }
}
