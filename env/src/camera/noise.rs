//! The SR300-like noise model (issue 2, item 6), applied after exact
//! rasterization: dropouts at grazing incidence and at depth edges, axial
//! Gaussian noise `sigma(z) = axial_sigma_floor_m + axial_sigma_m_at_1m * z^2`
//! (structured-light triangulation error grows with the square of the
//! distance), then quantization to `depth_unit_m` and the range limits.

use super::{DepthCamera, Quantizer};
use crate::geom::{DepthFrame, MASK_NONE};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use std::cell::RefCell;

thread_local! {
    /// The clean depth image, reused across frames on each thread (so a
    /// frame allocates nothing once the buffer has grown to the image size).
    static CLEAN: RefCell<Vec<f32>> = const { RefCell::new(Vec::new()) };
}

/// Turn the rasterized image in `out` (exact depths, `+inf` where nothing is
/// hit, negative where the surface is seen at a grazing angle) into a noisy
/// sensor frame. Draws from `rng` in pixel order: one uniform per depth-edge
/// pixel (if `edge_dropout_prob > 0`), then one standard normal per pixel that
/// survived the dropouts.
pub(super) fn finish_noisy(
    cam: &DepthCamera,
    quantize: bool,
    rng: &mut ChaCha8Rng,
    out: &mut DepthFrame,
) {
    let cfg = cam.config();
    let nz = &cfg.noise;
    let q = Quantizer::new(quantize, cfg.depth_unit_m);
    let (lo, hi) = (cfg.min_range_m, cfg.max_range_m);
    let (w, h) = (out.width, out.height);
    let jump = nz.edge_jump_m;
    let p_edge = nz.edge_dropout_prob;
    CLEAN.with(|cell| {
        let mut clean = cell.borrow_mut();
        clean.clear();
        clean.extend(out.depth_m.iter().map(|z| z.abs()));
        let clean = &clean[..];
        let in_range = |d: f64| d > 0.0 && d >= lo && d <= hi;
        for v in 0..h {
            for u in 0..w {
                let i = v * w + u;
                let z = clean[i];
                let grazing = out.depth_m[i] < 0.0;
                let zf = z as f64;
                if !z.is_finite() || !in_range(zf) || grazing {
                    out.depth_m[i] = 0.0;
                    out.mask[i] = MASK_NONE;
                    continue;
                }
                if p_edge > 0.0 {
                    let jumps = |j: usize| {
                        let n = clean[j];
                        n.is_finite() && ((n - z).abs() as f64) > jump
                    };
                    let edge = (u > 0 && jumps(i - 1))
                        || (u + 1 < w && jumps(i + 1))
                        || (v > 0 && jumps(i - w))
                        || (v + 1 < h && jumps(i + w));
                    if edge && rng.random::<f64>() < p_edge {
                        out.depth_m[i] = 0.0;
                        out.mask[i] = MASK_NONE;
                        continue;
                    }
                }
                let sigma = nz.axial_sigma_floor_m + nz.axial_sigma_m_at_1m * zf * zf;
                let n: f64 = rng.sample(StandardNormal);
                let d = q.apply(zf + sigma * n);
                if d.is_finite() && in_range(d) {
                    out.depth_m[i] = d as f32;
                } else {
                    out.depth_m[i] = 0.0;
                    out.mask[i] = MASK_NONE;
                }
            }
        }
    });
}
