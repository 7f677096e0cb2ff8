//! The target arrangement Â_goal (Sec. III): an unlabeled regular grid of
//! cuboids in the goal bin that maximizes the number of objects resting on a
//! chosen stable face and, among the grids that hold the requested count,
//! minimizes the hull of their volume.
//!
//! # Rules (all deterministic)
//!
//! * **Resting frame.** The box's vertical axis is its smallest dimension
//!   ([`StableFace::Wide`]), its middle one ([`StableFace::Narrow`]) or its
//!   largest one ([`StableFace::End`]); of the two horizontal axes the larger
//!   one lies along the bin's x in orientation 0 and along the bin's y in
//!   orientation 1 (a quarter turn of yaw). Both orientations are tried.
//! * **Capacity.** In orientation `o` a layer holds `nx_o × ny_o` objects,
//!   `nx_o = ⌊Lx / a_o⌋`, `ny_o = ⌊Ly / b_o⌋` (footprint `a_o × b_o`, with a
//!   relative tolerance of 1e-9 so a bin made exactly the grid size holds
//!   the grid). The layer capacity is `C = max_o nx_o ny_o`. Layers are
//!   `height` high (the object's vertical extent); at most
//!   `max(1, ⌊H / height⌋)` layers fit under the wall height `H` (an object
//!   taller than the wall may still stand in one layer).
//! * **Grid.** `count` objects need `l = ⌈count / C⌉` layers (error if more
//!   than fit); each layer then needs `m = ⌈count / l⌉` slots. Among all
//!   sub-grids `gx × gy` (`gx ≤ nx_o`, `gy ≤ ny_o`, `gx gy ≥ m`) of both
//!   orientations the one with the fewest cells (smallest footprint area,
//!   hence the smallest hull) wins; ties go to the smaller perimeter, then
//!   to the orientation with the larger full-layer capacity, then to
//!   orientation 0, then to the smaller `gx`. A full bin is the full
//!   `nx × ny` grid.
//! * **Placement.** The grid is centred in the bin, layer `k` has its centre
//!   at height `(k + ½) height` above the floor.
//! * **Slot order** (what "the next available target pose" means, Sec. IV-A):
//!   layer by layer from the floor up; inside a layer row by row, `x`
//!   fastest, starting at the grid's corner with the smallest bin-frame
//!   `x` and `y` (the **pivot corner**, see
//!   [`TargetArrangement::pivot_corner_m`], that FINECORRECTION (Alg. 4)
//!   sorts objects by). The last layer may be partly filled, from the
//!   pivot corner.
//!
//! ```
//! use tightpack_env::arrangement::{plan_grid, StableFace};
//! use tightpack_env::config::CellConfig;
//! let cell = CellConfig::default();
//! let t = plan_grid(&cell.goal_bin, cell.object("soap").unwrap(), StableFace::Wide, 9).unwrap();
//! assert_eq!((t.grid, t.layers, t.slots.len()), ([3, 3], 1, 9));
//! ```

use crate::config::{BinConfig, ObjectConfig};
use crate::error::{TpError, TpResult};
use crate::geom::Pose;
use nalgebra::{Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

/// Relative tolerance of the "does it fit" test (see the module doc).
const FIT_TOL: f64 = 1e-9;

/// Which face of a cuboid rests on the support surface. In TOML and JSON:
/// `"wide"`, `"narrow"` or `"end"` in any case (written `"Wide"`, ...).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
pub enum StableFace {
    /// Largest face down: the smallest dimension is vertical.
    Wide,
    /// The middle dimension is vertical (the object stands on a long side face).
    Narrow,
    /// The largest dimension is vertical (the object stands on its end).
    End,
}

impl StableFace {
    /// All three faces, widest first.
    pub const ALL: [StableFace; 3] = [StableFace::Wide, StableFace::Narrow, StableFace::End];

    /// The lower-case name (`wide`, `narrow`, `end`).
    pub fn name(self) -> &'static str {
        match self {
            StableFace::Wide => "wide",
            StableFace::Narrow => "narrow",
            StableFace::End => "end",
        }
    }
}

