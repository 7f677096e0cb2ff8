//! The contract of `CellError::Unreachable` for the scripted pipelines: a
//! cell that refuses a motion before moving (out of the arm's reach) costs
//! the pipeline that target only. Here a simulated cell refuses every motion
//! with a waypoint low over one goal slot: the pipeline skips that slot
//! (counted as `unreachable`), fills the others and ends `unreachable` when
//! only the refused slot is left, without any other cell error.

use tightpack_env::arrangement::{plan_grid, StableFace};
use tightpack_env::config::CellConfig;
use tightpack_env::geom::Pose;
use tightpack_scripted::cell::{CameraId, Capture, Cell, CellError, MotionOutcome, Waypoint};
use tightpack_scripted::noise::NoiseLevel;
use tightpack_scripted::pipeline::{
    run_policy, FailureReason, PackingTask, PipelineParams, PipelineVersion, ScriptedPipeline,
};
use tightpack_scripted::sim_cell::{SimCell, SimCellOptions};

mod pile_support;

/// A [`SimCell`] that refuses, before moving, every motion with a waypoint
/// within `radius_m` (horizontally) of `xy` and below `below_z_m`.
struct Refusing {
    inner: SimCell,
    xy: [f64; 2],
    radius_m: f64,
    below_z_m: f64,
    refused: usize,
}

impl Refusing {
    fn refuses(&self, p: &Pose) -> bool {
        let t = p.translation.vector;
        (t.x - self.xy[0]).hypot(t.y - self.xy[1]) < self.radius_m && t.z < self.below_z_m
    }
}

impl Cell for Refusing {
    fn move_through(&mut self, waypoints: &[Waypoint]) -> Result<MotionOutcome, CellError> {
        if let Some(i) = waypoints.iter().position(|w| self.refuses(&w.pose)) {
            self.refused += 1;
            return Err(CellError::Unreachable(format!(
                "waypoint {} out of reach",
                i + 1
            )));
        }
        self.inner.move_through(waypoints)
    }
    fn suction(&mut self, on: bool) -> Result<bool, CellError> {
        self.inner.suction(on)
    }
    fn vacuum_ok(&self) -> bool {
        self.inner.vacuum_ok()
    }
    fn capture(&mut self, camera: CameraId) -> Result<Capture, CellError> {
        self.inner.capture(camera)
    }
    fn hold(&mut self, duration_s: f64) -> Result<(), CellError> {
        self.inner.hold(duration_s)
    }
    fn stop(&mut self) {
        self.inner.stop()
    }
    fn tool_pose(&self) -> Pose {
        self.inner.tool_pose()
    }
    fn elapsed_ticks(&self) -> u64 {
        self.inner.elapsed_ticks()
    }
    fn tick_s(&self) -> f64 {
        self.inner.tick_s()
    }
}

fn run(v: PipelineVersion, count: usize, seed: u64, refused_slot: usize) {
    let cfg = CellConfig::default();
    let world = pile_support::random_pile(&cfg, count, seed);
    let target = plan_grid(
        &cfg.goal_bin,
        cfg.object("soap").unwrap(),
        StableFace::Wide,
        count,
    )
    .unwrap();
    let task = PackingTask::new(&cfg, "soap", target).unwrap();
    let slot = task.target.slots[refused_slot].pose.translation.vector;
    let inner = SimCell::new(
        world,
        SimCellOptions {
            seed,
            noise: NoiseLevel::None,
            ..SimCellOptions::default()
        },
    )
    .unwrap();
    let mut cell = Refusing {
        inner,
        xy: [slot.x, slot.y],
        radius_m: 0.01,
        below_z_m: task.transit_z_m() - 0.005,
        refused: 0,
    };
    let mut p = ScriptedPipeline::new(
        v,
        PipelineParams::paper(&task, NoiseLevel::None),
        NoiseLevel::None,
    );
    let log = run_policy(&mut p, &mut cell, &task, seed, 6 * count);
    eprintln!("{v:?}: {log:?}, {} refused", cell.refused);
    let f = &log.stats.failures;
    assert!(cell.refused >= 1, "the slot was tried");
    assert!(f.get("unreachable").copied().unwrap_or(0) >= 1, "{f:?}");
    assert!(!f.contains_key("cell_error"), "{f:?}");
    assert_eq!(log.terminal_failure, Some(FailureReason::Unreachable));
    assert!(p.refused_slots()[refused_slot]);
    // every other slot was filled (the policy's own record: transfers)
    assert_eq!(log.stats.transfers, count - 1, "{log:?}");
}

#[test]
fn v2_skips_a_refused_slot_and_fills_the_others() {
    run(PipelineVersion::V2, 4, 1, 0);
}

#[test]
fn v5_skips_a_refused_slot_and_fills_the_others() {
    run(PipelineVersion::V5, 4, 1, 1);
}
