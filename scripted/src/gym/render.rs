//! The shaded render the action abstractions share: both bins side by side,
//! from exact depth ([`render_pair`]).

use nalgebra::Point3;
use rand_chacha::ChaCha8Rng;
use tightpack_env::camera::{DepthCamera, RenderOptions};
use tightpack_env::geom::{MASK_BIN, MASK_NONE, MASK_TOOL};
use tightpack_env::world::SimWorld;

/// Render a shaded image of both bins side by side into `out` (`h`×`2w`×3):
/// exact depth (no noise) from each camera at `w`×`h`, colour by what the
/// pixel sees (floor grey, bins tan, objects in hues by index, tool red),
/// brightness from a headlight Lambert term on normals estimated from the
/// depth, and a nearer-is-brighter term.
pub fn render_pair(world: &SimWorld, cams: &[DepthCamera; 2], out: &mut [u8], w: usize, h: usize) {
    let mut boxes = Vec::new();
    world.scene_boxes_into(&mut boxes);
    let mut rng = <ChaCha8Rng as rand::SeedableRng>::seed_from_u64(0);
    for (c, cam) in cams.iter().enumerate() {
        let frame = cam.render(&boxes, &RenderOptions::exact(), &mut rng, world.time_s());
        let point = |u: usize, v: usize| -> Option<Point3<f64>> {
            let d = frame.depth_m[v * w + u];
            (d > 0.0).then(|| cam.deproject(u as f64, v as f64, d as f64))
        };
        let eye = Point3::from(cam.world_from_camera().translation.vector);
        for v in 0..h {
            for u in 0..w {
                let idx = v * w + u;
                let o = (v * 2 * w + c * w + u) * 3;
                let Some(p) = point(u, v) else {
                    out[o..o + 3].copy_from_slice(&[20, 20, 28]);
                    continue;
                };
                let pu = point((u + 1).min(w - 1), v).or_else(|| point(u.saturating_sub(1), v));
                let pv = point(u, (v + 1).min(h - 1)).or_else(|| point(u, v.saturating_sub(1)));
                let to_eye = (eye - p).normalize();
                let lambert = match (pu, pv) {
                    (Some(a), Some(b)) => {
                        let n = (a - p).cross(&(b - p));
                        if n.norm() > 1e-12 {
                            n.normalize().dot(&to_eye).abs()
                        } else {
                            1.0
                        }
                    }
                    _ => 1.0,
                };
                let mask = frame.mask[idx];
                let base: [f64; 3] = match mask {
                    MASK_NONE => [0.55, 0.55, 0.58],
                    MASK_BIN => [0.76, 0.62, 0.42],
                    MASK_TOOL => [0.85, 0.15, 0.12],
                    m => hue(m as usize - 1),
                };
                let shade = 0.35 + 0.65 * lambert;
                for k in 0..3 {
                    out[o + k] = (255.0 * (base[k] * shade).clamp(0.0, 1.0)).round() as u8;
                }
            }
        }
    }
}

fn hue(i: usize) -> [f64; 3] {
    // Golden-angle hues, saturated enough to tell neighbours apart.
    let h = (i as f64 * 0.618_033_988_75).fract() * 6.0;
    let x = 1.0 - (h % 2.0 - 1.0).abs();
    let (r, g, b) = match h as usize {
        0 => (1.0, x, 0.0),
        1 => (x, 1.0, 0.0),
        2 => (0.0, 1.0, x),
        3 => (0.0, x, 1.0),
        4 => (x, 0.0, 1.0),
        _ => (1.0, 0.0, x),
    };
    [0.25 + 0.7 * r, 0.25 + 0.7 * g, 0.25 + 0.7 * b]
}
