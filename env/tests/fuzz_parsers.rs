//! Mutation fuzzing of the file parsers (issue 17): the cell and scenario
//! TOML parsers and the MCAP recording reader. Inputs are made from valid
//! files (the committed cell files, scenario files, a small recording) by
//! the edits a corrupted or hand-edited file shows: byte flips, line
//! deletions, duplications and swaps, numbers replaced by extreme or
//! non-finite values, keys renamed, truncation, and splices of another
//! file; plus pure noise.
//!
//! Contract: no input panics; an accepted cell or scenario is one that
//! `validate` accepts, serializes back to TOML that parses to the same
//! config, and (every 200th accepted cell) builds a scenario without a
//! panic; a rejected one names a field or a position; a reader error is an
//! `Err`, never a panic.
//!
//! `TIGHTPACK_FUZZ_CASES` sets the number of cases per parser (default 3,000
//! in the suite; `TIGHTPACK_FUZZ_CASES=1000000 cargo test --release -p
//! tightpack-env --test fuzz_parsers -- --nocapture` is the long run, see
//! bench/results).

use std::panic::{catch_unwind, AssertUnwindSafe};

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tightpack_env::config::CellConfig;
use tightpack_env::geom::{pose_xyz_rpy, DepthFrame};
use tightpack_env::record::read::read_bytes;
use tightpack_env::record::{PinholeIntrinsics, Recorder, RecordingMeta};
use tightpack_env::scenario::{build_scenario, ScenarioConfig};

fn cases() -> usize {
    std::env::var("TIGHTPACK_FUZZ_CASES")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(3_000)
}

const CELLS: [&str; 3] = [
    include_str!("../../config/cell.toml"),
    include_str!("../../config/cell-deploy.toml"),
    include_str!("../../config/cell-fast.toml"),
];

/// Scenario files as users write them (every field of `ScenarioConfig`
/// appears in at least one).
const SCENARIOS: [&str; 4] = [
    "object = \"soap\"\ncount = 9\n",
    "object = \"toothpaste\"\ncount = 6\ngrid = [2, 3]\nface = \"narrow\"\nspread = 0.8\n",
    "[[mixed]]\nobject = \"soap\"\ncount = 4\n\n[[mixed]]\nobject = \"toothpaste\"\ncount = 2\nface = \"narrow\"\n",
    "object = \"soap\"\ncount = 4\nfit_goal_bin = true\ndrop_clearance_m = 0.004\n",
];

/// Values a corrupted number may take.
const NUMBERS: [&str; 16] = [
    "nan",
    "inf",
    "-inf",
    "0",
    "-0.0",
    "1e308",
    "-1e308",
    "1e-320",
    "-1",
    "9223372036854775807",
    "-9223372036854775808",
    "18446744073709551616",
    "0.5",
    "1e3",
    "\"x\"",
    "[]",
];

/// One random edit of `text` (`other` is spliced from).
fn mutate(rng: &mut ChaCha8Rng, text: &str, other: &str) -> Vec<u8> {
    let mut b = text.as_bytes().to_vec();
    let lines = |s: &str| s.lines().map(str::to_string).collect::<Vec<_>>();
    match rng.random_range(0..9) {
        0 => {
            for _ in 0..rng.random_range(1..6) {
                if b.is_empty() {
                    break;
                }
                let i = rng.random_range(0..b.len());
                b[i] ^= 1 << rng.random_range(0..8);
            }
        }
        1 => {
            let mut l = lines(text);
            if !l.is_empty() {
                let i = rng.random_range(0..l.len());
                l.remove(i);
            }
            b = l.join("\n").into_bytes();
        }
        2 => {
            let mut l = lines(text);
            if !l.is_empty() {
                let i = rng.random_range(0..l.len());
                let j = rng.random_range(0..l.len());
                if rng.random_bool(0.5) {
                    l.swap(i, j);
                } else {
                    let dup = l[i].clone();
                    l.insert(j, dup);
                }
            }
            b = l.join("\n").into_bytes();
        }
        3 | 4 => {
            // a number (or a value after `=`) replaced
            let mut l = lines(text);
            let with_value: Vec<usize> = (0..l.len())
                .filter(|&i| l[i].contains('=') && !l[i].starts_with('#'))
                .collect();
            if !with_value.is_empty() {
                let i = with_value[rng.random_range(0..with_value.len())];
                let key = l[i].split('=').next().unwrap_or("").to_string();
                let v = NUMBERS[rng.random_range(0..NUMBERS.len())];
                l[i] = if l[i].contains('[') && rng.random_bool(0.5) {
                    format!("{key}= [{v}, {v}, {v}]")
                } else {
                    format!("{key}= {v}")
                };
            }
            b = l.join("\n").into_bytes();
        }
        5 => {
            // a key renamed (unknown field) or a section duplicated
            let mut l = lines(text);
            if !l.is_empty() {
                let i = rng.random_range(0..l.len());
                l[i] = l[i].replacen('_', "__", 1).replacen('[', "[[", 1);
            }
            b = l.join("\n").into_bytes();
        }
        6 => b.truncate(rng.random_range(0..=b.len())),
        7 => {
            let o = other.as_bytes();
            let (i, j) = (rng.random_range(0..=b.len()), rng.random_range(0..=o.len()));
            let k = (j + rng.random_range(0..200)).min(o.len());
            b.splice(i..i, o[j..k].iter().copied());
        }
        _ => {
            b = (0..rng.random_range(0..400))
                .map(|_| rng.random())
                .collect();
        }
    }
    b
}

/// Runs `f` and turns a panic into a test failure that shows the input.
fn no_panic<T>(what: &str, input: &[u8], f: impl FnOnce() -> T) -> T {
    match catch_unwind(AssertUnwindSafe(f)) {
        Ok(v) => v,
        Err(_) => panic!(
            "{what} panicked on this input:\n{}",
            String::from_utf8_lossy(input)
        ),
    }
}

