//! Batch contracts: thread-count and batch-size independence, per-env seeds,
//! deterministic (cached) reset.

use nalgebra::Vector3;
use tightpack_env::batch::BatchSim;
use tightpack_env::config::CellConfig;
use tightpack_env::scenario::ScenarioConfig;

fn sc() -> ScenarioConfig {
    ScenarioConfig::from_toml_str("count = 3\n").unwrap()
}

/// Give every env's tool a seed-dependent push so that the worlds keep moving.
fn drive(b: &mut BatchSim) {
    for i in 0..b.len() {
        let e = b.env_mut(i).unwrap();
        let v = Vector3::new(0.0, 0.05 + 0.01 * (e.seed % 3) as f64, -0.02);
        e.world.set_tool_velocity(v, 0.3).unwrap();
    }
}

#[test]
fn one_and_two_threads_give_identical_worlds() {
    let cell = CellConfig::default();
    let mut a = BatchSim::new(&cell, &sc(), 4, 100, 1).unwrap();
    let mut b = BatchSim::new(&cell, &sc(), 4, 100, 2).unwrap();
    assert_eq!(a.state_hashes(), b.state_hashes());
    drive(&mut a);
    drive(&mut b);
    for _ in 0..60 {
        a.step_all();
        b.step_all();
    }
    a.step_all_n(40);
    b.step_all_n(40);
    assert_eq!(a.state_hashes(), b.state_hashes());
    // Different seeds differ.
    let h = a.state_hashes();
    for i in 1..h.len() {
        assert_ne!(h[0], h[i]);
    }
}

#[test]
fn env_zero_is_the_same_in_a_batch_of_one_and_of_eight() {
    let cell = CellConfig::default();
    let mut one = BatchSim::new(&cell, &sc(), 1, 7, 2).unwrap();
    let mut eight = BatchSim::new(&cell, &sc(), 8, 7, 2).unwrap();
    drive(&mut one);
    drive(&mut eight);
    for _ in 0..50 {
        one.step_all();
        eight.step_all();
    }
    assert_eq!(one.state_hashes()[0], eight.state_hashes()[0]);
    assert_eq!(eight.env(3).unwrap().seed, 10);
}

#[test]
fn reset_is_deterministic_and_cached_reset_equals_a_fresh_build() {
    let cell = CellConfig::default();
    let mut b = BatchSim::new(&cell, &sc(), 2, 40, 2).unwrap();
    let fresh = b.state_hashes();
    drive(&mut b);
    b.step_all_n(30);
    assert_ne!(b.state_hashes(), fresh);
    b.reset(1).unwrap();
    assert_eq!(b.state_hashes()[1], fresh[1]);
    // A new seed (built now), then the same seed again (from the cache).
    b.reset_with_seed(0, 999).unwrap();
    let h999 = b.state_hashes()[0];
    b.step_all_n(10);
    b.reset_with_seed(0, 999).unwrap();
    assert_eq!(b.state_hashes()[0], h999);
    let other = BatchSim::new(&cell, &sc(), 1, 999, 1).unwrap();
    assert_eq!(other.state_hashes()[0], h999);
    assert!(b.reset(2).is_err());
    assert!(BatchSim::new(&cell, &sc(), 0, 0, 1).is_err());
    assert!(BatchSim::new(&cell, &sc(), 1, 0, 0).is_err());
}
