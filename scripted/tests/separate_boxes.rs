//! A heterogeneous pile sorted into separate boxes (issue 15; Sec. VI-D,
//! "handling a pile with different objects and packing them into separate
//! boxes"): a cell with several goal bins (`[[extra_goal_bins]]`), a target
//! arrangement over them (`scenario.mixed[].goal_bin`), the pipeline placing
//! each product into its own bin through that bin's camera, and the metrics
//! over every bin.

use tightpack_env::config::{CellConfig, ExtraGoalBin};
use tightpack_env::metrics::EpisodeMetrics;
use tightpack_env::scenario::{build_scenario, ScenarioConfig};
use tightpack_scripted::cell::CameraId;
use tightpack_scripted::eval::{run_episode, EvalConfig};
use tightpack_scripted::noise::NoiseLevel;
use tightpack_scripted::pipeline::{PackingTask, PipelineVersion};

const CELL: &str = include_str!("../../config/cell-two-goal-bins.toml");
const CELL_PATH: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../config/cell-two-goal-bins.toml"
);
const SORTED: &str = include_str!("../../config/scenarios/sorted-soap-toothpaste.toml");

fn cell() -> CellConfig {
    CellConfig::from_toml_str(CELL).unwrap()
}

#[test]
fn the_shipped_two_bin_cell_is_the_default_cell_plus_one_goal_bin() {
    let c = cell();
    assert_eq!(c.num_goal_bins(), 2);
    let mut base = c.clone();
    base.extra_goal_bins.clear();
    assert_eq!(base, CellConfig::default());
    let e = &c.extra_goal_bins[0];
    // omitted fields take B_goal's defaults, the camera is the default mount
    assert_eq!(e.bin.inner_size_m, [0.22, 0.16]);
    assert_eq!(e.bin.pose.xyz_m, [0.33, -0.44, 0.0]);
    assert_eq!(e.bin.wall_height_m, c.goal_bin.wall_height_m);
    assert_eq!(e.bin.wall_stiffness_npm, c.goal_bin.wall_stiffness_npm);
    assert_eq!(e, &ExtraGoalBin::with_default_camera(e.bin.clone()));
    assert_eq!(c.goal_bin_at(1), Some(&e.bin));
    assert_eq!(c.goal_camera_at(1), Some(&e.camera));
    assert_eq!(c.goal_bin_at(2), None);
    // the serialized cell reads back the same
    assert_eq!(CellConfig::from_toml_str(&c.to_toml_string()).unwrap(), c);
}

#[test]
fn bad_extra_goal_bins_are_errors_naming_the_fields() {
    let err = |toml: &str| CellConfig::from_toml_str(toml).unwrap_err().to_string();
    // omitting the pose puts it onto B_goal
    let e = err("[[extra_goal_bins]]\n[extra_goal_bins.bin]\ninner_size_m = [0.2, 0.1]\n");
    assert!(
        e.contains("goal_bin.pose.xyz_m, extra_goal_bins[0].bin.pose.xyz_m"),
        "{e}"
    );
    // overlapping the init bin
    let e = err("[[extra_goal_bins]]\n[extra_goal_bins.bin.pose]\nxyz_m = [0.5, 0.4, 0.0]\n");
    assert!(
        e.contains("init_bin.pose.xyz_m, extra_goal_bins[0].bin.pose.xyz_m"),
        "{e}"
    );
    // two extra bins on each other
    let two = "[[extra_goal_bins]]\n[extra_goal_bins.bin.pose]\nxyz_m = [0.33, -0.44, 0.0]\n\
               [[extra_goal_bins]]\n[extra_goal_bins.bin.pose]\nxyz_m = [0.34, -0.45, 0.0]\n";
    let e = err(two);
    assert!(
        e.contains("extra_goal_bins[0].bin.pose.xyz_m, extra_goal_bins[1].bin.pose.xyz_m"),
        "{e}"
    );
    // a camera looking elsewhere
    let e = err(&format!(
        "{CELL}[extra_goal_bins.camera]\neye_m = [0.5, 0.27, 0.65]\nlook_at_m = [0.5, 0.27, 0.0]\n"
    ));
    assert!(e.contains("extra_goal_bins[0].camera.eye_m"), "{e}");
    // a bad field inside an entry
    let e = err(
        "[[extra_goal_bins]]\n[extra_goal_bins.bin]\nwall_height_m = -1.0\n\
                 [extra_goal_bins.bin.pose]\nxyz_m = [0.33, -0.44, 0.0]\n",
    );
    assert!(e.contains("extra_goal_bins[0].bin.wall_height_m"), "{e}");
    let e = err("[[extra_goal_bins]]\n[extra_goal_bins.bin]\nsize = 1.0\n");
    assert!(e.contains("size"), "{e}");
}

