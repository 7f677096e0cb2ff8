//! The hardware adapter's configuration as TOML: either the `[hardware]`
//! section of the cell config (`cell.toml`) or a file of its own with the
//! same fields at the top level (`config/hardware.toml` is the documented
//! example). Every field has a default; unknown fields are rejected; an
//! out-of-range value names the field and the allowed range.
//!
//! The safety envelope is derived from the cell: the workspace box is the
//! bins' footprints (in the robot base frame) grown by
//! `workspace_clearance_m`, from `workspace_floor_margin_m` above the lowest
//! bin floor to `workspace_top_m`.

use crate::cell::{BinZone, HardwareCellOptions, VacuumLostPolicy};
use crate::emulator::{IO_VACUUM_PRESSURE, IO_VALVE};
use crate::error::{HwError, HwResult};
use crate::fri::client::ClientOptions;
use crate::fri::codec::ConnectionQuality;
use crate::kinematics::{IiwaModel, JointLimits, SuctionTool};
use crate::lifecycle::{AdapterConfig, VacuumConfig};
use crate::safety::{BinFootprint, EnvelopeConfig};
use crate::trajectory::CartesianPathOptions;
use nalgebra::Point3;
use serde::{Deserialize, Serialize};
use tightpack_env::config::{BinConfig, CellConfig};
use tightpack_env::{TpError, TpResult};

/// The emulated cell (`[hardware.emulator]`), used by `deploy --emulate`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EmulatorSection {
    /// Send period of the emulated controller (ms), 1..=100. Default 5.
    pub send_period_ms: u32,
    /// Probability that a datagram is lost, each direction, [0, 0.5].
    /// Default 0.
    pub packet_loss: f64,
    /// Deliver the renderer's instance mask (a perfect segmenter). Default true.
    pub provide_mask: bool,
    /// Render with the SR300 noise model (the switch the gym options call
    /// `camera_noise` too; the older key `sensor_noise` is accepted).
    /// Default true.
    #[serde(alias = "sensor_noise")]
    pub camera_noise: bool,
    /// Run the emulation on the wall clock (the realtime rehearsal,
    /// [`crate::realtime`]): the client on its own thread as on the real
    /// cell, the robot on a fixed period. Default false (lockstep:
    /// deterministic and as fast as the simulator allows).
    pub realtime: bool,
    /// Realtime only: each datagram leaves up to this long after its period
    /// boundary (uniform, ms), [0, send_period_ms). Default 0.5.
    pub jitter_ms: f64,
}

impl Default for EmulatorSection {
    fn default() -> Self {
        EmulatorSection {
            send_period_ms: 5,
            packet_loss: 0.0,
            provide_mask: true,
            camera_noise: true,
            realtime: false,
            jitter_ms: 0.5,
        }
    }
}

