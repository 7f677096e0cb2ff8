//! The simulated Intel RealSense SR300 depth camera (issue 2, item 6; paper
//! Sec. V-VI: the cell's two cameras look down into `B_init` and `B_goal`).
//!
//! # Conventions
//! - **Camera frame** = OpenCV: x right, y down, z forward (the optical axis).
//!   The image "up" is the projection of [`CameraConfig::up`].
//! - **Pixel centres**: pixel `(u, v)` (column `u`, row `v`, `v = 0` the top
//!   row) has its centre at the continuous image coordinate `(u, v)`; the image
//!   covers `[-0.5, width - 0.5] x [-0.5, height - 0.5]`, so `cx = 319.5` for a
//!   640 px wide image is the centre of the image. The ray of pixel `(u, v)`
//!   has the camera-frame direction `((u - cx) / fx, (v - cy) / fy, 1)`.
//! - **Depth** is the distance along the optical axis (the camera-frame z of
//!   the hit point), not the ray length; with the direction above the ray
//!   parameter *is* the depth.
//! - **No return** is depth `0.0` with mask [`MASK_NONE`]: outside
//!   `[min_range_m, max_range_m]`, nothing hit, or dropped by the noise model.
//!   A surface closer than the minimum range still occludes what is behind it
//!   (as on the real sensor). A camera inside a box or at/below the floor
//!   sees nothing.
//!
//! # The scene
//! Oriented boxes ([`SceneBox`]) plus the floor, the solid half-space `z <= 0`
//! whose surface is always drawn with mask [`MASK_NONE`] (0). Boxes with
//! non-finite poses, non-positive or non-finite half extents, or coordinates
//! beyond 1 km are skipped (never NaN in the image).
//!
//! # The fast renderer
//! Specialized for boxes: for every box, each face that faces the camera (at
//! most 3) is rasterized over the bounding rectangle of its projected corners
//! (the whole image if a corner lies at or behind the camera plane, which
//! makes boxes that cross or lie behind the camera exact without clipping).
//! In the box's frame the ray direction `d(u, v)` is affine in the pixel
//! coordinates, so the inside test of a face is three affine functions and no
//! division: with `g > 0` the eye's distance to the face plane and
//! `D = -s d_k` the ray's approach speed to the face (normal `s e_k`), a pixel
//! hits the face iff `D > 0` and `|o_j D + g d_j| <= h_j D` for both in-plane
//! axes `j`; its depth is exactly `g / D` (the ray-plane intersection). A
//! z-buffer keeps the nearest hit. Everything is f64; the image is f32.
//! [`DepthCamera::render_into`] allocates nothing once `out` has the right
//! size (the noise pass reuses a thread-local scratch buffer).
//!
//! # Reference
//! [`DepthCamera::render_reference_parry`] casts one generic parry ray per
//! pixel against every box (`Cuboid`) and the floor (`HalfSpace`): slow, used
//! as the correctness reference in tests and as the `parry` method of the
//! benchmark.

mod noise;
mod reference;

use crate::config::CameraConfig;
use crate::error::{TpError, TpResult};
use crate::geom::{DepthFrame, PointCloud, Pose, SceneBox, MASK_NONE};
use nalgebra::{Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

/// Pinhole intrinsics of one image size (pixels). See the module docs for the
/// pixel-centre convention.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Intrinsics {
    /// Image width (px).
    pub width: usize,
    /// Image height (px).
    pub height: usize,
    /// Focal length along x (px).
    pub fx: f64,
    /// Focal length along y (px).
    pub fy: f64,
    /// Principal point x (px), in the pixel-centre convention.
    pub cx: f64,
    /// Principal point y (px), in the pixel-centre convention.
    pub cy: f64,
}

impl Intrinsics {
    /// Horizontal field of view (rad): from the left edge of pixel 0 to the
    /// right edge of pixel `width - 1`.
    pub fn fov_x_rad(&self) -> f64 {
        ((self.cx + 0.5) / self.fx).atan() + ((self.width as f64 - 0.5 - self.cx) / self.fx).atan()
    }

    /// Vertical field of view (rad), edge to edge as [`Self::fov_x_rad`].
    pub fn fov_y_rad(&self) -> f64 {
        ((self.cy + 0.5) / self.fy).atan() + ((self.height as f64 - 0.5 - self.cy) / self.fy).atan()
    }

