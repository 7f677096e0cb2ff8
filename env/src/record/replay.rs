//! The world-level command log (`/replay/log`) that makes a recording
//! re-simulatable, and its verification.
//!
//! Every command that changes the simulated world (tool target, speed limit,
//! velocity command, suction on/off, snapshot/restore) is logged with the
//! tick at which it was applied, interleaved with periodic
//! `SimWorld::state_hash()` values, on one JSON channel so that file order is
//! application order. Between two records the world only steps, so the
//! number of steps is implied by the ticks. `verify` rebuilds the scenario
//! from the recorded cell config, scenario config and seed, steps to each
//! record's tick, re-applies the commands and compares every hash bit for
//! bit.
//!
//! Floats are written as JSON numbers in their shortest round-trip form and
//! parsed back exactly (serde_json's `float_roundtrip`), so commands replay
//! with identical bits.

use serde::{Deserialize, Serialize};

pub use super::read::{summary, FileSummary};
pub use super::world_log::{
    log_world_state, verify, Mismatch, ReplayInit, ReplayLogger, VerifyReport,
};

use crate::error::{TpError, TpResult};
use crate::geom::Pose;

/// JSON schema of the `/replay/log` channel.
pub const JSON_REPLAY_SCHEMA: &str = r#"{"title":"tightpack.ReplayRecord","type":"object","properties":{"tick":{"type":"integer","minimum":0},"op":{"type":"string","enum":["begin","tool_target","tool_speed_limit","tool_velocity","suction_on","suction_off","snapshot","restore","add_object","add_pusher","pusher_velocity","state_hash"]},"xyz_m":{"type":"array","items":{"type":"number"}},"quat_xyzw":{"type":"array","items":{"type":"number"}},"speed_mps":{"type":"number"},"lin_mps":{"type":"array","items":{"type":"number"}},"yaw_rate_radps":{"type":"number"},"attached":{"type":"boolean"},"id":{"type":"integer"},"catalog":{"type":"string"},"init":{"type":"string"},"init_bin":{"type":"boolean"},"goal_bin":{"type":"boolean"},"static_walls":{"type":"boolean"},"half_extents_m":{"type":"array","items":{"type":"number"}},"index":{"type":"integer"},"hash":{"type":"string","description":"state_hash() as 16 lowercase hex digits"}},"required":["tick","op"]}"#;

/// One entry of the command log.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "op", rename_all = "snake_case", deny_unknown_fields)]
pub enum ReplayEntry {
    /// The first record: how the world was built before the first command.
    /// `init = "world"`: `SimWorld::with_layout(cell, layout)` with the
    /// layout flags below (objects are added by logged commands).
    Begin {
        /// Initial-world kind (`world`).
        init: String,
        /// `WorldLayout::init_bin`.
        #[serde(default)]
        init_bin: bool,
        /// `WorldLayout::goal_bin`.
        #[serde(default)]
        goal_bin: bool,
        /// `WorldLayout::static_walls`.
        #[serde(default)]
        static_walls: bool,
    },
    /// `SimWorld::set_tool_target(pose)`.
    ToolTarget {
        /// Translation (m).
        xyz_m: [f64; 3],
        /// Unit quaternion (x, y, z, w), stored unnormalized-exact.
        quat_xyzw: [f64; 4],
    },
    /// `SimWorld::set_tool_speed_limit(speed_mps)`.
    ToolSpeedLimit {
        /// Speed cap (m/s).
        speed_mps: f64,
    },
    /// `SimWorld::set_tool_velocity(lin_mps, yaw_rate_radps)`.
    ToolVelocity {
        /// Linear velocity (m/s).
        lin_mps: [f64; 3],
        /// Yaw rate (rad/s).
        yaw_rate_radps: f64,
    },
    /// `SimWorld::suction_on()` and whether it attached.
    SuctionOn {
        /// The return value of `suction_on()`.
        attached: bool,
    },
    /// `SimWorld::suction_off()`.
    SuctionOff,
    /// `SimWorld::snapshot()`, kept under `id` for a later restore.
    Snapshot {
        /// Snapshot id (unique within the file).
        id: u32,
    },
    /// `SimWorld::restore(&snapshot[id])`; the following ticks count from the
    /// snapshot's tick.
    Restore {
        /// Snapshot id.
        id: u32,
    },
    /// `SimWorld::add_object(catalog, pose)` after the scenario was built.
    AddObject {
        /// Catalog name.
        catalog: String,
        /// Translation (m).
        xyz_m: [f64; 3],
        /// Unit quaternion (x, y, z, w).
        quat_xyzw: [f64; 4],
    },
    /// `SimWorld::add_pusher(half_extents_m, pose)` (a kinematic pusher box).
    AddPusher {
        /// Half extents (m).
        half_extents_m: [f64; 3],
        /// Translation (m).
        xyz_m: [f64; 3],
        /// Unit quaternion (x, y, z, w).
        quat_xyzw: [f64; 4],
    },
    /// `SimWorld::set_pusher_velocity(index, lin_mps)`.
    PusherVelocity {
        /// Pusher index.
        index: usize,
        /// Linear velocity (m/s).
        lin_mps: [f64; 3],
    },
    /// `SimWorld::state_hash()` at this tick.
    StateHash {
        /// The hash as 16 lowercase hex digits (JSON numbers lose u64
        /// precision in JavaScript readers such as Foxglove).
        hash: String,
    },
}