/// The adapter's settings; defaults per field.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct HardwareConfig {
    /// Address the FRI client binds; the robot sends to it. Default
    /// "0.0.0.0:30200" (KUKA's client port).
    pub fri_bind: String,
    /// Expected FRI send period (ms), 1..=100. Default 5.
    pub send_period_ms: u32,
    /// Wait for one datagram before counting a missed cycle (ms), 1..=1000.
    /// Default 10.
    pub receive_timeout_ms: u32,
    /// Missed cycles in a row that count as a lost connection, 1..=1000.
    /// Default 10.
    pub connection_timeout_cycles: u32,
    /// Lowest connection quality at which commands are still sent:
    /// "poor", "fair", "good" or "excellent". Default "fair".
    pub min_quality: String,
    /// Largest tolerated reply lag (replies not yet reflected), 0..=100.
    /// Default 3.
    pub max_reply_lag: u32,
    /// Tool speed cap of planned motions (m/s), (0, speed_cap_mps]. A
    /// waypoint's own speed is used when lower. Default 0.2.
    pub cartesian_speed_mps: f64,
    /// The envelope's tool speed cap (m/s), (0, 1]. Default 0.275
    /// (`tool.max_speed_mps` = 0.25 plus 10 %).
    pub speed_cap_mps: f64,
    /// Planning velocity limits as a fraction of the data sheet, (0,
    /// envelope_velocity_fraction]. Default 0.5.
    pub planning_velocity_fraction: f64,
    /// Planning acceleration limits as a fraction of the data sheet, (0,
    /// envelope_acceleration_fraction]. Default 0.5.
    pub planning_acceleration_fraction: f64,
    /// Envelope position margin inside the joint limits (deg), [0, 20].
    /// Default 3.
    pub envelope_position_margin_deg: f64,
    /// Envelope velocity limits as a fraction of the data sheet, (0, 1].
    /// Default 0.9.
    pub envelope_velocity_fraction: f64,
    /// Envelope acceleration limits as a fraction of the model's, (0, 1].
    /// Default 0.9.
    pub envelope_acceleration_fraction: f64,
    /// Clearance of the workspace box around the bins (m), [0, 0.5].
    /// Default 0.1.
    pub workspace_clearance_m: f64,
    /// Lowest tool height above the lowest bin floor (m), [0, 0.2].
    /// Default 0.005.
    pub workspace_floor_margin_m: f64,
    /// Top of the workspace box in the base frame (m), (floor, 1.5].
    /// Default 0.7.
    pub workspace_top_m: f64,
    /// Flange to cup tip (m), [0.01, 0.5]. Default 0.14.
    pub tool_length_m: f64,
    /// Command cycles a setpoint stream may starve before the watchdog
    /// stops, 1..=1000. Default 20 (100 ms at 5 ms).
    pub watchdog_cycles: u32,
    /// BOOLEAN output of the suction valve. Default "Suction.VacuumOn".
    pub valve_output: String,
    /// ANALOG input of the vacuum pressure (bar). Default "Vacuum.Pressure".
    pub pressure_input: String,
    /// Vacuum ok at or below this pressure (bar), [-1, 0]. Default -0.5.
    pub vacuum_ok_below_bar: f64,
    /// What a vacuum loss while holding does: "stop" (a fault), "report"
    /// (`lost_object`, the run goes on) or "by_phase" (with the cup inside
    /// a bin, e.g. during a placement push or a correction in the goal bin,
    /// as "report": an outcome the pipeline handles, as in simulation;
    /// carrying over free space, as "stop"). Default "by_phase".
    pub vacuum_lost: VacuumLostPolicy,
    /// Wait after opening the valve (s), [0, 5]. Default 0.06.
    pub suction_settle_s: f64,
    /// Motion budget: planned duration times this plus 1 s, [1, 100].
    /// Default 2.
    pub motion_timeout_factor: f64,
    /// Most time to reach COMMANDING_ACTIVE at start (s), (0, 600].
    /// Default 10.
    pub bring_up_timeout_s: f64,
    /// The emulated cell.
    pub emulator: EmulatorSection,
}

impl Default for HardwareConfig {
    fn default() -> Self {
        HardwareConfig {
            fri_bind: "0.0.0.0:30200".into(),
            send_period_ms: 5,
            receive_timeout_ms: 10,
            connection_timeout_cycles: 10,
            min_quality: "fair".into(),
            max_reply_lag: 3,
            cartesian_speed_mps: 0.2,
            speed_cap_mps: 0.275,
            planning_velocity_fraction: 0.5,
            planning_acceleration_fraction: 0.5,
            envelope_position_margin_deg: 3.0,
            envelope_velocity_fraction: 0.9,
            envelope_acceleration_fraction: 0.9,
            workspace_clearance_m: 0.1,
            workspace_floor_margin_m: 0.005,
            workspace_top_m: 0.7,
            tool_length_m: 0.14,
            watchdog_cycles: 20,
            valve_output: IO_VALVE.into(),
            pressure_input: IO_VACUUM_PRESSURE.into(),
            vacuum_ok_below_bar: -0.5,
            vacuum_lost: VacuumLostPolicy::ByPhase,
            suction_settle_s: 0.06,
            motion_timeout_factor: 2.0,
            bring_up_timeout_s: 10.0,
            emulator: EmulatorSection::default(),
        }
    }
}