    /// The same field of view at another image size: the pixel grid is
    /// rescaled about the image edges, `f' = f * s`, `c' = (c + 0.5) * s - 0.5`
    /// with `s = new / old` per axis (a change of aspect ratio gives
    /// non-square pixels; both fields of view are kept).
    pub fn rescaled(&self, width: usize, height: usize) -> Intrinsics {
        let sx = width as f64 / self.width as f64;
        let sy = height as f64 / self.height as f64;
        Intrinsics {
            width,
            height,
            fx: self.fx * sx,
            fy: self.fy * sy,
            cx: (self.cx + 0.5) * sx - 0.5,
            cy: (self.cy + 0.5) * sy - 0.5,
        }
    }
}

/// What the renderer adds on top of exact geometry.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RenderOptions {
    /// Apply the noise model of [`crate::config::NoiseConfig`] (axial
    /// Gaussian noise, grazing-angle and depth-edge dropouts).
    pub noise: bool,
    /// Round depths to multiples of `depth_unit_m`.
    pub quantize: bool,
}

impl RenderOptions {
    /// What the configured sensor delivers: noise as `noise.enabled`,
    /// quantization on.
    pub fn from_config(cfg: &CameraConfig) -> Self {
        Self {
            noise: cfg.noise.enabled,
            quantize: true,
        }
    }

    /// Exact geometry: no noise, no quantization.
    pub fn exact() -> Self {
        Self {
            noise: false,
            quantize: false,
        }
    }
}

/// A pinhole depth camera rendering [`SceneBox`] scenes. Cheap to clone;
/// `Send + Sync` (rendering takes `&self`).
///
/// ```
/// use rand_chacha::{rand_core::SeedableRng, ChaCha8Rng};
/// use tightpack_env::camera::{DepthCamera, RenderOptions};
/// use tightpack_env::config::CameraConfig;
/// let cfg = CameraConfig {
///     eye_m: [0.0, 0.0, 0.6],
///     look_at_m: [0.0, 0.0, 0.0],
///     up: [0.0, 1.0, 0.0],
///     ..CameraConfig::default()
/// };
/// let cam = DepthCamera::new(&cfg).unwrap().with_resolution(64, 64).unwrap();
/// let mut rng = ChaCha8Rng::seed_from_u64(0);
/// let frame = cam.render(&[], &RenderOptions::exact(), &mut rng, 0.0);
/// // Straight down onto the floor: depth 0.6 m at every pixel.
/// assert!(frame.depth_m.iter().all(|&d| (d - 0.6).abs() < 1e-6));
/// assert_eq!(cam.point_cloud(&frame).points_m.len(), 64 * 64);
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct DepthCamera {
    cfg: CameraConfig,
    intr: Intrinsics,
    world_from_camera: Pose,
    /// Rotation world-from-camera (columns: right, down, forward).
    rot: Matrix3<f64>,
    eye: Vector3<f64>,
}

/// How a [`DepthCamera`] turns a frame into world points (its intrinsics
/// and pose, in the form the camera computes with), detached from the
/// camera: a capture carries it and deprojects only when its cloud is read
/// (issue 13: most captures of the scripted pipeline never read it).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Deprojection {
    intr: Intrinsics,
    rot: Matrix3<f64>,
    eye: Vector3<f64>,
}

impl Deprojection {
    /// The world points (and mask ids) of the pixels of `frame` with a
    /// return (finite depth above 0), in pixel order, into `out` (reusing
    /// its buffers). A frame of another size than the camera's image (or
    /// with inconsistent buffers) is an error.
    pub fn point_cloud_into(&self, frame: &DepthFrame, out: &mut PointCloud) -> TpResult<()> {
        let n = self.intr.width * self.intr.height;
        if frame.width != self.intr.width
            || frame.height != self.intr.height
            || frame.depth_m.len() != n
            || frame.mask.len() != n
        {
            return Err(TpError::Command(format!(
                "depth frame {}x{} ({} depths, {} mask ids) does not match the camera's {}x{} image",
                frame.width,
                frame.height,
                frame.depth_m.len(),
                frame.mask.len(),
                self.intr.width,
                self.intr.height
            )));
        }
        out.points_m.clear();
        out.mask.clear();
        // one allocation for the valid pixels instead of repeated growth
        let valid = frame
            .depth_m
            .iter()
            .filter(|z| **z > 0.0 && z.is_finite())
            .count();
        out.points_m.reserve(valid);
        out.mask.reserve(valid);
        let w = self.intr.width;
        if w == 0 {
            return Ok(());
        }
        // the ray's x per column and y per row, computed once per frame
        // (the same expressions as `ray_cam`, so the points are those of
        // `deproject` bit for bit)
        let ray_x: Vec<f64> = (0..w)
            .map(|u| (u as f64 - self.intr.cx) / self.intr.fx)
            .collect();
        for (v, (row_z, row_m)) in frame
            .depth_m
            .chunks_exact(w)
            .zip(frame.mask.chunks_exact(w))
            .enumerate()
        {
            let ray_y = (v as f64 - self.intr.cy) / self.intr.fy;
            for ((&z, &m), &rx) in row_z.iter().zip(row_m).zip(&ray_x) {
                if z > 0.0 && z.is_finite() {
                    let ray = Vector3::new(rx, ray_y, 1.0);
                    out.points_m
                        .push(Point3::from(self.eye + self.rot * (ray * z as f64)));
                    out.mask.push(m);
                }
            }
        }
        Ok(())
    }

