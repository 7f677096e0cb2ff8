//! Seeded scenarios (Sec. III, VI-C/D): a random stable pile of `n` cuboids
//! dropped into B_init and settled, and the target arrangement Â_goal in
//! B_goal planned by [`crate::arrangement`] (a grid maximizing the count on
//! the chosen stable face with minimal hull; several layers; heterogeneous
//! catalogs through `mixed`). With `fit_goal_bin` the goal bin is made
//! exactly the grid footprint (no clearance, Sec. VI-D).
//!
//! ```
//! use tightpack_env::config::CellConfig;
//! use tightpack_env::scenario::{build_scenario, ScenarioConfig};
//! let sc = ScenarioConfig::from_toml_str("count = 3\n").unwrap();
//! let s = build_scenario(&CellConfig::default(), &sc, 7).unwrap();
//! assert_eq!(s.world.num_objects(), 3);
//! assert_eq!(s.target.slots.len(), 3);
//! ```

use crate::arrangement::{
    grid_capacity, plan_grid, plan_grid_fixed, plan_mixed, resting_frame, StableFace,
    TargetArrangement,
};
use crate::config::{CellConfig, ObjectConfig};
use crate::error::{TpError, TpResult};
use crate::geom::Pose;
use crate::world::SimWorld;
use nalgebra::{Quaternion, Translation3, UnitQuaternion};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// One entry of a heterogeneous scenario.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MixedItem {
    /// Catalog name.
    pub object: String,
    /// How many.
    pub count: usize,
    /// Resting face in the target arrangement. Default Wide.
    #[serde(default = "default_face")]
    pub face: StableFace,
    /// Goal bin the item's block goes to: 0 is `[goal_bin]`, k >= 1 the
    /// cell's `extra_goal_bins[k - 1]` (a heterogeneous pile sorted into
    /// separate boxes, Sec. VI-D). Items of one bin share it as blocks side
    /// by side. Default 0.
    #[serde(default)]
    pub goal_bin: usize,
}

fn default_face() -> StableFace {
    StableFace::Wide
}

/// What to build. Every field may be omitted (defaults below); unknown
/// fields are rejected.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ScenarioConfig {
    /// Catalog name of the objects. Default "soap" (the paper's dove soap
    /// bars, Sec. VI-A).
    pub object: String,
    /// Number of objects. Default 9 (the paper's 3×3 grid).
    pub count: usize,
    /// Resting face in the target arrangement. Default Wide.
    pub face: StableFace,
    /// Grid cells along the goal bin's (x, y); None = the grid that holds
    /// `count` with minimal hull (auto). Default None.
    pub grid: Option<[usize; 2]>,
    /// Make the goal bin's inner size exactly the target footprint (no
    /// clearance, Sec. VI-D). Default false.
    pub fit_goal_bin: bool,
    /// Heterogeneous catalog: when non-empty, replaces `object`/`count`/
    /// `face`/`grid`; the target is a block per item. Default empty.
    pub mixed: Vec<MixedItem>,
    /// Fraction of the init bin's inner size over which object centres are
    /// scattered. Default 1.0 (the whole bin, less each object's bounding
    /// radius from the walls).
    pub spread: f64,
    /// Clearance between the bounding spheres of dropped objects and above
    /// the floor at the drop (m). Default 0.003: a short drop, no initial
    /// overlap.
    pub drop_clearance_m: f64,
}

impl Default for ScenarioConfig {
    fn default() -> Self {
        Self {
            object: "soap".into(),
            count: 9,
            face: StableFace::Wide,
            grid: None,
            fit_goal_bin: false,
            mixed: Vec::new(),
            spread: 1.0,
            drop_clearance_m: 0.003,
        }
    }
}

impl ScenarioConfig {
    /// Number of objects of the scenario: `count`, or the sum of the
    /// `mixed` items' counts when there are any.
    pub fn num_objects(&self) -> usize {
        if self.mixed.is_empty() {
            self.count
        } else {
            self.mixed.iter().map(|m| m.count).sum()
        }
    }

