//! `PackMotion-v0`'s action on the cell (a first piece of deploying that
//! id): the 10 Hz tool-velocity action (`vx`, `vy`, `vz`, `yaw_rate` as
//! fractions of the cell's tool limits, `suction` > 0 on) integrated into a
//! Cartesian tool target, which the cell then reaches through its planner and
//! safety envelope ([`crate::cell::HardwareCell`]: IK, timed joint path, every
//! plan checked against the envelope before any of it is commanded).
//!
//! The integration is the simulator's (`tightpack_scripted::gym::motion`):
//! velocity components pushing out of the workspace box
//! ([`motion::WS_MIN`], [`motion::WS_MAX`]) are zeroed, and the target moves
//! by `v / control_hz`. A motion the cell refuses (`CellError::Unreachable`:
//! no feasible plan, nothing moved) is a held step: the target stays where
//! the tool is and the cell holds for the step period. Faults are returned.
//!
//! Missing for a deployed `PackMotion-v0` (see NOTES): each step is its own
//! planned motion (it starts and ends at rest, so a step takes longer than
//! 0.1 s of robot time; streaming setpoints through the FRI motion controller
//! would follow the velocity), and the env around it (observation with the
//! arm in view, rewards) is not built.

use nalgebra::{UnitQuaternion, Vector3};
use tightpack_cell::{Cell, CellError, Waypoint};
use tightpack_env::config::CellConfig;
use tightpack_env::geom::Pose;
use tightpack_env::{TpError, TpResult};
use tightpack_scripted::gym::motion;

/// What one velocity step did.
#[derive(Debug, Clone, PartialEq)]
pub struct VelocityStep {
    /// A motion was commanded and executed.
    pub moved: bool,
    /// Why the cell refused the step's motion (a held step).
    pub refused: Option<String>,
    /// Robot cycles the step took.
    pub ticks: u64,
}

/// Integrates `PackMotion-v0` actions into tool targets on a cell.
#[derive(Debug, Clone)]
pub struct VelocityCommander {
    target: Pose,
    dt_s: f64,
    max_speed_mps: f64,
    max_yaw_rate_radps: f64,
    suction: bool,
}

impl VelocityCommander {
    /// Start at the cell's tool pose, at `control_hz` (1..=120) with the
    /// tool limits of `cell_cfg`.
    pub fn new(cell: &dyn Cell, cell_cfg: &CellConfig, control_hz: f64) -> TpResult<Self> {
        if !(control_hz.is_finite() && (1.0..=120.0).contains(&control_hz)) {
            return Err(TpError::config("control_hz", control_hz, "[1, 120]"));
        }
        Ok(Self {
            target: cell.tool_pose(),
            dt_s: 1.0 / control_hz,
            max_speed_mps: cell_cfg.tool.max_speed_mps,
            max_yaw_rate_radps: cell_cfg.tool.max_yaw_rate_radps,
            suction: false,
        })
    }

    /// The step period (s): 1 / `control_hz`.
    pub fn dt_s(&self) -> f64 {
        self.dt_s
    }

    /// The integrated tool target.
    pub fn target(&self) -> &Pose {
        &self.target
    }