    /// [`Deprojection::point_cloud_into`] into a new cloud.
    pub fn try_point_cloud(&self, frame: &DepthFrame) -> TpResult<PointCloud> {
        let mut pc = PointCloud::default();
        self.point_cloud_into(frame, &mut pc)?;
        Ok(pc)
    }
}

/// Largest coordinate (m) a box may have and still be drawn.
const MAX_COORD_M: f64 = 1000.0;
/// Projected corners at a camera-frame depth at or below this (m) make a face
/// be scanned over the whole image.
const MIN_PROJ_DEPTH_M: f64 = 1e-9;

fn cfg_err(field: &str, got: impl std::fmt::Display, allowed: &str) -> TpError {
    TpError::config(format!("camera.{field}"), got, allowed)
}

fn check(field: &str, v: f64, lo: f64, hi: f64) -> TpResult<()> {
    if v.is_finite() && v >= lo && v <= hi {
        Ok(())
    } else {
        Err(cfg_err(field, v, &format!("[{lo}, {hi}]")))
    }
}

fn validate(c: &CameraConfig) -> TpResult<()> {
    for (name, v) in [("eye_m", c.eye_m), ("look_at_m", c.look_at_m), ("up", c.up)] {
        for (i, x) in v.iter().enumerate() {
            check(&format!("{name}[{i}]"), *x, -MAX_COORD_M, MAX_COORD_M)?;
        }
    }
    let f = Vector3::from(c.look_at_m) - Vector3::from(c.eye_m);
    let up = Vector3::from(c.up);
    if f.norm() < 1e-9 {
        return Err(cfg_err(
            "look_at_m",
            format!("{:?}", c.look_at_m),
            "a point different from eye_m",
        ));
    }
    if up.norm() < 1e-12 || f.cross(&up).norm() < 1e-6 * f.norm() * up.norm() {
        return Err(cfg_err(
            "up",
            format!("{:?}", c.up),
            "a non-zero vector not parallel to look_at_m - eye_m",
        ));
    }
    for (name, v) in [("width", c.width), ("height", c.height)] {
        if !(1..=4096).contains(&v) {
            return Err(cfg_err(name, v, "[1, 4096]"));
        }
    }
    for (name, v) in [("fx", c.fx), ("fy", c.fy)] {
        if !(v.is_finite() && v > 0.0 && v <= 1e6) {
            return Err(cfg_err(name, v, "(0, 1e6]"));
        }
    }
    check("cx", c.cx, -1e6, 1e6)?;
    check("cy", c.cy, -1e6, 1e6)?;
    check("min_range_m", c.min_range_m, 0.0, 100.0)?;
    if !(c.max_range_m.is_finite() && c.max_range_m > c.min_range_m && c.max_range_m <= 1000.0) {
        return Err(cfg_err(
            "max_range_m",
            c.max_range_m,
            &format!("({}, 1000]", c.min_range_m),
        ));
    }
    check("depth_unit_m", c.depth_unit_m, 0.0, 0.01)?;
    let n = &c.noise;
    check("noise.axial_sigma_m_at_1m", n.axial_sigma_m_at_1m, 0.0, 0.1)?;
    check("noise.axial_sigma_floor_m", n.axial_sigma_floor_m, 0.0, 0.1)?;
    check(
        "noise.grazing_dropout_rad",
        n.grazing_dropout_rad,
        0.0,
        std::f64::consts::FRAC_PI_2,
    )?;
    check("noise.edge_jump_m", n.edge_jump_m, 0.0, 10.0)?;
    check("noise.edge_dropout_prob", n.edge_dropout_prob, 0.0, 1.0)?;
    Ok(())
}

/// An affine function of the pixel coordinates, `c + cu * u + cv * v`.
#[derive(Debug, Clone, Copy)]
struct Affine {
    c: f64,
    cu: f64,
    cv: f64,
}

