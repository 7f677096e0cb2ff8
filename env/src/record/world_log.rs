//! Logging the commands applied to a [`SimWorld`] and verifying a recording
//! by re-simulation (`tightpack replay FILE --verify`).

use std::collections::BTreeMap;
use std::fmt;
use std::path::{Path, PathBuf};

use nalgebra::Vector3;

use super::read::read_file;
use super::replay::{pose_parts, ReplayEntry, ReplayRecord};
use super::{Recorder, CELL_ATTACHMENT, REPLAY_TOPIC, SCENARIO_ATTACHMENT};
use crate::config::CellConfig;
use crate::error::{TpError, TpResult};
use crate::geom::Pose;
use crate::scenario::{build_scenario, ScenarioConfig};
use crate::world::{SimWorld, WorldLayout, WorldSnapshot};

/// Logs every state-changing command applied to a world, and periodic state
/// hashes, to the recorder's `/replay/log` channel. Apply commands through
/// it (instead of directly on the world) for the whole episode; stepping may
/// go through [`ReplayLogger::step_n`] or directly through the world.
///
/// Commands the world refuses (`TpError`) leave its state untouched and are
/// not logged.
#[derive(Debug, Clone)]
pub struct ReplayLogger {
    hash_every_ticks: u64,
    last_hash_tick: u64,
    next_snapshot_id: u32,
}

impl ReplayLogger {
    /// Starts the log of `world` (which must be in its initial state as
    /// `init` describes) with a `begin` record and the initial state hash.
    /// A hash is logged whenever at least `hash_every_ticks` ticks passed
    /// since the last one (checked at each command and step call).
    pub fn start(
        world: &SimWorld,
        rec: &mut Recorder,
        init: ReplayInit,
        hash_every_ticks: u64,
    ) -> TpResult<Self> {
        if hash_every_ticks == 0 {
            return Err(TpError::Command("hash_every_ticks must be >= 1".into()));
        }
        let mut me = Self {
            hash_every_ticks,
            last_hash_tick: world.ticks(),
            next_snapshot_id: 0,
        };
        me.log(world, rec, init.entry(world))?;
        me.checkpoint(world, rec)?;
        Ok(me)
    }

    fn log(&mut self, world: &SimWorld, rec: &mut Recorder, entry: ReplayEntry) -> TpResult<()> {
        let r = ReplayRecord {
            tick: world.ticks(),
            entry,
        };
        rec.log_json(REPLAY_TOPIC, world.time_s(), &r.to_json()?)
    }

    fn maybe_hash(&mut self, world: &SimWorld, rec: &mut Recorder) -> TpResult<()> {
        if world.ticks() >= self.last_hash_tick + self.hash_every_ticks {
            self.checkpoint(world, rec)?;
        }
        Ok(())
    }

    /// Low-level API for callers that apply commands themselves (e.g. a
    /// cell that must not let a failed log write change the episode): call
    /// `before_command` right before applying a command to the world, then,
    /// if the world accepted it, [`ReplayLogger::logged`] with its entry.
    /// Logs a state hash if one is due.
    pub fn before_command(&mut self, world: &SimWorld, rec: &mut Recorder) -> TpResult<()> {
        self.maybe_hash(world, rec)
    }

    /// Logs `entry` as applied to `world` at its current tick (see
    /// [`ReplayLogger::before_command`]). Snapshot and restore entries must
    /// go through [`ReplayLogger::snapshot`] / [`ReplayLogger::restore`].
    pub fn logged(
        &mut self,
        world: &SimWorld,
        rec: &mut Recorder,
        entry: ReplayEntry,
    ) -> TpResult<()> {
        if matches!(
            entry,
            ReplayEntry::Begin { .. } | ReplayEntry::Snapshot { .. } | ReplayEntry::Restore { .. }
        ) {
            return Err(TpError::Command(format!(
                "{entry:?} cannot be logged through ReplayLogger::logged"
            )));
        }
        self.log(world, rec, entry)
    }

    /// Call after stepping the world directly: logs a state hash if one is
    /// due (hashes then fall on every `hash_every_ticks`-th tick when the
    /// world is stepped one tick at a time).
    pub fn after_step(&mut self, world: &SimWorld, rec: &mut Recorder) -> TpResult<()> {
        self.maybe_hash(world, rec)
    }

