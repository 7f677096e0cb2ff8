//! # tightpack-env
//!
//! The simulated tight-packing cell of Shome, Tang et al., "Tight Robot Packing
//! in the Real World" (Sec. III, V): a rapier3d world with compliant bins and a
//! compliant suction cup, an SR300-like depth camera, seeded scenarios (random
//! piles, grid target arrangements), the paper's metrics (Sec. VI-B), and a
//! batch of independent worlds stepped in parallel.
//!
//! Conventions: z up, SI units (m, s, rad, kg, N), public math in nalgebra
//! f64. No wall-clock time is read anywhere in simulation code: timeouts count
//! ticks.
#![warn(missing_docs)]

pub mod arrangement;
pub mod batch;
pub mod camera;
pub mod config;
pub mod error;
pub mod geom;
pub mod metrics;
pub mod record;
pub mod scenario;
pub mod seeds;
pub mod soapbin;
pub mod tool;
pub mod world;

pub use config::CellConfig;
pub use error::{TpError, TpResult};
pub use geom::{DepthFrame, PointCloud, Pose, SceneBox};