impl Affine {
    #[inline(always)]
    fn row(&self, v: f64) -> f64 {
        self.c + self.cv * v
    }
}

/// One camera-facing box face prepared for rasterization.
struct Face {
    /// Approach speed `D(u, v)` of the ray to the face plane (> 0: towards).
    d: Affine,
    /// In-plane numerators `E_a`, `E_b` (inside iff `|E| <= h D`).
    ea: Affine,
    eb: Affine,
    ha: f64,
    hb: f64,
    /// Eye-to-plane distance (m), > 0.
    g: f64,
    /// Pixel rectangle to scan (inclusive).
    u0: usize,
    u1: usize,
    v0: usize,
    v1: usize,
    mask: u16,
}

impl DepthCamera {
    /// A camera from its configuration (validated; errors name the field as
    /// `camera.<field>`).
    pub fn new(cfg: &CameraConfig) -> TpResult<Self> {
        validate(cfg)?;
        let eye = Vector3::from(cfg.eye_m);
        let fwd = (Vector3::from(cfg.look_at_m) - eye).normalize();
        let right = fwd.cross(&Vector3::from(cfg.up)).normalize();
        let down = fwd.cross(&right);
        let m = Matrix3::from_columns(&[right, down, fwd]);
        let q = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(m));
        let world_from_camera = Pose::from_parts(Translation3::from(eye), q);
        let rot = *q.to_rotation_matrix().matrix();
        Ok(Self {
            cfg: cfg.clone(),
            intr: Intrinsics {
                width: cfg.width,
                height: cfg.height,
                fx: cfg.fx,
                fy: cfg.fy,
                cx: cfg.cx,
                cy: cfg.cy,
            },
            world_from_camera,
            rot,
            eye,
        })
    }

    /// The same camera at another resolution (e.g. 64x64 for learning), with
    /// the intrinsics rescaled so that the field of view is kept (see
    /// [`Intrinsics::rescaled`]). `width`, `height` in `[1, 4096]`.
    pub fn with_resolution(&self, width: usize, height: usize) -> TpResult<Self> {
        for (name, v) in [("width", width), ("height", height)] {
            if !(1..=4096).contains(&v) {
                return Err(cfg_err(name, v, "[1, 4096]"));
            }
        }
        let intr = self.intr.rescaled(width, height);
        let mut cfg = self.cfg.clone();
        cfg.width = width;
        cfg.height = height;
        cfg.fx = intr.fx;
        cfg.fy = intr.fy;
        cfg.cx = intr.cx;
        cfg.cy = intr.cy;
        let mut out = self.clone();
        out.cfg = cfg;
        out.intr = intr;
        Ok(out)
    }

    /// The intrinsics.
    pub fn intrinsics(&self) -> &Intrinsics {
        &self.intr
    }

    /// The configuration this camera was built from (with the current
    /// resolution and intrinsics).
    pub fn config(&self) -> &CameraConfig {
        &self.cfg
    }

    /// World from camera (camera frame = OpenCV: x right, y down, z forward).
    pub fn world_from_camera(&self) -> Pose {
        self.world_from_camera
    }

    /// Camera-frame direction of the ray through image point `(u, v)`,
    /// scaled so that its z is 1 (the ray parameter is the depth).
    #[inline]
    fn ray_cam(&self, u: f64, v: f64) -> Vector3<f64> {
        Vector3::new(
            (u - self.intr.cx) / self.intr.fx,
            (v - self.intr.cy) / self.intr.fy,
            1.0,
        )
    }

    /// World-frame point at depth `depth_m` (along the optical axis) on the
    /// ray of image point `(u, v)` (pixel-centre convention: pixel `(u, v)`
    /// is at integer coordinates).
    pub fn deproject(&self, u: f64, v: f64, depth_m: f64) -> Point3<f64> {
        Point3::from(self.eye + self.rot * (self.ray_cam(u, v) * depth_m))
    }

    /// Image point `(u, v)` and depth (m) of a world point, or `None` if it
    /// is not in front of the camera (depth <= 0) or not finite. The point
    /// may lie outside the image.
    pub fn project(&self, p_world: &Point3<f64>) -> Option<(f64, f64, f64)> {
        let pc = self.rot.transpose() * (p_world.coords - self.eye);
        if !pc.iter().all(|x| x.is_finite()) || pc.z <= 0.0 {
            return None;
        }
        Some((
            self.intr.fx * pc.x / pc.z + self.intr.cx,
            self.intr.fy * pc.y / pc.z + self.intr.cy,
            pc.z,
        ))
    }

    /// Render a frame (see [`Self::render_into`]).
    pub fn render(
        &self,
        boxes: &[SceneBox],
        opts: &RenderOptions,
        rng: &mut ChaCha8Rng,
        stamp_s: f64,
    ) -> DepthFrame {
        let mut out = DepthFrame {
            width: 0,
            height: 0,
            depth_m: Vec::new(),
            mask: Vec::new(),
            stamp_s,
        };
        self.render_into(boxes, opts, rng, stamp_s, &mut out);
        out
    }

    /// Render the boxes and the floor into `out` (resized if needed; no
    /// allocation otherwise), on the calling thread. With `opts.noise` one
    /// 32-byte key is drawn from `rng` per frame and each image row draws its
    /// noise from its own ChaCha8 stream of that key, so the same seed gives
    /// a bit-identical frame, and [`Self::render_into_par`] gives the same
    /// frame as this. Without noise `rng` is not touched.
    pub fn render_into(
        &self,
        boxes: &[SceneBox],
        opts: &RenderOptions,
        rng: &mut ChaCha8Rng,
        stamp_s: f64,
        out: &mut DepthFrame,
    ) {
        self.render_impl(boxes, opts, rng, stamp_s, out, false);
    }

    /// As [`Self::render_into`], with the image split into bands of rows
    /// rendered in parallel on the current rayon pool (use
    /// `ThreadPool::install` to choose one). The frame is bit-identical to
    /// [`Self::render_into`]'s for any number of threads. Worth it for large
    /// images rendered one at a time; batched environments should rather
    /// parallelize across worlds.
    pub fn render_into_par(
        &self,
        boxes: &[SceneBox],
        opts: &RenderOptions,
        rng: &mut ChaCha8Rng,
        stamp_s: f64,
        out: &mut DepthFrame,
    ) {
        self.render_impl(boxes, opts, rng, stamp_s, out, true);
    }

    fn render_impl(
        &self,
        boxes: &[SceneBox],
        opts: &RenderOptions,
        rng: &mut ChaCha8Rng,
        stamp_s: f64,
        out: &mut DepthFrame,
        parallel: bool,
    ) {
        let (w, h) = (self.intr.width, self.intr.height);
        out.width = w;
        out.height = h;
        out.stamp_s = stamp_s;
        out.depth_m.resize(w * h, 0.0);
        out.mask.resize(w * h, MASK_NONE);
        if self.enclosed(boxes) {
            // Still draw the noise key, so that the rng advances the same
            // way whatever the scene.
            if opts.noise {
                let _ = noise::frame_key(rng);
            }
            out.depth_m.fill(0.0);
            out.mask.fill(MASK_NONE);
            return;
        }
        let gc2 = opts
            .noise
            .then(|| self.cfg.noise.grazing_dropout_rad.cos().powi(2));
        // Every pixel's value is independent of the banding (the face set-up
        // is recomputed identically per band), so any band size gives the
        // same image.
        let band_rows = if parallel {
            h.div_ceil(4 * rayon::current_num_threads()).max(8)
        } else {
            h
        };
        let raster = |(bi, (d, m)): (usize, (&mut [f32], &mut [u16]))| {
            self.raster_band(boxes, gc2, bi * band_rows, d, m);
        };
        if parallel {
            out.depth_m
                .par_chunks_mut(band_rows * w)
                .zip(out.mask.par_chunks_mut(band_rows * w))
                .enumerate()
                .for_each(raster);
        } else {
            raster((0, (&mut out.depth_m[..], &mut out.mask[..])));
        }
        if opts.noise {
            noise::finish_noisy(self, opts.quantize, rng, out, band_rows, parallel);
        } else {
            self.finish_clean(opts.quantize, out);
        }
    }

    /// Whether the eye is inside (or on) a box or at/below the floor: then
    /// nothing is seen.
    fn enclosed(&self, boxes: &[SceneBox]) -> bool {
        self.eye.z <= 0.0
            || boxes.iter().any(|b| {
                box_frame(b).is_some_and(|(r, t, h)| {
                    let o = r.transpose() * (self.eye - t);
                    (0..3).all(|k| o[k].abs() <= h[k])
                })
            })
    }

    /// Exact depths of the nearest surfaces (m) of the image rows
    /// `v_start..v_start + depth.len() / width` into `depth` (`+inf` where
    /// nothing is hit) and their mask ids. With `gc2` (the squared cosine of
    /// the grazing limit) set, a pixel whose surface is seen at an incidence
    /// angle beyond the limit is stored with a negative sign. The eye must
    /// not be enclosed (see [`Self::enclosed`]).
    fn raster_band(
        &self,
        boxes: &[SceneBox],
        gc2: Option<f64>,
        v_start: usize,
        depth: &mut [f32],
        mask: &mut [u16],
    ) {
        let Intrinsics {
            width,
            fx,
            fy,
            cx,
            cy,
            ..
        } = self.intr;
        let v_end = v_start + depth.len() / width;
        // Squared length of the camera ray (z = 1) of pixel (u, v).
        let ray_len2 = |u: f64, v: f64| {
            let x = (u - cx) / fx;
            let y = (v - cy) / fy;
            x * x + y * y + 1.0
        };
        // Floor: the plane z = 0 seen from above. The world ray's z
        // component is r2 . ((u - cx)/fx, (v - cy)/fy, 1); the approach speed
        // to the floor is its negative, the depth eye_z / speed.
        let ez = self.eye.z;
        let r2 = self.rot.row(2);
        let fd = Affine {
            c: -(r2[2] - r2[0] * cx / fx - r2[1] * cy / fy),
            cu: -r2[0] / fx,
            cv: -r2[1] / fy,
        };
        mask.fill(MASK_NONE);
        for v in v_start..v_end {
            let vf = v as f64;
            let base = fd.row(vf);
            let row = &mut depth[(v - v_start) * width..(v - v_start + 1) * width];
            match gc2 {
                None => {
                    for (u, z) in row.iter_mut().enumerate() {
                        let dd = base + fd.cu * u as f64;
                        *z = if dd > 0.0 {
                            (ez / dd) as f32
                        } else {
                            f32::INFINITY
                        };
                    }
                }
                Some(c2) => {
                    for (u, z) in row.iter_mut().enumerate() {
                        let dd = base + fd.cu * u as f64;
                        *z = if dd > 0.0 {
                            let t = (ez / dd) as f32;
                            if dd * dd < c2 * ray_len2(u as f64, vf) {
                                -t
                            } else {
                                t
                            }
                        } else {
                            f32::INFINITY
                        };
                    }
                }
            }
        }
        // Boxes, in list order (ties keep the earlier surface).
        for b in boxes {
            for face in self.box_faces(b).into_iter().flatten() {
                let v0 = face.v0.max(v_start);
                let v1 = face.v1.min(v_end - 1);
                if v0 <= v1 {
                    raster_face(&face, width, v_start, v0, v1, gc2, &ray_len2, depth, mask);
                }
            }
        }
    }

    /// The faces of a box that face the eye (at most one per axis), prepared
    /// for rasterization; `None` for hidden or off-image faces and for
    /// boxes that are not drawable.
    fn box_faces(&self, b: &SceneBox) -> [Option<Face>; 3] {
        let mut faces = [None, None, None];
        let Some((rb, tb, h)) = box_frame(b) else {
            return faces;
        };
        let Intrinsics { fx, fy, cx, cy, .. } = self.intr;
        let rbt = rb.transpose();
        let o = rbt * (self.eye - tb);
        // Box-local ray direction d(u, v) = c0 u + c1 v + c2.
        let m = rbt * self.rot;
        let c0 = m.column(0) / fx;
        let c1 = m.column(1) / fy;
        let c2 = m.column(2) - c0 * cx - c1 * cy;
        let dl = |k: usize| Affine {
            c: c2[k],
            cu: c0[k],
            cv: c1[k],
        };
        for (k, slot) in faces.iter_mut().enumerate() {
            // The face on the eye's side of the slab along axis k, if the
            // eye is outside that slab.
            let s = if o[k] > 0.0 { 1.0 } else { -1.0 };
            let g = s * o[k] - h[k];
            if g <= 0.0 {
                continue;
            }
            let (a, bb) = ((k + 1) % 3, (k + 2) % 3);
            let dk = dl(k);
            let d = Affine {
                c: -s * dk.c,
                cu: -s * dk.cu,
                cv: -s * dk.cv,
            };
            let e = |j: usize| {
                let dj = dl(j);
                Affine {
                    c: o[j] * d.c + g * dj.c,
                    cu: o[j] * d.cu + g * dj.cu,
                    cv: o[j] * d.cv + g * dj.cv,
                }
            };
            let mut corner = Vector3::zeros();
            corner[k] = s * h[k];
            let Some((u0, u1, v0, v1)) = self.face_rect(&rb, &tb, corner, a, bb, h) else {
                continue;
            };
            *slot = Some(Face {
                d,
                ea: e(a),
                eb: e(bb),
                ha: h[a],
                hb: h[bb],
                g,
                u0,
                u1,
                v0,
                v1,
                mask: b.mask_id,
            });
        }
        faces
    }

    /// The inclusive pixel rectangle that contains every pixel whose ray can
    /// hit the face (corners `corner +- h_a e_a +- h_b e_b` in the box frame),
    /// or `None` if it is off the image.
    fn face_rect(
        &self,
        rb: &Matrix3<f64>,
        tb: &Vector3<f64>,
        corner: Vector3<f64>,
        a: usize,
        b: usize,
        h: Vector3<f64>,
    ) -> Option<(usize, usize, usize, usize)> {
        let Intrinsics {
            width,
            height,
            fx,
            fy,
            cx,
            cy,
        } = self.intr;
        let rt = self.rot.transpose();
        let (mut umin, mut umax, mut vmin, mut vmax) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
        for (sa, sb) in [(1.0, 1.0), (1.0, -1.0), (-1.0, 1.0), (-1.0, -1.0)] {
            let mut p = corner;
            p[a] = sa * h[a];
            p[b] = sb * h[b];
            let pc = rt * (rb * p + tb - self.eye);
            if pc.z <= MIN_PROJ_DEPTH_M {
                return Some((0, width - 1, 0, height - 1));
            }
            let u = fx * pc.x / pc.z + cx;
            let v = fy * pc.y / pc.z + cy;
            umin = umin.min(u);
            umax = umax.max(u);
            vmin = vmin.min(v);
            vmax = vmax.max(v);
        }
        let clamp_px = |lo: f64, hi: f64, n: usize| -> Option<(usize, usize)> {
            let lo = lo.floor().max(0.0);
            let hi = hi.ceil().min(n as f64 - 1.0);
            (lo <= hi).then_some((lo as usize, hi as usize))
        };
        let (u0, u1) = clamp_px(umin, umax, width)?;
        let (v0, v1) = clamp_px(vmin, vmax, height)?;
        Some((u0, u1, v0, v1))
    }

    /// Noise-free finish: range check and optional quantization.
    fn finish_clean(&self, quantize: bool, out: &mut DepthFrame) {
        let q = Quantizer::new(quantize, self.cfg.depth_unit_m);
        let (lo, hi) = (self.cfg.min_range_m, self.cfg.max_range_m);
        for (z, m) in out.depth_m.iter_mut().zip(out.mask.iter_mut()) {
            let d = q.apply(z.abs() as f64);
            if d > 0.0 && d >= lo && d <= hi {
                *z = d as f32;
            } else {
                *z = 0.0;
                *m = MASK_NONE;
            }
        }
    }

    /// The world-frame points of the pixels with a return, with their mask
    /// ids, in pixel order. A frame whose size does not match this camera
    /// gives an empty cloud (use [`Self::try_point_cloud`] to get the error).
    pub fn point_cloud(&self, frame: &DepthFrame) -> PointCloud {
        self.try_point_cloud(frame).unwrap_or_default()
    }

    /// As [`Self::point_cloud`], but a frame of another size than this
    /// camera's image (or with inconsistent buffers) is an error.
    pub fn try_point_cloud(&self, frame: &DepthFrame) -> TpResult<PointCloud> {
        let mut pc = PointCloud::default();
        self.point_cloud_into(frame, &mut pc)?;
        Ok(pc)
    }

    /// As [`Self::try_point_cloud`], reusing `out`'s buffers.
    pub fn point_cloud_into(&self, frame: &DepthFrame, out: &mut PointCloud) -> TpResult<()> {
        self.deprojection().point_cloud_into(frame, out)
    }

    /// This camera's deprojection (pose and intrinsics): what turns its
    /// frames into world points, to defer that until the points are read.
    pub fn deprojection(&self) -> Deprojection {
        Deprojection {
            intr: self.intr,
            rot: self.rot,
            eye: self.eye,
        }
    }

    /// The same exact image (no noise, no quantization, range limits
    /// applied) by generic parry ray casting: one ray per pixel against
    /// every box and the floor. The correctness reference of the fast
    /// renderer; slow.
    pub fn render_reference_parry(&self, boxes: &[SceneBox]) -> DepthFrame {
        reference::render(self, boxes)
    }

    pub(crate) fn eye(&self) -> Vector3<f64> {
        self.eye
    }

    pub(crate) fn rot(&self) -> &Matrix3<f64> {
        &self.rot
    }
}