/// Case-insensitive: `"narrow"`, `"Narrow"` and `"NARROW"` are the same face;
/// an unknown name is a [`TpError::Config`] of field `face` listing the
/// names.
impl std::str::FromStr for StableFace {
    type Err = TpError;
    fn from_str(s: &str) -> TpResult<Self> {
        StableFace::ALL
            .into_iter()
            .find(|f| f.name().eq_ignore_ascii_case(s.trim()))
            .ok_or_else(|| {
                TpError::config("face", format!("{s:?}"), "wide, narrow or end (any case)")
            })
    }
}

impl<'de> Deserialize<'de> for StableFace {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let s = String::deserialize(d)?;
        s.parse().map_err(|_| {
            serde::de::Error::custom(format!(
                "unknown face {s:?}: allowed wide, narrow or end (any case)"
            ))
        })
    }
}

/// How a box of the catalog rests on a [`StableFace`]: which of its axes is
/// vertical and how the other two are laid out in orientation 0.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RestingFrame {
    /// Index (0, 1, 2) of the box axis that points up.
    pub vertical_axis: usize,
    /// Box axis along the bin's x in orientation 0 (the larger horizontal one).
    pub long_axis: usize,
    /// Box axis along the bin's y in orientation 0.
    pub short_axis: usize,
    /// Footprint (long, short) extents (m).
    pub footprint_m: [f64; 2],
    /// Vertical extent (m): the layer height.
    pub height_m: f64,
    /// Rotation taking the box's catalog frame to the resting orientation 0
    /// (long axis along +x, vertical axis along ±z, proper rotation).
    pub rotation: UnitQuaternion<f64>,
}

/// The resting frame of a box with full extents `size_m` on `face`. Equal
/// dimensions are ordered by axis index, so the result is deterministic.
pub fn resting_frame(size_m: &[f64; 3], face: StableFace) -> RestingFrame {
    // Axes sorted by extent, ascending; ties keep the axis order.
    let mut asc = [0usize, 1, 2];
    asc.sort_by(|&i, &j| size_m[i].total_cmp(&size_m[j]).then(i.cmp(&j)));
    let vertical = match face {
        StableFace::Wide => asc[0],
        StableFace::Narrow => asc[1],
        StableFace::End => asc[2],
    };
    // Remaining two axes, larger first (ties: lower index first).
    let mut rest: Vec<usize> = (0..3).filter(|&k| k != vertical).collect();
    rest.sort_by(|&i, &j| size_m[j].total_cmp(&size_m[i]).then(i.cmp(&j)));
    let (long, short) = (rest[0], rest[1]);
    // Columns of R = world directions of the box axes: long -> +x,
    // vertical -> +z, short -> ±y with the sign making det R = +1.
    let mut m = Matrix3::zeros();
    m[(0, long)] = 1.0;
    m[(2, vertical)] = 1.0;
    m[(1, short)] = 1.0;
    if m.determinant() < 0.0 {
        m[(1, short)] = -1.0;
    }
    let rotation = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(m));
    RestingFrame {
        vertical_axis: vertical,
        long_axis: long,
        short_axis: short,
        footprint_m: [size_m[long], size_m[short]],
        height_m: size_m[vertical],
        rotation,
    }
}

/// One target pose p̂ʲ of Â_goal.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Slot {
    /// World pose of the object's centre when it sits in the slot: the bin
    /// pose, the slot's offset, the yaw of the grid orientation and the
    /// rotation taking the catalog box frame to its resting orientation.
    pub pose: Pose,
    /// Full extents of the object along its own (catalog) axes (m).
    pub size_m: Vector3<f64>,
    /// Catalog name of the object meant for this slot.
    pub object: String,
    /// Layer index, 0 on the floor.
    pub layer: usize,
    /// Goal bin of the slot (0: B_goal, k >= 1: the cell's
    /// `extra_goal_bins[k - 1]`). Default 0.
    #[serde(default)]
    pub bin: usize,
}