    /// Parse TOML (unknown fields rejected) and validate.
    pub fn from_toml_str(s: &str) -> TpResult<Self> {
        let c: Self = toml::from_str(s).map_err(|e| TpError::toml(s, &e))?;
        c.validate()?;
        Ok(c)
    }

    /// Check the ranges; the error names the field.
    pub fn validate(&self) -> TpResult<()> {
        if self.mixed.is_empty() && !(1..=1000).contains(&self.count) {
            return Err(TpError::config("scenario.count", self.count, "[1, 1000]"));
        }
        if let Some(g) = self.grid {
            if g[0] == 0 || g[1] == 0 {
                return Err(TpError::config(
                    "scenario.grid",
                    format!("{g:?}"),
                    "both cells >= 1",
                ));
            }
        }
        for (i, m) in self.mixed.iter().enumerate() {
            if !(1..=1000).contains(&m.count) {
                return Err(TpError::config(
                    format!("scenario.mixed[{i}].count"),
                    m.count,
                    "[1, 1000]",
                ));
            }
        }
        if !(self.spread.is_finite() && self.spread >= 0.0 && self.spread <= 1.0) {
            return Err(TpError::config("scenario.spread", self.spread, "[0, 1]"));
        }
        if !(self.drop_clearance_m.is_finite()
            && self.drop_clearance_m >= 0.0
            && self.drop_clearance_m <= 0.1)
        {
            return Err(TpError::config(
                "scenario.drop_clearance_m",
                self.drop_clearance_m,
                "[0, 0.1]",
            ));
        }
        Ok(())
    }

    /// The (object, face, count) items of the scenario.
    fn items(&self) -> Vec<(String, StableFace, usize)> {
        if self.mixed.is_empty() {
            vec![(self.object.clone(), self.face, self.count)]
        } else {
            self.mixed
                .iter()
                .map(|m| (m.object.clone(), m.face, m.count))
                .collect()
        }
    }

    /// The goal bins the scenario's items go to, increasing (`[0]` without
    /// `mixed`).
    pub fn goal_bins(&self) -> Vec<usize> {
        let mut v: Vec<usize> = self.mixed.iter().map(|m| m.goal_bin).collect();
        if v.is_empty() {
            v.push(0);
        }
        v.sort_unstable();
        v.dedup();
        v
    }
}

/// A built scenario: the world with the settled pile in B_init, the target
/// arrangement Â_goal, and the seed it came from.
#[derive(Clone)]
pub struct Scenario {
    /// The world (its config is the cell, with the fitted goal bin if asked).
    pub world: SimWorld,
    /// Â_goal.
    pub target: TargetArrangement,
    /// The seed.
    pub seed: u64,
    /// Objects that fell over B_init's walls while the pile settled and were
    /// dropped again (once per round they fell; empty for most piles).
    pub redropped: Vec<usize>,
}

/// A uniformly distributed random rotation (Shoemake's method), so that
/// some objects land on their narrow side or end.
fn uniform_rotation(rng: &mut ChaCha8Rng) -> UnitQuaternion<f64> {
    let (u1, u2, u3): (f64, f64, f64) = (rng.random(), rng.random(), rng.random());
    let tau = std::f64::consts::TAU;
    let (a, b) = ((1.0 - u1).sqrt(), u1.sqrt());
    UnitQuaternion::new_normalize(Quaternion::new(
        b * (tau * u3).cos(),
        a * (tau * u2).sin(),
        a * (tau * u2).cos(),
        b * (tau * u3).sin(),
    ))
}

/// The catalog index and entry of `name` (NotFound naming the catalog).
fn catalog_entry<'a>(cell: &'a CellConfig, name: &str) -> TpResult<(usize, &'a ObjectConfig)> {
    let obj = cell.object(name)?;
    let i = cell
        .objects
        .iter()
        .position(|o| o.name == name)
        .unwrap_or(0);
    Ok((i, obj))
}

