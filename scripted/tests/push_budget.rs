//! The iteration budget of ADAPTIVEPUSH at the noise level high (Sec. VI-E,
//! eps = 1.25 x 2 cm): a box wedged between neighbours and a wall must reach
//! the local-minimum check and shrink its expansion, not creep along the
//! obstacles by a fraction of a millimetre per step until the budget is
//! spent.

mod push_support;

use push_support::*;
use rand::Rng;
use tightpack_scripted::push::{tight_push_place, PushFailure, PushParams};

const WALL_H: f64 = 0.11;
const THICK: f64 = 0.01;
/// The default cell's goal bin: 0.3 x 0.22 m inside, 15 and 16 mm wider
/// than the soap grid.
const INNER: [f64; 2] = [0.3, 0.22];

/// Slot (i, j) of the 3x3 grid spread evenly over the default goal bin.
fn slot(i: usize, j: usize) -> nalgebra::Vector2<f64> {
    let gx = (INNER[0] - 3.0 * SOAP[0]) / 4.0;
    let gy = (INNER[1] - 3.0 * SOAP[1]) / 4.0;
    nalgebra::Vector2::new(
        (i as f64 - 1.0) * (SOAP[0] + gx),
        (j as f64 - 1.0) * (SOAP[1] + gy),
    )
}

/// Outcomes of TIGHTPUSHPLACE for every slot of `scenes` random fills in
/// row-major order: the slots before it placed off their slots by up to
/// 6 mm and 4 deg (what fine correction leaves at the noise level high).
fn outcomes(p: &PushParams, scenes: u64) -> (usize, usize, usize) {
    let (mut ok, mut local, mut budget) = (0, 0, 0);
    for seed in 0..scenes {
        let mut r = rng(seed);
        let mut placed = Vec::new();
        for j in 0..3 {
            for i in 0..3 {
                let s = slot(i, j);
                let target = resting(s.x, s.y, 0.0);
                let mut cloud = scene_cloud(&placed, 0.002);
                add_walls(&mut cloud, INNER, WALL_H, THICK, 0.002, false);
                match tight_push_place(&cloud, &target, &soap(), WALL_H, p) {
                    Ok(_) => ok += 1,
                    Err(PushFailure::LocalMinimum { .. }) => local += 1,
                    Err(PushFailure::MaxIters { .. }) => budget += 1,
                    Err(e) => panic!("{e}"),
                }
                let dx = r.random_range(-0.006..=0.006);
                let dy = r.random_range(-0.006..=0.006);
                let dyaw = r.random_range(-4f64..=4.0).to_radians();
                placed.push(resting(s.x + dx, s.y + dy, dyaw));
            }
        }
    }
    (ok, local, budget)
}

#[test]
fn wedged_boxes_shrink_their_expansion_within_the_budget() {
    // 20 fills x 9 slots at eps = 25 mm: every slot gets its two plans.
    let high = PushParams::paper(SOAP[2], 0.02);
    assert_eq!(outcomes(&high, 20), (180, 0, 0));
}

#[test]
fn counting_any_decrease_as_progress_spends_the_budget_creeping() {
    // The rule before: a step a hair better than the best resets the
    // local-minimum check, and 18 of the same 180 slots run out of
    // iterations at the first expansion level (in the simulator these fell
    // back to a straight lowering and most were knocked off the cup).
    let any = PushParams {
        min_progress_fraction: 0.0,
        ..PushParams::paper(SOAP[2], 0.02)
    };
    let (ok, local, budget) = outcomes(&any, 20);
    assert_eq!(ok + local + budget, 180);
    assert!(budget >= 10, "{ok} {local} {budget}");
}

#[test]
fn progress_fraction_out_of_range_is_rejected() {
    let cloud = scene_cloud(&[], 0.004);
    for f in [-0.1, 1.0, f64::NAN] {
        let p = PushParams {
            min_progress_fraction: f,
            ..PushParams::paper(SOAP[2], 0.02)
        };
        assert!(matches!(
            tight_push_place(&cloud, &resting(0.0, 0.0, 0.0), &soap(), WALL_H, &p),
            Err(PushFailure::InvalidInput(_))
        ));
    }
}
