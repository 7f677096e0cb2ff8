//! The SR300-like noise model (issue 2, item 6), applied after exact
//! rasterization: dropouts at grazing incidence and at depth edges, axial
//! Gaussian noise `sigma(z) = axial_sigma_floor_m + axial_sigma_m_at_1m * z^2`
//! (structured-light triangulation error grows with the square of the
//! distance), then quantization to `depth_unit_m` and the range limits.
//!
//! Randomness: one 32-byte key per frame from the caller's rng; image row
//! `v` draws from the ChaCha8 stream `v` of that key, in pixel order (one
//! uniform per depth-edge pixel when `edge_dropout_prob > 0`, then one
//! standard normal per pixel that survived the dropouts). Rows are thus
//! independent, and the frame does not depend on how rows are split among
//! threads.

use super::{DepthCamera, Quantizer};
use crate::geom::{DepthFrame, MASK_NONE};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use rayon::prelude::*;
use std::cell::RefCell;

thread_local! {
    /// The clean depth image, reused across frames on each thread (so a
    /// frame allocates nothing once the buffer has grown to the image size).
    static CLEAN: RefCell<Vec<f32>> = const { RefCell::new(Vec::new()) };
}

/// The per-frame noise key.
pub(super) fn frame_key(rng: &mut ChaCha8Rng) -> [u8; 32] {
    rng.random()
}

/// Turn the rasterized image in `out` (exact depths, `+inf` where nothing is
/// hit, negative where the surface is seen at a grazing angle) into a noisy
/// sensor frame, in bands of `band_rows` rows (in parallel if `parallel`).
pub(super) fn finish_noisy(
    cam: &DepthCamera,
    quantize: bool,
    rng: &mut ChaCha8Rng,
    out: &mut DepthFrame,
    band_rows: usize,
    parallel: bool,
) {
    let key = frame_key(rng);
    let mut run = |clean: &mut Vec<f32>| {
        clean.clear();
        clean.extend(out.depth_m.iter().map(|z| z.abs()));
        let w = out.width;
        let band = |(bi, (d, m)): (usize, (&mut [f32], &mut [u16]))| {
            noisy_band(cam, quantize, &key, clean, w, bi * band_rows, d, m);
        };
        if parallel {
            out.depth_m
                .par_chunks_mut(band_rows * w)
                .zip(out.mask.par_chunks_mut(band_rows * w))
                .enumerate()
                .for_each(band);
        } else {
            out.depth_m
                .chunks_mut(band_rows * w)
                .zip(out.mask.chunks_mut(band_rows * w))
                .enumerate()
                .for_each(band);
        }
    };
    // A nested render on this thread (rayon work stealing inside a parallel
    // render) finds the buffer borrowed and uses a fresh one.
    CLEAN.with(|cell| match cell.try_borrow_mut() {
        Ok(mut clean) => run(&mut clean),
        Err(_) => run(&mut Vec::new()),
    });
}

/// The noise model on the rows `v_start..` covered by `depth` / `mask`.
#[allow(clippy::too_many_arguments)]
fn noisy_band(
    cam: &DepthCamera,
    quantize: bool,
    key: &[u8; 32],
    clean: &[f32],
    w: usize,
    v_start: usize,
    depth: &mut [f32],
    mask: &mut [u16],
) {
    let cfg = cam.config();
    let nz = &cfg.noise;
    let q = Quantizer::new(quantize, cfg.depth_unit_m);
    let (lo, hi) = (cfg.min_range_m, cfg.max_range_m);
    let h = clean.len() / w;
    let jump = nz.edge_jump_m;
    let p_edge = nz.edge_dropout_prob;
    let in_range = |d: f64| d > 0.0 && d >= lo && d <= hi;
    for v in v_start..v_start + depth.len() / w {
        let mut rng = ChaCha8Rng::from_seed(*key);
        rng.set_stream(v as u64);
        for u in 0..w {
            let i = v * w + u;
            let j = i - v_start * w;
            let z = clean[i];
            let zf = z as f64;
            if !z.is_finite() || !in_range(zf) || depth[j] < 0.0 {
                // No surface, out of range, or grazing incidence.
                depth[j] = 0.0;
                mask[j] = MASK_NONE;
                continue;
            }
            if p_edge > 0.0 {
                // A 4-neighbour with a surface (in range or not) whose depth
                // differs by more than the edge jump.
                let jumps = |n: usize| {
                    let zn = clean[n];
                    zn.is_finite() && ((zn - z).abs() as f64) > jump
                };
                let edge = (u > 0 && jumps(i - 1))
                    || (u + 1 < w && jumps(i + 1))
                    || (v > 0 && jumps(i - w))
                    || (v + 1 < h && jumps(i + w));
                if edge && rng.random::<f64>() < p_edge {
                    depth[j] = 0.0;
                    mask[j] = MASK_NONE;
                    continue;
                }
            }
            let sigma = nz.axial_sigma_floor_m + nz.axial_sigma_m_at_1m * zf * zf;
            let n: f64 = rng.sample(StandardNormal);
            let d = q.apply(zf + sigma * n);
            if d.is_finite() && in_range(d) {
                depth[j] = d as f32;
            } else {
                depth[j] = 0.0;
                mask[j] = MASK_NONE;
            }
        }
    }
}