/// One record of `/replay/log`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReplayRecord {
    /// `SimWorld::ticks()` when the entry was applied / taken.
    pub tick: u64,
    /// What happened.
    #[serde(flatten)]
    pub entry: ReplayEntry,
}

/// Translation and quaternion `(x, y, z, w)` of a pose.
pub fn pose_parts(pose: &Pose) -> ([f64; 3], [f64; 4]) {
    let t = pose.translation.vector;
    let q = pose.rotation.coords;
    ([t.x, t.y, t.z], [q.x, q.y, q.z, q.w])
}

/// The pose of [`pose_parts`] output, bit-exact (no renormalization).
pub fn pose_from(xyz_m: &[f64; 3], quat_xyzw: &[f64; 4]) -> Pose {
    let [x, y, z, w] = *quat_xyzw;
    Pose::from_parts(
        nalgebra::Translation3::new(xyz_m[0], xyz_m[1], xyz_m[2]),
        nalgebra::UnitQuaternion::new_unchecked(nalgebra::Quaternion::new(w, x, y, z)),
    )
}

impl ReplayEntry {
    /// A tool-target entry (non-finite poses are a [`TpError::Command`]:
    /// the world refuses them and they never change its state).
    pub fn tool_target(pose: &Pose) -> TpResult<Self> {
        let (xyz_m, quat_xyzw) = pose_parts(pose);
        let e = ReplayEntry::ToolTarget { xyz_m, quat_xyzw };
        e.check_finite()?;
        Ok(e)
    }

    /// A state-hash entry.
    pub fn state_hash(hash: u64) -> Self {
        ReplayEntry::StateHash {
            hash: format!("{hash:016x}"),
        }
    }

    /// The pose of a [`ReplayEntry::ToolTarget`], [`ReplayEntry::AddObject`]
    /// or [`ReplayEntry::AddPusher`], bit-exact (the quaternion is not
    /// renormalized).
    pub fn pose(&self) -> Option<Pose> {
        match self {
            ReplayEntry::ToolTarget { xyz_m, quat_xyzw }
            | ReplayEntry::AddObject {
                xyz_m, quat_xyzw, ..
            }
            | ReplayEntry::AddPusher {
                xyz_m, quat_xyzw, ..
            } => Some(pose_from(xyz_m, quat_xyzw)),
            _ => None,
        }
    }

    /// The hash of a [`ReplayEntry::StateHash`].
    pub fn hash(&self) -> TpResult<Option<u64>> {
        match self {
            ReplayEntry::StateHash { hash } => u64::from_str_radix(hash, 16)
                .map(Some)
                .map_err(|e| TpError::Io(format!("bad state hash `{hash}`: {e}"))),
            _ => Ok(None),
        }
    }

    fn check_finite(&self) -> TpResult<()> {
        let ok = match self {
            ReplayEntry::ToolTarget { xyz_m, quat_xyzw }
            | ReplayEntry::AddObject {
                xyz_m, quat_xyzw, ..
            } => xyz_m.iter().chain(quat_xyzw).all(|x| x.is_finite()),
            ReplayEntry::AddPusher {
                half_extents_m,
                xyz_m,
                quat_xyzw,
            } => half_extents_m
                .iter()
                .chain(xyz_m)
                .chain(quat_xyzw)
                .all(|x| x.is_finite()),
            ReplayEntry::PusherVelocity { lin_mps, .. } => lin_mps.iter().all(|x| x.is_finite()),
            ReplayEntry::ToolSpeedLimit { speed_mps } => speed_mps.is_finite(),
            ReplayEntry::ToolVelocity {
                lin_mps,
                yaw_rate_radps,
            } => lin_mps.iter().all(|x| x.is_finite()) && yaw_rate_radps.is_finite(),
            _ => true,
        };
        if ok {
            Ok(())
        } else {
            Err(TpError::Command(format!("non-finite command {self:?}")))
        }
    }
}

impl ReplayRecord {
    /// Parses one `/replay/log` message.
    pub fn from_json(data: &[u8]) -> TpResult<Self> {
        serde_json::from_slice(data).map_err(|e| TpError::Io(format!("bad replay record: {e}")))
    }

    /// The record as a JSON object (non-finite values are a
    /// [`TpError::Command`]).
    pub fn to_json(&self) -> TpResult<serde_json::Value> {
        self.entry.check_finite()?;
        serde_json::to_value(self).map_err(|e| TpError::Io(e.to_string()))
    }
}
