//! # tightpack-hardware
//!
//! The adapter between tightpack policies and the real packing cell of
//! Shome, Tang et al., "Tight Robot Packing in the Real World" (Sec. VI-A: a
//! KUKA LBR iiwa 14 R820 with a suction cup): iiwa kinematics and trajectory
//! timing, a KUKA FRI 1.15 client with our own protobuf codec, a loopback FRI
//! robot emulator with fault injection, the safety envelope and the adapter
//! lifecycle (unconfigured -> inactive -> active, explicit arming).
//!
//! Conventions: z up, SI units (m, s, rad), nalgebra f64. The emulator can be
//! driven tick by tick (no wall-clock time) for deterministic tests.
#![warn(missing_docs)]

pub mod error;
pub mod fri;
pub mod kinematics;
pub mod reach;
pub mod safety;
pub mod trajectory;

pub use error::{HwError, HwResult};
pub use kinematics::{IiwaModel, Joints, JointLimits, NUM_JOINTS};
