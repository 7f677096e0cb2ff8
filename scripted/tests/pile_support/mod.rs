//! Shared by the simulation tests: a seeded random pile of soap bars dropped
//! into the source bin and settled (independent of the scenario builder),
//! the default soap task over it and a simulated cell.

// each test binary uses a part of this module
#![allow(dead_code)]

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tightpack_env::arrangement::{plan_grid, StableFace};
use tightpack_env::config::CellConfig;
use tightpack_env::geom::pose_xyz_rpy;
use tightpack_env::world::SimWorld;
use tightpack_scripted::noise::NoiseLevel;
use tightpack_scripted::pipeline::PackingTask;
use tightpack_scripted::sim_cell::{SimCell, SimCellOptions};

/// Drop `n` soap bars one by one at random positions and orientations near
/// the middle of the source bin, letting each settle briefly, then settle.
pub fn random_pile(cfg: &CellConfig, n: usize, seed: u64) -> SimWorld {
    let mut world = SimWorld::new(cfg).unwrap();
    let c = cfg.init_bin.pose.xyz_m;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    for k in 0..n {
        let x = c[0] + rng.random_range(-0.08..0.08);
        let y = c[1] + rng.random_range(-0.15..0.15);
        let rpy = [
            rng.random_range(-0.3..0.3),
            rng.random_range(-0.3..0.3),
            rng.random_range(-3.1..3.1),
        ];
        world
            .add_object("soap", pose_xyz_rpy([x, y, 0.02 + 0.04 * k as f64], rpy))
            .unwrap();
        world.settle(300);
    }
    world.settle(2000);
    world
}

/// The task of packing `count` soap bars wide face down into `cfg`'s goal
/// bin as a grid.
pub fn soap_grid_task(cfg: &CellConfig, count: usize) -> PackingTask {
    let target = plan_grid(
        &cfg.goal_bin,
        cfg.object("soap").unwrap(),
        StableFace::Wide,
        count,
    )
    .unwrap();
    PackingTask::new(cfg, "soap", target).unwrap()
}

/// A simulated cell over `world` with `seed` and perception noise `noise`.
pub fn sim_cell(world: SimWorld, seed: u64, noise: NoiseLevel) -> SimCell {
    SimCell::new(
        world,
        SimCellOptions {
            seed,
            noise,
            ..SimCellOptions::default()
        },
    )
    .unwrap()
}
