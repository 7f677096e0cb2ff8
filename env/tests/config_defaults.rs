//! `config/cell.toml` promises "every field may be omitted (it takes the
//! default shown here)": a section given in part keeps *its own* defaults for
//! the fields it omits (a partial `[init_bin]` is not the goal bin).

use tightpack_env::config::{BinConfig, CellConfig, ObjectConfig, DEFAULT_CELL_TOML};
use tightpack_env::TpError;

/// One field of each section (and sub-section) given alone: the result is the
/// default cell with exactly that field changed.
#[test]
fn one_field_of_each_section_changes_only_that_field() {
    type Edit = fn(&mut CellConfig);
    let cases: &[(&str, Edit)] = &[
        ("[robot]\nreach_max_m = 0.75\n", |c| {
            c.robot.reach_max_m = 0.75
        }),
        ("[robot.base_pose]\nrpy_rad = [0.0, 0.0, 0.1]\n", |c| {
            c.robot.base_pose.rpy_rad = [0.0, 0.0, 0.1]
        }),
        ("[tool]\nmax_speed_mps = 0.3\n", |c| {
            c.tool.max_speed_mps = 0.3
        }),
        // The example: this used to move the init bin onto the goal bin.
        ("[init_bin]\nfriction = 0.6\n", |c| {
            c.init_bin.friction = 0.6
        }),
        ("[init_bin]\nwall_height_m = 0.12\n", |c| {
            c.init_bin.wall_height_m = 0.12
        }),
        ("[init_bin.pose]\nrpy_rad = [0.0, 0.0, 0.01]\n", |c| {
            c.init_bin.pose.rpy_rad = [0.0, 0.0, 0.01]
        }),
        ("[init_bin.pose]\nxyz_m = [0.5, 0.28, 0.0]\n", |c| {
            c.init_bin.pose.xyz_m = [0.5, 0.28, 0.0]
        }),
        ("[goal_bin]\nwall_height_m = 0.12\n", |c| {
            c.goal_bin.wall_height_m = 0.12
        }),
        ("[goal_bin.pose]\nrpy_rad = [0.0, 0.0, 0.01]\n", |c| {
            c.goal_bin.pose.rpy_rad = [0.0, 0.0, 0.01]
        }),
        ("[init_camera]\nfx = 600.0\n", |c| c.init_camera.fx = 600.0),
        ("[init_camera]\neye_m = [0.55, 0.27, 0.7]\n", |c| {
            c.init_camera.eye_m = [0.55, 0.27, 0.7]
        }),
        ("[init_camera.noise]\nenabled = false\n", |c| {
            c.init_camera.noise.enabled = false
        }),
        ("[goal_camera]\nmax_range_m = 1.4\n", |c| {
            c.goal_camera.max_range_m = 1.4
        }),
        ("[goal_camera.noise]\nedge_dropout_prob = 0.2\n", |c| {
            c.goal_camera.noise.edge_dropout_prob = 0.2
        }),
        ("[physics]\ndt_s = 0.002\n", |c| c.physics.dt_s = 0.002),
        // `[[objects]]` replaces the catalog; an entry may omit its friction.
        (
            "[[objects]]\nname = \"soap\"\nsize_m = [0.095, 0.068, 0.036]\nmass_kg = 0.1\n",
            |c| {
                c.objects = vec![ObjectConfig {
                    name: "soap".into(),
                    size_m: [0.095, 0.068, 0.036],
                    mass_kg: 0.1,
                    friction: 0.5,
                }]
            },
        ),
    ];
    for (toml, edit) in cases {
        let got = CellConfig::from_toml_str(toml).unwrap_or_else(|e| panic!("{toml}: {e}"));
        let mut want = CellConfig::default();
        edit(&mut want);
        assert_eq!(got, want, "{toml}");
    }
}

#[test]
fn a_partial_init_bin_is_not_the_goal_bin() {
    let c = CellConfig::from_toml_str("[init_bin]\nfriction = 0.6\n").unwrap();
    assert_eq!(c.init_bin.pose, BinConfig::paper_init().pose);
    assert_eq!(c.init_bin.inner_size_m, [0.30, 0.45]);
    assert_ne!(c.init_bin.pose, c.goal_bin.pose);
}

/// Empty sections are the default sections.
#[test]
fn empty_sections_are_the_defaults() {
    let s = "[robot]\n[robot.base_pose]\n[tool]\n[init_bin]\n[init_bin.pose]\n[goal_bin]\n\
             [goal_bin.pose]\n[init_camera]\n[init_camera.noise]\n[goal_camera]\n\
             [goal_camera.noise]\n[physics]\n";
    assert_eq!(CellConfig::from_toml_str(s).unwrap(), CellConfig::default());
}

/// Every `key = value` line of `config/cell.toml` may be left out: the file
/// without it is still the default cell. (In `[[objects]]` only `friction`
/// is optional: an entry without a name, size or mass is no product.)
#[test]
fn every_line_of_the_shipped_file_may_be_omitted() {
    let lines: Vec<&str> = DEFAULT_CELL_TOML.lines().collect();
    let mut section = "";
    let mut tried = 0;
    for (i, line) in lines.iter().enumerate() {
        let t = line.trim();
        if t.starts_with('[') {
            section = t;
            continue;
        }
        if t.is_empty() || t.starts_with('#') {
            continue;
        }
        if section == "[[objects]]" && !t.starts_with("friction") {
            continue;
        }
        let without: String = lines
            .iter()
            .enumerate()
            .filter(|(j, _)| *j != i)
            .map(|(_, l)| format!("{l}\n"))
            .collect();
        let got = CellConfig::from_toml_str(&without)
            .unwrap_or_else(|e| panic!("without `{t}` in {section}: {e}"));
        assert_eq!(got, CellConfig::default(), "without `{t}` in {section}");
        tried += 1;
    }
    assert!(tried > 80, "only {tried} lines tried");
}

#[test]
fn unknown_and_mistyped_fields_of_a_partial_section_are_named() {
    let e = CellConfig::from_toml_str("[init_bin]\nfrction = 0.6\n").unwrap_err();
    let TpError::Parse(m) = &e else { panic!("{e}") };
    assert!(
        m.starts_with("line 2, column 1 (`frction = 0.6`): unknown field `frction`"),
        "{m}"
    );
    let e = CellConfig::from_toml_str("[init_bin.pose]\nxyz = [0.5, 0.27, 0.0]\n").unwrap_err();
    assert!(e.to_string().contains("xyz"), "{e}");
    let e = CellConfig::from_toml_str("[init_camera]\nfx = \"wide\"\n").unwrap_err();
    let m = e.to_string();
    // the key's line and column, the value's type
    assert!(
        m.contains("line 2, column 6") && m.contains("expected f64"),
        "{m}"
    );
    assert!(!m.contains('\n'), "one line: {m}");
}