/// Plan Â_goal. The fit is checked first, so that a scenario whose objects
/// cannot fit the goal bin is a [`TpError::Config`] naming the fields and the
/// allowed range (the planner's own errors do not know the TOML fields).
fn plan(cell: &CellConfig, sc: &ScenarioConfig) -> TpResult<TargetArrangement> {
    let bin = &cell.goal_bin;
    if sc.mixed.is_empty() {
        let (i, obj) = catalog_entry(cell, &sc.object)?;
        let cap = grid_capacity(bin, obj, sc.face);
        let f = resting_frame(&obj.size_m, sc.face);
        let what = format!(
            "`{}` on its {:?} face ({:.4} x {:.4} m footprint, {:.4} m high)",
            obj.name, sc.face, f.footprint_m[0], f.footprint_m[1], f.height_m
        );
        if cap.per_layer == 0 {
            return Err(TpError::config(
                format!("objects[{i}].size_m, scenario.face, goal_bin.inner_size_m"),
                format!("{what}: {:?} m", obj.size_m),
                format!(
                    "a footprint that fits in goal_bin.inner_size_m {:?} m in either yaw \
                     orientation",
                    bin.inner_size_m
                ),
            ));
        }
        let layers = format!(
            "{} layer(s) of {what} under goal_bin.wall_height_m = {} m in goal_bin.inner_size_m \
             {:?} m",
            cap.layers, bin.wall_height_m, bin.inner_size_m
        );
        match sc.grid {
            None => {
                if sc.count > cap.total() {
                    return Err(TpError::config(
                        "scenario.count",
                        sc.count,
                        format!(
                            "[1, {}]: {} per layer x {layers}",
                            cap.total(),
                            cap.per_layer
                        ),
                    ));
                }
                plan_grid(bin, obj, sc.face, sc.count)
            }
            Some(g) => {
                let [mx, my] = cap.max_grid;
                if g[0] > mx || g[1] > my {
                    return Err(TpError::config(
                        "scenario.grid",
                        format!("{g:?}"),
                        format!(
                            "grid[0] in [1, {mx}], grid[1] in [1, {my}]: cells of {what} along \
                             goal_bin.inner_size_m {:?} m",
                            bin.inner_size_m
                        ),
                    ));
                }
                let most = g[0] * g[1] * cap.layers;
                if sc.count > most {
                    return Err(TpError::config(
                        "scenario.count",
                        sc.count,
                        format!("[1, {most}]: a {}x{} grid x {layers}", g[0], g[1]),
                    ));
                }
                plan_grid_fixed(bin, obj, sc.face, sc.count, g)
            }
        }
    } else {
        let mut parts = Vec::new();
        for k in sc.goal_bins() {
            let Some(bin) = cell.goal_bin_at(k) else {
                let i = sc.mixed.iter().position(|m| m.goal_bin == k).unwrap_or(0);
                return Err(TpError::config(
                    format!("scenario.mixed[{i}].goal_bin"),
                    k,
                    format!(
                        "[0, {}]: goal bin 0 ([goal_bin]) or one of the cell's {} \
                         [[extra_goal_bins]]",
                        cell.num_goal_bins() - 1,
                        cell.extra_goal_bins.len()
                    ),
                ));
            };
            let section = CellConfig::goal_bin_section(k);
            let mut v: Vec<(ObjectConfig, StableFace, usize)> = Vec::new();
            for m in sc.mixed.iter().filter(|m| m.goal_bin == k) {
                v.push((cell.object(&m.object)?.clone(), m.face, m.count));
            }
            let part = plan_mixed(bin, &v).map_err(|e| match e {
                TpError::Scenario(m) => TpError::config(
                    format!("scenario.mixed, {section}.inner_size_m, {section}.wall_height_m"),
                    if k == 0 {
                        m
                    } else {
                        format!("goal bin {k}: {m}")
                    },
                    format!(
                        "items whose blocks (one per item, side by side along x) fit in \
                         {section}.inner_size_m {:?} m under {section}.wall_height_m = {} m",
                        bin.inner_size_m, bin.wall_height_m
                    ),
                ),
                other => other,
            })?;
            parts.push((k, part));
        }
        TargetArrangement::combine(parts)
    }
}

/// Rounds of dropping again the objects that left B_init while the pile
/// settled (see [`build_scenario`]).
const REDROP_ROUNDS: usize = 4;

