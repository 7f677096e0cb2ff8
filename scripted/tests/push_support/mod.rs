//! Synthetic scenes for the placement tests: point clouds sampled from boxes
//! at known poses (the faces a camera above would see), bin walls, and exact
//! oriented-rectangle overlap for ground-truth collision checks.
#![allow(dead_code)]

use nalgebra::{Point3, Vector2, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tightpack_env::geom::{pose_xyz_rpy, MASK_BIN};
use tightpack_env::{PointCloud, Pose};

/// Soap bar of the default catalog (m).
pub const SOAP: [f64; 3] = [0.095, 0.068, 0.036];

/// The soap size as a vector.
pub fn soap() -> Vector3<f64> {
    Vector3::from(SOAP)
}

/// A soap bar resting wide face down at planar `(x, y)`, yaw `yaw`.
pub fn resting(x: f64, y: f64, yaw: f64) -> Pose {
    pose_xyz_rpy([x, y, SOAP[2] / 2.0], [0.0, 0.0, yaw])
}

/// Append points on the top face (object +z face) of a box at `pose` with full
/// extents `size`, on a grid of `spacing`, with instance id `mask`. With
/// `sides`, the four side faces are sampled too (as an oblique camera sees
/// them).
pub fn add_box(
    cloud: &mut PointCloud,
    pose: &Pose,
    size: &Vector3<f64>,
    spacing: f64,
    mask: u16,
    sides: bool,
) {
    let h = size / 2.0;
    let nx = (size.x / spacing).ceil() as i64;
    let ny = (size.y / spacing).ceil() as i64;
    let nz = (size.z / spacing).ceil() as i64;
    let mut push = |p: Point3<f64>| {
        cloud.points_m.push(pose * p);
        cloud.mask.push(mask);
    };
    for i in 0..=nx {
        for j in 0..=ny {
            let x = -h.x + size.x * i as f64 / nx as f64;
            let y = -h.y + size.y * j as f64 / ny as f64;
            push(Point3::new(x, y, h.z));
        }
    }
    if sides {
        for k in 0..nz {
            let z = -h.z + size.z * k as f64 / nz as f64;
            for i in 0..=nx {
                let x = -h.x + size.x * i as f64 / nx as f64;
                push(Point3::new(x, h.y, z));
                push(Point3::new(x, -h.y, z));
            }
            for j in 0..=ny {
                let y = -h.y + size.y * j as f64 / ny as f64;
                push(Point3::new(h.x, y, z));
                push(Point3::new(-h.x, y, z));
            }
        }
    }
}

/// Append the floor (z = 0) over `[x0, x1] x [y0, y1]`, mask 0, skipping
/// points covered by `boxes` footprints.
pub fn add_floor(
    cloud: &mut PointCloud,
    x: [f64; 2],
    y: [f64; 2],
    spacing: f64,
    boxes: &[(Pose, Vector3<f64>)],
) {
    let nx = ((x[1] - x[0]) / spacing).ceil() as i64;
    let ny = ((y[1] - y[0]) / spacing).ceil() as i64;
    for i in 0..=nx {
        for j in 0..=ny {
            let p = Point3::new(x[0] + i as f64 * spacing, y[0] + j as f64 * spacing, 0.0);
            let covered = boxes.iter().any(|(pose, s)| {
                let l = pose.inverse_transform_point(&Point3::new(p.x, p.y, s.z / 2.0));
                l.x.abs() <= s.x / 2.0 && l.y.abs() <= s.y / 2.0
            });
            if !covered {
                cloud.points_m.push(p);
                cloud.mask.push(0);
            }
        }
    }
}

/// Append the four walls of an axis-aligned bin centred at the origin with
/// inner size `inner`, wall height `height` and thickness `thick`: their top
/// faces and inner faces, mask [`MASK_BIN`] unless `mask_free`.
pub fn add_walls(
    cloud: &mut PointCloud,
    inner: [f64; 2],
    height: f64,
    thick: f64,
    spacing: f64,
    mask_free: bool,
) {
    let m = if mask_free { 0 } else { MASK_BIN };
    let (hx, hy) = (inner[0] / 2.0, inner[1] / 2.0);
    let steps = |a: f64, b: f64| {
        let n = ((b - a) / spacing).ceil().max(1.0) as i64;
        (0..=n).map(move |i| a + (b - a) * i as f64 / n as f64)
    };
    let mut push = |p: Point3<f64>| {
        cloud.points_m.push(p);
        cloud.mask.push(m);
    };
    // Top faces (rim).
    for x in steps(-hx - thick, hx + thick) {
        for t in steps(0.0, thick) {
            push(Point3::new(x, hy + t, height));
            push(Point3::new(x, -hy - t, height));
        }
    }
    for y in steps(-hy, hy) {
        for t in steps(0.0, thick) {
            push(Point3::new(hx + t, y, height));
            push(Point3::new(-hx - t, y, height));
        }
    }
    // Inner faces.
    for z in steps(0.0, height) {
        for x in steps(-hx, hx) {
            push(Point3::new(x, hy, z));
            push(Point3::new(x, -hy, z));
        }
        for y in steps(-hy, hy) {
            push(Point3::new(hx, y, z));
            push(Point3::new(-hx, y, z));
        }
    }
}

/// Corners of the planar footprint of a box (x, y extents of `size`) at `pose`.
pub fn corners(pose: &Pose, size: &Vector3<f64>) -> [Vector2<f64>; 4] {
    let h = size / 2.0;
    let c = |sx: f64, sy: f64| {
        let p = pose * Point3::new(sx * h.x, sy * h.y, 0.0);
        Vector2::new(p.x, p.y)
    };
    [c(1.0, 1.0), c(-1.0, 1.0), c(-1.0, -1.0), c(1.0, -1.0)]
}

/// Penetration depth of two convex planar polygons by the separating axis
/// theorem: 0 if they are separated (or merely touch), else the smallest
/// overlap over the edge normals.
pub fn overlap_depth(a: &[Vector2<f64>; 4], b: &[Vector2<f64>; 4]) -> f64 {
    let mut best = f64::INFINITY;
    for poly in [a, b] {
        for i in 0..4 {
            let e = poly[(i + 1) % 4] - poly[i];
            let n = Vector2::new(-e.y, e.x).normalize();
            let (amin, amax) = project(a, &n);
            let (bmin, bmax) = project(b, &n);
            let o = amax.min(bmax) - amin.max(bmin);
            if o <= 0.0 {
                return 0.0;
            }
            best = best.min(o);
        }
    }
    best
}

fn project(p: &[Vector2<f64>; 4], n: &Vector2<f64>) -> (f64, f64) {
    let mut lo = f64::INFINITY;
    let mut hi = f64::NEG_INFINITY;
    for v in p {
        let d = v.dot(n);
        lo = lo.min(d);
        hi = hi.max(d);
    }
    (lo, hi)
}

/// A 3x3 tight soap grid (zero gaps) centred at the origin: slot `(i, j)` with
/// `i` along x, `j` along y.
pub fn grid_slot(i: usize, j: usize) -> Pose {
    resting((i as f64 - 1.0) * SOAP[0], (j as f64 - 1.0) * SOAP[1], 0.0)
}

/// Slots of the 3x3 grid placed before slot `(1, 1)` in row-major order from
/// the (-x, -y) corner: the neighbours an adaptive push sees when placing the
/// centre bar.
pub const PLACED_BEFORE_CENTRE: [(usize, usize); 4] = [(0, 0), (1, 0), (2, 0), (0, 1)];

/// True neighbour poses: the grid slots `slots` each displaced by a planar
/// offset up to `max_t` and a yaw up to `max_r`, then pushed apart from the
/// centre slot by nothing (offsets may intrude into it).
pub fn offset_neighbours(
    rng: &mut ChaCha8Rng,
    slots: &[(usize, usize)],
    max_t: f64,
    max_r: f64,
) -> Vec<Pose> {
    slots
        .iter()
        .map(|&(i, j)| {
            let s = grid_slot(i, j);
            let t = s.translation.vector;
            let dx = rng.random_range(-max_t..=max_t);
            let dy = rng.random_range(-max_t..=max_t);
            let dyaw = rng.random_range(-max_r..=max_r);
            resting(t.x + dx, t.y + dy, dyaw)
        })
        .collect()
}

/// A seeded generator.
pub fn rng(seed: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed)
}

/// Cloud of the top faces (and sides) of `boxes` plus the floor around them.
pub fn scene_cloud(boxes: &[Pose], spacing: f64) -> PointCloud {
    let mut c = PointCloud::default();
    let s = soap();
    for (k, b) in boxes.iter().enumerate() {
        add_box(&mut c, b, &s, spacing, (k + 1) as u16, true);
    }
    let list: Vec<(Pose, Vector3<f64>)> = boxes.iter().map(|b| (*b, s)).collect();
    add_floor(&mut c, [-0.2, 0.2], [-0.15, 0.15], spacing * 2.0, &list);
    c
}