/// Rotation, translation and half extents of a drawable box, or `None` if the
/// box is degenerate or not finite.
pub(crate) fn box_frame(b: &SceneBox) -> Option<(Matrix3<f64>, Vector3<f64>, Vector3<f64>)> {
    let h = b.half_extents_m;
    let t = b.pose.translation.vector;
    let q = b.pose.rotation.quaternion();
    let ok = h
        .iter()
        .all(|x| x.is_finite() && *x > 0.0 && *x <= MAX_COORD_M)
        && t.iter().all(|x| x.is_finite() && x.abs() <= MAX_COORD_M)
        && q.coords.iter().all(|x| x.is_finite())
        && (q.norm() - 1.0).abs() < 1e-6;
    ok.then(|| (*b.pose.rotation.to_rotation_matrix().matrix(), t, h))
}

/// Rasterize one prepared face into the z-buffer of a band starting at row
/// `v_start`, over the face's rows `v0..=v1` (inside the band).
#[inline]
#[allow(clippy::too_many_arguments)]
fn raster_face(
    f: &Face,
    width: usize,
    v_start: usize,
    v0: usize,
    v1: usize,
    gc2: Option<f64>,
    ray_len2: &impl Fn(f64, f64) -> f64,
    depth: &mut [f32],
    mask: &mut [u16],
) {
    for v in v0..=v1 {
        let vf = v as f64;
        let (d0, a0, b0) = (f.d.row(vf), f.ea.row(vf), f.eb.row(vf));
        let off = (v - v_start) * width;
        for u in f.u0..=f.u1 {
            let uf = u as f64;
            let d = d0 + f.d.cu * uf;
            if d <= 0.0 {
                continue;
            }
            let ea = a0 + f.ea.cu * uf;
            let eb = b0 + f.eb.cu * uf;
            if ea.abs() > f.ha * d || eb.abs() > f.hb * d {
                continue;
            }
            let t = (f.g / d) as f32;
            let i = off + u;
            if t < depth[i].abs() {
                depth[i] = match gc2 {
                    Some(c2) if d * d < c2 * ray_len2(uf, vf) => -t,
                    _ => t,
                };
                mask[i] = f.mask;
            }
        }
    }
}

