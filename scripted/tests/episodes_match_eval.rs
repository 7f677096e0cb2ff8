//! The primitive-level ids' episodes are the pipeline's runs (issue 18): on
//! the task users run (9 soap bars, the default cell) an episode ends where
//! `tightpack eval` ends a run, never on a damage contact, and it is scored
//! the same way (the `episode/*` info of the last step: the paper's metrics
//! of the final state, Sec. VI-B).
//!
//! The committed run over 50 seeds per noise level, for every id's scripted
//! action: `bench/results/episodes-vs-eval-2026-12-17.md` (the
//! `episodes_vs_eval` example).

use tightpack_env::config::CellConfig;
use tightpack_env::scenario::build_scenario;
use tightpack_scripted::cell::CameraId;
use tightpack_scripted::eval::{run_episode, EvalConfig};
use tightpack_scripted::gym::episode::{Episode, Truth};
use tightpack_scripted::gym::options::EnvOptions;
use tightpack_scripted::gym::reward::weights;
use tightpack_scripted::gym::rollout::{self, RolloutPolicy};
use tightpack_scripted::gym::sim_env::{EPISODE_STATS, TIME_PENALTY};
use tightpack_scripted::gym::{place, residual};
use tightpack_scripted::noise::NoiseLevel;
use tightpack_scripted::pipeline::{PackingTask, PipelineVersion};
use tightpack_scripted::sim_cell::CellEventCounts;