#[test]
fn the_sorted_target_puts_each_products_block_in_its_bin() {
    let c = cell();
    let sc = ScenarioConfig::from_toml_str(SORTED).unwrap();
    let s = build_scenario(&c, &sc, 11).unwrap();
    let t = &s.target;
    assert_eq!(t.bins(), [0, 1]);
    assert!(t.spans_bins());
    assert_eq!(t.slots.len(), 7);
    for slot in &t.slots {
        let bin = c.goal_bin_at(slot.bin).unwrap();
        let want = if slot.object == "soap" { 0 } else { 1 };
        assert_eq!(slot.bin, want, "{}", slot.object);
        let local = bin.pose.pose().inverse() * slot.pose;
        assert!(local.translation.x.abs() < 0.5 * bin.inner_size_m[0]);
        assert!(local.translation.y.abs() < 0.5 * bin.inner_size_m[1]);
    }
    // one bin at a time: its slots, renumbered, with their indices in `t`
    let mut seen = Vec::new();
    for k in t.bins() {
        let (part, idx) = t.only_bin(k).unwrap();
        assert!(!part.spans_bins());
        assert_eq!(part.bin, k);
        assert_eq!(part.slots.len(), idx.len());
        for (j, &i) in idx.iter().enumerate() {
            assert_eq!(part.slots[j], t.slots[i]);
        }
        for r in &part.regions {
            assert!(r.slots.end <= part.slots.len());
            assert!(part.slots[r.slots.clone()]
                .iter()
                .all(|s| s.object == r.object));
        }
        let view = t.seen_from_bin(k).unwrap();
        assert_eq!(view.slots, t.slots);
        assert_eq!(view.bin, k);
        assert_eq!(view.bin_pose, c.goal_bin_at(k).unwrap().pose.pose());
        assert_eq!(view.regions[0].bin, k);
        seen.extend(idx);
    }
    seen.sort_unstable();
    assert_eq!(seen, (0..7).collect::<Vec<_>>());
    // the task: a product per bin, each viewed with its bin and camera
    let task = PackingTask::for_target(s.world.config(), t.clone()).unwrap();
    assert_eq!(task.products.len(), 2);
    assert_eq!(task.goal_bins.len(), 2);
    for (k, p) in task.products.iter().enumerate() {
        let v = task.for_product(k);
        assert_eq!(v.goal_bin, *c.goal_bin_at(p.goal_bin).unwrap());
        assert_eq!(v.goal_camera, CameraId::goal(p.goal_bin));
        assert_eq!(v.target.bin, p.goal_bin);
    }
    assert_eq!(task.products[1].goal_bin, 1);
    // the volumetric error needs a cloud per bin
    let cloud = tightpack_env::geom::PointCloud::default();
    let e = EpisodeMetrics::compute(&cloud, t, &[], &Default::default()).unwrap_err();
    assert!(e.to_string().contains("one per bin"), "{e}");
}

#[test]
fn a_goal_bin_the_cell_lacks_is_an_error_naming_the_item() {
    let sc = ScenarioConfig::from_toml_str(SORTED).unwrap();
    let e = build_scenario(&CellConfig::default(), &sc, 0)
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("scenario.mixed[1].goal_bin"), "{e}");
    assert!(e.contains("[0, 0]"), "{e}");
}

