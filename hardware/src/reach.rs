//! The top-down reachability map of the cell: a grid over `x, y` at pick
//! height, where each cell records for which tool yaws a top-down tool pose
//! has an IK solution inside the joint limits (with a margin). The paper
//! reports top-down picks reachable "in a 40-70 cm annulus around the base"
//! (Sec. VI-A); [`ReachabilityMap::annulus`] extracts the annulus our model
//! gives, so the two can be compared.

use crate::error::{HwError, HwResult};
use crate::kinematics::{top_down_pose, ArmConfig, IiwaModel};
use nalgebra::Vector3;
use std::f64::consts::PI;

/// The grid of a reachability map.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GridSpec {
    /// Smallest cell-centre x (m).
    pub x_min_m: f64,
    /// Largest cell-centre x (m).
    pub x_max_m: f64,
    /// Smallest cell-centre y (m).
    pub y_min_m: f64,
    /// Largest cell-centre y (m).
    pub y_max_m: f64,
    /// Cell pitch (m).
    pub step_m: f64,
    /// Height of the cup tip in the robot base frame (m).
    pub z_tip_m: f64,
}

impl GridSpec {
    /// A square grid of half-width `half_m` around the base at pick height
    /// `z_tip_m`.
    pub fn square(half_m: f64, step_m: f64, z_tip_m: f64) -> Self {
        GridSpec {
            x_min_m: -half_m,
            x_max_m: half_m,
            y_min_m: -half_m,
            y_max_m: half_m,
            step_m,
            z_tip_m,
        }
    }

    fn validate(&self) -> HwResult<()> {
        let vals = [
            self.x_min_m,
            self.x_max_m,
            self.y_min_m,
            self.y_max_m,
            self.step_m,
            self.z_tip_m,
        ];
        if vals.iter().any(|v| !v.is_finite()) {
            return Err(HwError::config("grid", "non-finite", "finite values"));
        }
        if self.step_m < 1e-3 {
            return Err(HwError::config("grid.step_m", self.step_m, ">= 0.001"));
        }
        if self.x_max_m < self.x_min_m || self.y_max_m < self.y_min_m {
            return Err(HwError::config("grid", "max < min", "min <= max"));
        }
        let n = ((self.x_max_m - self.x_min_m) / self.step_m + 1.0)
            * ((self.y_max_m - self.y_min_m) / self.step_m + 1.0);
        if n > 1e6 {
            return Err(HwError::config("grid", n, "<= 1e6 cells"));
        }
        Ok(())
    }
}

/// Reachability of one grid cell.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReachCell {
    /// Cell-centre x (m).
    pub x_m: f64,
    /// Cell-centre y (m).
    pub y_m: f64,
    /// Number of tested yaws with a solution.
    pub reachable_yaws: usize,
}

/// One ring of [`ReachabilityMap::radial_profile`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RadialBin {
    /// Inner radius (m).
    pub r_lo_m: f64,
    /// Outer radius (m).
    pub r_hi_m: f64,
    /// Cells whose centre falls in the ring.
    pub cells: usize,
    /// Fraction of those reachable for every tested yaw.
    pub all_yaws_fraction: f64,
    /// Fraction of those reachable for at least one yaw.
    pub any_yaw_fraction: f64,
}

/// The map: every cell of the grid with its reachable yaw count.
#[derive(Debug, Clone, PartialEq)]
pub struct ReachabilityMap {
    /// The grid.
    pub spec: GridSpec,
    /// The tool yaws tested in every cell (rad).
    pub yaws_rad: Vec<f64>,
    /// Joint-limit margin required of every solution (rad).
    pub margin_rad: f64,
    /// Cells along x.
    pub nx: usize,
    /// Cells along y.
    pub ny: usize,
    /// Cells, row-major with x fastest.
    pub cells: Vec<ReachCell>,
}

impl ReachabilityMap {
    /// Compute the map for a top-down tool with `yaw_count` yaws evenly spread
    /// over `[0, pi)` (the cup is symmetric under a half turn only in
    /// combination with the object, so half a turn is what a pick needs).
    pub fn compute(
        model: &IiwaModel,
        spec: GridSpec,
        yaw_count: usize,
        margin_rad: f64,
    ) -> HwResult<Self> {
        spec.validate()?;
        if yaw_count == 0 || yaw_count > 360 {
            return Err(HwError::config("yaw_count", yaw_count, "1..=360"));
        }
        if !(0.0..0.5).contains(&margin_rad) {
            return Err(HwError::config("margin_rad", margin_rad, "[0, 0.5)"));
        }
        let yaws_rad: Vec<f64> = (0..yaw_count)
            .map(|k| k as f64 * PI / yaw_count as f64)
            .collect();
        let nx = ((spec.x_max_m - spec.x_min_m) / spec.step_m).round() as usize + 1;
        let ny = ((spec.y_max_m - spec.y_min_m) / spec.step_m).round() as usize + 1;
        let mut cells = Vec::with_capacity(nx * ny);
        for iy in 0..ny {
            for ix in 0..nx {
                let x = spec.x_min_m + ix as f64 * spec.step_m;
                let y = spec.y_min_m + iy as f64 * spec.step_m;
                let reachable_yaws = yaws_rad
                    .iter()
                    .filter(|&&yaw| {
                        reachable(model, &Vector3::new(x, y, spec.z_tip_m), yaw, margin_rad)
                    })
                    .count();
                cells.push(ReachCell {
                    x_m: x,
                    y_m: y,
                    reachable_yaws,
                });
            }
        }
        Ok(ReachabilityMap {
            spec,
            yaws_rad,
            margin_rad,
            nx,
            ny,
            cells,
        })
    }