fn range(field: &str, v: f64, lo: f64, hi: f64, lo_open: bool) -> HwResult<()> {
    let ok = v.is_finite() && (if lo_open { v > lo } else { v >= lo }) && v <= hi;
    if ok {
        Ok(())
    } else {
        let l = if lo_open { "(" } else { "[" };
        Err(HwError::config(field, v, format!("{l}{lo}, {hi}]")))
    }
}

fn irange(field: &str, v: u32, lo: u32, hi: u32) -> HwResult<()> {
    if (lo..=hi).contains(&v) {
        Ok(())
    } else {
        Err(HwError::config(field, v, format!("{lo}..={hi}")))
    }
}

/// `TpError` of a hardware configuration error (same field/got/allowed).
pub fn to_tp(e: HwError) -> TpError {
    match e {
        HwError::Config {
            field,
            got,
            allowed,
        } => TpError::Config {
            field,
            got,
            allowed,
        },
        HwError::Io(m) => TpError::Io(m),
        other => TpError::Command(other.to_string()),
    }
}

impl HardwareConfig {
    /// Parse a TOML file of its own (fields at the top level).
    pub fn from_toml_str(s: &str) -> TpResult<Self> {
        let c: HardwareConfig =
            toml::from_str(s).map_err(|e| prefixed("hardware config", TpError::toml(s, &e)))?;
        c.validate().map_err(to_tp)?;
        Ok(c)
    }

    /// The documented defaults as TOML.
    pub fn to_toml_string(&self) -> String {
        toml::to_string(self).unwrap_or_default()
    }

    /// The connection quality named by `min_quality`.
    pub fn min_quality(&self) -> HwResult<ConnectionQuality> {
        match self.min_quality.as_str() {
            "poor" => Ok(ConnectionQuality::Poor),
            "fair" => Ok(ConnectionQuality::Fair),
            "good" => Ok(ConnectionQuality::Good),
            "excellent" => Ok(ConnectionQuality::Excellent),
            other => Err(HwError::config(
                "hardware.min_quality",
                other,
                "poor, fair, good, excellent",
            )),
        }
    }