/// One homogeneous grid block of an arrangement (a single-type arrangement
/// has exactly one).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GridRegion {
    /// Catalog name.
    pub object: String,
    /// Resting face.
    pub face: StableFace,
    /// Cells along the bin's x and y.
    pub grid: [usize; 2],
    /// Number of layers.
    pub layers: usize,
    /// Whether the footprint is turned by a quarter of yaw (orientation 1:
    /// the object's long horizontal axis along the bin's y).
    pub quarter_turn: bool,
    /// Extent of one cell along the bin's x and y (m).
    pub cell_m: [f64; 2],
    /// Bin-frame (x, y) of the block's pivot corner (smallest x and y) (m).
    pub corner_m: [f64; 2],
    /// Block footprint along the bin's x and y (m).
    pub footprint_m: [f64; 2],
    /// Indices of this block's slots in [`TargetArrangement::slots`].
    pub slots: std::ops::Range<usize>,
    /// Goal bin of the block (as [`Slot::bin`]). Default 0.
    #[serde(default)]
    pub bin: usize,
}

/// What an arrangement knows of one of its goal bins: the bin-level fields
/// of [`TargetArrangement`] for that bin.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BinFrame {
    /// Goal bin index (as [`Slot::bin`]).
    pub bin: usize,
    /// Cells along the bin's x and y (of its first region).
    pub grid: [usize; 2],
    /// Number of layers (the most of its regions).
    pub layers: usize,
    /// Footprint of its slots along the bin's x and y (m).
    pub footprint_m: [f64; 2],
    /// World pose of the bin (centre of the floor's top surface).
    pub bin_pose: Pose,
    /// Resting face (of its first region).
    pub face: StableFace,
    /// Inner size of the bin along its x and y (m).
    pub bin_inner_size_m: [f64; 2],
    /// Wall height of the bin (m).
    pub bin_wall_height_m: f64,
}

/// The target arrangement Â_goal: slots in placement order.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TargetArrangement {
    /// Target poses in placement order (see the module doc).
    pub slots: Vec<Slot>,
    /// Cells along the bin's x and y (of the first region for a mixed plan).
    pub grid: [usize; 2],
    /// Number of layers (the most of any region for a mixed plan).
    pub layers: usize,
    /// Footprint of all slots along the bin's x and y (m).
    pub footprint_m: [f64; 2],
    /// World pose of the goal bin (centre of the floor's top surface).
    pub bin_pose: Pose,
    /// Resting face (of the first region for a mixed plan).
    pub face: StableFace,
    /// Inner size of the bin along its x and y (m).
    pub bin_inner_size_m: [f64; 2],
    /// Wall height of the bin (m).
    pub bin_wall_height_m: f64,
    /// The homogeneous grid blocks (one for [`plan_grid`]).
    pub regions: Vec<GridRegion>,
    /// The goal bin the fields above describe (as [`Slot::bin`]). Default 0.
    #[serde(default)]
    pub bin: usize,
    /// The other goal bins that hold slots, in increasing index (an
    /// arrangement over several goal bins, a product per bin: the mixed pile
    /// sorted into separate boxes of Sec. VI-D). Empty for one bin.
    #[serde(default)]
    pub other_bins: Vec<BinFrame>,
}

impl TargetArrangement {
    /// World position of the pivot corner of the first region: its corner
    /// with the smallest bin-frame x and y, on the bin floor. Slot 0 sits in
    /// this corner; FINECORRECTION (Alg. 4) orders objects by their distance
    /// to it.
    pub fn pivot_corner_m(&self) -> Point3<f64> {
        let c = self
            .regions
            .first()
            .map(|r| r.corner_m)
            .unwrap_or([-0.5 * self.footprint_m[0], -0.5 * self.footprint_m[1]]);
        self.bin_pose * Point3::new(c[0], c[1], 0.0)
    }

    /// Total volume of the slot boxes (m³).
    pub fn volume_m3(&self) -> f64 {
        self.slots
            .iter()
            .map(|s| s.size_m.x * s.size_m.y * s.size_m.z)
            .sum()
    }

    /// Slot poses in the bin frame (bin floor centre = origin). For an
    /// arrangement over several bins, each slot in its own bin's frame.
    pub fn slot_poses_in_bin(&self) -> Vec<Pose> {
        self.slots
            .iter()
            .map(|s| {
                let bp = self.frame(s.bin).map_or(self.bin_pose, |f| f.bin_pose);
                bp.inverse() * s.pose
            })
            .collect()
    }

    /// The bin-level fields (as a [`BinFrame`]) of the bin they describe.
    fn own_frame(&self) -> BinFrame {
        BinFrame {
            bin: self.bin,
            grid: self.grid,
            layers: self.layers,
            footprint_m: self.footprint_m,
            bin_pose: self.bin_pose,
            face: self.face,
            bin_inner_size_m: self.bin_inner_size_m,
            bin_wall_height_m: self.bin_wall_height_m,
        }
    }