/// PackResidual-v0's zero residual is V1, so its episode is eval's run: the
/// same number of steps, and the same final-state metrics bit for bit
/// (slots filled, transfers, volumetric error of the final capture, ADI,
/// recall, and the damage contacts and drops), at low and high noise.
/// Seed 2014's pile shed a bar over B_init's wall while it settled (the
/// bar lay on the table from the start, and the episode once ended there,
/// one slot filled of 9); the scenario now drops it again, and every bar is
/// transferred.
#[test]
fn a_zero_residual_episode_is_scored_as_evals_v1_run() {
    for (noise, seed) in [
        (NoiseLevel::Low, 31),
        (NoiseLevel::High, 32),
        (NoiseLevel::Low, 2014),
    ] {
        let json = format!(r#"{{"noise": "{}", "image_size": 16}}"#, noise.name());
        let ep = rollout::run_episode(residual::ID, &json, seed, RolloutPolicy::Zero).unwrap();
        let cfg = EvalConfig::new(PipelineVersion::V1, noise, 1, seed);
        let ev = run_episode(&cfg, seed).unwrap();
        let m = &ev.metrics;
        let what = format!("{} seed {seed}: {ep:?} vs {:?}", noise.name(), ev.log);
        assert_eq!(ep.metric("final"), 1.0, "{what}");
        // The episode ends at the pipeline's end: where it finished or gave
        // up, or one step earlier when the last transfer filled every slot
        // (the env sees the success at once, the pipeline on its next step,
        // which only senses that nothing is left and moves home).
        let steps = ep.steps as usize;
        assert!(
            steps == ev.log.steps || (ev.log.completed && steps + 1 == ev.log.steps),
            "{what}"
        );
        let gave_up = ev
            .log
            .terminal_failure
            .as_ref()
            .is_some_and(|f| *f != tightpack_scripted::pipeline::FailureReason::StepBudget);
        assert_eq!(ep.terminated, ev.log.completed || gave_up, "{what}");
        assert_same_final(&ep, &ev, &what);
        // the task users run is solved, not cut short
        assert!(m.slots_filled >= 8, "{what}");
        if seed == 2014 {
            assert_eq!(
                ep.metric("transfer_success_rate"),
                1.0,
                "{what}: the bar dropped again"
            );
        }
    }
}

/// The episode's final-state metrics are eval's run's, bit for bit.
fn assert_same_final(
    ep: &rollout::RolloutEpisode,
    ev: &tightpack_scripted::eval::EpisodeResult,
    what: &str,
) {
    let m = &ev.metrics;
    assert_eq!(
        ep.metric("slots_filled_rate"),
        m.slots_filled as f64 / m.num_slots as f64,
        "{what}"
    );
    assert_eq!(
        ep.metric("transfer_success_rate"),
        m.objects_transferred as f64 / m.num_objects as f64,
        "{what}"
    );
    assert_eq!(
        ep.metric("volumetric_error_pct"),
        m.volumetric_error_pct,
        "{what}"
    );
    assert_eq!(
        ep.metric("adi_mm_mean"),
        m.adi_mm_mean.unwrap_or(0.0),
        "{what}"
    );
    for t in ["5", "10", "20"] {
        assert_eq!(
            ep.metric(&format!("recall_{t}mm")),
            m.pose_recall[t],
            "{what}: recall@{t}"
        );
    }
    assert_eq!(
        ep.metric("damage_contacts"),
        ev.damage_contacts as f64,
        "{what}"
    );
    assert_eq!(ep.metric("drops"), ev.drops as f64, "{what}");
}

/// PackPlace-v0's scripted action is V2's own placement decision (the step
/// boundary is the decision point), so its episode is eval's V2 run: the
/// same final-state metrics bit for bit on the 9-bar task at low and high
/// noise, ended where eval ends the run. Seed 2028 needs 16 pipeline steps
/// (39 before session 18, when a box beside its picks counted as a rider);
/// under a budget of 1 step per object (9, eval's `max_steps`) the env
/// truncates itself where eval stops and scores that end once.
#[test]
fn a_scripted_packplace_episode_is_evals_v2_run() {
    for (noise, seed, per_object) in [
        (NoiseLevel::Low, 31, None),
        (NoiseLevel::High, 32, None),
        (NoiseLevel::Low, 2028, Some(1usize)),
    ] {
        let budget = per_object.map_or(String::new(), |k| {
            format!(r#", "pipeline_steps_per_object": {k}"#)
        });
        let json = format!(
            r#"{{"noise": "{}", "image_size": 16{budget}}}"#,
            noise.name()
        );
        let ep = rollout::run_episode(place::ID, &json, seed, RolloutPolicy::Scripted).unwrap();
        let mut cfg = EvalConfig::new(PipelineVersion::V2, noise, 1, seed);
        cfg.max_steps = per_object.map(|k| k * 9);
        let ev = run_episode(&cfg, seed).unwrap();
        let what = format!("{} seed {seed}: {ep:?} vs {:?}", noise.name(), ev.log);
        assert_eq!(ep.metric("final"), 1.0, "{what}");
        assert_same_final(&ep, &ev, &what);
        // one step per placement decision: at least one per transfer
        assert!(ep.steps as usize >= ev.log.stats.transfers, "{what}");
        if per_object.is_some() {
            assert_eq!(
                ev.log.terminal_failure.as_ref().map(|f| f.name()),
                Some("step_budget".to_string()),
                "{what}"
            );
            assert!(!ep.terminated, "{what}");
            assert!(ev.log.stats.transfers < 9, "{what}");
        } else {
            // every bar reaches B_goal (V2 has no fine correction: at high
            // noise few end within the slot tolerance, as in the study)
            assert_eq!(ep.metric("transfer_success_rate"), 1.0, "{what}");
        }
    }
}

/// PackPrimitive-v1's scripted action is V1's own decision at each of its
/// decision points (pick, topple, placement, correction), so its episode is
/// eval's V1 run: the same final-state metrics bit for bit on the 9-bar
/// task at low and high noise, and the same corrections, ended where eval ends the run. Seed 2028
/// (17 pipeline steps with V1; 22 before session 18) under a budget of 1 per
/// object (9): the env truncates itself where eval stops.
#[test]
fn a_scripted_packprimitive_episode_is_evals_v1_run() {
    use tightpack_scripted::gym::primitive;
    for (noise, seed, per_object) in [
        (NoiseLevel::Low, 31, None),
        (NoiseLevel::High, 32, None),
        (NoiseLevel::Low, 2028, Some(1usize)),
    ] {
        let budget = per_object.map_or(String::new(), |k| {
            format!(r#", "pipeline_steps_per_object": {k}"#)
        });
        let json = format!(
            r#"{{"noise": "{}", "image_size": 16{budget}}}"#,
            noise.name()
        );
        let ep = rollout::run_episode(primitive::ID, &json, seed, RolloutPolicy::Scripted).unwrap();
        let mut cfg = EvalConfig::new(PipelineVersion::V1, noise, 1, seed);
        cfg.max_steps = per_object.map(|k| k * 9);
        let ev = run_episode(&cfg, seed).unwrap();
        let what = format!("{} seed {seed}: {ep:?} vs {:?}", noise.name(), ev.log);
        assert_eq!(ep.metric("final"), 1.0, "{what}");
        assert_same_final(&ep, &ev, &what);
        assert_eq!(ep.corrections, ev.log.stats.corrections as f64, "{what}");
        // one step per decision: a pick decision per attempt, a placement
        // decision per transfer, one per correction
        assert!(
            ep.steps as usize >= ev.log.stats.transfers * 2 + ev.log.stats.corrections,
            "{what}"
        );
        if per_object.is_some() {
            assert!(!ep.terminated, "{what}");
            assert_eq!(
                ev.log.terminal_failure.as_ref().map(|f| f.name()),
                Some("step_budget".to_string()),
                "{what}"
            );
        } else {
            assert!(ep.metric("slots_filled_rate") >= 8.0 / 9.0, "{what}");
        }
    }
}

/// A damage contact costs `weights::DAMAGE` per contact and the episode
/// goes on; what ends it is success or the policy being done.
#[test]
fn damage_is_a_reward_term_and_ends_nothing() {
    let opts = EnvOptions::from_json(r#"{"image_size": 16}"#).unwrap();
    let cell = CellConfig::default();
    let sc = build_scenario(&cell, &opts.scenario, 7).unwrap();
    let task = PackingTask::new(&cell, &opts.scenario.object, sc.target).unwrap();
    let spec = residual::spec(&opts, &cell);
    let keys = spec.info_keys.clone();
    let start = CellEventCounts::default();
    let mut ep = Episode::new(
        spec,
        &opts,
        &cell,
        &[CameraId::Init, CameraId::Goal],
        task,
        Some(Truth {
            world: &sc.world,
            events: start,
        }),
        TIME_PENALTY,
    )
    .unwrap();
    let crushed = CellEventCounts {
        possible_damage: 3,
        detached: 1,
    };
    let r = ep.end_step(
        Some(Truth {
            world: &sc.world,
            events: crushed,
        }),
        0.0,
        &[],
        false,
    );
    assert!(!r.terminated && !r.truncated, "damage ended the episode");
    let mut info = vec![0.0; keys.len()];
    ep.write_info(&mut info, &[0.0; 3]);
    let at = |k: &str| keys.iter().position(|x| x == k).unwrap();
    assert_eq!(info[at("reward/damage")], 3.0 * weights::DAMAGE);
    assert_eq!(info[at("reward/drop")], weights::DROP);
    assert!((r.reward - (3.0 * weights::DAMAGE + weights::DROP + TIME_PENALTY)).abs() < 1e-12);
    // nothing final on a step that does not end the episode
    for k in EPISODE_STATS {
        assert_eq!(info[at(k)], 0.0, "{k}");
    }
    // an object on the floor outside both bins costs FAILURE once, on the
    // step it is first seen there, and ends nothing (the pipeline goes on
    // with the other slots)
    let mut lost = sc.world.clone();
    lost.add_object(
        &opts.scenario.object,
        tightpack_env::geom::Pose::translation(0.0, 3.0, 0.02),
    )
    .unwrap();
    for (step, want) in [(0, weights::FAILURE), (1, 0.0)] {
        let r = ep.end_step(
            Some(Truth {
                world: &lost,
                events: crushed,
            }),
            0.0,
            &[],
            false,
        );
        ep.write_info(&mut info, &[0.0; 3]);
        assert_eq!(info[at("reward/failure")], want, "step {step}");
        assert!(!r.terminated, "an object out of the bins ended the episode");
        assert!(ep.object_out_of_bins());
    }
    // the policy being done ends it
    let r = ep.end_step(
        Some(Truth {
            world: &sc.world,
            events: crushed,
        }),
        0.0,
        &[],
        true,
    );
    assert!(r.terminated);
}

/// Every cell-based id's last step carries the final-state metrics, and
/// only the last: on a short episode (a step limit of 2) of each id.
#[test]
fn only_the_last_step_of_an_episode_is_scored() {
    use tightpack_scripted::gym::registry::make_env;
    for id in [
        residual::ID,
        tightpack_scripted::gym::place::ID,
        tightpack_scripted::gym::primitive::ID,
    ] {
        let mut env = make_env(
            id,
            r#"{"scenario": {"count": 2}, "image_size": 16, "max_episode_steps": 2}"#,
        )
        .unwrap();
        env.reset(3).unwrap();
        let keys = env.spec().info_keys.clone();
        let fin = keys.iter().position(|k| k == "episode/final").unwrap();
        let mut info = vec![0.0; keys.len()];
        let mut a = vec![0.0f32; env.spec().action_low.len()];
        for step in 0..2 {
            assert!(env.baseline_action(&mut a));
            let r = env.step(&a).unwrap();
            env.write_info(&mut info);
            let last = r.terminated || step == 1;
            assert_eq!(info[fin], last as u8 as f64, "{id} step {step}");
            if last {
                let vol = keys
                    .iter()
                    .position(|k| k == "episode/volumetric_error_pct")
                    .unwrap();
                assert!(info[vol].is_finite() && info[vol] >= 0.0, "{id}");
                break;
            }
        }
    }
}

/// A mixed pile into one box (soap, toothpaste, near-cubes) through the env:
/// PackResidual-v0's zero-residual episode is eval's V1 run of the same
/// scenario, final-state metrics bit for bit, and fills the products'
/// blocks (the env builds the task with every product of the target).
#[test]
fn a_mixed_pile_episode_is_evals_v1_run() {
    let scenario = r#"{"mixed": [{"object": "soap", "count": 3}, {"object": "toothpaste", "count": 2}, {"object": "cube", "count": 2}]}"#;
    let seed = 3001;
    let json = format!(r#"{{"noise": "low", "image_size": 16, "scenario": {scenario}}}"#);
    let ep = rollout::run_episode(residual::ID, &json, seed, RolloutPolicy::Zero).unwrap();
    let mut cfg = EvalConfig::new(PipelineVersion::V1, NoiseLevel::Low, 1, seed);
    cfg.scenario = serde_json::from_str(scenario).unwrap();
    let ev = run_episode(&cfg, seed).unwrap();
    let what = format!("mixed seed {seed}: {ep:?} vs {:?}", ev.log);
    assert_eq!(ev.metrics.num_slots, 7, "{what}");
    assert_same_final(&ep, &ev, &what);
    assert!(ev.metrics.slots_filled >= 6, "{what}");
}
