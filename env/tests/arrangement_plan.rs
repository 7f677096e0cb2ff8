//! Contracts of the target arrangement Â_goal (Sec. III): grid sizes against
//! hand computation, placement, slot order, multi-layer, heterogeneous
//! catalogs and errors.

use nalgebra::{Point3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tightpack_env::arrangement::{
    grid_footprint_m, plan_grid, plan_grid_fixed, plan_mixed, resting_frame, StableFace,
    TargetArrangement,
};
use tightpack_env::config::{BinConfig, CellConfig, ObjectConfig, PoseConfig};
use tightpack_env::TpError;

fn soap() -> ObjectConfig {
    CellConfig::default().object("soap").unwrap().clone()
}

fn toothpaste() -> ObjectConfig {
    CellConfig::default().object("toothpaste").unwrap().clone()
}

fn bin(x: f64, y: f64, h: f64) -> BinConfig {
    BinConfig {
        inner_size_m: [x, y],
        wall_height_m: h,
        pose: PoseConfig {
            xyz_m: [0.5, -0.2, 0.0],
            rpy_rad: [0.0, 0.0, 0.3],
        },
        ..BinConfig::default()
    }
}

/// Bin-frame axis-aligned bounds of every slot: (lo, hi).
fn slot_bounds(t: &TargetArrangement) -> Vec<(Vector3<f64>, Vector3<f64>)> {
    t.slot_poses_in_bin()
        .iter()
        .zip(&t.slots)
        .map(|(p, s)| {
            let r = p.rotation.to_rotation_matrix();
            let h = 0.5 * (r.matrix().abs() * s.size_m);
            (p.translation.vector - h, p.translation.vector + h)
        })
        .collect()
}

/// Every slot inside the bin (up to the wall height or one layer), no two
/// slots overlapping by more than 1e-9 m.
fn assert_valid(t: &TargetArrangement, b: &BinConfig) {
    let bb = slot_bounds(t);
    for (i, (lo, hi)) in bb.iter().enumerate() {
        assert!(lo.x >= -0.5 * b.inner_size_m[0] - 1e-9, "slot {i} {lo:?}");
        assert!(lo.y >= -0.5 * b.inner_size_m[1] - 1e-9, "slot {i} {lo:?}");
        assert!(hi.x <= 0.5 * b.inner_size_m[0] + 1e-9, "slot {i} {hi:?}");
        assert!(hi.y <= 0.5 * b.inner_size_m[1] + 1e-9, "slot {i} {hi:?}");
        assert!(
            lo.z.abs() < 1e-9 || t.slots[i].layer > 0,
            "slot {i} floats: {lo:?}"
        );
        if t.slots[i].layer > 0 {
            assert!(hi.z <= b.wall_height_m + 1e-9, "slot {i} above the wall");
        }
        for (j, (lo2, hi2)) in bb.iter().enumerate().skip(i + 1) {
            let ov = (0..3)
                .map(|k| hi[k].min(hi2[k]) - lo[k].max(lo2[k]))
                .fold(f64::INFINITY, f64::min);
            assert!(ov <= 1e-9, "slots {i} and {j} overlap by {ov}");
        }
    }
}

#[test]
fn soap_3x3_in_the_paper_bin() {
    let b = bin(0.30, 0.22, 0.11);
    let t = plan_grid(&b, &soap(), StableFace::Wide, 9).unwrap();
    assert_eq!(t.grid, [3, 3]);
    assert_eq!(t.layers, 1);
    assert_eq!(t.slots.len(), 9);
    assert!((t.footprint_m[0] - 0.285).abs() < 1e-12);
    assert!((t.footprint_m[1] - 0.204).abs() < 1e-12);
    assert_eq!(t.regions.len(), 1);
    assert!(!t.regions[0].quarter_turn);
    assert_valid(&t, &b);
    // Slot order: from the pivot corner (-x, -y), x fastest.
    let local = t.slot_poses_in_bin();
    for (k, p) in local.iter().enumerate() {
        let (ix, iy) = ((k % 3) as f64, (k / 3) as f64);
        let want = Vector3::new(
            -0.1425 + 0.0475 + ix * 0.095,
            -0.102 + 0.034 + iy * 0.068,
            0.018,
        );
        assert!(
            (p.translation.vector - want).norm() < 1e-12,
            "slot {k}: {p:?}"
        );
        // Wide face, orientation 0: the catalog frame is the resting frame.
        assert!(p.rotation.angle() < 1e-12);
        assert_eq!(t.slots[k].object, "soap");
        assert_eq!(t.slots[k].size_m, Vector3::new(0.095, 0.068, 0.036));
    }
    // The pivot corner is the grid corner next to slot 0, on the floor.
    let want = b.pose.pose() * Point3::new(-0.1425, -0.102, 0.0);
    assert!((t.pivot_corner_m() - want).norm() < 1e-12);
    assert!((t.volume_m3() - 9.0 * 0.095 * 0.068 * 0.036).abs() < 1e-15);
}

#[test]
fn grid_footprint_and_exact_fit_bin() {
    let fp = grid_footprint_m(&soap(), StableFace::Wide, [3, 3]);
    assert!((fp[0] - 0.285).abs() < 1e-12 && (fp[1] - 0.204).abs() < 1e-12);
    // A bin made exactly the grid size (no clearance) holds the grid despite
    // rounding in 3 * 0.095 and 3 * 0.068.
    let b = bin(fp[0], fp[1], 0.11);
    let t = plan_grid(&b, &soap(), StableFace::Wide, 9).unwrap();
    assert_eq!(t.grid, [3, 3]);
    assert_valid(&t, &b);
    let fp = grid_footprint_m(&soap(), StableFace::Narrow, [2, 4]);
    assert!((fp[0] - 0.19).abs() < 1e-12 && (fp[1] - 0.144).abs() < 1e-12);
}

#[test]
fn narrow_and_end_faces() {
    let b = bin(0.30, 0.22, 0.11);
    // Narrow: 0.068 vertical, footprint 0.095 x 0.036: orientation 0 holds
    // 3 x 6 = 18, orientation 1 holds 8 x 2 = 16; 9 objects -> 3 x 3.
    let t = plan_grid(&b, &soap(), StableFace::Narrow, 9).unwrap();
    assert_eq!(t.grid, [3, 3]);
    assert!((t.footprint_m[0] - 0.285).abs() < 1e-12);
    assert!((t.footprint_m[1] - 0.108).abs() < 1e-12);
    assert_valid(&t, &b);
    for p in t.slot_poses_in_bin() {
        assert!((p.translation.z - 0.034).abs() < 1e-12);
        let r = p.rotation;
        assert!(
            (r * Vector3::y()).z.abs() > 1.0 - 1e-12,
            "y axis must be vertical"
        );
        assert!((r * Vector3::x() - Vector3::x()).norm() < 1e-12);
    }
    // End: 0.095 vertical, footprint 0.068 x 0.036: 4 x 6 = 24 in
    // orientation 0; 24 objects fill it, one layer (2 x 0.095 > 0.11).
    let t = plan_grid(&b, &soap(), StableFace::End, 24).unwrap();
    assert_eq!((t.grid, t.layers), ([4, 6], 1));
    assert_valid(&t, &b);
    for p in t.slot_poses_in_bin() {
        assert!((p.translation.z - 0.0475).abs() < 1e-12);
        assert!((p.rotation * Vector3::x()).z.abs() > 1.0 - 1e-12);
    }
    let e = plan_grid(&b, &soap(), StableFace::End, 25).unwrap_err();
    assert!(
        matches!(e, TpError::Scenario(ref m) if m.contains("24")),
        "{e}"
    );
}

#[test]
fn multi_layer() {
    let b = bin(0.30, 0.22, 0.11);
    // floor(0.11 / 0.036) = 3 layers of 9.
    let t = plan_grid(&b, &soap(), StableFace::Wide, 18).unwrap();
    assert_eq!((t.grid, t.layers, t.slots.len()), ([3, 3], 2, 18));
    assert_valid(&t, &b);
    let local = t.slot_poses_in_bin();
    for (k, p) in local.iter().enumerate() {
        assert_eq!(t.slots[k].layer, k / 9);
        let z = 0.018 + 0.036 * (k / 9) as f64;
        assert!((p.translation.z - z).abs() < 1e-12);
        // Layer 1 is stacked exactly above layer 0.
        if k >= 9 {
            let d = p.translation.vector - local[k - 9].translation.vector;
            assert!((d - Vector3::new(0.0, 0.0, 0.036)).norm() < 1e-12);
        }
    }
    let t = plan_grid(&b, &soap(), StableFace::Wide, 27).unwrap();
    assert_eq!(t.layers, 3);
    assert_valid(&t, &b);
    // 10 objects: 2 layers, 5 per layer -> a 2 x 3 grid (6 cells, the
    // smallest perimeter of the 6-cell grids; tie with the turned 3 x 2
    // goes to the orientation holding more per layer).
    let t = plan_grid(&b, &soap(), StableFace::Wide, 10).unwrap();
    assert_eq!((t.grid, t.layers), ([2, 3], 2));
    assert_eq!(t.slots.iter().filter(|s| s.layer == 1).count(), 4);
    assert_valid(&t, &b);
}

#[test]
fn smallest_sub_grid_for_fewer_objects() {
    let b = bin(0.30, 0.22, 0.11);
    let t = plan_grid(&b, &soap(), StableFace::Wide, 4).unwrap();
    assert_eq!(t.grid, [2, 2]);
    assert!((t.footprint_m[0] - 0.19).abs() < 1e-12);
    assert_valid(&t, &b);
    // Centred: the slots' mean is the bin centre.
    let c: Vector3<f64> = t
        .slot_poses_in_bin()
        .iter()
        .map(|p| p.translation.vector)
        .sum::<Vector3<f64>>()
        / 4.0;
    assert!(c.x.abs() < 1e-12 && c.y.abs() < 1e-12);
    // 8 objects: the turned 4 x 2 grid (8 cells) beats the 3 x 3 (9 cells).
    let t = plan_grid(&b, &soap(), StableFace::Wide, 8).unwrap();
    assert_eq!(t.grid, [4, 2]);
    assert!(t.regions[0].quarter_turn);
    assert!((t.footprint_m[0] - 0.272).abs() < 1e-12);
    assert!((t.footprint_m[1] - 0.19).abs() < 1e-12);
    assert_valid(&t, &b);
    for p in t.slot_poses_in_bin() {
        // Long axis along the bin's y.
        assert!((p.rotation * Vector3::x()).y.abs() > 1.0 - 1e-12);
    }
    // 5 objects in one layer: 6 cells (2 x 3), slot 5 left free.
    let t = plan_grid(&b, &soap(), StableFace::Wide, 5).unwrap();
    assert_eq!(t.grid[0] * t.grid[1], 6);
    assert_eq!(t.slots.len(), 5);
}

#[test]
fn errors_carry_the_numbers() {
    let e = plan_grid(&bin(0.09, 0.09, 0.11), &soap(), StableFace::Wide, 1).unwrap_err();
    let m = e.to_string();
    assert!(matches!(e, TpError::Scenario(_)), "{m}");
    assert!(m.contains("0.0950") && m.contains("0.0900"), "{m}");
    let e = plan_grid(&bin(0.30, 0.22, 0.11), &soap(), StableFace::Wide, 28).unwrap_err();
    let m = e.to_string();
    assert!(
        m.contains("28") && m.contains("27") && m.contains("3 layer"),
        "{m}"
    );
    assert!(plan_grid(&bin(0.30, 0.22, 0.11), &soap(), StableFace::Wide, 0).is_err());
    let mut bad = soap();
    bad.size_m[1] = f64::NAN;
    assert!(matches!(
        plan_grid(&bin(0.30, 0.22, 0.11), &bad, StableFace::Wide, 1),
        Err(TpError::Scenario(_))
    ));
    assert!(plan_grid(
        &bin(f64::INFINITY, 0.22, 0.11),
        &soap(),
        StableFace::Wide,
        1
    )
    .is_err());
    let e = plan_grid_fixed(&bin(0.30, 0.22, 0.11), &soap(), StableFace::Wide, 9, [4, 3]);
    assert!(e.unwrap_err().to_string().contains("0.3800"));
    let e = plan_grid_fixed(
        &bin(0.30, 0.22, 0.11),
        &soap(),
        StableFace::Wide,
        40,
        [3, 3],
    );
    assert!(e.unwrap_err().to_string().contains("5 layers"));
}

#[test]
fn fixed_grid() {
    let b = bin(0.30, 0.22, 0.11);
    let t = plan_grid_fixed(&b, &soap(), StableFace::Wide, 6, [3, 1]).unwrap();
    assert_eq!((t.grid, t.layers, t.slots.len()), ([3, 1], 2, 6));
    assert_valid(&t, &b);
}

#[test]
fn heterogeneous_catalog() {
    let b = bin(0.30, 0.22, 0.11);
    let items = [
        (soap(), StableFace::Wide, 4),
        (toothpaste(), StableFace::Wide, 3),
    ];
    let t = plan_mixed(&b, &items).unwrap();
    assert_eq!(t.slots.len(), 7);
    assert_eq!(t.regions.len(), 2);
    // Soap: the narrowest strip holding 4 is the turned 2 x 2 (0.136 m);
    // toothpaste in the remaining 0.164 m: turned, 3 x 1 (0.135 m).
    assert_eq!(t.regions[0].grid, [2, 2]);
    assert!(t.regions[0].quarter_turn);
    assert_eq!(t.regions[1].grid, [3, 1]);
    assert!((t.footprint_m[0] - 0.271).abs() < 1e-12);
    assert_eq!(t.regions[0].slots, 0..4);
    assert_eq!(t.regions[1].slots, 4..7);
    for (k, s) in t.slots.iter().enumerate() {
        assert_eq!(s.object, if k < 4 { "soap" } else { "toothpaste" });
    }
    assert_valid(&t, &b);
    // Centred along x: the strips span [-0.1355, 0.1355].
    let bb = slot_bounds(&t);
    let lo = bb.iter().map(|b| b.0.x).fold(f64::INFINITY, f64::min);
    let hi = bb.iter().map(|b| b.1.x).fold(f64::NEG_INFINITY, f64::max);
    assert!((lo + 0.1355).abs() < 1e-12 && (hi - 0.1355).abs() < 1e-12);
    // Too much: the second item no longer fits.
    let items = [
        (soap(), StableFace::Wide, 9),
        (toothpaste(), StableFace::Wide, 3),
    ];
    let e = plan_mixed(&b, &items).unwrap_err().to_string();
    assert!(e.contains("mixed item 1"), "{e}");
    assert!(plan_mixed(&b, &[]).is_err());
}

/// Property over random bins, objects, faces and counts (fixed seed): a
/// plan either errors or is valid, holds exactly `count` slots, and never
/// uses more layers than needed by the best single-layer capacity.
#[test]
fn random_plans_are_valid() {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let mut planned = 0;
    for _ in 0..400 {
        let b = bin(
            rng.random_range(0.05..0.6),
            rng.random_range(0.05..0.6),
            rng.random_range(0.02..0.3),
        );
        let obj = ObjectConfig {
            name: "x".into(),
            size_m: [
                rng.random_range(0.01..0.2),
                rng.random_range(0.01..0.2),
                rng.random_range(0.01..0.2),
            ],
            mass_kg: 0.1,
            friction: 0.5,
        };
        let face = StableFace::ALL[rng.random_range(0..3)];
        let count = rng.random_range(1..60);
        match plan_grid(&b, &obj, face, count) {
            Ok(t) => {
                planned += 1;
                assert_eq!(t.slots.len(), count);
                assert_valid(&t, &b);
                let f = resting_frame(&obj.size_m, face);
                let cap = |a: f64, c: f64| (a / c * (1.0 + 1e-9)).floor() as usize;
                let layer_cap = (cap(b.inner_size_m[0], f.footprint_m[0])
                    * cap(b.inner_size_m[1], f.footprint_m[1]))
                .max(
                    cap(b.inner_size_m[0], f.footprint_m[1])
                        * cap(b.inner_size_m[1], f.footprint_m[0]),
                );
                assert_eq!(t.layers, count.div_ceil(layer_cap));
                assert!(t.grid[0] * t.grid[1] * t.layers >= count);
            }
            Err(e) => assert!(matches!(e, TpError::Scenario(_)), "{e}"),
        }
    }
    assert!(
        planned > 100,
        "only {planned} of 400 random plans succeeded"
    );
}
