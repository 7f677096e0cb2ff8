//! Cross-field validation: bins that overlap, a camera that does not see its
//! bin, and objects that cannot fit are `TpError::Config` errors naming the
//! TOML fields and the allowed range. The shipped configs pass.

use tightpack_env::arrangement::StableFace;
use tightpack_env::config::{CellConfig, DEFAULT_CELL_TOML, FAST_CELL_TOML};
use tightpack_env::scenario::{build_scenario, ScenarioConfig};
use tightpack_env::TpError;

/// The field and allowed range of a config error (panics on another variant).
fn config_err(e: TpError) -> (String, String, String) {
    match e {
        TpError::Config {
            field,
            got,
            allowed,
        } => (field, got, allowed),
        other => panic!("expected a config error, got {other}"),
    }
}

fn cell_err(toml: &str) -> (String, String, String) {
    config_err(CellConfig::from_toml_str(toml).expect_err(toml))
}

#[test]
fn shipped_configs_validate() {
    for (name, text) in [
        ("cell.toml", DEFAULT_CELL_TOML),
        ("cell-fast.toml", FAST_CELL_TOML),
        (
            "cell-deploy.toml",
            include_str!("../../config/cell-deploy.toml"),
        ),
    ] {
        let c = CellConfig::from_toml_str(text).unwrap_or_else(|e| panic!("{name}: {e}"));
        c.validate().unwrap();
        // and the default scenario builds in it
        build_scenario(&c, &ScenarioConfig::default(), 0).unwrap_or_else(|e| panic!("{name}: {e}"));
    }
}

#[test]
fn overlapping_bins_name_both_poses_and_the_distance_needed() {
    // The init bin moved next to the goal bin: 0.10 m between centres along
    // y, where the outer half widths are 0.235 + 0.12 m.
    let (field, got, allowed) = cell_err("[init_bin.pose]\nxyz_m = [0.5, -0.1, 0.0]\n");
    assert_eq!(field, "init_bin.pose.xyz_m, goal_bin.pose.xyz_m");
    assert!(got.contains("overlap by 0.2550 m"), "{got}");
    assert!(
        allowed.contains("at least 0.3550 m apart") && allowed.contains("(now 0.1000 m)"),
        "{allowed}"
    );
    // An init bin grown onto the goal bin is the same error.
    let (field, _, _) = cell_err("[init_bin]\ninner_size_m = [0.3, 0.8]\n");
    assert_eq!(field, "init_bin.pose.xyz_m, goal_bin.pose.xyz_m");
}

#[test]
fn bin_overlap_accounts_for_yaw() {
    // 0.37 m between centres along y: clear when the goal bin is unturned
    // (0.235 + 0.12 = 0.355 needed) ...
    let placed = "[goal_bin.pose]\nxyz_m = [0.5, -0.1, 0.0]\n";
    CellConfig::from_toml_str(placed).unwrap();
    // ... overlapping when it is turned by a quarter (0.235 + 0.16 needed).
    let turned = format!("{placed}rpy_rad = [0.0, 0.0, 1.5707963267948966]\n");
    let (field, _, allowed) = cell_err(&turned);
    assert_eq!(field, "init_bin.pose.xyz_m, goal_bin.pose.xyz_m");
    assert!(allowed.contains("at least 0.3950 m apart"), "{allowed}");
}

#[test]
fn a_camera_that_does_not_see_its_bin_is_named() {
    // Looking up, away from the bin: its centre is behind the camera.
    let (field, got, allowed) = cell_err("[init_camera]\nlook_at_m = [0.5, 0.27, 1.0]\n");
    assert_eq!(
        field,
        "init_camera.eye_m, init_camera.look_at_m, init_bin.pose.xyz_m"
    );
    assert!(got.contains("behind the camera"), "{got}");
    assert!(
        allowed.contains("[-0.5, 639.5] x [-0.5, 479.5]") && allowed.contains("[0.2, 1.5] m"),
        "{allowed}"
    );
    // The bin moved out of the (unmoved) camera's field of view.
    let (field, got, _) = cell_err("[init_bin.pose]\nxyz_m = [0.5, 0.9, 0.0]\n");
    assert_eq!(
        field,
        "init_camera.eye_m, init_camera.look_at_m, init_bin.pose.xyz_m"
    );
    assert!(got.contains("outside the 640x480 image"), "{got}");
    // The bin beyond the camera's range.
    let (field, got, allowed) = cell_err("[goal_camera]\nmax_range_m = 0.4\n");
    assert_eq!(
        field,
        "goal_camera.eye_m, goal_camera.look_at_m, goal_bin.pose.xyz_m"
    );
    assert!(got.contains("outside goal_camera's range"), "{got}");
    assert!(allowed.contains("[0.2, 0.4] m"), "{allowed}");
}