    /// Ring statistics of width `dr_m` from the base axis outwards.
    pub fn radial_profile(&self, dr_m: f64) -> HwResult<Vec<RadialBin>> {
        if !(dr_m.is_finite() && dr_m >= 1e-3) {
            return Err(HwError::config("dr_m", dr_m, ">= 0.001"));
        }
        let r_max = self
            .cells
            .iter()
            .map(|c| c.x_m.hypot(c.y_m))
            .fold(0.0, f64::max);
        let n = (r_max / dr_m).ceil() as usize + 1;
        let mut counts = vec![(0usize, 0usize, 0usize); n];
        let ny = self.yaws_rad.len();
        for c in &self.cells {
            let k = (c.x_m.hypot(c.y_m) / dr_m) as usize;
            let e = &mut counts[k.min(n - 1)];
            e.0 += 1;
            e.1 += usize::from(c.reachable_yaws == ny);
            e.2 += usize::from(c.reachable_yaws > 0);
        }
        Ok(counts
            .iter()
            .enumerate()
            .map(|(k, &(cells, all, any))| RadialBin {
                r_lo_m: k as f64 * dr_m,
                r_hi_m: (k + 1) as f64 * dr_m,
                cells,
                all_yaws_fraction: if cells > 0 {
                    all as f64 / cells as f64
                } else {
                    0.0
                },
                any_yaw_fraction: if cells > 0 {
                    any as f64 / cells as f64
                } else {
                    0.0
                },
            })
            .collect())
    }

    /// The widest band of consecutive rings (width `dr_m`) in which at least
    /// `min_fraction` of the cells are reachable for every tested yaw:
    /// `(inner, outer)` radius in m, or `None` if no ring qualifies.
    pub fn annulus(&self, dr_m: f64, min_fraction: f64) -> HwResult<Option<(f64, f64)>> {
        let prof = self.radial_profile(dr_m)?;
        let mut best: Option<(f64, f64)> = None;
        let mut start: Option<f64> = None;
        for (i, b) in prof.iter().enumerate() {
            let ok = b.cells > 0 && b.all_yaws_fraction >= min_fraction;
            if ok && start.is_none() {
                start = Some(b.r_lo_m);
            }
            let last = i + 1 == prof.len();
            if let Some(s) = start {
                if !ok || last {
                    let end = if ok { b.r_hi_m } else { b.r_lo_m };
                    if best.is_none_or(|(bs, be)| end - s > be - bs) {
                        best = Some((s, end));
                    }
                    start = None;
                }
            }
        }
        Ok(best)
    }

    /// Fraction of the cells whose centre lies in the axis-aligned rectangle
    /// that are reachable for every tested yaw (`None` if no cell lies in it).
    pub fn coverage(&self, x_range_m: (f64, f64), y_range_m: (f64, f64)) -> Option<f64> {
        let inside: Vec<&ReachCell> = self
            .cells
            .iter()
            .filter(|c| {
                c.x_m >= x_range_m.0
                    && c.x_m <= x_range_m.1
                    && c.y_m >= y_range_m.0
                    && c.y_m <= y_range_m.1
            })
            .collect();
        if inside.is_empty() {
            return None;
        }
        let all = inside
            .iter()
            .filter(|c| c.reachable_yaws == self.yaws_rad.len())
            .count();
        Some(all as f64 / inside.len() as f64)
    }

    /// A character map (y up, x right): `#` every yaw reachable, `+` some
    /// yaws, `.` none, `o` the base axis.
    pub fn ascii(&self) -> String {
        let mut s = String::new();
        for iy in (0..self.ny).rev() {
            for ix in 0..self.nx {
                let c = &self.cells[iy * self.nx + ix];
                let ch = if c.x_m.hypot(c.y_m) < 0.5 * self.spec.step_m {
                    'o'
                } else if c.reachable_yaws == self.yaws_rad.len() {
                    '#'
                } else if c.reachable_yaws > 0 {
                    '+'
                } else {
                    '.'
                };
                s.push(ch);
            }
            s.push('\n');
        }
        s
    }
}

/// Whether a top-down tool pose at `xyz_m` with `yaw_rad` has an IK solution
/// within the limits shrunk by `margin_rad` (any configuration, arm angles on
/// a 5° grid).
pub fn reachable(model: &IiwaModel, xyz_m: &Vector3<f64>, yaw_rad: f64, margin_rad: f64) -> bool {
    let pose = top_down_pose(*xyz_m, yaw_rad);
    let flange = pose * model.tool.flange_from_tool().inverse();
    if !model.wrist_in_reach(&flange) {
        return false;
    }
    let seed = [0.0; 7];
    for c in ArmConfig::all() {
        for k in 0..72 {
            let psi = -PI + k as f64 * (PI / 36.0);
            match model.ik_flange(&flange, psi, c, &seed) {
                Ok(q) if model.limits.contains(&q, margin_rad) => return true,
                _ => {}
            }
        }
    }
    false
}
