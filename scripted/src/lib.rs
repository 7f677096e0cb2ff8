//! # tightpack-scripted
//!
//! The packing pipeline of Shome, Tang et al., "Tight Robot Packing in the
//! Real World" (Sec. IV) as scripted policies: the [`cell::Cell`] contract
//! (simulator now, real robot later), perception from depth (segmentation,
//! cuboid pose estimation, pick points), the sense-pick-transfer baseline,
//! TOPPLE (Alg. 1), and the pipeline versions V1-V5 of Sec. VI-C with an
//! evaluation harness.
#![warn(missing_docs)]

/// The Cell contract (its own crate, `tightpack-cell`, so that a cell
/// implementation depends on it without the pipelines).
pub use tightpack_cell as cell;
pub mod alloc;
pub mod correction;
pub mod eval;
pub mod geometry;
pub mod gym;
pub mod noise;
pub mod perception;
pub mod pick;
pub mod pipeline;
pub mod primitives;
pub mod push;
pub mod robot_time;
pub mod sim_cell;
pub mod topple;
