//! Scenario contracts: seeded piles settle, stay in B_init, differ by seed;
//! targets and fitted bins; impossible scenarios are clear errors.

use tightpack_env::arrangement::StableFace;
use tightpack_env::config::CellConfig;
use tightpack_env::scenario::{build_scenario, MixedItem, ScenarioConfig};
use tightpack_env::world::BinId;
use tightpack_env::TpError;

#[test]
fn fifty_seeded_piles_come_to_rest_inside_the_init_bin() {
    let cell = CellConfig::default();
    let sc = ScenarioConfig::default();
    let bin = &cell.init_bin;
    let max_ticks = (cell.physics.max_settle_s / cell.physics.dt_s).ceil() as u64;
    let mut not_wide = 0;
    let mut worst = 0;
    for seed in 0..50 {
        let s = build_scenario(&cell, &sc, seed).unwrap_or_else(|e| panic!("seed {seed}: {e}"));
        let w = &s.world;
        assert!(w.ticks() <= max_ticks);
        worst = worst.max(w.ticks());
        assert!(w.max_object_speed_mps() < cell.physics.rest_speed_mps);
        let inv = bin.pose.pose().inverse();
        for p in w.object_poses() {
            let q = inv * p;
            assert!(
                q.translation.x.abs() < bin.inner_size_m[0] / 2.0,
                "seed {seed}"
            );
            assert!(
                q.translation.y.abs() < bin.inner_size_m[1] / 2.0,
                "seed {seed}"
            );
            // On the floor or on other objects, not through the floor; the top
            // of a stacked pile may rise a little above the walls.
            let z = q.translation.z;
            assert!(
                z > 0.015 && z < bin.wall_height_m + 0.05,
                "seed {seed} z {z}"
            );
            // Which body axis is vertical: the smallest one means "wide face down".
            let up = p.rotation.inverse() * nalgebra::Vector3::z();
            if up.z.abs() < 0.9 {
                not_wide += 1;
            }
        }
        // the default pile never sheds an object, so nothing is dropped again
        assert!(s.redropped.is_empty(), "seed {seed}: {:?}", s.redropped);
    }
    eprintln!("worst settle {worst} ticks, {not_wide} objects not on their wide face");
    // Uniform random orientations: some objects end on a narrow side.
    assert!(not_wide > 0);
}

/// Two layers (18 bars): before the re-drop these piles shed 1-2 bars over
/// B_init's walls while settling (seeds 3000, 3004, 3006, 3008), so half the
/// suite's two-layer bins ended with `no_objects_seen` and bars on the table.
#[test]
fn a_tall_pile_keeps_every_object_in_the_init_bin() {
    let cell = CellConfig::default();
    let sc = ScenarioConfig::from_toml_str("count = 18\n").unwrap();
    let bin = &cell.init_bin;
    let inv = bin.pose.pose().inverse();
    let mut redropped = 0;
    for seed in [3000, 3004, 3006, 3008] {
        let s = build_scenario(&cell, &sc, seed).unwrap_or_else(|e| panic!("seed {seed}: {e}"));
        assert_eq!(s.world.num_objects(), 18);
        assert!(s.world.max_object_speed_mps() < cell.physics.rest_speed_mps);
        for (i, p) in s.world.object_poses().iter().enumerate() {
            let q = inv * p;
            assert!(
                q.translation.x.abs() < bin.inner_size_m[0] / 2.0
                    && q.translation.y.abs() < bin.inner_size_m[1] / 2.0,
                "seed {seed}: object {i} outside the init bin at {:?}",
                p.translation.vector
            );
        }
        redropped += s.redropped.len();
        if seed == 3008 {
            let again = build_scenario(&cell, &sc, seed).unwrap();
            assert_eq!(again.world.state_hash(), s.world.state_hash());
            assert_eq!(again.redropped, s.redropped);
        }
    }
    // the seeds were chosen because their piles shed objects
    assert!(redropped >= 4, "only {redropped} objects dropped again");
}