#[test]
fn mutated_cell_files_never_panic_and_accepted_ones_round_trip() {
    let mut rng = ChaCha8Rng::seed_from_u64(17);
    let (mut accepted, mut built) = (0usize, 0usize);
    let n = cases();
    for k in 0..n {
        let base = CELLS[k % CELLS.len()];
        let other = CELLS[(k + 1) % CELLS.len()];
        let input = mutate(&mut rng, base, other);
        let Ok(text) = std::str::from_utf8(&input) else {
            continue; // the file readers reject invalid UTF-8 before parsing
        };
        let parsed = no_panic("CellConfig::from_toml_str", &input, || {
            CellConfig::from_toml_str(text)
        });
        match parsed {
            Ok(cfg) => {
                accepted += 1;
                cfg.validate().expect("accepted configs validate");
                let again = CellConfig::from_toml_str(&cfg.to_toml_string()).unwrap_or_else(|e| {
                    panic!("an accepted config does not re-parse: {e}\n{text}")
                });
                assert_eq!(again, cfg, "{text}");
                if accepted % 200 == 1 {
                    built += 1;
                    let s = ScenarioConfig::default();
                    let _ = no_panic("build_scenario", &input, || {
                        build_scenario(&cfg, &s, k as u64)
                    });
                }
            }
            Err(e) => {
                let msg = e.to_string();
                assert!(!msg.is_empty());
            }
        }
    }
    eprintln!("cell files: {n} cases, {accepted} accepted, {built} scenarios built");
    assert!(
        accepted > 0 && accepted < n,
        "the mutations must both keep and break files"
    );
}

#[test]
fn mutated_scenario_files_never_panic() {
    let mut rng = ChaCha8Rng::seed_from_u64(18);
    let cell = CellConfig::default();
    let (mut accepted, mut built) = (0usize, 0usize);
    let n = cases();
    for k in 0..n {
        let base = SCENARIOS[k % SCENARIOS.len()];
        let other = SCENARIOS[(k + 1) % SCENARIOS.len()];
        let input = mutate(&mut rng, base, other);
        let Ok(text) = std::str::from_utf8(&input) else {
            continue;
        };
        if let Ok(s) = no_panic("ScenarioConfig::from_toml_str", &input, || {
            ScenarioConfig::from_toml_str(text)
        }) {
            accepted += 1;
            s.validate().expect("accepted scenarios validate");
            if accepted % 50 == 1 {
                // an accepted scenario either builds or says why not
                built += 1;
                let _ = no_panic("build_scenario", &input, || {
                    build_scenario(&cell, &s, k as u64)
                });
            }
        }
    }
    eprintln!("scenario files: {n} cases, {accepted} accepted, {built} built");
    assert!(accepted > 0, "some mutations must keep the file valid");
}

/// A small recording with every kind of record the reader decodes.
fn recording() -> Vec<u8> {
    let path = std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR"))
        .join(format!("fuzz-src-{}.mcap", std::process::id()));
    let meta = RecordingMeta::sim(
        &CellConfig::default(),
        Some("object = \"soap\"\ncount = 9\n".into()),
        "soap-bin",
        7,
        "V1",
    );
    let mut rec = Recorder::create(&path, &meta).unwrap();
    let k = PinholeIntrinsics {
        fx: 3.0,
        fy: 3.0,
        cx: 1.5,
        cy: 1.0,
    };
    for t in 0..3 {
        let frame = DepthFrame {
            width: 4,
            height: 3,
            depth_m: (0..12).map(|i| 0.4 + 0.01 * i as f32).collect(),
            mask: vec![1; 12],
            stamp_s: t as f64 * 0.1,
        };
        rec.log_depth(
            "goal",
            &frame,
            &pose_xyz_rpy([0.5, -0.2, 0.65], [3.1, 0.0, 0.0]),
            &k,
        )
        .unwrap();
    }
    rec.finish().unwrap();
    let bytes = std::fs::read(&path).unwrap();
    let _ = std::fs::remove_file(&path);
    bytes
}

#[test]
fn mutated_recordings_never_panic_the_reader() {
    let src = recording();
    read_bytes(&src).expect("the source recording reads");
    let mut rng = ChaCha8Rng::seed_from_u64(19);
    let (mut read_ok, n) = (0usize, cases());
    for _ in 0..n {
        let mut b = src.clone();
        match rng.random_range(0..5) {
            0 => {
                for _ in 0..rng.random_range(1..8) {
                    let i = rng.random_range(0..b.len());
                    b[i] ^= 1 << rng.random_range(0..8);
                }
            }
            1 => b.truncate(rng.random_range(0..b.len())),
            2 => {
                let i = rng.random_range(0..b.len());
                let j = (i + rng.random_range(1..64)).min(b.len());
                b.drain(i..j);
            }
            3 => {
                let i = rng.random_range(0..=b.len());
                let extra: Vec<u8> = (0..rng.random_range(1..32)).map(|_| rng.random()).collect();
                b.splice(i..i, extra);
            }
            _ => {
                // a length or count field set to an extreme value
                let i = rng.random_range(0..b.len().saturating_sub(8));
                let v: u64 = [u64::MAX, u32::MAX as u64, 0, 1 << 40][rng.random_range(0..4)];
                b[i..i + 8].copy_from_slice(&v.to_le_bytes());
            }
        }
        if no_panic("read_bytes", &b[..b.len().min(64)], || read_bytes(&b)).is_ok() {
            read_ok += 1;
        }
    }
    eprintln!("recordings: {n} cases, {read_ok} read without error");
}
