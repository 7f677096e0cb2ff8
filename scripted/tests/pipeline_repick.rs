//! The re-pick from the goal bin (`correction::find_misplaced`, not in the
//! paper): a part fine correction cannot fix, because it stands on its end,
//! is picked out of B_goal and put back into B_init, and the pipeline packs
//! it from there. Here an extra bar stands on its end in the middle of
//! B_goal from the start (as after a knock-off), the other eight lie in
//! B_init: V1 takes the standing bar out after its first placement, frees
//! no slot (every placed slot shows its own face) and fills all nine slots
//! (ground truth); with the check off, the standing bar stays and its slot
//! is lost.

use std::f64::consts::FRAC_PI_2;
use tightpack_env::config::CellConfig;
use tightpack_env::geom::pose_xyz_rpy;
use tightpack_env::metrics::assign_slots;
use tightpack_env::world::SimWorld;
use tightpack_scripted::eval::placed_objects;
use tightpack_scripted::noise::NoiseLevel;
use tightpack_scripted::pipeline::{
    run_policy, PackingTask, PipelineParams, PipelineVersion, RunLog, ScriptedPipeline,
};

mod pile_support;

/// Slots within 10 mm ADI of an object (ground truth).
fn slots_filled(world: &SimWorld, task: &PackingTask) -> usize {
    assign_slots(&task.target, &placed_objects(world))
        .iter()
        .filter(|m| m.as_ref().is_some_and(|m| m.adi_m < 0.01))
        .count()
}

fn run(seed: u64, repick: bool) -> (RunLog, usize) {
    let cfg = CellConfig::default();
    let mut world = pile_support::random_pile(&cfg, 8, seed);
    let task = pile_support::soap_grid_task(&cfg, 9);
    // the ninth bar on its end (long axis vertical) over the middle slot
    let mid = task.target.slots[4].pose.translation.vector;
    let size = task.size_m;
    let floor_z = mid.z - size.z / 2.0;
    let i = world
        .add_object(
            "soap",
            pose_xyz_rpy(
                [mid.x, mid.y, floor_z + size.x / 2.0],
                [0.0, FRAC_PI_2, 0.3],
            ),
        )
        .unwrap();
    world.settle(500);
    let stands = world.object_pose(i).translation.vector.z;
    assert!(
        (stands - (floor_z + size.x / 2.0)).abs() < 0.003,
        "the bar settled standing: z {stands}"
    );
    let mut cell = pile_support::sim_cell(world, seed, NoiseLevel::None);
    let mut params = PipelineParams::paper(&task, NoiseLevel::None);
    if !repick {
        params.correction.repick_rise_fraction = 0.0;
    }
    let mut p = ScriptedPipeline::new(PipelineVersion::V1, params, NoiseLevel::None);
    let log = run_policy(&mut p, &mut cell, &task, seed, 6 * 9);
    let filled = slots_filled(cell.world(), &task);
    (log, filled)
}

#[test]
fn a_bar_standing_on_its_end_in_the_goal_bin_is_taken_out_and_packed() {
    let (log, filled) = run(2, true);
    let f = &log.stats.failures;
    assert!(log.completed, "{log:?}");
    assert!(
        f.get("misplaced_in_goal").copied().unwrap_or(0) >= 1,
        "{f:?}"
    );
    assert!(log.stats.transfers >= 8, "{log:?}");
    assert_eq!(filled, 9, "{log:?}");
    // without the check, the standing bar keeps its place
    let (off, filled_off) = run(2, false);
    assert!(!off.stats.failures.contains_key("misplaced_in_goal"));
    assert!(filled_off < 9, "{off:?}");
}