#[test]
fn same_seed_same_pile_different_seed_different_pile() {
    let cell = CellConfig::default();
    let sc = ScenarioConfig::from_toml_str("count = 4\n").unwrap();
    let a = build_scenario(&cell, &sc, 11).unwrap();
    let b = build_scenario(&cell, &sc, 11).unwrap();
    let c = build_scenario(&cell, &sc, 12).unwrap();
    assert_eq!(a.world.state_hash(), b.world.state_hash());
    assert_eq!(a.world.object_poses(), b.world.object_poses());
    assert_ne!(a.world.state_hash(), c.world.state_hash());
    assert_eq!(a.target, b.target);
}

#[test]
fn fit_goal_bin_makes_the_bin_exactly_the_grid() {
    let cell = CellConfig::default();
    let sc = ScenarioConfig {
        fit_goal_bin: true,
        count: 2,
        grid: Some([3, 3]),
        ..Default::default()
    };
    let s = build_scenario(&cell, &sc, 3).unwrap();
    let goal = s.world.bin_config(BinId::Goal);
    let soap = cell.object("soap").unwrap();
    assert_eq!(
        goal.inner_size_m,
        [3.0 * soap.size_m[0], 3.0 * soap.size_m[1]]
    );
    assert_eq!(s.target.footprint_m, goal.inner_size_m);
    assert_eq!(s.target.grid, [3, 3]);
}

#[test]
fn heterogeneous_scenario_builds() {
    let cell = CellConfig::default();
    let sc = ScenarioConfig {
        mixed: vec![
            MixedItem {
                object: "soap".into(),
                count: 2,
                face: StableFace::Wide,
                goal_bin: 0,
            },
            MixedItem {
                object: "toothpaste".into(),
                count: 2,
                face: StableFace::Wide,
                goal_bin: 0,
            },
        ],
        ..Default::default()
    };
    let s = build_scenario(&cell, &sc, 5).unwrap();
    assert_eq!(s.world.num_objects(), 4);
    assert_eq!(s.target.slots.len(), 4);
    let names: Vec<_> = (0..4)
        .map(|i| s.world.object_info(i).catalog.clone())
        .collect();
    assert_eq!(names, ["soap", "soap", "toothpaste", "toothpaste"]);
}

#[test]
fn impossible_scenarios_are_clear_errors() {
    let mut cell = CellConfig::default();
    // An object larger than the init bin.
    cell.objects[1].size_m = [0.6, 0.045, 0.035];
    let sc = ScenarioConfig {
        object: "toothpaste".into(),
        count: 1,
        ..Default::default()
    };
    // (config errors naming the fields: env/tests/config_validation.rs)
    let e = build_scenario(&cell, &sc, 0).err().unwrap();
    assert!(
        matches!(e, TpError::Config { ref field, .. } if field == "objects[1].size_m, init_bin.inner_size_m"),
        "{e}"
    );
    // More objects than the goal bin holds.
    let cell = CellConfig::default();
    let sc = ScenarioConfig::from_toml_str("count = 30\ngrid = [3, 3]\n").unwrap();
    let e = build_scenario(&cell, &sc, 0).err().unwrap();
    assert!(
        matches!(e, TpError::Config { ref field, .. } if field == "scenario.count"),
        "{e}"
    );
    // Unknown object and unknown field.
    let sc = ScenarioConfig::from_toml_str("object = \"anvil\"\n").unwrap();
    assert!(matches!(
        build_scenario(&cell, &sc, 0),
        Err(TpError::NotFound(_))
    ));
    assert!(matches!(
        ScenarioConfig::from_toml_str("cuont = 3\n"),
        Err(TpError::Parse(_))
    ));
    let e = ScenarioConfig::from_toml_str("count = 0\n").unwrap_err();
    assert!(e.to_string().contains("scenario.count"), "{e}");
}
