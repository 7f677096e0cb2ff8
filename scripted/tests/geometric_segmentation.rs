//! The geometric segmenter (no instance mask) on real noisy SR300 captures
//! of seeded piles: every clearly visible top face that the renderer's mask
//! delimits is found as one segment (the mask is the reference here, never
//! an input of the segmenter).

use tightpack_env::config::CellConfig;
use tightpack_env::scenario::{build_scenario, ScenarioConfig};
use tightpack_scripted::cell::{CameraId, Cell};
use tightpack_scripted::noise::NoiseLevel;
use tightpack_scripted::perception::{
    geometric_segments, mask_segments, GeometricSegmentParams, OrganizedCloud,
};
use tightpack_scripted::pipeline::PackingTask;
use tightpack_scripted::sim_cell::{SimCell, SimCellOptions};

#[test]
fn geometric_segments_recover_the_visible_faces_of_noisy_piles() {
    let cfg = CellConfig::default();
    let (region, floor) = PackingTask::bin_region(&cfg.init_bin, 0.0);
    let (mut faces, mut found) = (0usize, 0usize);
    for seed in 0..4u64 {
        let sc = build_scenario(&cfg, &ScenarioConfig::default(), seed).unwrap();
        let mut cell = SimCell::new(
            sc.world,
            SimCellOptions {
                noise: NoiseLevel::Low,
                seed,
                ..SimCellOptions::default()
            },
        )
        .unwrap();
        // with the mask: the reference faces; without it: what is tested
        let cap = cell.capture(CameraId::Init).unwrap();
        assert!(cap.has_mask);
        let oc = OrganizedCloud::from_capture(&cap);
        let reference: Vec<_> = mask_segments(&oc, 2000)
            .into_iter()
            .filter(|s| {
                let c = s.centroid_m;
                c.x >= region[0] && c.x <= region[2] && c.y >= region[1] && c.y <= region[3]
            })
            .collect();
        let mut blind = cap.clone();
        blind.frame.mask.iter_mut().for_each(|m| {
            if *m != tightpack_env::geom::MASK_TOOL {
                *m = tightpack_env::geom::MASK_NONE
            }
        });
        blind.has_mask = false;
        let oc_blind = OrganizedCloud::from_capture(&blind);
        let mut p = GeometricSegmentParams::for_region(floor, region);
        p.min_pixels = 200;
        let segs = geometric_segments(&oc_blind, &p);
        for r in &reference {
            faces += 1;
            // the largest geometric segment inside this object's pixels
            let best = segs
                .iter()
                .map(|s| {
                    s.pixels
                        .iter()
                        .filter(|i| r.pixels.binary_search(i).is_ok())
                        .count()
                })
                .max()
                .unwrap_or(0);
            // a visible object shows its top face and maybe a side: the top
            // face alone covers at least half of its pixels
            if best * 2 >= r.pixels.len() {
                found += 1;
            }
        }
    }
    assert!(
        faces >= 12,
        "only {faces} clearly visible objects in 4 piles"
    );
    assert!(
        found * 10 >= faces * 9,
        "{found} of {faces} visible objects recovered as one segment"
    );
}
