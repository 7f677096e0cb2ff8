//! Row-parallel rendering gives the same bits as the serial renderer, for
//! any number of threads, with and without noise.

mod camera_util;

use camera_util::*;
use rand_chacha::rand_core::SeedableRng;
use rand_chacha::ChaCha8Rng;
use tightpack_env::camera::{DepthCamera, RenderOptions};

#[test]
fn parallel_rendering_is_bit_identical_for_any_thread_count() {
    let mut scene_rng = ChaCha8Rng::seed_from_u64(99);
    let cfg = camera_cfg(
        [0.1, -0.2, 0.7],
        [0.0, 0.0, 0.0],
        [0.0, 1.0, 0.0],
        203,
        157,
        60.0,
    );
    let cam = DepthCamera::new(&cfg).unwrap();
    for opts in [
        RenderOptions::exact(),
        RenderOptions {
            noise: true,
            quantize: false,
        },
        RenderOptions::from_config(&cfg),
    ] {
        let boxes = random_boxes(&mut scene_rng, 14);
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let serial = cam.render(&boxes, &opts, &mut rng, 0.0);
        let after_serial = rng.clone();
        assert!(serial.depth_m.iter().any(|&d| d > 0.0));
        for threads in [1, 2, 3, 7] {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            let mut rng = ChaCha8Rng::seed_from_u64(5);
            let mut par = serial.clone();
            par.depth_m.fill(-1.0);
            pool.install(|| cam.render_into_par(&boxes, &opts, &mut rng, 0.0, &mut par));
            let bits = |f: &tightpack_env::DepthFrame| {
                f.depth_m.iter().map(|d| d.to_bits()).collect::<Vec<_>>()
            };
            assert_eq!(bits(&par), bits(&serial), "{threads} threads, {opts:?}");
            assert_eq!(par.mask, serial.mask);
            assert_eq!(rng, after_serial, "the caller's rng advances the same way");
        }
    }
}