    /// Check every field (the error names the field and the allowed range).
    pub fn validate(&self) -> HwResult<()> {
        self.fri_bind
            .parse::<std::net::SocketAddr>()
            .map_err(|_| HwError::config("hardware.fri_bind", &self.fri_bind, "IP:PORT"))?;
        irange("hardware.send_period_ms", self.send_period_ms, 1, 100)?;
        irange(
            "hardware.receive_timeout_ms",
            self.receive_timeout_ms,
            1,
            1000,
        )?;
        irange(
            "hardware.connection_timeout_cycles",
            self.connection_timeout_cycles,
            1,
            1000,
        )?;
        self.min_quality()?;
        irange("hardware.max_reply_lag", self.max_reply_lag, 0, 100)?;
        range("hardware.speed_cap_mps", self.speed_cap_mps, 0.0, 1.0, true)?;
        range(
            "hardware.cartesian_speed_mps",
            self.cartesian_speed_mps,
            0.0,
            self.speed_cap_mps,
            true,
        )?;
        range(
            "hardware.envelope_velocity_fraction",
            self.envelope_velocity_fraction,
            0.0,
            1.0,
            true,
        )?;
        range(
            "hardware.envelope_acceleration_fraction",
            self.envelope_acceleration_fraction,
            0.0,
            1.0,
            true,
        )?;
        range(
            "hardware.planning_velocity_fraction",
            self.planning_velocity_fraction,
            0.0,
            self.envelope_velocity_fraction,
            true,
        )?;
        range(
            "hardware.planning_acceleration_fraction",
            self.planning_acceleration_fraction,
            0.0,
            self.envelope_acceleration_fraction,
            true,
        )?;
        range(
            "hardware.envelope_position_margin_deg",
            self.envelope_position_margin_deg,
            0.0,
            20.0,
            false,
        )?;
        range(
            "hardware.workspace_clearance_m",
            self.workspace_clearance_m,
            0.0,
            0.5,
            false,
        )?;
        range(
            "hardware.workspace_floor_margin_m",
            self.workspace_floor_margin_m,
            0.0,
            0.2,
            false,
        )?;
        range(
            "hardware.workspace_top_m",
            self.workspace_top_m,
            -1.5,
            1.5,
            false,
        )?;
        range(
            "hardware.tool_length_m",
            self.tool_length_m,
            0.01,
            0.5,
            false,
        )?;
        irange("hardware.watchdog_cycles", self.watchdog_cycles, 1, 1000)?;
        for (f, v) in [
            ("hardware.valve_output", &self.valve_output),
            ("hardware.pressure_input", &self.pressure_input),
        ] {
            if v.is_empty() || v.len() > 256 {
                return Err(HwError::config(f, v, "an IO name of 1..=256 characters"));
            }
        }
        range(
            "hardware.vacuum_ok_below_bar",
            self.vacuum_ok_below_bar,
            -1.0,
            0.0,
            false,
        )?;
        range(
            "hardware.suction_settle_s",
            self.suction_settle_s,
            0.0,
            5.0,
            false,
        )?;
        range(
            "hardware.motion_timeout_factor",
            self.motion_timeout_factor,
            1.0,
            100.0,
            false,
        )?;
        range(
            "hardware.bring_up_timeout_s",
            self.bring_up_timeout_s,
            0.0,
            600.0,
            true,
        )?;
        irange(
            "hardware.emulator.send_period_ms",
            self.emulator.send_period_ms,
            1,
            100,
        )?;
        range(
            "hardware.emulator.packet_loss",
            self.emulator.packet_loss,
            0.0,
            0.5,
            false,
        )?;
        let period = f64::from(self.emulator.send_period_ms);
        if !(self.emulator.jitter_ms.is_finite()
            && (0.0..period).contains(&self.emulator.jitter_ms))
        {
            return Err(HwError::config(
                "hardware.emulator.jitter_ms",
                self.emulator.jitter_ms,
                format!("[0, {period}) (less than hardware.emulator.send_period_ms)"),
            ));
        }
        Ok(())
    }

