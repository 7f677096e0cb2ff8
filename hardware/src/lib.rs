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
//!
//! ## Modules
//! * [`kinematics`]: FK from the DH parameters, closed-form 7-DoF IK with
//!   the arm angle as redundancy, joint limits, the suction tool frame.
//! * [`reach`]: the top-down reachability map and its annulus (Sec. VI-A).
//! * [`trajectory`]: synchronized trapezoids, timed joint paths, Cartesian
//!   waypoints to joint paths.
//! * [`fri`]: the FRI 1.15 protobuf codec and the client state machine
//!   (replies equal KUKA's official client on the golden fixtures).
//! * [`safety`]: the envelope every command passes before the socket.
//! * [`lifecycle`]: unconfigured -> inactive -> active (explicit arming),
//!   the motion controller, stops, watchdog, dry run, the recording.
//! * [`cycle_log`]: the compact FRI cycle log (state changes exact, cycles
//!   delta-coded).
//! * [`emulator`]: the robot side on loopback UDP with fault injection.
//! * [`cell`]: [`cell::HardwareCell`], the scripted `Cell` contract over
//!   IK, trajectories, the envelope, the FRI client and a depth source.
//! * [`emulated`]: the emulated cell (emulator arm driving the simulator's
//!   tool, emulated cameras rendering the simulator).
//! * [`policy_env`]: a learned `PackPlace-v0` policy on the cell (the env
//!   step over the hardware cell, observations from its cameras).
//!
//! ## Running a cell
//! ```no_run
//! use tightpack_hardware::fri::client::FriUdpClient;
//! use tightpack_hardware::lifecycle::{Adapter, AdapterConfig};
//! # fn main() -> tightpack_hardware::HwResult<()> {
//! let mut adapter = Adapter::new();
//! adapter.configure(AdapterConfig::default())?;
//! let mut udp = FriUdpClient::bind("0.0.0.0:30200".parse().unwrap(), adapter)?;
//! loop {
//!     // One receive per robot cycle; the reply is sent inside `poll`.
//!     udp.poll(std::time::Duration::from_millis(5))?;
//!     // ... between polls: `udp.endpoint_mut().arm()`, then
//!     // `controller_mut()?.move_cartesian(&waypoints)`, `set_suction(true)`,
//!     // read `vacuum_ok()`, `motion_done()`, `stop()`.
//! #   break;
//! }
//! # Ok(())
//! # }
//! ```
#![warn(missing_docs)]
// Joint math walks several parallel per-joint arrays (limits, positions,
// velocities) at once: an index reads clearer than zipped iterators.
#![allow(clippy::needless_range_loop)]

pub mod cell;
pub mod config;
pub mod cycle_log;
pub mod deploy;
pub mod emulated;
pub mod emulator;
pub mod error;
pub mod fri;
pub mod kinematics;
pub mod lifecycle;
pub mod policy_env;
pub mod reach;
pub mod realtime;
pub mod safety;
pub mod trajectory;
pub mod velocity;

pub use error::{HwError, HwResult};
pub use kinematics::{IiwaModel, JointLimits, Joints, NUM_JOINTS};