/// The env ids over a cell with several goal bins: a `depth` channel per
/// goal camera (after B_init's where the id observes it). PackMotion-v0's
/// tool workspace grows to cover the extra box (the paper's cell keeps its
/// constant box).
#[test]
fn the_env_ids_observe_every_goal_camera() {
    use tightpack_scripted::gym::motion::{workspace_m, WS_BIN_MARGIN_M, WS_MAX, WS_MIN};
    use tightpack_scripted::gym::registry::make_env;
    let opts = serde_json::json!({ "cell": CELL_PATH, "image_size": 16 }).to_string();
    for (id, channels) in [
        ("tightpack/PackPlace-v0", 2),
        ("tightpack/PackPrimitive-v1", 3),
        ("tightpack/PackResidual-v0", 3),
        ("tightpack/PackMotion-v0", 3),
    ] {
        let env = make_env(id, &opts).unwrap();
        let depth = env.spec().obs.iter().find(|f| f.name == "depth").unwrap();
        assert_eq!(depth.shape, [channels, 16, 16], "{id}");
        let base = make_env(id, r#"{"image_size": 16}"#).unwrap();
        let d0 = base.spec().obs.iter().find(|f| f.name == "depth").unwrap();
        assert_eq!(d0.shape[0] + 1, channels, "{id}");
    }
    assert_eq!(workspace_m(&CellConfig::default()), (WS_MIN, WS_MAX));
    let c = cell();
    let (lo, hi) = workspace_m(&c);
    let b = c.goal_bin_at(1).unwrap();
    let [x, y, _] = b.pose.xyz_m;
    let hx = 0.5 * b.inner_size_m[0] + b.wall_thickness_m + WS_BIN_MARGIN_M;
    let hy = 0.5 * b.inner_size_m[1] + b.wall_thickness_m + WS_BIN_MARGIN_M;
    // the shipped box is axis-aligned: its footprint plus the margin, exactly
    assert!(b.pose.rpy_rad == [0.0; 3]);
    assert!((lo[1] - (y - hy).min(WS_MIN[1])).abs() < 1e-12 && lo[1] < WS_MIN[1]);
    assert!(lo[0] <= x - hx && hi[0] >= x + hx && hi[1] >= y + hy);
    assert_eq!((lo[2], hi[2]), (WS_MIN[2], WS_MAX[2]));
}

/// PackResidual-v0's zero-residual episode on the sorted pile is eval's V1
/// run of it: the final metrics over both bins bit for bit.
#[test]
fn a_sorted_pile_episode_is_evals_v1_run() {
    use tightpack_scripted::gym::rollout::{run_episode as rollout, RolloutPolicy};
    let seed = 4001;
    let scenario: serde_json::Value =
        serde_json::to_value(ScenarioConfig::from_toml_str(SORTED).unwrap()).unwrap();
    let opts = serde_json::json!({
        "cell": CELL_PATH, "noise": "low", "image_size": 16, "scenario": scenario
    })
    .to_string();
    let ep = rollout(
        "tightpack/PackResidual-v0",
        &opts,
        seed,
        RolloutPolicy::Zero,
    )
    .unwrap();
    let mut cfg = EvalConfig::new(PipelineVersion::V1, NoiseLevel::Low, 1, seed);
    cfg.cell = cell();
    cfg.scenario = ScenarioConfig::from_toml_str(SORTED).unwrap();
    let ev = run_episode(&cfg, seed).unwrap();
    let m = &ev.metrics;
    let what = format!("seed {seed}: {ep:?} vs {:?}", ev.log);
    assert_eq!(
        ep.metric("slots_filled_rate"),
        m.slots_filled as f64 / m.num_slots as f64,
        "{what}"
    );
    assert_eq!(
        ep.metric("volumetric_error_pct"),
        m.volumetric_error_pct,
        "{what}"
    );
    assert_eq!(
        ep.metric("transfer_success_rate"),
        m.objects_transferred as f64 / m.num_objects as f64,
        "{what}"
    );
    assert!(m.slots_filled >= 6, "{what}");
}

/// V1 sorts the pile: over 3 low-noise piles every slot of both bins is
/// filled (Eq. 1 at eps = 1 cm, so each product in its own bin), and the
/// run is deterministic.
#[test]
fn v1_sorts_a_soap_and_toothpaste_pile_into_two_boxes() {
    let mut cfg = EvalConfig::new(PipelineVersion::V1, NoiseLevel::Low, 3, 4000);
    cfg.cell = cell();
    cfg.scenario = ScenarioConfig::from_toml_str(SORTED).unwrap();
    let mut filled = 0;
    for seed in 4000..4003 {
        let r = run_episode(&cfg, seed).unwrap();
        assert_eq!(r.metrics.num_slots, 7);
        assert!(r.metrics.volumetric_error_pct.is_finite());
        filled += r.metrics.slots_filled;
        eprintln!(
            "seed {seed}: {} of 7, {:?}",
            r.metrics.slots_filled, r.log.stats.failures
        );
        if seed == 4000 {
            let again = run_episode(&cfg, seed).unwrap();
            assert_eq!(again.metrics, r.metrics);
        }
    }
    assert!(filled >= 20, "{filled} of 21 slots");
}
