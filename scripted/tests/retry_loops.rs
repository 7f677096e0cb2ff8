//! Issue 15: "No retry loops: a failure repeated on the same object changes
//! the strategy (another object, another pick point, a topple, a push) or
//! gives up with a named reason within a few attempts."
//!
//! Two piles of the scenario suite on which V1 used to spend the step budget
//! on one object, each replayed here against the rules that end the loop:
//! - the sorted pile, seed 3001 (low noise): a toothpaste box leaning on
//!   B_init's rim, its upper end near every pick, made each pick a "double
//!   lift" (the paper's one-box test of the held segment, Sec. IV-B), then
//!   [`FailureReason::RepeatedDoubleLift`] nudged the pile 28 steps in a row
//!   (3 of 7 slots). The post-pick check now looks again without the pixels
//!   that did not move since the pick's sensing capture.
//! - toothpaste-long, seed 3000 (low noise, no mask): a box on its narrow
//!   side slid instead of tipping under the rigid push topple and was pushed
//!   back and forth 23 times (5 of 6 slots). Now at most
//!   [`MAX_PUSH_TOPPLES_AT`] pushes at one place, then the cup and TOPPLE.
//! - V4 pile 72 of the default task nudged after repeated double lifts 51
//!   times; mixed-three pile 3006 without the mask nudged a pile that never
//!   changed 36 times. Both now give up by name after a few nudges.

use tightpack_env::config::CellConfig;
use tightpack_env::scenario::ScenarioConfig;
use tightpack_scripted::eval::{run_episode, EpisodeResult, EvalConfig};
use tightpack_scripted::noise::NoiseLevel;
use tightpack_scripted::pipeline::{
    FailureReason, PipelineVersion, MAX_NUDGES_IN_A_ROW, MAX_PUSH_TOPPLES_AT,
    MAX_REPEATED_DOUBLE_LIFT_NUDGES,
};

const TWO_BIN_CELL: &str = include_str!("../../config/cell-two-goal-bins.toml");
const SORTED: &str = include_str!("../../config/scenarios/sorted-soap-toothpaste.toml");
const TOOTHPASTE: &str = include_str!("../../config/scenarios/toothpaste-long.toml");
const MIXED_THREE: &str = include_str!("../../config/scenarios/mixed-three.toml");

fn v1(cell: CellConfig, scenario: &str, seed: u64, mask: bool) -> EpisodeResult {
    let mut cfg = EvalConfig::new(PipelineVersion::V1, NoiseLevel::Low, 1, seed);
    cfg.cell = cell;
    cfg.scenario = ScenarioConfig::from_toml_str(scenario).unwrap();
    cfg.provide_mask = mask;
    run_episode(&cfg, seed).unwrap()
}

fn count(r: &EpisodeResult, f: FailureReason) -> usize {
    r.log.stats.failures.get(&f.name()).copied().unwrap_or(0)
}

#[test]
fn a_box_leaning_beside_the_picks_is_no_double_lift_and_the_sorted_pile_packs() {
    let r = v1(
        CellConfig::from_toml_str(TWO_BIN_CELL).unwrap(),
        SORTED,
        3001,
        true,
    );
    eprintln!(
        "{} of {} in {} steps, {:?}",
        r.metrics.slots_filled, r.metrics.num_slots, r.log.steps, r.log.stats.failures
    );
    assert_eq!(r.metrics.num_slots, 7);
    assert_ne!(r.log.terminal_failure, Some(FailureReason::StepBudget));
    // before: 9 double lifts, 14 repeated-double-lift nudges, 3 slots
    assert!(count(&r, FailureReason::DoubleLift) <= 3);
    assert_eq!(count(&r, FailureReason::RepeatedDoubleLift), 0);
    assert_eq!(r.metrics.slots_filled, 7);
}

#[test]
fn a_box_that_slides_instead_of_tipping_is_pushed_a_bounded_number_of_times() {
    let r = v1(CellConfig::default(), TOOTHPASTE, 3000, false);
    eprintln!(
        "{} of {} in {} steps, {:?}",
        r.metrics.slots_filled, r.metrics.num_slots, r.log.steps, r.log.stats.failures
    );
    assert_ne!(r.log.terminal_failure, Some(FailureReason::StepBudget));
    // before: 23 push topples, 14 of them in a row on one box
    assert!(count(&r, FailureReason::PushToppled) <= 2 * MAX_PUSH_TOPPLES_AT);
    // the pile packed 6 of 6 until pulls turned past the cup's twist lag
    // (CorrectionParams::pull_yaw_overshoot_fraction); since then it ends
    // 5 of 6 (4 knock-offs in B_goal, 2 correction timeouts): a lost slot,
    // not a retry loop
    assert!(r.metrics.slots_filled + 1 >= r.metrics.num_slots);
}

/// V4 (no topple) on pile 72 of the default task without noise: every
/// candidate left had lifted another bar along twice, and the nudge that
/// followed was repeated 51 times until the step budget. Now it nudges
/// [`MAX_REPEATED_DOUBLE_LIFT_NUDGES`] times, then gives up by name.
#[test]
fn repeated_double_lifts_give_up_by_name_after_a_few_nudges() {
    let cfg = EvalConfig::new(PipelineVersion::V4, NoiseLevel::None, 1, 72);
    let r = run_episode(&cfg, 72).unwrap();
    eprintln!(
        "{} of {} in {} steps, {:?}",
        r.metrics.slots_filled, r.metrics.num_slots, r.log.steps, r.log.stats.failures
    );
    assert_eq!(
        r.log.terminal_failure,
        Some(FailureReason::RepeatedDoubleLift)
    );
    // the nudging decisions, the one that gave up, and the terminal count
    assert_eq!(
        count(&r, FailureReason::RepeatedDoubleLift),
        MAX_REPEATED_DOUBLE_LIFT_NUDGES + 2
    );
    assert!(r.log.steps < 20, "{} steps (before: 54)", r.log.steps);
}

/// mixed-three, pile 3006, low noise, no mask: two toothpaste boxes side by
/// side on their narrow face form one segment, no pick is found, and the
/// pile was nudged 36 times until the step budget without changing. Now
/// [`MAX_NUDGES_IN_A_ROW`] nudges, then the run ends by name.
#[test]
fn nudges_that_change_nothing_end_by_name() {
    let r = v1(CellConfig::default(), MIXED_THREE, 3006, false);
    eprintln!(
        "{} of {} in {} steps, {:?}",
        r.metrics.slots_filled, r.metrics.num_slots, r.log.steps, r.log.stats.failures
    );
    assert_eq!(r.log.terminal_failure, Some(FailureReason::RepeatedNudges));
    assert_eq!(count(&r, FailureReason::Nudged), MAX_NUDGES_IN_A_ROW);
    assert!(r.log.steps < 20, "{} steps (before: 42)", r.log.steps);
    // the default pile 16 needs several presses in a row to flatten a bar
    // (5 before the push planner's progress rule of session 19, 4 since),
    // and still gets them
    let cfg = EvalConfig::new(PipelineVersion::V1, NoiseLevel::Low, 1, 16);
    let r = run_episode(&cfg, 16).unwrap();
    eprintln!(
        "pile 16: {} of {}, {:?}",
        r.metrics.slots_filled, r.metrics.num_slots, r.log.stats.failures
    );
    let presses = count(&r, FailureReason::Nudged);
    assert!((3..MAX_NUDGES_IN_A_ROW).contains(&presses), "{presses}");
    assert!(r.metrics.slots_filled >= 8);
    assert_ne!(r.log.terminal_failure, Some(FailureReason::RepeatedNudges));
}