    fn set_frame(&mut self, f: &BinFrame) {
        self.bin = f.bin;
        self.grid = f.grid;
        self.layers = f.layers;
        self.footprint_m = f.footprint_m;
        self.bin_pose = f.bin_pose;
        self.face = f.face;
        self.bin_inner_size_m = f.bin_inner_size_m;
        self.bin_wall_height_m = f.bin_wall_height_m;
    }

    /// The goal bins that hold slots: [`Self::bin`], then
    /// [`Self::other_bins`].
    pub fn bins(&self) -> Vec<usize> {
        std::iter::once(self.bin)
            .chain(self.other_bins.iter().map(|f| f.bin))
            .collect()
    }

    /// Whether the slots lie in more than one goal bin.
    pub fn spans_bins(&self) -> bool {
        !self.other_bins.is_empty()
    }

    /// The frame of goal bin `k`, if it holds slots.
    pub fn frame(&self, k: usize) -> Option<BinFrame> {
        if k == self.bin {
            Some(self.own_frame())
        } else {
            self.other_bins.iter().find(|f| f.bin == k).cloned()
        }
    }

    /// The same slots (same indices), with the bin-level fields those of
    /// goal bin `k` and its regions first (what a policy handling a product
    /// of bin `k` reads: its pivot corner, walls, footprint). `None` if no
    /// slot is in bin `k`.
    pub fn seen_from_bin(&self, k: usize) -> Option<Self> {
        if k == self.bin {
            return Some(self.clone());
        }
        let f = self.frame(k)?;
        let mut t = self.clone();
        let own = self.own_frame();
        t.other_bins.retain(|o| o.bin != k);
        t.other_bins.push(own);
        t.other_bins.sort_by_key(|o| o.bin);
        t.set_frame(&f);
        let (mut mine, rest): (Vec<_>, Vec<_>) = t.regions.drain(..).partition(|r| r.bin == k);
        mine.extend(rest);
        t.regions = mine;
        Some(t)
    }

    /// The arrangement of goal bin `k` alone (its slots, renumbered from 0,
    /// and its regions), with the indices its slots have in `self`. `None`
    /// if no slot is in bin `k`.
    pub fn only_bin(&self, k: usize) -> Option<(Self, Vec<usize>)> {
        let f = self.frame(k)?;
        let idx: Vec<usize> = (0..self.slots.len())
            .filter(|&i| self.slots[i].bin == k)
            .collect();
        let mut t = self.clone();
        t.set_frame(&f);
        t.other_bins.clear();
        t.slots = idx.iter().map(|&i| self.slots[i].clone()).collect();
        let renumber = |i: usize| idx.iter().position(|&j| j == i);
        t.regions = self
            .regions
            .iter()
            .filter(|r| r.bin == k)
            .map(|r| {
                let mut r = r.clone();
                let a = renumber(r.slots.start).unwrap_or(0);
                r.slots = a..a + r.slots.len();
                r
            })
            .collect();
        Some((t, idx))
    }

    /// One arrangement over several goal bins from one arrangement per bin
    /// (`parts[i].0` is the goal-bin index of `parts[i].1`, increasing):
    /// the slots and regions of each in turn, tagged with their bin. One
    /// part is returned as it is, tagged. Errors on no parts or a bin index
    /// given twice.
    pub fn combine(parts: Vec<(usize, TargetArrangement)>) -> TpResult<Self> {
        let mut seen = Vec::new();
        let mut out: Option<TargetArrangement> = None;
        for (k, mut part) in parts {
            if seen.contains(&k) {
                return Err(TpError::Scenario(format!(
                    "goal bin {k} given twice to a combined arrangement"
                )));
            }
            seen.push(k);
            part.bin = k;
            part.other_bins.clear();
            for s in &mut part.slots {
                s.bin = k;
            }
            for r in &mut part.regions {
                r.bin = k;
            }
            match out.as_mut() {
                None => out = Some(part),
                Some(t) => {
                    let off = t.slots.len();
                    t.other_bins.push(part.own_frame());
                    t.slots.extend(part.slots);
                    t.regions.extend(part.regions.into_iter().map(|mut r| {
                        r.slots = r.slots.start + off..r.slots.end + off;
                        r
                    }));
                }
            }
        }
        out.ok_or_else(|| TpError::Scenario("an arrangement over no goal bin".into()))
    }
}

