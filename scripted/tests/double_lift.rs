//! A pick that lifts a second object along (the post-pick check's double
//! lift, Sec. IV-B) must not be retried until the step budget ends the run.
//!
//! Reference: seeds 2022, 2028 and 2031 of the 50-pile study
//! (`bench/results/episodes-vs-eval-2026-12-17.md`, V2, low noise) spent
//! the whole budget of 54 pipeline steps on 48-49 double lifts of the same
//! topple candidate (a tilted bar riding on it) and placed 3-4 of 9 bars.
//! Now a place that lifted another object goes after the other candidates,
//! and after [`REPEATED_DOUBLE_LIFTS`] double lifts there the pipeline
//! nudges the highest object instead of picking again.

use tightpack_scripted::eval::{run_episode, EvalConfig};
use tightpack_scripted::noise::NoiseLevel;
use tightpack_scripted::pipeline::{PipelineVersion, REPEATED_DOUBLE_LIFTS};

#[test]
fn repeated_double_lifts_change_the_strategy_and_the_bin_gets_packed() {
    let mut double_lifts = 0;
    for seed in [2022u64, 2028, 2031] {
        let cfg = EvalConfig::new(PipelineVersion::V2, NoiseLevel::Low, 1, seed);
        let ev = run_episode(&cfg, seed).unwrap();
        let s = &ev.log.stats;
        let what = format!("seed {seed}: {:?}", ev.log);
        let count = |k: &str| s.failures.get(k).copied().unwrap_or(0);
        assert_eq!(ev.log.terminal_failure, None, "{what}");
        assert_eq!(s.transfers, 9, "{what}");
        // every double lift is followed by another candidate or, once a
        // place has lifted a rider REPEATED_DOUBLE_LIFTS times, by a nudge:
        // never the same pick dozens of times
        assert!(count("double_lift") <= 10, "{what}");
        assert!(count("repeated_double_lift") <= count("nudged"), "{what}");
        double_lifts += count("double_lift");
    }
    // Until session 18 seed 2028's "rider" only came off when pressed (the
    // repeated-double-lift branch). Most of those double lifts were a box
    // beside the pick that the post-pick check took for a rider; with its
    // second look (pixels that did not move are not lifted along) they are
    // gone, and the branch is exercised by
    // `retry_loops.rs::repeated_double_lifts_give_up_by_name_after_a_few_nudges`.
    assert!(double_lifts <= 30);
    assert_eq!(REPEATED_DOUBLE_LIFTS, 2);
}
