//! The evaluation harness over `build_scenario` piles: deterministic and
//! independent of the thread count; bad scenarios fail before running. The
//! 20-episode acceptance run is `#[ignore]`d (use the `eval` example).

use tightpack_scripted::eval::{evaluate, format_table, EvalConfig};
use tightpack_scripted::noise::NoiseLevel;
use tightpack_scripted::pipeline::PipelineVersion;

#[test]
fn eval_is_deterministic_and_thread_independent() {
    let mut cfg = EvalConfig::new(PipelineVersion::V5, NoiseLevel::Low, 2, 11);
    cfg.threads = 1;
    let a = evaluate(&cfg).unwrap();
    cfg.threads = 2;
    let b = evaluate(&cfg).unwrap();
    assert_eq!(a.per_episode.len(), 2);
    for (x, y) in a.per_episode.iter().zip(&b.per_episode) {
        assert_eq!(x.metrics, y.metrics);
        assert_eq!(x.log, y.log);
        assert_eq!(x.sim_time_s, y.sim_time_s);
    }
    let json = serde_json::to_value(&a).unwrap();
    for k in [
        "pipeline",
        "noise",
        "episodes",
        "transfer_success_rate",
        "slots_filled_rate",
        "volumetric_error_pct",
        "adi_mm_mean",
        "pose_recall",
        "topples_per_bin",
        "corrections_per_bin",
        "picks_per_transfer",
        "robot_time_s_per_bin",
        "wall_time_s_per_bin",
        "failures",
    ] {
        assert!(json.get(k).is_some(), "missing key {k}");
    }
    for k in ["5", "10", "20"] {
        assert!(json["pose_recall"].get(k).is_some());
    }
    assert!(format_table(&[a]).contains("v5"));
}

#[test]
fn zero_episodes_is_an_error() {
    let cfg = EvalConfig::new(PipelineVersion::V1, NoiseLevel::Low, 0, 0);
    assert!(evaluate(&cfg).is_err());
}

#[test]
#[ignore = "20 episodes x 5 pipelines: long; run the eval example instead"]
fn acceptance_20_episodes() {
    let mut reports = Vec::new();
    for v in PipelineVersion::ALL {
        let mut cfg = EvalConfig::new(v, NoiseLevel::Low, 20, 0);
        cfg.threads = 2;
        reports.push(evaluate(&cfg).unwrap());
    }
    println!("{}", format_table(&reports));
    assert_eq!(reports[0].all_slots_filled_rate, 1.0);
    assert!(reports[0].pose_recall["10"] >= 0.95);
    assert!(reports[0].volumetric_error_pct < reports[1].volumetric_error_pct);
    assert!(reports[1].volumetric_error_pct < reports[2].volumetric_error_pct);
}
