//! Perception on rendered random piles (issue 3 acceptance): the pose error
//! of the estimated top object (the highest segment, Sec. IV-A) against
//! ground truth, with the depth sensor's noise off (must be under 5 mm / 3°)
//! and on (reported). The default run uses 12 piles; the 100-pile run of the
//! acceptance criterion is `#[ignore]`d (minutes in the dev profile):
//! `cargo test -p tightpack-scripted --test perception_piles -- --ignored --nocapture`.

mod pile_support;

use tightpack_env::config::CellConfig;
use tightpack_scripted::cell::{CameraId, Cell};
use tightpack_scripted::perception::pose::{symmetric_pose_error, PoseParams};
use tightpack_scripted::perception::{estimate_cuboid_pose, mask_segments, OrganizedCloud};
use tightpack_scripted::sim_cell::{SimCell, SimCellOptions};

struct Stats {
    trans_mm: Vec<f64>,
    rot_deg: Vec<f64>,
    failures: usize,
}

fn run(piles: u64, camera_noise: bool) -> Stats {
    let cfg = CellConfig::default();
    let mut st = Stats {
        trans_mm: vec![],
        rot_deg: vec![],
        failures: 0,
    };
    for seed in 0..piles {
        let world = pile_support::random_pile(&cfg, 9, 1000 + seed);
        let opts = SimCellOptions {
            seed,
            camera_noise,
            ..SimCellOptions::default()
        };
        let mut cell = SimCell::new(world, opts).unwrap();
        let cap = cell.capture(CameraId::Init).unwrap();
        let oc = OrganizedCloud::from_capture(&cap);
        let segs = mask_segments(&oc, 200);
        let size = cell.world().object_info(0).size_m;
        // the highest segment that yields a pose (the pipeline's choice)
        let mut done = false;
        for seg in &segs {
            let Ok(est) = estimate_cuboid_pose(&oc, seg, &size, &PoseParams::default()) else {
                continue;
            };
            let truth = cell.world().object_pose(seg.label as usize - 1);
            let (t, r) = symmetric_pose_error(&est.pose, &truth);
            st.trans_mm.push(t * 1e3);
            st.rot_deg.push(r.to_degrees());
            done = true;
            break;
        }
        if !done {
            st.failures += 1;
        }
    }
    st
}

fn summarize(name: &str, s: &Stats) -> (f64, f64) {
    let mut t = s.trans_mm.clone();
    let mut r = s.rot_deg.clone();
    t.sort_by(f64::total_cmp);
    r.sort_by(f64::total_cmp);
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
    let p = |v: &[f64], q: f64| v[((v.len() as f64 - 1.0) * q).round() as usize];
    println!(
        "{name}: n={} fail={} trans mm mean {:.2} p90 {:.2} max {:.2}; rot deg mean {:.2} p90 {:.2} max {:.2}",
        t.len(),
        s.failures,
        mean(&t),
        p(&t, 0.9),
        t[t.len() - 1],
        mean(&r),
        p(&r, 0.9),
        r[r.len() - 1]
    );
    (t[t.len() - 1], r[r.len() - 1])
}

fn check(piles: u64) {
    let exact = run(piles, false);
    assert_eq!(exact.failures, 0, "a pile without any pose");
    let (tmax, rmax) = summarize("sensor noise off", &exact);
    // every pile's top object under 5 mm / 3°
    assert!(tmax < 5.0, "translation max {tmax} mm");
    assert!(rmax < 3.0, "rotation max {rmax} deg");
    let noisy = run(piles, true);
    summarize("sensor noise on (SR300 model)", &noisy);
}

#[test]
fn top_object_pose_error_small_on_rendered_piles() {
    check(12);
}

#[test]
#[ignore = "100 piles: several minutes in the dev profile"]
fn top_object_pose_error_small_on_100_piles() {
    check(100);
}
