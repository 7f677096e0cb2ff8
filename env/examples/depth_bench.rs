//! Depth-rendering throughput on the soap-bin reference scene
//! (`shared/scenes/soap-bin.md`, figure C): frames per second of the fast
//! box renderer (`fast`: noise off; `fast_noise`: noise + quantization on),
//! of the row-parallel renderer on 2 threads with noise (`fast_noise_par2`),
//! and of generic parry ray casting (`parry`), at 64x64, 320x240 and
//! 640x480; single thread unless named.
//!
//! `cargo run --release -p tightpack-env --example depth_bench [-- --quick]`
//! prints one JSON object with keys `C.<w>x<h>.<method>_fps` (median of the
//! repetitions) plus `_min`/`_max` and the per-frame time.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use rand_chacha::rand_core::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::time::{Duration, Instant};
use tightpack_env::camera::{DepthCamera, RenderOptions};
use tightpack_env::config::CameraConfig;
use tightpack_env::geom::{BoxKind, SceneBox, MASK_BIN, MASK_TOOL};

fn cuboid(c: [f64; 3], h: [f64; 3], mask_id: u16, kind: BoxKind) -> SceneBox {
    SceneBox {
        pose: Isometry3::from_parts(
            Translation3::new(c[0], c[1], c[2]),
            UnitQuaternion::identity(),
        ),
        half_extents_m: Vector3::from(h),
        mask_id,
        kind,
    }
}

/// The soap-bin scene: 3x3 grid, 4 walls, the held extra cuboid.
fn soap_bin() -> Vec<SceneBox> {
    let half = [0.0475, 0.0325, 0.015];
    let mut boxes = Vec::new();
    for &x in &[-0.1, 0.0, 0.1] {
        for &y in &[-0.07, 0.0, 0.07] {
            let id = boxes.len() as u16 + 1;
            boxes.push(cuboid([x, y, 0.015], half, id, BoxKind::Object));
        }
    }
    for (c, h) in [
        ([0.0, 0.110, 0.05], [0.175, 0.005, 0.05]),
        ([0.0, -0.110, 0.05], [0.175, 0.005, 0.05]),
        ([0.170, 0.0, 0.05], [0.005, 0.105, 0.05]),
        ([-0.170, 0.0, 0.05], [0.005, 0.105, 0.05]),
    ] {
        boxes.push(cuboid(c, h, MASK_BIN, BoxKind::Bin));
    }
    boxes.push(cuboid([0.0, 0.0, 0.095], half, 10, BoxKind::Object));
    // The holder is kinematic and above the cuboid; the scene spec draws
    // only the cuboids and walls, so MASK_TOOL is unused here.
    let _ = MASK_TOOL;
    boxes
}

/// Eye (0, 0, 0.6) straight down, image up = +y, vertical FOV 55 degrees,
/// square pixels, near 0.05 m, far 2.0 m.
fn soap_bin_camera(w: usize, h: usize) -> DepthCamera {
    let f = (h as f64 / 2.0) / 27.5f64.to_radians().tan();
    let cfg = CameraConfig {
        eye_m: [0.0, 0.0, 0.6],
        look_at_m: [0.0, 0.0, 0.0],
        up: [0.0, 1.0, 0.0],
        width: w,
        height: h,
        fx: f,
        fy: f,
        cx: (w as f64 - 1.0) / 2.0,
        cy: (h as f64 - 1.0) / 2.0,
        min_range_m: 0.05,
        max_range_m: 2.0,
        ..CameraConfig::default()
    };
    DepthCamera::new(&cfg).expect("valid bench camera")
}

/// CPU time of the calling thread (s) from `/proc/thread-self/schedstat`
/// (Linux), or `None` elsewhere. On a loaded machine this is a fairer
/// measure of single-threaded work than the wall clock.
fn thread_cpu_s() -> Option<f64> {
    let s = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    let ns: f64 = s.split_whitespace().next()?.parse().ok()?;
    Some(ns * 1e-9)
}