/// Footprint (along the bin's x, y) of a `grid` of objects on `face` in
/// orientation 0 (long horizontal axis along x), with no clearance: the
/// inner size of a bin made exactly to the grid (Sec. VI-D, no-clearance
/// packing).
pub fn grid_footprint_m(obj: &ObjectConfig, face: StableFace, grid: [usize; 2]) -> [f64; 2] {
    let f = resting_frame(&obj.size_m, face);
    [
        grid[0] as f64 * f.footprint_m[0],
        grid[1] as f64 * f.footprint_m[1],
    ]
}

fn fit_count(len: f64, ext: f64) -> usize {
    ((len / ext) * (1.0 + FIT_TOL)).floor().max(0.0) as usize
}

fn check_object(obj: &ObjectConfig) -> TpResult<()> {
    if obj.size_m.iter().any(|s| !s.is_finite() || *s <= 0.0) {
        return Err(TpError::Scenario(format!(
            "object `{}` has size {:?} m; every extent must be finite and > 0",
            obj.name, obj.size_m
        )));
    }
    Ok(())
}

fn check_bin(bin: &BinConfig) -> TpResult<()> {
    let ok = |v: f64| v.is_finite() && v > 0.0;
    if !ok(bin.inner_size_m[0]) || !ok(bin.inner_size_m[1]) || !ok(bin.wall_height_m) {
        return Err(TpError::Scenario(format!(
            "bin inner size {:?} m, wall height {} m: all must be finite and > 0",
            bin.inner_size_m, bin.wall_height_m
        )));
    }
    let p = bin.pose.xyz_m.iter().chain(bin.pose.rpy_rad.iter());
    if p.clone().any(|v| !v.is_finite()) {
        return Err(TpError::Scenario(format!(
            "bin pose {:?} / {:?} is not finite",
            bin.pose.xyz_m, bin.pose.rpy_rad
        )));
    }
    Ok(())
}

/// What a bin holds of one object resting on one face, by the rules of
/// [`plan_grid`] and [`plan_grid_fixed`] (see [`grid_capacity`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct GridCapacity {
    /// Objects per layer: the larger of the two yaw orientations' full
    /// grids (0 when the footprint fits in neither).
    pub per_layer: usize,
    /// Layers that fit under the walls (at least 1).
    pub layers: usize,
    /// The largest grid of orientation 0 (the one [`plan_grid_fixed`]
    /// uses), cells along the bin's (x, y).
    pub max_grid: [usize; 2],
}

impl GridCapacity {
    /// Objects in all layers.
    pub fn total(&self) -> usize {
        self.per_layer * self.layers
    }
}

/// How many `obj` resting on `face` fit in `bin` (the planner's capacity:
/// [`plan_grid`] fails exactly for counts above [`GridCapacity::total`]).
pub fn grid_capacity(bin: &BinConfig, obj: &ObjectConfig, face: StableFace) -> GridCapacity {
    let f = resting_frame(&obj.size_m, face);
    let [lx, ly] = bin.inner_size_m;
    let per_layer = orientations(&f)
        .iter()
        .map(|&(_, c)| fit_count(lx, c[0]) * fit_count(ly, c[1]))
        .max()
        .unwrap_or(0);
    GridCapacity {
        per_layer,
        layers: max_layers(&f, bin.wall_height_m),
        max_grid: [
            fit_count(lx, f.footprint_m[0]),
            fit_count(ly, f.footprint_m[1]),
        ],
    }
}

/// A chosen block layout.
#[derive(Debug, Clone, Copy)]
struct Choice {
    quarter: bool,
    gx: usize,
    gy: usize,
    layers: usize,
    cell: [f64; 2],
}

/// Cell extents of the two orientations.
fn orientations(f: &RestingFrame) -> [(bool, [f64; 2]); 2] {
    [
        (false, f.footprint_m),
        (true, [f.footprint_m[1], f.footprint_m[0]]),
    ]
}