    /// Ticks between logged state hashes.
    pub fn hash_every_ticks(&self) -> u64 {
        self.hash_every_ticks
    }

    /// Logs the world's state hash now.
    pub fn checkpoint(&mut self, world: &SimWorld, rec: &mut Recorder) -> TpResult<()> {
        self.last_hash_tick = world.ticks();
        self.log(world, rec, ReplayEntry::state_hash(world.state_hash()))
    }

    /// Steps the world `n` ticks, logging hashes on the way.
    pub fn step_n(&mut self, world: &mut SimWorld, rec: &mut Recorder, n: u64) -> TpResult<()> {
        let mut left = n;
        while left > 0 {
            let due = (self.last_hash_tick + self.hash_every_ticks).saturating_sub(world.ticks());
            let k = left.min(due.max(1));
            world.step_n(k);
            left -= k;
            self.maybe_hash(world, rec)?;
        }
        Ok(())
    }

    /// `world.set_tool_target(pose)`, logged.
    pub fn set_tool_target(
        &mut self,
        world: &mut SimWorld,
        rec: &mut Recorder,
        pose: Pose,
    ) -> TpResult<()> {
        self.maybe_hash(world, rec)?;
        world.set_tool_target(pose)?;
        self.log(world, rec, ReplayEntry::tool_target(&pose)?)
    }

    /// `world.set_tool_speed_limit(speed_mps)`, logged.
    pub fn set_tool_speed_limit(
        &mut self,
        world: &mut SimWorld,
        rec: &mut Recorder,
        speed_mps: f64,
    ) -> TpResult<()> {
        self.maybe_hash(world, rec)?;
        world.set_tool_speed_limit(speed_mps)?;
        self.log(world, rec, ReplayEntry::ToolSpeedLimit { speed_mps })
    }

    /// `world.set_tool_velocity(lin_mps, yaw_rate_radps)`, logged.
    pub fn set_tool_velocity(
        &mut self,
        world: &mut SimWorld,
        rec: &mut Recorder,
        lin_mps: Vector3<f64>,
        yaw_rate_radps: f64,
    ) -> TpResult<()> {
        self.maybe_hash(world, rec)?;
        world.set_tool_velocity(lin_mps, yaw_rate_radps)?;
        self.log(
            world,
            rec,
            ReplayEntry::ToolVelocity {
                lin_mps: [lin_mps.x, lin_mps.y, lin_mps.z],
                yaw_rate_radps,
            },
        )
    }

    /// `world.suction_on()`, logged with its result.
    pub fn suction_on(&mut self, world: &mut SimWorld, rec: &mut Recorder) -> TpResult<bool> {
        self.maybe_hash(world, rec)?;
        let attached = world.suction_on();
        self.log(world, rec, ReplayEntry::SuctionOn { attached })?;
        Ok(attached)
    }

    /// `world.suction_off()`, logged.
    pub fn suction_off(&mut self, world: &mut SimWorld, rec: &mut Recorder) -> TpResult<()> {
        self.maybe_hash(world, rec)?;
        world.suction_off();
        self.log(world, rec, ReplayEntry::SuctionOff)
    }

    /// `world.add_object(catalog, pose)`, logged.
    pub fn add_object(
        &mut self,
        world: &mut SimWorld,
        rec: &mut Recorder,
        catalog: &str,
        pose: Pose,
    ) -> TpResult<usize> {
        self.maybe_hash(world, rec)?;
        let i = world.add_object(catalog, pose)?;
        let (xyz_m, quat_xyzw) = pose_parts(&pose);
        self.log(
            world,
            rec,
            ReplayEntry::AddObject {
                catalog: catalog.to_string(),
                xyz_m,
                quat_xyzw,
            },
        )?;
        Ok(i)
    }

    /// `world.add_pusher(half_extents_m, pose)`, logged.
    pub fn add_pusher(
        &mut self,
        world: &mut SimWorld,
        rec: &mut Recorder,
        half_extents_m: Vector3<f64>,
        pose: Pose,
    ) -> TpResult<usize> {
        self.maybe_hash(world, rec)?;
        let i = world.add_pusher(half_extents_m, pose)?;
        let (xyz_m, quat_xyzw) = pose_parts(&pose);
        self.log(
            world,
            rec,
            ReplayEntry::AddPusher {
                half_extents_m: [half_extents_m.x, half_extents_m.y, half_extents_m.z],
                xyz_m,
                quat_xyzw,
            },
        )?;
        Ok(i)
    }