/// Frames per second of `frame` by the wall clock (median, min, max over
/// `reps` repetitions of at least `min_time` each, after one warm-up
/// repetition) and by the thread's CPU time (median; NaN if unavailable).
fn fps(reps: usize, min_time: Duration, mut frame: impl FnMut()) -> [f64; 4] {
    let mut rates = Vec::new();
    let mut cpu_rates = Vec::new();
    for rep in 0..=reps {
        let start = Instant::now();
        let cpu0 = thread_cpu_s();
        let mut n = 0u64;
        while n == 0 || start.elapsed() < min_time {
            frame();
            n += 1;
        }
        if rep > 0 {
            rates.push(n as f64 / start.elapsed().as_secs_f64());
            if let (Some(a), Some(b)) = (cpu0, thread_cpu_s()) {
                cpu_rates.push(n as f64 / (b - a).max(1e-9));
            }
        }
    }
    rates.sort_by(|a, b| a.total_cmp(b));
    cpu_rates.sort_by(|a, b| a.total_cmp(b));
    let cpu = cpu_rates
        .get(cpu_rates.len() / 2)
        .copied()
        .unwrap_or(f64::NAN);
    [
        rates[rates.len() / 2],
        rates[0],
        rates[rates.len() - 1],
        cpu,
    ]
}

fn main() {
    let quick = std::env::args().any(|a| a == "--quick");
    let (reps, min_time) = if quick {
        (3, Duration::from_millis(100))
    } else {
        (7, Duration::from_millis(400))
    };
    let boxes = soap_bin();
    let mut out = serde_json::Map::new();
    for &(w, h) in &[(64usize, 64usize), (320, 240), (640, 480)] {
        let cam = soap_bin_camera(w, h);
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let mut frame = cam.render(&boxes, &RenderOptions::exact(), &mut rng, 0.0);
        let noisy = RenderOptions {
            noise: true,
            quantize: true,
        };
        let mut results = Vec::new();
        results.push((
            "fast",
            fps(reps, min_time, || {
                cam.render_into(&boxes, &RenderOptions::exact(), &mut rng, 0.0, &mut frame);
                std::hint::black_box(&frame);
            }),
        ));
        results.push((
            "fast_noise",
            fps(reps, min_time, || {
                cam.render_into(&boxes, &noisy, &mut rng, 0.0, &mut frame);
                std::hint::black_box(&frame);
            }),
        ));
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(2)
            .build()
            .expect("a 2-thread pool");
        results.push((
            "fast_noise_par2",
            fps(reps, min_time, || {
                pool.install(|| cam.render_into_par(&boxes, &noisy, &mut rng, 0.0, &mut frame));
                std::hint::black_box(&frame);
            }),
        ));
        results.push((
            "parry",
            fps(reps, min_time, || {
                std::hint::black_box(cam.render_reference_parry(&boxes));
            }),
        ));
        for (name, [med, lo, hi, cpu]) in results {
            let key = format!("C.{w}x{h}.{name}");
            out.insert(format!("{key}_fps"), med.into());
            out.insert(format!("{key}_fps_min"), lo.into());
            out.insert(format!("{key}_fps_max"), hi.into());
            out.insert(format!("{key}_ms_per_frame"), (1e3 / med).into());
            if !name.contains("par") && cpu.is_finite() {
                out.insert(format!("{key}_cpu_fps"), cpu.into());
            }
            eprintln!(
                "{key}: {med:.0} fps wall ({:.4} ms/frame), {cpu:.0} fps by thread CPU time ({:.4} ms)",
                1e3 / med,
                1e3 / cpu
            );
        }
    }
    out.insert("boxes".into(), boxes.len().into());
    out.insert(
        "cores".into(),
        std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(1)
            .into(),
    );
    println!("{}", serde_json::Value::Object(out));
}