fn max_layers(f: &RestingFrame, wall_height_m: f64) -> usize {
    fit_count(wall_height_m, f.height_m).max(1)
}

/// How the candidates of a region are ranked.
#[derive(Clone, Copy, PartialEq)]
enum Rank {
    /// Smallest cell count, then perimeter, then full capacity (centred grid).
    Compact,
    /// Narrowest along x, then cell count (strips of a mixed plan).
    Narrow,
}

fn choose(
    region_m: [f64; 2],
    wall_height_m: f64,
    obj: &ObjectConfig,
    face: StableFace,
    count: usize,
    rank: Rank,
) -> TpResult<Choice> {
    let f = resting_frame(&obj.size_m, face);
    let caps: Vec<(bool, [f64; 2], usize, usize)> = orientations(&f)
        .iter()
        .map(|&(q, c)| {
            (
                q,
                c,
                fit_count(region_m[0], c[0]),
                fit_count(region_m[1], c[1]),
            )
        })
        .collect();
    let layer_cap = caps.iter().map(|c| c.2 * c.3).max().unwrap_or(0);
    if layer_cap == 0 {
        return Err(TpError::Scenario(format!(
            "object `{}` on its {face:?} face has a {:.4} x {:.4} m footprint and does not fit in \
             the {:.4} x {:.4} m bin area in either yaw orientation",
            obj.name, f.footprint_m[0], f.footprint_m[1], region_m[0], region_m[1]
        )));
    }
    let lmax = max_layers(&f, wall_height_m);
    let layers = count.div_ceil(layer_cap);
    if layers > lmax {
        return Err(TpError::Scenario(format!(
            "{count} x `{}` on the {face:?} face do not fit: the {:.4} x {:.4} m bin area holds \
             {layer_cap} per layer and {lmax} layer(s) of {:.4} m fit under the {:.4} m walls, \
             {} in all",
            obj.name,
            region_m[0],
            region_m[1],
            f.height_m,
            wall_height_m,
            layer_cap * lmax
        )));
    }
    let per_layer = count.div_ceil(layers);
    let mut best: Option<(Choice, [f64; 3])> = None;
    for &(q, cell, nx, ny) in &caps {
        for gx in 1..=nx {
            for gy in 1..=ny {
                if gx * gy < per_layer {
                    continue;
                }
                let cells = (gx * gy) as f64;
                let key = match rank {
                    Rank::Compact => [
                        cells,
                        gx as f64 * cell[0] + gy as f64 * cell[1],
                        -((nx * ny) as f64),
                    ],
                    Rank::Narrow => [gx as f64 * cell[0], cells, 0.0],
                };
                let better = match &best {
                    None => true,
                    Some((_, bk)) => {
                        let mut ord = std::cmp::Ordering::Equal;
                        for k in 0..3 {
                            let d = key[k] - bk[k];
                            if d.abs() > 1e-12 * (1.0 + bk[k].abs()) {
                                ord = d.total_cmp(&0.0);
                                break;
                            }
                        }
                        ord == std::cmp::Ordering::Less
                    }
                };
                if better {
                    best = Some((
                        Choice {
                            quarter: q,
                            gx,
                            gy,
                            layers,
                            cell,
                        },
                        key,
                    ));
                }
            }
        }
    }
    // layer_cap > 0 guarantees the full grid of some orientation qualifies.
    best.map(|b| b.0)
        .ok_or_else(|| TpError::Scenario(format!("no grid holds {count} x `{}`", obj.name)))
}

/// Append the slots of one block whose pivot corner is at `corner` (bin frame).
fn push_slots(
    out: &mut Vec<Slot>,
    bin_pose: &Pose,
    obj: &ObjectConfig,
    face: StableFace,
    c: &Choice,
    corner: [f64; 2],
    count: usize,
) {
    let f = resting_frame(&obj.size_m, face);
    let yaw = if c.quarter {
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::FRAC_PI_2)
    } else {
        UnitQuaternion::identity()
    };
    let rot = yaw * f.rotation;
    let per_layer = c.gx * c.gy;
    for k in 0..count {
        let layer = k / per_layer;
        let in_layer = k % per_layer;
        let (ix, iy) = (in_layer % c.gx, in_layer / c.gx);
        let x = corner[0] + (ix as f64 + 0.5) * c.cell[0];
        let y = corner[1] + (iy as f64 + 0.5) * c.cell[1];
        let z = (layer as f64 + 0.5) * f.height_m;
        let local = Pose::from_parts(Translation3::new(x, y, z), rot);
        out.push(Slot {
            pose: bin_pose * local,
            size_m: Vector3::from(obj.size_m),
            object: obj.name.clone(),
            layer,
            bin: 0,
        });
    }
}

