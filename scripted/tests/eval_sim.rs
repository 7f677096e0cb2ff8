//! The evaluation harness over `build_scenario` piles: deterministic and
//! independent of the thread count; bad scenarios fail before running. The
//! 20-episode acceptance run is `#[ignore]`d (use the `eval` example).

use tightpack_scripted::eval::{evaluate, format_table, EvalConfig};
use tightpack_scripted::noise::NoiseLevel;
use tightpack_scripted::pipeline::{FailureReason, PipelineVersion};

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

/// The acceptance run of issue 3 (Sec. VI-C): 20 seeded piles of 9 bars,
/// low noise. Measured 2026-12-14 (release, `eval --pipeline all --episodes
/// 20 --seed 0 --noise low`, bench/results/eval-2026-12-17-low-20.json):
/// V1 fills every slot in 18/20 (seed 16: one bar placed out of
/// tolerance; seed 19: a bar riding on the one picked came off during the
/// double-lift set-down and fell outside both bins), recall@10 0.99,
/// volumetric error 0.57 % < V2 1.35 % < V3 3.97 %; V5 transfers 0.91 with
/// ADI 60 mm (the worst); V4 fails with no_valid_face on 20/20 piles, on
/// most of which V1 completes. (Until 2026-12-17 the perception noise drew
/// the scenario's random stream and V1 filled 20/20; `env::seeds`.)
#[test]
#[ignore = "20 episodes x 5 pipelines: about 4 min in release, 20+ min in the dev profile"]
fn acceptance_20_episodes() {
    let mut reports = Vec::new();
    for v in PipelineVersion::ALL {
        let mut cfg = EvalConfig::new(v, NoiseLevel::Low, 20, 0);
        cfg.threads = 2;
        reports.push(evaluate(&cfg).unwrap());
    }
    println!("{}", format_table(&reports));
    assert!(reports[0].all_slots_filled_rate >= 0.9);
    assert!(reports[0].pose_recall["10"] >= 0.95);
    assert!(reports[0].volumetric_error_pct < reports[1].volumetric_error_pct);
    assert!(reports[1].volumetric_error_pct < reports[2].volumetric_error_pct);
    // V5 transfers objects, with the worst accuracy of all
    assert!(reports[4].transfer_success_rate > 0.5);
    for r in &reports[..4] {
        assert!(reports[4].adi_mm_mean > r.adi_mm_mean, "{}", r.pipeline);
    }
    // V4 declares failure (no valid face) on piles V1 completes
    let v4_failed: Vec<u64> = reports[3]
        .per_episode
        .iter()
        .filter(|e| e.log.terminal_failure == Some(FailureReason::NoValidFace))
        .map(|e| e.seed)
        .collect();
    assert!(!v4_failed.is_empty());
    let v1_completed = reports[0]
        .per_episode
        .iter()
        .filter(|e| v4_failed.contains(&e.seed) && e.log.completed)
        .count();
    assert!(v1_completed as f64 >= 0.9 * v4_failed.len() as f64);
}
