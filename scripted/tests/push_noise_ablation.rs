//! The paper's Fig. 9 (middle) trend as a pure geometry check: the bar is
//! lowered at the ADAPTIVEPUSH pre-push pose, but where it truly ends up is
//! that pose perturbed by the noise level (Sec. VI-E). The lowering is
//! collision-free when the true footprint does not overlap any true
//! neighbour. With the expansion at or above the noise level the lowering is
//! collision-free in >= 99 % of seeded trials; with no expansion under high
//! noise it is not.

mod push_support;

use push_support::*;
use tightpack_scripted::noise::{NoiseLevel, NoiseModel};
use tightpack_scripted::push::{adaptive_push, PushParams};

const TRIALS: u64 = 300;

/// Fraction of collision-free lowerings with expansion `k x` the level's
/// translation bound.
fn free_rate(level: NoiseLevel, k: f64) -> f64 {
    let size = soap();
    let target = grid_slot(1, 1);
    let mut free = 0u64;
    for seed in 0..TRIALS {
        // Earlier placements, each off its slot by up to 4 mm and 3°.
        let mut r = rng(1000 + seed);
        let nbs = offset_neighbours(&mut r, &PLACED_BEFORE_CENTRE, 0.004, 3f64.to_radians());
        let cloud = scene_cloud(&nbs, 0.002);
        let params = PushParams::paper(size.z, k * level.max_translation_m());
        let Ok(plan) = adaptive_push(&cloud, &target, &size, &params) else {
            continue;
        };
        let mut noise = NoiseModel::new(level, seed);
        let truth = noise.perturb_pose(&plan.pre_push);
        let me = corners(&truth, &size);
        if nbs
            .iter()
            .all(|nb| overlap_depth(&me, &corners(nb, &size)) < 1e-4)
        {
            free += 1;
        }
    }
    free as f64 / TRIALS as f64
}

#[test]
fn expansion_at_noise_level_makes_lowering_safe() {
    let mut table = Vec::new();
    for level in [NoiseLevel::Low, NoiseLevel::High] {
        let rates: Vec<f64> = [0.0, 0.5, 1.0, 1.25]
            .iter()
            .map(|&k| free_rate(level, k))
            .collect();
        println!("{level}: free rate at eps = 0, 0.5, 1.0, 1.25 x noise: {rates:?}");
        table.push(rates);
    }
    let (low, high) = (&table[0], &table[1]);
    assert!(low[3] >= 0.99, "low noise, eps = 1.25 x: {}", low[3]);
    assert!(low[2] >= 0.99, "low noise, eps = 1.0 x: {}", low[2]);
    assert!(
        high[3] >= 0.99 && high[2] >= 0.99,
        "high noise, eps >= noise: {high:?}"
    );
    assert!(
        high[0] < 0.9,
        "high noise, eps = 0 should collide often: {}",
        high[0]
    );
    for rates in &table {
        assert!(
            rates[0] <= rates[1] && rates[1] <= rates[3],
            "monotone in eps: {rates:?}"
        );
    }
}