    /// `world.set_pusher_velocity(index, lin_mps)`, logged.
    pub fn set_pusher_velocity(
        &mut self,
        world: &mut SimWorld,
        rec: &mut Recorder,
        index: usize,
        lin_mps: Vector3<f64>,
    ) -> TpResult<()> {
        self.maybe_hash(world, rec)?;
        world.set_pusher_velocity(index, lin_mps)?;
        self.log(
            world,
            rec,
            ReplayEntry::PusherVelocity {
                index,
                lin_mps: [lin_mps.x, lin_mps.y, lin_mps.z],
            },
        )
    }

    /// `world.snapshot()`, logged; returns the snapshot's id (for
    /// [`ReplayLogger::restore`]) and the snapshot.
    pub fn snapshot(
        &mut self,
        world: &SimWorld,
        rec: &mut Recorder,
    ) -> TpResult<(u32, WorldSnapshot)> {
        self.maybe_hash(world, rec)?;
        let id = self.next_snapshot_id;
        self.next_snapshot_id += 1;
        let snap = world.snapshot();
        self.log(world, rec, ReplayEntry::Snapshot { id })?;
        Ok((id, snap))
    }

    /// `world.restore(snap)`, logged (`id` as returned by
    /// [`ReplayLogger::snapshot`]); logs the restored state's hash.
    pub fn restore(
        &mut self,
        world: &mut SimWorld,
        rec: &mut Recorder,
        id: u32,
        snap: &WorldSnapshot,
    ) -> TpResult<()> {
        if id >= self.next_snapshot_id {
            return Err(TpError::NotFound(format!("snapshot {id}")));
        }
        self.log(world, rec, ReplayEntry::Restore { id })?;
        world.restore(snap);
        self.checkpoint(world, rec)
    }

    /// Logs the final state hash; call before [`Recorder::finish`].
    pub fn finish(mut self, world: &SimWorld, rec: &mut Recorder) -> TpResult<()> {
        self.checkpoint(world, rec)
    }
}

/// Logs the world's ground-truth state at its current simulation time: one
/// `/tf` message (`tool`, `object_{i}`, `bin_init`, `bin_goal`) and one
/// `/scene` update of all scene boxes.
pub fn log_world_state(rec: &mut Recorder, world: &SimWorld) -> TpResult<()> {
    let t_s = world.time_s();
    let cfg = world.config();
    let mut names: Vec<String> = Vec::with_capacity(world.num_objects() + 3);
    let mut poses: Vec<Pose> = Vec::with_capacity(world.num_objects() + 3);
    names.push("tool".into());
    poses.push(world.tool_pose());
    for (i, p) in world.object_poses().into_iter().enumerate() {
        names.push(format!("object_{i}"));
        poses.push(p);
    }
    names.push("bin_init".into());
    poses.push(cfg.init_bin.pose.pose());
    names.push("bin_goal".into());
    poses.push(cfg.goal_bin.pose.pose());
    let tf: Vec<(&str, Pose)> = names.iter().map(String::as_str).zip(poses).collect();
    rec.log_transforms(t_s, &tf)?;
    rec.log_scene(t_s, &world.scene_boxes())
}

/// How the replayed world is built before the first command.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ReplayInit {
    /// `SimWorld::with_layout(cell, layout)`: an empty cell; objects come
    /// from logged `add_object` commands.
    World(WorldLayout),
    /// `scenario::build_scenario(cell, sc, seed).world`: the recording must
    /// hold the *input* cell config (not `world.config()`, which differs with
    /// `fit_goal_bin`) and the scenario config as attachments.
    Scenario {
        /// The scenario seed.
        seed: u64,
    },
}

impl ReplayInit {
    fn entry(&self, _world: &SimWorld) -> ReplayEntry {
        match self {
            ReplayInit::World(l) => ReplayEntry::Begin {
                init: "world".into(),
                init_bin: l.init_bin,
                goal_bin: l.goal_bin,
                static_walls: l.static_walls,
                seed: 0,
            },
            ReplayInit::Scenario { seed } => ReplayEntry::Begin {
                init: "scenario".into(),
                init_bin: false,
                goal_bin: false,
                static_walls: false,
                seed: *seed,
            },
        }
    }
}

