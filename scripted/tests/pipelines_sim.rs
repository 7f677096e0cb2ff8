//! End-to-end pipelines in simulation (Sec. VI-C): V1 on a random pile of 9
//! soap bars into a 3x3 grid under low noise fills every slot; V4 declares
//! failure on a pile where no object shows a valid face while V1 completes it.
//! Piles come from `pile_support::random_pile` (seeded).

use tightpack_env::config::CellConfig;
use tightpack_env::geom::pose_xyz_rpy;
use tightpack_env::metrics::adi_m;
use tightpack_env::world::SimWorld;
use tightpack_scripted::noise::NoiseLevel;
use tightpack_scripted::pipeline::{
    run_policy, FailureReason, PackingTask, PipelineParams, PipelineVersion, ScriptedPipeline,
};
use tightpack_scripted::sim_cell::SimCell;

mod pile_support;

fn run(
    v: PipelineVersion,
    seed: u64,
) -> (tightpack_scripted::pipeline::RunLog, SimCell, PackingTask) {
    let cfg = CellConfig::default();
    let world = pile_support::random_pile(&cfg, 9, seed);
    let task = pile_support::soap_grid_task(&cfg, 9);
    let mut cell = pile_support::sim_cell(world, seed, NoiseLevel::Low);
    let mut p = ScriptedPipeline::new(
        v,
        PipelineParams::paper(&task, NoiseLevel::Low),
        NoiseLevel::Low,
    );
    let log = run_policy(&mut p, &mut cell, &task, seed, 60);
    (log, cell, task)
}

fn filled_within(cell: &SimCell, task: &PackingTask, eps_m: f64) -> usize {
    let w = cell.world();
    task.target
        .slots
        .iter()
        .filter(|slot| {
            (0..w.num_objects())
                .map(|i| adi_m(&w.object_info(i).size_m, &slot.pose, &w.object_pose(i)))
                .fold(f64::INFINITY, f64::min)
                < eps_m
        })
        .count()
}

/// V1 on random piles of 9 bars, low noise: every object is transferred
/// and every slot holds an object within 10 mm ADI (Eq. 1, ground truth).
/// (The 20-episode acceptance run over the eval scenarios is the `eval`
/// example; see NOTES.md for its figures.)
#[test]
fn v1_low_noise_fills_every_slot() {
    for seed in [1, 2] {
        let (log, cell, task) = run(PipelineVersion::V1, seed);
        println!("seed {seed}: {log:?}");
        assert!(log.completed, "seed {seed}: {:?}", log.terminal_failure);
        assert_eq!(log.stats.transfers, 9, "seed {seed}");
        let filled = filled_within(&cell, &task, 0.01);
        assert_eq!(filled, 9, "seed {seed}: {filled}/9 slots within 10 mm");
    }
}

/// Three bars standing on their narrow faces: no valid (wide) face visible.
fn no_valid_face_pile(seed: u64) -> (SimCell, PackingTask) {
    let cfg = CellConfig::default();
    let mut world = SimWorld::new(&cfg).unwrap();
    let c = cfg.init_bin.pose.xyz_m;
    for k in 0..3 {
        let y = c[1] - 0.12 + 0.12 * k as f64;
        world
            .add_object(
                "soap",
                pose_xyz_rpy(
                    [c[0] + 0.03 * (k as f64 - 1.0), y, 0.035],
                    [std::f64::consts::FRAC_PI_2, 0.0, 0.2 * k as f64],
                ),
            )
            .unwrap();
    }
    world.settle(2000);
    let task = pile_support::soap_grid_task(&cfg, 3);
    let cell = pile_support::sim_cell(world, seed, NoiseLevel::Low);
    (cell, task)
}

#[test]
fn v4_declares_failure_where_v1_does_not() {
    let (mut cell, task) = no_valid_face_pile(3);
    let mut v4 = ScriptedPipeline::new(
        PipelineVersion::V4,
        PipelineParams::paper(&task, NoiseLevel::Low),
        NoiseLevel::Low,
    );
    let log = run_policy(&mut v4, &mut cell, &task, 3, 20);
    assert_eq!(log.terminal_failure, Some(FailureReason::NoValidFace));
    assert_eq!(log.stats.transfers, 0);

    let (mut cell, task) = no_valid_face_pile(3);
    let mut v1 = ScriptedPipeline::new(
        PipelineVersion::V1,
        PipelineParams::paper(&task, NoiseLevel::Low),
        NoiseLevel::Low,
    );
    let log = run_policy(&mut v1, &mut cell, &task, 3, 20);
    assert!(log.completed, "{log:?}");
    assert!(log.stats.topples >= 3, "{log:?}");
}