/// Objects whose centre is outside B_init's inner footprint (they fell over
/// a wall while the pile settled).
fn escaped(world: &SimWorld, init: &crate::config::BinConfig) -> Vec<usize> {
    let inv = init.pose.pose().inverse();
    (0..world.num_objects())
        .filter(|&i| {
            let t = inv * nalgebra::Point3::from(world.object_pose(i).translation.vector);
            t.x.abs() > 0.5 * init.inner_size_m[0] || t.y.abs() > 0.5 * init.inner_size_m[1]
        })
        .collect()
}

/// Build the scenario of `sc` in `cell` for `seed` (deterministic: the same
/// inputs give a bit-identical world). The pile is made by dropping the
/// objects, uniformly randomly oriented, from just above the floor and the
/// objects already placed (bounding spheres kept `drop_clearance_m` apart),
/// then settled for at most `physics.max_settle_s`. Objects that fell over
/// B_init's walls while the pile settled are dropped again near the bin's
/// middle, on top of the pile, and the pile settles again (at most
/// [`REDROP_ROUNDS`] rounds; a pile that keeps shedding objects is a
/// [`TpError::Scenario`]). Every object of a built scenario lies in B_init.
///
/// Errors: objects that cannot fit are [`TpError::Config`] naming the TOML
/// fields and the allowed range: an object larger than B_init (it cannot
/// lie on its wide face inside it: `objects[i].size_m, init_bin.inner_size_m`),
/// a pile over half of B_init's volume under its walls (`scenario.count`),
/// a target arrangement that cannot hold the objects in B_goal
/// (`scenario.count`, `scenario.grid`, `objects[i].size_m, scenario.face,
/// goal_bin.inner_size_m`, `scenario.mixed, ...`); like every bad field.
/// A pile that does not come to rest in time is [`TpError::Scenario`];
/// unknown catalog names give [`TpError::NotFound`].
pub fn build_scenario(cell: &CellConfig, sc: &ScenarioConfig, seed: u64) -> TpResult<Scenario> {
    cell.validate()?;
    sc.validate()?;
    let mut cell = cell.clone();
    // The pile's objects, each of which must fit in B_init.
    let init = cell.init_bin.clone();
    let mut objs: Vec<ObjectConfig> = Vec::new();
    let (inner_lo, inner_hi) = (
        init.inner_size_m[0].min(init.inner_size_m[1]),
        init.inner_size_m[0].max(init.inner_size_m[1]),
    );
    for (name, _, count) in sc.items() {
        let (i, o) = catalog_entry(&cell, &name)?;
        let o = o.clone();
        let mut s = o.size_m;
        s.sort_by(f64::total_cmp);
        if s[2] > inner_hi || s[1] > inner_lo {
            return Err(TpError::config(
                format!("objects[{i}].size_m, init_bin.inner_size_m"),
                format!(
                    "`{name}` of {:?} m in an init bin of {:?} m",
                    o.size_m, init.inner_size_m
                ),
                format!(
                    "an object that lies on its wide face in the init bin: largest extent <= \
                     {inner_hi} m and middle extent <= {inner_lo} m"
                ),
            ));
        }
        objs.extend(std::iter::repeat_n(o, count));
    }
    // The target (its fit in B_goal), then the pile's volume in B_init.
    let mut target = plan(&cell, sc)?;
    if sc.fit_goal_bin {
        // every goal bin that holds slots is made exactly its footprint
        for k in target.bins() {
            let fp = target
                .frame(k)
                .map_or(target.footprint_m, |f| f.footprint_m);
            match k {
                0 => cell.goal_bin.inner_size_m = fp,
                _ => cell.extra_goal_bins[k - 1].bin.inner_size_m = fp,
            }
        }
        target = plan(&cell, sc)?;
    }
    let pile_volume: f64 = objs.iter().map(|o| o.size_m.iter().product::<f64>()).sum();
    let bin_volume = init.inner_size_m[0] * init.inner_size_m[1] * init.wall_height_m;
    if pile_volume > 0.5 * bin_volume {
        let half = format!(
            "a pile of at most half the init bin's inner volume ({:.5} m³ of \
             init_bin.inner_size_m x init_bin.wall_height_m = {bin_volume:.5} m³)",
            0.5 * bin_volume
        );
        return Err(if sc.mixed.is_empty() {
            let one = objs[0].size_m.iter().product::<f64>();
            let most = ((0.5 * bin_volume / one).floor() as usize).max(1);
            TpError::config("scenario.count", objs.len(), format!("[1, {most}]: {half}"))
        } else {
            TpError::config(
                "scenario.mixed[*].count",
                format!("{} objects, {pile_volume:.5} m³", objs.len()),
                half,
            )
        });
    }
    let mut world = SimWorld::new(&cell)?;
    let mut rng = crate::seeds::rng(seed, crate::seeds::Stream::Scenario);
    let bin_pose = init.pose.pose();
    let clear = sc.drop_clearance_m;
    // Placed bounding spheres: (bin-frame x, y, z, radius).
    let mut spheres: Vec<[f64; 4]> = Vec::with_capacity(objs.len());
    for o in &objs {
        let r = 0.5 * o.size_m.iter().map(|x| x * x).sum::<f64>().sqrt();
        let rot = uniform_rotation(&mut rng);
        let mut xy = [0.0; 2];
        for (k, c) in xy.iter_mut().enumerate() {
            let room = (0.5 * init.inner_size_m[k] - r).max(0.0) * sc.spread;
            let u: f64 = rng.random();
            *c = (2.0 * u - 1.0) * room;
        }
        let mut z = r + clear;
        for s in &spheres {
            let d2 = (xy[0] - s[0]).powi(2) + (xy[1] - s[1]).powi(2);
            let rr = r + s[3] + clear;
            if d2 < rr * rr {
                z = z.max(s[2] + (rr * rr - d2).sqrt());
            }
        }
        spheres.push([xy[0], xy[1], z, r]);
        let pose = bin_pose * Pose::from_parts(Translation3::new(xy[0], xy[1], z), rot);
        world.add_object(&o.name, pose)?;
    }
    let max_ticks = (cell.physics.max_settle_s / cell.physics.dt_s).ceil() as u64;
    let settle = |world: &mut SimWorld| {
        if world.settle(max_ticks) {
            Ok(())
        } else {
            Err(TpError::Scenario(format!(
                "the pile of seed {seed} did not come to rest within {max_ticks} ticks \
                 (fastest point {:.4} m/s)",
                world.max_object_speed_mps()
            )))
        }
    };
    settle(&mut world)?;
    // A tall pile can shed objects over B_init's walls while it settles.
    // Those are dropped again, one round at a time, onto the pile near the
    // bin's middle; a pile whose objects keep leaving is an error. A pile
    // that kept all its objects is unchanged (no draw is made).
    let mut redropped = Vec::new();
    for round in 0..=REDROP_ROUNDS {
        let out = escaped(&world, &init);
        if out.is_empty() {
            break;
        }
        redropped.extend_from_slice(&out);
        if round == REDROP_ROUNDS {
            return Err(TpError::Scenario(format!(
                "the pile of seed {seed} does not stay in the init bin: objects {out:?} \
                 fell over its walls after {REDROP_ROUNDS} drops again (lower scenario.count \
                 or raise init_bin.wall_height_m)"
            )));
        }
        // top of what stays, in the bin frame
        let inv = bin_pose.inverse();
        let mut top = 0.0f64;
        for i in (0..world.num_objects()).filter(|i| !out.contains(i)) {
            let t = inv * world.object_pose(i);
            top = top.max(t.translation.z + 0.5 * world.object_info(i).size_m.norm());
        }
        for &i in &out {
            let r = 0.5 * world.object_info(i).size_m.norm();
            let rot = uniform_rotation(&mut rng);
            let mut xy = [0.0; 2];
            for (k, c) in xy.iter_mut().enumerate() {
                let room = (0.5 * init.inner_size_m[k] - r).max(0.0) * 0.5;
                let u: f64 = rng.random();
                *c = (2.0 * u - 1.0) * room;
            }
            let z = top + r + clear;
            top = z + r;
            let pose = bin_pose * Pose::from_parts(Translation3::new(xy[0], xy[1], z), rot);
            world.place_object(i, pose)?;
        }
        settle(&mut world)?;
    }
    world.drain_events();
    Ok(Scenario {
        world,
        target,
        seed,
        redropped,
    })
}