/// Most ticks [`verify`] re-simulates between two records (11.6 h of
/// simulated time at 240 Hz); a larger gap is reported as a mismatch instead
/// of being stepped through.
pub const MAX_REPLAY_GAP_TICKS: u64 = 10_000_000;

/// The first difference found by [`verify`].
#[derive(Debug, Clone, PartialEq)]
pub struct Mismatch {
    /// Index of the offending `/replay/log` record.
    pub record: usize,
    /// Its tick.
    pub tick: u64,
    /// What differs.
    pub what: String,
}

/// What [`verify`] found.
#[derive(Debug, Clone, PartialEq)]
pub struct VerifyReport {
    /// The file.
    pub path: PathBuf,
    /// `/replay/log` records read.
    pub records: u64,
    /// Commands re-applied.
    pub commands: u64,
    /// State hashes compared (all equal up to `mismatch`).
    pub hashes_checked: u64,
    /// Tick of the last record processed.
    pub final_tick: u64,
    /// Tick of the last state hash that matched (`None` before the first).
    pub last_match_tick: Option<u64>,
    /// The file is finished and undamaged.
    pub complete: bool,
    /// The first difference, if any.
    pub mismatch: Option<Mismatch>,
}

impl VerifyReport {
    /// Verification passed: a complete file, at least one hash compared and
    /// every hash and command result identical.
    pub fn ok(&self) -> bool {
        self.complete && self.mismatch.is_none() && self.hashes_checked > 0
    }
}

impl fmt::Display for VerifyReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "{}: {}",
            self.path.display(),
            if self.ok() { "VERIFIED" } else { "FAILED" }
        )?;
        writeln!(
            f,
            "  {} records, {} commands re-applied, {} state hashes compared, last tick {}",
            self.records, self.commands, self.hashes_checked, self.final_tick
        )?;
        if !self.complete {
            writeln!(f, "  the file is not finished or is damaged")?;
        }
        if let Some(m) = &self.mismatch {
            writeln!(
                f,
                "  first divergence at tick {} (record {}): {}",
                m.tick, m.record, m.what
            )?;
            match self.last_match_tick {
                Some(t) => writeln!(f, "  the state last matched the recording at tick {t}")?,
                None => writeln!(f, "  no recorded state matched")?,
            }
        }
        Ok(())
    }
}

/// Re-simulates a recording from its cell configuration and `/replay/log`
/// and compares every logged state hash bit for bit. A file without a
/// replay log or configuration is a [`TpError::NotFound`]; a difference is
/// reported in [`VerifyReport::mismatch`], not as an error.
pub fn verify(path: impl AsRef<Path>) -> TpResult<VerifyReport> {
    let path = path.as_ref();
    let c = read_file(path)?;
    let cell = CellConfig::from_toml_str(c.attachment_text(CELL_ATTACHMENT)?)?;
    let records: Vec<ReplayRecord> = c
        .topic(REPLAY_TOPIC)
        .map(|m| ReplayRecord::from_json(&m.data))
        .collect::<TpResult<_>>()?;
    let log_ns: Vec<u64> = c.topic(REPLAY_TOPIC).map(|m| m.log_time_ns).collect();
    let mut report = VerifyReport {
        path: path.to_path_buf(),
        records: records.len() as u64,
        commands: 0,
        hashes_checked: 0,
        final_tick: 0,
        last_match_tick: None,
        complete: c.finished && !c.truncated,
        mismatch: None,
    };
    let Some(first) = records.first() else {
        return Err(TpError::NotFound(format!(
            "{}: no {REPLAY_TOPIC} records",
            path.display()
        )));
    };
    let mut world = match &first.entry {
        ReplayEntry::Begin {
            init,
            init_bin,
            goal_bin,
            static_walls,
            ..
        } if init == "world" => SimWorld::with_layout(
            &cell,
            WorldLayout {
                init_bin: *init_bin,
                goal_bin: *goal_bin,
                static_walls: *static_walls,
            },
        )?,
        ReplayEntry::Begin { init, seed, .. } if init == "scenario" => {
            let sc = ScenarioConfig::from_toml_str(c.attachment_text(SCENARIO_ATTACHMENT)?)?;
            build_scenario(&cell, &sc, *seed)?.world
        }
        other => {
            return Err(TpError::NotFound(format!(
                "{}: the replay log must start with a `begin` record, got {other:?}",
                path.display()
            )))
        }
    };
    let mut snapshots: BTreeMap<u32, WorldSnapshot> = BTreeMap::new();
    for (i, r) in records.iter().enumerate().skip(1) {
        let fail = |what: String| Mismatch {
            record: i,
            tick: r.tick,
            what,
        };
        if r.tick < world.ticks() {
            report.mismatch = Some(fail(format!(
                "tick goes back to {} while the world is at {}",
                r.tick,
                world.ticks()
            )));
            break;
        }
        let gap = r.tick - world.ticks();
        if gap > MAX_REPLAY_GAP_TICKS {
            report.mismatch = Some(fail(format!(
                "{gap} ticks without a record (more than {MAX_REPLAY_GAP_TICKS})"
            )));
            break;
        }
        // Records are logged at `world.time_s()`: the tick and the log time
        // must agree (a cheap check before re-simulating a forged gap).
        let expect_ns = (r.tick as f64 * world.dt_s() * 1e9).round() as u64;
        if log_ns[i].abs_diff(expect_ns) > 1_000 {
            report.mismatch = Some(fail(format!(
                "tick {} is at {} ns of simulation time, the record is logged at {} ns",
                r.tick, expect_ns, log_ns[i]
            )));
            break;
        }
        world.step_n(gap);
        report.final_tick = r.tick;
        let res = apply(&mut world, &r.entry, &mut snapshots);
        match res {
            Ok(Applied::Command) => report.commands += 1,
            Ok(Applied::Hash(logged)) => {
                let now = world.state_hash();
                if now != logged {
                    report.mismatch = Some(fail(format!(
                        "state hash {now:016x} differs from the recorded {logged:016x}"
                    )));
                    break;
                }
                report.hashes_checked += 1;
                report.last_match_tick = Some(r.tick);
            }
            Err(what) => {
                report.mismatch = Some(fail(what));
                break;
            }
        }
    }
    Ok(report)
}