fn scenario_err(cell: &str, scenario: &str) -> (String, String, String) {
    let cell = CellConfig::from_toml_str(cell).unwrap();
    let sc = ScenarioConfig::from_toml_str(scenario).unwrap();
    config_err(build_scenario(&cell, &sc, 0).err().expect(scenario))
}

#[test]
fn an_object_larger_than_the_init_bin_names_its_size_and_the_bin() {
    let cell = "[[objects]]\nname = \"soap\"\nsize_m = [0.095, 0.068, 0.036]\nmass_kg = 0.1\n\
                [[objects]]\nname = \"board\"\nsize_m = [0.6, 0.045, 0.035]\nmass_kg = 0.1\n";
    let (field, got, allowed) = scenario_err(cell, "object = \"board\"\ncount = 1\n");
    assert_eq!(field, "objects[1].size_m, init_bin.inner_size_m");
    assert!(got.contains("[0.6, 0.045, 0.035]"), "{got}");
    assert!(
        allowed.contains("largest extent <= 0.45 m") && allowed.contains("middle extent <= 0.3 m"),
        "{allowed}"
    );
}

#[test]
fn an_object_larger_than_the_goal_bin_names_its_size_face_and_the_bin() {
    let (field, _, allowed) =
        scenario_err("[goal_bin]\ninner_size_m = [0.06, 0.22]\n", "count = 1\n");
    assert_eq!(
        field,
        "objects[0].size_m, scenario.face, goal_bin.inner_size_m"
    );
    assert!(allowed.contains("[0.06, 0.22]"), "{allowed}");
}

#[test]
fn a_target_that_cannot_fit_the_goal_bin_gives_the_count_range() {
    // 9 soap bars per layer (3x3), 3 layers under the 0.11 m walls.
    let (field, got, allowed) = scenario_err("", "count = 28\n");
    assert_eq!(field, "scenario.count");
    assert_eq!(got, "28");
    assert!(
        allowed.starts_with("[1, 27]: 9 per layer x 3 layer(s)"),
        "{allowed}"
    );
    // A forced grid: at most 3 x 3 cells along the default goal bin.
    let (field, got, allowed) = scenario_err("", "count = 4\ngrid = [4, 1]\n");
    assert_eq!((field.as_str(), got.as_str()), ("scenario.grid", "[4, 1]"));
    assert!(
        allowed.starts_with("grid[0] in [1, 3], grid[1] in [1, 3]"),
        "{allowed}"
    );
    let (field, _, allowed) = scenario_err("", "count = 30\ngrid = [3, 3]\n");
    assert_eq!(field, "scenario.count");
    assert!(allowed.starts_with("[1, 27]"), "{allowed}");
    // A mixed target whose blocks do not fit side by side.
    let mixed =
        "[[mixed]]\nobject = \"soap\"\ncount = 27\n[[mixed]]\nobject = \"toothpaste\"\ncount = 2\n";
    let (field, _, _) = scenario_err("", mixed);
    assert_eq!(
        field,
        "scenario.mixed, goal_bin.inner_size_m, goal_bin.wall_height_m"
    );
}

#[test]
fn a_pile_too_large_for_the_init_bin_gives_the_count_range() {
    // A wider goal bin holds 36 bars; the init bin takes at most 31 (half its
    // 0.01485 m³ inner volume over 0.00023256 m³ per bar).
    let (field, got, allowed) =
        scenario_err("[goal_bin]\ninner_size_m = [0.3, 0.3]\n", "count = 32\n");
    assert_eq!((field.as_str(), got.as_str()), ("scenario.count", "32"));
    assert!(allowed.starts_with("[1, 31]"), "{allowed}");
}

#[test]
fn face_names_are_case_insensitive() {
    for name in ["narrow", "Narrow", "NARROW"] {
        let sc = ScenarioConfig::from_toml_str(&format!("face = \"{name}\"\n")).unwrap();
        assert_eq!(sc.face, StableFace::Narrow, "{name}");
    }
    let e = ScenarioConfig::from_toml_str("face = \"side\"\n").unwrap_err();
    let m = e.to_string();
    assert!(
        m.contains("\"side\"") && m.contains("wide, narrow or end"),
        "{m}"
    );
    assert!(!m.contains('\n'), "{m}");
    assert_eq!("End".parse::<StableFace>().unwrap(), StableFace::End);
}