/// Plan Â_goal for `count` objects of type `obj` resting on `face` in `bin`
/// (rules in the module doc). Errors ([`TpError::Scenario`], with the
/// numbers): the object does not fit in the bin in either orientation,
/// `count` exceeds what the bin holds in all layers, `count == 0`, or a
/// non-finite / non-positive size.
pub fn plan_grid(
    bin: &BinConfig,
    obj: &ObjectConfig,
    face: StableFace,
    count: usize,
) -> TpResult<TargetArrangement> {
    check_object(obj)?;
    check_bin(bin)?;
    if count == 0 {
        return Err(TpError::Scenario(
            "a target arrangement needs at least one object (count = 0)".into(),
        ));
    }
    let c = choose(
        bin.inner_size_m,
        bin.wall_height_m,
        obj,
        face,
        count,
        Rank::Compact,
    )?;
    Ok(build_single(bin, obj, face, count, c))
}

/// Like [`plan_grid`] with the grid forced to `grid` cells along the bin's
/// (x, y) in orientation 0 (long horizontal axis along x); as many layers
/// as `count` needs. Errors when the grid does not fit in the bin, the
/// layers do not fit under the walls, or the grid is empty.
pub fn plan_grid_fixed(
    bin: &BinConfig,
    obj: &ObjectConfig,
    face: StableFace,
    count: usize,
    grid: [usize; 2],
) -> TpResult<TargetArrangement> {
    check_object(obj)?;
    check_bin(bin)?;
    if count == 0 || grid[0] == 0 || grid[1] == 0 {
        return Err(TpError::Scenario(format!(
            "grid {grid:?} with count {count}: both need to be non-zero"
        )));
    }
    let f = resting_frame(&obj.size_m, face);
    let fp = grid_footprint_m(obj, face, grid);
    if fit_count(bin.inner_size_m[0], fp[0]) == 0 || fit_count(bin.inner_size_m[1], fp[1]) == 0 {
        return Err(TpError::Scenario(format!(
            "a {}x{} grid of `{}` on the {face:?} face is {:.4} x {:.4} m, larger than the \
             {:.4} x {:.4} m bin",
            grid[0], grid[1], obj.name, fp[0], fp[1], bin.inner_size_m[0], bin.inner_size_m[1]
        )));
    }
    let layers = count.div_ceil(grid[0] * grid[1]);
    let lmax = max_layers(&f, bin.wall_height_m);
    if layers > lmax {
        return Err(TpError::Scenario(format!(
            "{count} x `{}` in a {}x{} grid need {layers} layers of {:.4} m; {lmax} fit under \
             the {:.4} m walls",
            obj.name, grid[0], grid[1], f.height_m, bin.wall_height_m
        )));
    }
    let c = Choice {
        quarter: false,
        gx: grid[0],
        gy: grid[1],
        layers,
        cell: f.footprint_m,
    };
    Ok(build_single(bin, obj, face, count, c))
}

fn build_single(
    bin: &BinConfig,
    obj: &ObjectConfig,
    face: StableFace,
    count: usize,
    c: Choice,
) -> TargetArrangement {
    let bin_pose = bin.pose.pose();
    let fp = [c.gx as f64 * c.cell[0], c.gy as f64 * c.cell[1]];
    let corner = [-0.5 * fp[0], -0.5 * fp[1]];
    let mut slots = Vec::with_capacity(count);
    push_slots(&mut slots, &bin_pose, obj, face, &c, corner, count);
    TargetArrangement {
        grid: [c.gx, c.gy],
        layers: c.layers,
        footprint_m: fp,
        bin_pose,
        face,
        bin_inner_size_m: bin.inner_size_m,
        bin_wall_height_m: bin.wall_height_m,
        regions: vec![GridRegion {
            object: obj.name.clone(),
            face,
            grid: [c.gx, c.gy],
            layers: c.layers,
            quarter_turn: c.quarter,
            cell_m: c.cell,
            corner_m: corner,
            footprint_m: fp,
            slots: 0..count,
            bin: 0,
        }],
        slots,
        bin: 0,
        other_bins: Vec::new(),
    }
}

