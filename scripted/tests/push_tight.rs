//! TIGHTPUSHPLACE (Alg. 3) in a no-clearance bin (Sec. VI-D): the bin's inner
//! size is exactly the 3x3 grid's footprint, so a corner slot has walls on
//! two sides and placed neighbours, a little off their slots, on the others.

mod push_support;

use nalgebra::Vector3;
use push_support::*;
use tightpack_env::PointCloud;
use tightpack_scripted::push::{
    adaptive_push, classify_wall_points, tight_push_place, PushFailure, PushParams,
};

const WALL_H: f64 = 0.11;
const THICK: f64 = 0.01;

fn inner() -> [f64; 2] {
    [3.0 * SOAP[0], 3.0 * SOAP[1]]
}

/// Every slot but (2, 2) filled; the two neighbours of (2, 2) intrude 3 mm
/// into it.
fn scene(mask_free: bool) -> PointCloud {
    let mut nbs = Vec::new();
    for j in 0..3 {
        for i in 0..3 {
            let s = grid_slot(i, j).translation.vector;
            match (i, j) {
                (2, 2) => continue,
                (1, 2) => nbs.push(resting(s.x + 0.003, s.y, 0.0)),
                (2, 1) => nbs.push(resting(s.x, s.y + 0.003, 0.0)),
                _ => nbs.push(resting(s.x, s.y, 0.0)),
            }
        }
    }
    let mut cloud = scene_cloud(&nbs, 0.002);
    add_walls(&mut cloud, inner(), WALL_H, THICK, 0.002, mask_free);
    if mask_free {
        cloud.mask.iter_mut().for_each(|m| *m = 0);
    }
    cloud
}

fn params() -> PushParams {
    PushParams::paper(SOAP[2], 0.01)
}

#[test]
fn first_push_goes_into_the_walls_of_a_corner_slot() {
    for mask_free in [false, true] {
        let cloud = scene(mask_free);
        let target = grid_slot(2, 2);
        let p = params();
        let plans = tight_push_place(&cloud, &target, &soap(), WALL_H, &p)
            .unwrap_or_else(|e| panic!("mask_free {mask_free}: {e}"));
        assert_eq!(plans.len(), 2);
        let high = &plans[0];
        // Line 1-2: at the target raised clear of the neighbours (their tops
        // 36 mm above the target's bottom) by the clearance, h = 0.
        let z = target.translation.vector.z + SOAP[2] + p.high_clearance_m;
        assert!((high.pre_push.translation.vector.z - z).abs() < 1e-12);
        assert!((high.end.translation.vector.z - z).abs() < 1e-12);
        // The expanded box is pushed off the +x and +y walls, so the push
        // goes into both walls, each by at least the expansion.
        assert!(
            high.push_m.x >= p.expansion_m && high.push_m.y >= p.expansion_m,
            "mask_free {mask_free}: first push {:?}",
            high.push_m
        );
        assert!(high.push_m.norm() < 0.03);
        assert_eq!(high.expansion_m, p.expansion_m);

        // Line 3: at the target raised by h, walls compliant: clear of every
        // neighbour, into the walls by at most the yield.
        let low = &plans[1];
        let t = low.pre_push.translation.vector;
        assert!((t.z - (target.translation.vector.z + p.raise_m)).abs() < 1e-12);
        let walls = classify_wall_points(&cloud, WALL_H, p.wall_rim_tolerance_m);
        let bottom = t.z - SOAP[2] / 2.0;
        let hx = SOAP[0] / 2.0 + low.expansion_m;
        let hy = SOAP[1] / 2.0 + low.expansion_m;
        let hits = cloud
            .points_m
            .iter()
            .zip(&walls)
            .filter(|(q, w)| {
                !**w && q.z > bottom && (q.x - t.x).abs() < hx && (q.y - t.y).abs() < hy
            })
            .count();
        assert_eq!(hits, 0, "mask_free {mask_free}");
        let into_x = t.x + SOAP[0] / 2.0 - inner()[0] / 2.0;
        let into_y = t.y + SOAP[1] / 2.0 - inner()[1] / 2.0;
        assert!(into_x <= p.wall_yield_m + 1e-9 && into_y <= p.wall_yield_m + 1e-9);
        assert!(
            into_x > 0.0 || into_y > 0.0,
            "leans into a wall to clear the neighbours"
        );
        // The final push goes towards the corner too.
        assert!(low.push_m.x <= 0.0 && low.push_m.y <= 0.0 && low.push_m.norm() > 0.0);
    }
}

#[test]
fn plain_adaptive_push_cannot_place_the_corner_slot() {
    // Without the wall compliance the slot is boxed in: a typed failure.
    let cloud = scene(false);
    let err = adaptive_push(&cloud, &grid_slot(2, 2), &soap(), &params()).unwrap_err();
    assert!(
        matches!(
            err,
            PushFailure::LocalMinimum { .. } | PushFailure::MaxIters { .. }
        ),
        "{err:?}"
    );
}

#[test]
fn wall_classification_without_masks() {
    let cloud = scene(true);
    let walls = classify_wall_points(&cloud, WALL_H, 0.01);
    let (hx, hy) = (inner()[0] / 2.0, inner()[1] / 2.0);
    for (q, w) in cloud.points_m.iter().zip(&walls) {
        // Rim points and inner-face points above the objects are walls.
        let on_wall = (q.x.abs() >= hx - 1e-9 || q.y.abs() >= hy - 1e-9)
            && q.x.abs() <= hx + THICK + 1e-9
            && q.y.abs() <= hy + THICK + 1e-9
            && q.z > SOAP[2] + 0.001;
        if on_wall {
            assert!(*w, "{q:?}");
        }
        // Points more than 10 mm inside the walls never are.
        if q.x.abs() < hx - 0.0101 && q.y.abs() < hy - 0.0101 {
            assert!(!*w, "{q:?}");
        }
    }
}

#[test]
fn centre_slot_has_no_wall_push() {
    // An empty no-clearance bin: the centre slot is far from every wall, so
    // both plans are trivial; a corner slot still gets the wall push.
    let mut empty = PointCloud::default();
    add_walls(&mut empty, inner(), WALL_H, THICK, 0.002, false);
    let p = tight_push_place(&empty, &grid_slot(1, 1), &soap(), WALL_H, &params()).unwrap();
    assert_eq!(p[0].push_m, Vector3::zeros());
    assert_eq!(p[1].push_m, Vector3::zeros());
    let c = tight_push_place(&empty, &grid_slot(0, 0), &soap(), WALL_H, &params()).unwrap();
    assert!(c[0].push_m.x <= -params().expansion_m && c[0].push_m.y <= -params().expansion_m);
    assert_eq!(c[1].push_m, Vector3::zeros());
}

#[test]
fn bad_container_height() {
    let cloud = scene(false);
    for h in [0.0, -0.1, f64::NAN, f64::INFINITY] {
        assert!(matches!(
            tight_push_place(&cloud, &grid_slot(2, 2), &soap(), h, &params()),
            Err(PushFailure::InvalidInput(_))
        ));
    }
}