enum Applied {
    Command,
    Hash(u64),
}

fn apply(
    world: &mut SimWorld,
    e: &ReplayEntry,
    snapshots: &mut BTreeMap<u32, WorldSnapshot>,
) -> Result<Applied, String> {
    let err = |x: TpError| format!("command refused on replay: {x}");
    match e {
        ReplayEntry::ToolTarget { .. } => {
            let pose = e.pose().ok_or("no pose")?;
            world.set_tool_target(pose).map_err(err)?;
        }
        ReplayEntry::ToolSpeedLimit { speed_mps } => {
            world.set_tool_speed_limit(*speed_mps).map_err(err)?
        }
        ReplayEntry::ToolVelocity {
            lin_mps,
            yaw_rate_radps,
        } => world
            .set_tool_velocity(Vector3::from(*lin_mps), *yaw_rate_radps)
            .map_err(err)?,
        ReplayEntry::SuctionOn { attached } => {
            let now = world.suction_on();
            if now != *attached {
                return Err(format!(
                    "suction_on() returned {now}, the recording says {attached}"
                ));
            }
        }
        ReplayEntry::SuctionOff => world.suction_off(),
        ReplayEntry::AddObject { catalog, .. } => {
            let pose = e.pose().ok_or("no pose")?;
            world.add_object(catalog, pose).map_err(err)?;
        }
        ReplayEntry::AddPusher { half_extents_m, .. } => {
            let pose = e.pose().ok_or("no pose")?;
            world
                .add_pusher(Vector3::from(*half_extents_m), pose)
                .map_err(err)?;
        }
        ReplayEntry::PusherVelocity { index, lin_mps } => world
            .set_pusher_velocity(*index, Vector3::from(*lin_mps))
            .map_err(err)?,
        ReplayEntry::Snapshot { id } => {
            if snapshots.insert(*id, world.snapshot()).is_some() {
                return Err(format!("snapshot id {id} used twice"));
            }
        }
        ReplayEntry::Restore { id } => {
            let s = snapshots
                .get(id)
                .ok_or_else(|| format!("restore of unknown snapshot {id}"))?;
            world.restore(s);
        }
        ReplayEntry::StateHash { .. } => {
            let h = e.hash().map_err(|x| x.to_string())?.ok_or("no hash")?;
            return Ok(Applied::Hash(h));
        }
        ReplayEntry::Begin { .. } => return Err("a second `begin` record".into()),
    }
    Ok(Applied::Command)
}