/// Plan Â_goal for a heterogeneous catalog: `items` are `(object, face,
/// count)`. Rule: each item gets its own homogeneous block, a strip across
/// the bin's full y extent, laid side by side along the bin's x in the
/// order given. For each item, in turn, the block is chosen in the part of
/// the bin not yet used: its layer count is the least that holds the item's
/// count there, and among the sub-grids that then hold it the narrowest
/// along x wins (ties: fewer cells, then orientation 0). Each block is
/// centred in y; the row of blocks is centred in x. Slots are ordered item
/// by item, each block layer by layer from its own pivot corner. Errors like
/// [`plan_grid`], naming the item that no longer fits.
pub fn plan_mixed(
    bin: &BinConfig,
    items: &[(ObjectConfig, StableFace, usize)],
) -> TpResult<TargetArrangement> {
    check_bin(bin)?;
    if items.is_empty() || items.iter().all(|i| i.2 == 0) {
        return Err(TpError::Scenario(
            "a mixed target arrangement needs at least one object".into(),
        ));
    }
    let [lx, ly] = bin.inner_size_m;
    let mut used_x = 0.0;
    let mut blocks = Vec::new();
    for (k, (obj, face, count)) in items.iter().enumerate() {
        check_object(obj)?;
        if *count == 0 {
            continue;
        }
        let left = lx - used_x;
        let c = choose(
            [left, ly],
            bin.wall_height_m,
            obj,
            *face,
            *count,
            Rank::Narrow,
        )
        .map_err(|e| match e {
            TpError::Scenario(m) => TpError::Scenario(format!(
                "mixed item {k} (after {used_x:.4} m of the bin's x used by earlier items): {m}"
            )),
            other => other,
        })?;
        let w = c.gx as f64 * c.cell[0];
        blocks.push((used_x, c, obj, *face, *count));
        used_x += w;
    }
    let bin_pose = bin.pose.pose();
    let x0 = -0.5 * used_x;
    let mut slots = Vec::new();
    let mut regions = Vec::new();
    let mut max_y: f64 = 0.0;
    for (off, c, obj, face, count) in blocks {
        let fp = [c.gx as f64 * c.cell[0], c.gy as f64 * c.cell[1]];
        max_y = max_y.max(fp[1]);
        let corner = [x0 + off, -0.5 * fp[1]];
        let start = slots.len();
        push_slots(&mut slots, &bin_pose, obj, face, &c, corner, count);
        regions.push(GridRegion {
            object: obj.name.clone(),
            face,
            grid: [c.gx, c.gy],
            layers: c.layers,
            quarter_turn: c.quarter,
            cell_m: c.cell,
            corner_m: corner,
            footprint_m: fp,
            slots: start..slots.len(),
            bin: 0,
        });
    }
    let first = &regions[0];
    Ok(TargetArrangement {
        grid: first.grid,
        layers: regions.iter().map(|r| r.layers).max().unwrap_or(1),
        footprint_m: [used_x, max_y],
        bin_pose,
        face: first.face,
        bin_inner_size_m: bin.inner_size_m,
        bin_wall_height_m: bin.wall_height_m,
        slots,
        regions,
        bin: 0,
        other_bins: Vec::new(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn resting_frame_is_proper_and_maps_axes() {
        for size in [
            [0.095, 0.068, 0.036],
            [0.036, 0.095, 0.068],
            [0.05, 0.05, 0.02],
        ] {
            for face in StableFace::ALL {
                let f = resting_frame(&size, face);
                let r = f.rotation.to_rotation_matrix();
                assert!((r.matrix().determinant() - 1.0).abs() < 1e-12);
                let mut e = Vector3::zeros();
                e[f.vertical_axis] = 1.0;
                assert!((r * e).z.abs() > 1.0 - 1e-12);
                let mut e = Vector3::zeros();
                e[f.long_axis] = 1.0;
                assert!((r * e - Vector3::x()).norm() < 1e-12);
                assert!(f.footprint_m[0] >= f.footprint_m[1]);
            }
        }
    }
}