    /// The envelope around the bins of `cell`.
    pub fn envelope(&self, cell: &CellConfig) -> HwResult<EnvelopeConfig> {
        let base_from_world = cell.robot.base_pose.pose().inverse();
        let foot = |b: &BinConfig| {
            let p = base_from_world * b.pose.pose();
            let (hx, hy) = (b.inner_size_m[0] / 2.0, b.inner_size_m[1] / 2.0);
            let mut lo = [f64::INFINITY; 3];
            let mut hi = [f64::NEG_INFINITY; 3];
            for (sx, sy) in [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)] {
                let q = p * Point3::new(sx * hx, sy * hy, 0.0);
                for k in 0..3 {
                    lo[k] = lo[k].min(q[k]);
                    hi[k] = hi[k].max(q[k]);
                }
            }
            BinFootprint {
                center_m: [0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1]), lo[2]],
                inner_size_m: [hi[0] - lo[0], hi[1] - lo[1]],
            }
        };
        let mut env = EnvelopeConfig::around_bins(
            &[foot(&cell.init_bin), foot(&cell.goal_bin)],
            self.workspace_clearance_m,
            self.workspace_floor_margin_m,
            self.workspace_top_m,
            self.speed_cap_mps,
        )?;
        let mut model = IiwaModel::iiwa14();
        model.tool = SuctionTool {
            length_m: self.tool_length_m,
        };
        env.model = model;
        env.limits = JointLimits::iiwa14().with_margins(
            self.envelope_position_margin_deg.to_radians(),
            self.envelope_velocity_fraction,
            self.envelope_acceleration_fraction,
        )?;
        Ok(env)
    }

    /// The adapter configuration and the cell options for `cell`.
    pub fn adapter(
        &self,
        cell: &CellConfig,
        dry_run: bool,
    ) -> HwResult<(AdapterConfig, HardwareCellOptions)> {
        self.validate()?;
        let envelope = self.envelope(cell)?;
        let planning = JointLimits::iiwa14().with_margins(
            0.0,
            self.planning_velocity_fraction,
            self.planning_acceleration_fraction,
        )?;
        let cfg = AdapterConfig {
            envelope,
            client: ClientOptions {
                min_quality: self.min_quality()?,
                max_reply_lag: self.max_reply_lag,
                timeout_cycles: self.connection_timeout_cycles,
            },
            planning,
            cartesian_speed_mps: self.cartesian_speed_mps,
            // plans keep 2° more than the envelope's position margin
            cartesian: CartesianPathOptions {
                margin_rad: (self.envelope_position_margin_deg + 2.0).to_radians(),
                // the whole arm-angle circle may be searched where keeping
                // the previous knot's arm angle leaves the limits
                psi_window_rad: std::f64::consts::PI,
                ..CartesianPathOptions::default()
            },
            watchdog_cycles: self.watchdog_cycles,
            vacuum: VacuumConfig {
                valve_output: self.valve_output.clone(),
                pressure_input: self.pressure_input.clone(),
                ok_below_bar: self.vacuum_ok_below_bar,
            },
            dry_run,
        };
        let wall_top = [&cell.init_bin, &cell.goal_bin]
            .iter()
            .map(|b| b.pose.xyz_m[2] + b.wall_height_m)
            .fold(f64::NEG_INFINITY, f64::max);
        let largest = cell
            .objects
            .iter()
            .flat_map(|o| o.size_m)
            .fold(0.0, f64::max);
        let opts = HardwareCellOptions {
            world_from_base: cell.robot.base_pose.pose(),
            swing_min_z_m: wall_top + largest + 0.02,
            motion_timeout_factor: self.motion_timeout_factor,
            suction_settle_s: self.suction_settle_s,
            bring_up_timeout_s: self.bring_up_timeout_s,
            vacuum_lost: self.vacuum_lost,
            vacuum_loss_zones: [("goal", &cell.goal_bin), ("init", &cell.init_bin)].map(
                |(name, b)| {
                    Some(BinZone::of_bin(
                        name,
                        b.pose.pose(),
                        b.inner_size_m,
                        b.wall_thickness_m,
                        b.wall_height_m,
                        largest,
                    ))
                },
            ),
            tick_s: f64::from(self.send_period_ms) * 1e-3,
            ..HardwareCellOptions::default()
        };
        Ok((cfg, opts))
    }
}

/// `e` with its parse message prefixed by `what`.
fn prefixed(what: &str, e: TpError) -> TpError {
    match e {
        TpError::Parse(m) => TpError::Parse(format!("{what}: {m}")),
        other => other,
    }
}