    /// One step: the action (5 components in [-1, 1], checked) becomes the
    /// next target and the suction state, executed on `cell`.
    pub fn step(&mut self, cell: &mut dyn Cell, action: &[f32]) -> Result<VelocityStep, CellError> {
        if action.len() != 5 {
            return Err(CellError::InvalidCommand(format!(
                "velocity action has {} components, expected 5 (vx, vy, vz, yaw_rate, suction)",
                action.len()
            )));
        }
        if let Some((i, a)) = action
            .iter()
            .enumerate()
            .find(|(_, a)| !(a.is_finite() && (-1.0..=1.0).contains(*a)))
        {
            return Err(CellError::InvalidCommand(format!(
                "velocity action component {i} is {a}, allowed [-1, 1]"
            )));
        }
        let t0 = cell.elapsed_ticks();
        let want = action[4] > 0.0;
        if want != self.suction {
            cell.suction(want)?;
            self.suction = want;
        }
        let p = self.target.translation.vector;
        let mut v =
            Vector3::new(action[0] as f64, action[1] as f64, action[2] as f64) * self.max_speed_mps;
        for k in 0..3 {
            if (p[k] <= motion::WS_MIN[k] && v[k] < 0.0)
                || (p[k] >= motion::WS_MAX[k] && v[k] > 0.0)
            {
                v[k] = 0.0;
            }
        }
        let yaw = action[3] as f64 * self.max_yaw_rate_radps * self.dt_s;
        let mut next = self.target;
        next.translation.vector += v * self.dt_s;
        next.rotation = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw) * next.rotation;
        if v.norm() * self.dt_s < 1e-6 && yaw.abs() < 1e-6 {
            cell.hold(self.dt_s)?;
            return Ok(VelocityStep {
                moved: false,
                refused: None,
                ticks: cell.elapsed_ticks() - t0,
            });
        }
        let speed = v.norm().max(0.01);
        match cell.move_through(&[Waypoint::new(next, speed)]) {
            Ok(_) => {
                self.target = next;
                Ok(VelocityStep {
                    moved: true,
                    refused: None,
                    ticks: cell.elapsed_ticks() - t0,
                })
            }
            Err(CellError::Unreachable(why)) => {
                self.target = cell.tool_pose();
                cell.hold(self.dt_s)?;
                Ok(VelocityStep {
                    moved: false,
                    refused: Some(why),
                    ticks: cell.elapsed_ticks() - t0,
                })
            }
            Err(e) => Err(e),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::deploy::{build_emulated, DeployConfig, DeployPolicy};
    use tightpack_env::scenario::ScenarioConfig;

    /// A short scripted velocity sequence on the emulated cell: down and
    /// sideways move the tool by `v / control_hz` per step; driving on into
    /// the envelope's limit gets refused steps that hold the tool (no fault,
    /// nothing outside the envelope commanded), after which the cell still
    /// moves; bad actions are refused before anything moves.
    #[test]
    fn velocity_steps_move_the_tool_and_refusals_hold() {
        let mut cfg = DeployConfig::new(
            DeployPolicy::Scripted(tightpack_scripted::pipeline::PipelineVersion::V1),
            0,
        );
        cfg.scenario = ScenarioConfig {
            count: 1,
            ..ScenarioConfig::default()
        };
        cfg.emulate = true;
        let (mut cell, _world, _task, _) = build_emulated(&cfg).unwrap();
        let mut vc = VelocityCommander::new(&cell, &cfg.cell, 10.0).unwrap();
        assert!(vc.step(&mut cell, &[0.0; 4]).is_err());
        assert!(vc.step(&mut cell, &[2.0, 0.0, 0.0, 0.0, 0.0]).is_err());
        let max_v = cfg.cell.tool.max_speed_mps;
        let p0 = cell.tool_pose().translation.vector;
        for _ in 0..4 {
            let s = vc.step(&mut cell, &[0.0, 0.0, -0.5, 0.0, -1.0]).unwrap();
            assert!(s.moved && s.refused.is_none(), "{s:?}");
        }
        for _ in 0..4 {
            let s = vc.step(&mut cell, &[0.0, 0.4, 0.0, 0.2, -1.0]).unwrap();
            assert!(s.moved, "{s:?}");
        }
        let p1 = cell.tool_pose().translation.vector;
        let want = Vector3::new(0.0, 4.0 * 0.4 * max_v * 0.1, -4.0 * 0.5 * max_v * 0.1);
        assert!(
            (p1 - p0 - want).norm() < 2e-3,
            "moved {:?}, wanted {want:?}",
            p1 - p0
        );
        // up and out (the workspace box is open upwards to its top, the
        // envelope's box and the arm's reach end first): refused steps hold
        let mut refused = 0;
        let mut why = None;
        for _ in 0..60 {
            let before = cell.tool_pose().translation.vector;
            let s = vc.step(&mut cell, &[-1.0, 0.0, 1.0, 0.0, -1.0]).unwrap();
            if s.refused.is_some() {
                refused += 1;
                why = why.or(s.refused.clone());
                let after = cell.tool_pose().translation.vector;
                assert!((after - before).norm() < 1e-3, "a refused step moved");
                assert!(s.ticks > 0, "a held step takes the step period");
            }
        }
        eprintln!(
            "{refused} refused steps, the first: {why:?}; tool at {:?}",
            cell.tool_pose().translation.vector
        );
        assert!(refused > 0, "nothing refused");
        assert!(cell.fault().is_none(), "{:?}", cell.fault());
        let s = vc.step(&mut cell, &[1.0, 0.0, -1.0, 0.0, -1.0]).unwrap();
        assert!(s.moved, "the cell moves again after refusals: {s:?}");
    }
}