/// Rounding to the sensor's depth unit (identity when off or unit 0).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Quantizer {
    unit: f64,
    inv: f64,
}

impl Quantizer {
    pub(crate) fn new(on: bool, unit: f64) -> Self {
        if on && unit > 0.0 {
            Self {
                unit,
                inv: 1.0 / unit,
            }
        } else {
            Self {
                unit: 0.0,
                inv: 0.0,
            }
        }
    }

    #[inline(always)]
    pub(crate) fn apply(&self, d: f64) -> f64 {
        if self.unit > 0.0 {
            round_half_away(d * self.inv) * self.unit
        } else {
            d
        }
    }
}

/// `x.round()` (half away from zero), bit for bit, without the libm call
/// on the common case: for `0 < x < 2^52` the integer part is a truncating
/// conversion and `x - floor(x)` is exact.
#[inline(always)]
pub(crate) fn round_half_away(x: f64) -> f64 {
    if x > 0.0 && x < 4_503_599_627_370_496.0 {
        // (the select compiles to a mask, not a branch: the fraction is
        // random per pixel, so a branch would mispredict half the time)
        let t = x as i64 as f64;
        t + f64::from(u8::from(x - t >= 0.5))
    } else {
        x.round()
    }
}

#[cfg(test)]
mod tests {
    use super::round_half_away;
    use rand::{Rng, SeedableRng};

    /// The quantizer's rounding is `f64::round` bit for bit: on ties, signed
    /// zeros, non-finite values, the 2^52 boundary, depths of 0.05-3 m in
    /// units of 1/8 mm, and arbitrary bit patterns.
    #[test]
    fn round_half_away_is_round_bit_for_bit() {
        let mut vals = vec![
            0.0,
            -0.0,
            0.5,
            1.5,
            2.5,
            0.499_999_999_999_999_94,
            4_503_599_627_370_495.5,
            4_503_599_627_370_496.0,
            1e300,
            -0.5,
            -2.5,
            f64::NAN,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::MIN_POSITIVE,
        ];
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
        for _ in 0..200_000 {
            vals.push(rng.random_range(400.0..24_000.0));
            vals.push(rng.random_range(0..24_000) as f64 + 0.5);
            vals.push(f64::from_bits(rng.random()));
        }
        for x in vals {
            assert_eq!(round_half_away(x).to_bits(), x.round().to_bits(), "{x:e}");
        }
    }
}