/// Split a cell config that may carry a `[hardware]` section: the cell
/// (validated by the simulator's rules) and the hardware settings (defaults
/// when absent).
pub fn split_cell_toml(text: &str) -> TpResult<(CellConfig, HardwareConfig)> {
    let mut table: toml::Table =
        toml::from_str(text).map_err(|e| prefixed("cell config", TpError::toml(text, &e)))?;
    let hw = match table.remove("hardware") {
        None => HardwareConfig::default(),
        Some(toml::Value::Table(t)) => {
            let c: HardwareConfig = t.try_into().map_err(|e: toml::de::Error| {
                TpError::Parse(format!("[hardware]: {}", e.message()))
            })?;
            c.validate().map_err(to_tp)?;
            c
        }
        Some(_) => {
            return Err(TpError::config(
                "hardware",
                "not a table",
                "a [hardware] table",
            ))
        }
    };
    let rest = toml::to_string(&table).map_err(|e| TpError::Parse(e.to_string()))?;
    Ok((CellConfig::from_toml_str(&rest)?, hw))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_reproduce_the_default_cell_envelope() {
        let hw = HardwareConfig::default();
        hw.validate().unwrap();
        let env = hw.envelope(&CellConfig::default()).unwrap();
        let d = EnvelopeConfig::default_cell();
        for k in 0..3 {
            assert!((env.workspace_min_m[k] - d.workspace_min_m[k]).abs() < 1e-9);
            assert!((env.workspace_max_m[k] - d.workspace_max_m[k]).abs() < 1e-9);
        }
        assert_eq!(env.limits, d.limits);
        let (a, o) = hw.adapter(&CellConfig::default(), false).unwrap();
        let d = crate::lifecycle::AdapterConfig::default();
        assert_eq!(a.planning, d.planning);
        assert_eq!(a.client, d.client);
        assert_eq!(a.vacuum, d.vacuum);
        assert_eq!(a.cartesian_speed_mps, d.cartesian_speed_mps);
        assert_eq!(a.watchdog_cycles, d.watchdog_cycles);
        assert!((a.cartesian.margin_rad - d.cartesian.margin_rad).abs() < 1e-12);
        assert_eq!(o.tick_s, 0.005);
    }

    /// One name per switch: `camera_noise`, as in the gym options; the older
    /// key `sensor_noise` still reads.
    #[test]
    fn camera_noise_has_one_name_and_reads_the_old_key() {
        for key in ["camera_noise", "sensor_noise"] {
            let hw = HardwareConfig::from_toml_str(&format!("[emulator]\n{key} = false")).unwrap();
            assert!(!hw.emulator.camera_noise, "{key}");
        }
        assert!(HardwareConfig::default().emulator.camera_noise);
    }

    #[test]
    fn bad_values_name_field_and_range() {
        let e = HardwareConfig::from_toml_str("cartesian_speed_mps = 0.5").unwrap_err();
        assert_eq!(
            e,
            TpError::Config {
                field: "hardware.cartesian_speed_mps".into(),
                got: "0.5".into(),
                allowed: "(0, 0.275]".into()
            }
        );
        let e = HardwareConfig::from_toml_str("min_quality = \"great\"").unwrap_err();
        assert!(e.to_string().contains("hardware.min_quality"), "{e}");
        let e = HardwareConfig::from_toml_str("[emulator]\npacket_loss = 0.9").unwrap_err();
        assert!(
            e.to_string().contains("hardware.emulator.packet_loss"),
            "{e}"
        );
        assert!(HardwareConfig::from_toml_str("colour = 1").is_err());
        assert!(HardwareConfig::from_toml_str("vacuum_lost = \"report\"").is_ok());
    }

    #[test]
    fn cell_toml_with_a_hardware_section() {
        let text = format!(
            "{}\n[hardware]\nvacuum_lost = \"report\"\nsend_period_ms = 4\n",
            CellConfig::default().to_toml_string()
        );
        let (cell, hw) = split_cell_toml(&text).unwrap();
        assert_eq!(cell, CellConfig::default());
        assert_eq!(hw.vacuum_lost, VacuumLostPolicy::Report);
        assert_eq!(hw.send_period_ms, 4);
        let (_, hw) = split_cell_toml(&CellConfig::default().to_toml_string()).unwrap();
        assert_eq!(hw, HardwareConfig::default());
        let bad = format!(
            "{}\n[hardware]\nwatchdog_cycles = 0\n",
            CellConfig::default().to_toml_string()
        );
        assert!(split_cell_toml(&bad)
            .unwrap_err()
            .to_string()
            .contains("hardware.watchdog_cycles"));
    }

    #[test]
    fn the_committed_example_parses_to_the_defaults() {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../config/hardware.toml");
        let text = std::fs::read_to_string(path).expect("config/hardware.toml");
        assert_eq!(
            HardwareConfig::from_toml_str(&text).unwrap(),
            HardwareConfig::default()
        );
    }
}
