//! Mixed piles into one box (issue 15; Sec. VI's demonstration with one
//! goal box): the task lists every product of the target, the pose
//! estimate tells the products apart on rendered piles, and V1 fills each
//! product's block with that product.

use tightpack_env::arrangement::StableFace;
use tightpack_env::config::CellConfig;
use tightpack_env::scenario::{build_scenario, ScenarioConfig};
use tightpack_scripted::cell::{CameraId, Cell};
use tightpack_scripted::eval::{run_episode, EvalConfig};
use tightpack_scripted::noise::NoiseLevel;
use tightpack_scripted::perception::pose::PoseParams;
use tightpack_scripted::perception::{estimate_product_pose, mask_segments, OrganizedCloud};
use tightpack_scripted::pipeline::{PackingTask, PipelineVersion};
use tightpack_scripted::sim_cell::{SimCell, SimCellOptions};

const THREE: &str = r#"
[[mixed]]
object = "soap"
count = 3
[[mixed]]
object = "toothpaste"
count = 2
[[mixed]]
object = "cube"
count = 2
"#;

#[test]
fn the_task_of_a_mixed_target_lists_each_product_with_its_slots_and_face() {
    let cell = CellConfig::default();
    let sc = ScenarioConfig::from_toml_str(THREE).unwrap();
    let s = build_scenario(&cell, &sc, 5).unwrap();
    let task = PackingTask::for_target(s.world.config(), s.target.clone()).unwrap();
    let names: Vec<&str> = task.products.iter().map(|p| p.object.as_str()).collect();
    assert_eq!(names, ["soap", "toothpaste", "cube"]);
    assert_eq!(
        task.products.iter().map(|p| p.count).collect::<Vec<_>>(),
        [3, 2, 2]
    );
    assert_eq!(task.count, 7);
    for p in &task.products {
        let o = cell.object(&p.object).unwrap();
        assert_eq!(p.size_m.as_slice(), &o.size_m[..]);
        assert_eq!(p.face, StableFace::Wide);
    }
    // the task is seen as the first product's; the view of another is that
    // product's, with the full target (slot indices are the target's)
    assert_eq!(task.object, "soap");
    let v = task.for_product(1);
    assert_eq!(v.object, "toothpaste");
    assert_eq!(v.size_m, task.products[1].size_m);
    assert_eq!(v.target.slots.len(), 7);
    for (i, slot) in task.target.slots.iter().enumerate() {
        assert_eq!(task.products[task.slot_product(i)].object, slot.object);
    }
    // a single-object task of a mixed target is refused with a clear error
    let e = PackingTask::new(&cell, "soap", s.target.clone()).unwrap_err();
    assert!(
        e.to_string().contains("smaller than the object soap"),
        "{e}"
    );
    // a single-product target gives one product
    let one = build_scenario(&cell, &ScenarioConfig::default(), 5).unwrap();
    let t1 = PackingTask::for_target(one.world.config(), one.target.clone()).unwrap();
    assert_eq!(t1.products.len(), 1);
    assert_eq!(
        (t1.products[0].object.as_str(), t1.products[0].count),
        ("soap", 9)
    );
}

/// The best-fitting model names the right product for most visible objects
/// of rendered mixed piles (mask segments, sensor noise on): over 12 piles
/// of soap, toothpaste and near-cubes, at least 85 % of the segments that
/// yield an estimate, and every product identified at least once.
#[test]
fn the_best_fitting_model_names_the_product_on_rendered_mixed_piles() {
    let cell = CellConfig::default();
    let sc = ScenarioConfig::from_toml_str(THREE).unwrap();
    let s0 = build_scenario(&cell, &sc, 0).unwrap();
    let task = PackingTask::for_target(s0.world.config(), s0.target).unwrap();
    let sizes: Vec<_> = task.products.iter().map(|p| p.size_m).collect();
    let (mut right, mut total) = (0, 0);
    let mut seen = [0usize; 3];
    for seed in 0..12 {
        let s = build_scenario(&cell, &sc, 4000 + seed).unwrap();
        let opts = SimCellOptions {
            seed,
            ..SimCellOptions::default()
        };
        let mut c = SimCell::new(s.world, opts).unwrap();
        let cap = c.capture(CameraId::Init).unwrap();
        let oc = OrganizedCloud::from_capture(&cap);
        for seg in mask_segments(&oc, 200) {
            let Ok(est) = estimate_product_pose(&oc, &seg, &sizes, &PoseParams::default()) else {
                continue;
            };
            let truth = &c.world().object_info(seg.label as usize - 1).catalog;
            total += 1;
            if &task.products[est.model].object == truth {
                right += 1;
                seen[est.model] += 1;
            }
        }
    }
    eprintln!("{right} of {total} segments named right, per product {seen:?}");
    assert!(total >= 40, "{total}");
    assert!(right as f64 >= 0.85 * total as f64, "{right} of {total}");
    assert!(seen.iter().all(|&n| n > 0), "{seen:?}");
}

/// V1 on mixed piles into one box, low noise: each product's slots are
/// filled with that product (the metrics pair a slot only with an object
/// of its catalog type), at least 6 of 7 slots on average over 3 piles.
#[test]
fn v1_fills_each_products_block_with_that_product() {
    let sc = ScenarioConfig::from_toml_str(THREE).unwrap();
    let mut cfg = EvalConfig::new(PipelineVersion::V1, NoiseLevel::Low, 3, 3000);
    cfg.scenario = sc;
    let mut filled = 0;
    for seed in 3000..3003 {
        let r = run_episode(&cfg, seed).unwrap();
        assert_eq!(r.metrics.num_slots, 7);
        filled += r.metrics.slots_filled;
        eprintln!(
            "seed {seed}: {} of 7, {:?}",
            r.metrics.slots_filled, r.log.stats.failures
        );
    }
    assert!(filled >= 18, "{filled} of 21 slots");
}
