//! Issue 15: a part knocked off its cup in the goal bin often comes to rest
//! with one end on a neighbour's edge, its top face tilted 23-30 deg: too
//! far for the cup to seal on, so the re-pick of a raised part
//! ([`tightpack_scripted::correction::find_misplaced`]) passed it by and
//! the slot was lost. Traced on the scenario suite of 2026-12-25 (with
//! `examples/episode_trace`): 7 of the 8 bins of soap-no-clearance at low
//! noise with the mask that lost a slot, and all 4 of soap-3x3 at high
//! noise, ended with such a part. V1 now presses such a part down
//! at its raised end ([`tightpack_scripted::primitives::press_flat`],
//! [`CorrectionParams::max_presses`]).
//!
//! Three of those piles (soap-no-clearance, low noise, with the mask),
//! replayed with and without the press. In pile 3008 the parts pressed
//! stand on their narrow side, tilted 20-23 deg (a 95 x 36 mm top face in
//! a 95 x 68 mm slot): the press tips them onto their wide face, so a face
//! qualifies by its long side alone
//! ([`tightpack_scripted::correction::Misplaced::face_fits_slot`]); with
//! both sides checked, the pile ended 8 of 9.

use tightpack_env::config::CellConfig;
use tightpack_env::scenario::ScenarioConfig;
use tightpack_scripted::eval::{run_episode, EpisodeResult, EvalConfig};
use tightpack_scripted::noise::NoiseLevel;
use tightpack_scripted::pipeline::{FailureReason, PipelineVersion};

const NO_CLEARANCE: &str = include_str!("../../config/scenarios/soap-no-clearance.toml");

fn v1(seed: u64, max_presses: Option<usize>) -> EpisodeResult {
    let mut cfg = EvalConfig::new(PipelineVersion::V1, NoiseLevel::Low, 1, seed);
    cfg.cell = CellConfig::default();
    cfg.scenario = ScenarioConfig::from_toml_str(NO_CLEARANCE).unwrap();
    cfg.ablation.max_presses = max_presses;
    run_episode(&cfg, seed).unwrap()
}

fn presses(r: &EpisodeResult) -> usize {
    r.log
        .stats
        .failures
        .get(&FailureReason::PressedTilted.name())
        .copied()
        .unwrap_or(0)
}

#[test]
fn a_part_too_tilted_to_re_pick_is_pressed_flat_and_its_slot_is_filled() {
    // pile: (slots filled without the press, as the suite of 2026-12-25
    // recorded them)
    for (seed, before) in [(3001, 8), (3006, 7), (3008, 6)] {
        let off = v1(seed, Some(0));
        let on = v1(seed, None);
        eprintln!(
            "pile {seed}: without the press {} of 9 {:?}; with it {} of 9 {:?}",
            off.metrics.slots_filled,
            off.log.stats.failures,
            on.metrics.slots_filled,
            on.log.stats.failures
        );
        assert_eq!(presses(&off), 0, "pile {seed}: max_presses 0 presses");
        assert_eq!(off.metrics.slots_filled, before, "pile {seed}");
        assert!(presses(&on) >= 1, "pile {seed}: no press");
        assert_eq!(on.metrics.slots_filled, 9, "pile {seed}");
        assert_eq!(on.log.terminal_failure, None, "pile {seed}");
    }
}

#[test]
fn the_press_budget_is_validated_by_name() {
    let mut cfg = EvalConfig::new(PipelineVersion::V1, NoiseLevel::Low, 1, 0);
    cfg.ablation.max_presses = Some(21);
    let e = cfg.ablation.validate().unwrap_err().to_string();
    assert!(
        e.contains("ablation.max_presses") && e.contains("[0, 20]"),
        "{e}"
    );
    cfg.ablation.max_presses = Some(20);
    assert!(cfg.ablation.validate().is_ok());
}
