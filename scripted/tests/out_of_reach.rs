//! Objects the arm cannot reach end the run with a typed reason, not with
//! the step budget.
//!
//! Reference: `cargo run --release -p tightpack-hardware --example
//! deploy_parity -- --seeds 20` (config/cell-deploy.toml, low noise): on
//! seeds 0, 5 and 9 a bar lies in the far corner of B_init, about 0.80 m
//! from the base axis, beyond the arm's 0.70 m; every step the cell refused
//! its pick before moving and the pipeline asked again until the budget of
//! 54 steps (42-49 refusals). The simulator's free tool reaches everywhere,
//! so simulated runs never take this branch. Here a cell that refuses every
//! pose over B_init stands in for the arm.

use tightpack_env::config::CellConfig;
use tightpack_env::geom::Pose;
use tightpack_env::scenario::{build_scenario, ScenarioConfig};
use tightpack_scripted::cell::{CameraId, Capture, Cell, CellError, MotionOutcome, Waypoint};
use tightpack_scripted::gym::sim_env::scripted_pipeline;
use tightpack_scripted::noise::NoiseLevel;
use tightpack_scripted::pipeline::{
    run_policy, FailureReason, PackingTask, PipelineVersion, REFUSED_PICK_STEPS,
};
use tightpack_scripted::sim_cell::{SimCell, SimCellOptions};

/// A simulated cell whose arm cannot reach over B_init: any motion with a
/// waypoint inside the bin's footprint below `max_z_m` is refused before it
/// moves (as the hardware cell refuses a pose outside the arm's limits).
struct NoReachOverInit {
    sim: SimCell,
    region_xy: [f64; 4],
    max_z_m: f64,
    refused: usize,
}

impl NoReachOverInit {
    fn over_init(&self, p: &Pose) -> bool {
        let t = p.translation.vector;
        let [x0, y0, x1, y1] = self.region_xy;
        t.x >= x0 && t.x <= x1 && t.y >= y0 && t.y <= y1 && t.z < self.max_z_m
    }
}

impl Cell for NoReachOverInit {
    fn move_through(&mut self, waypoints: &[Waypoint]) -> Result<MotionOutcome, CellError> {
        if waypoints.iter().any(|w| self.over_init(&w.pose)) {
            self.refused += 1;
            return Err(CellError::Unreachable("over B_init".into()));
        }
        self.sim.move_through(waypoints)
    }
    fn suction(&mut self, on: bool) -> Result<bool, CellError> {
        self.sim.suction(on)
    }
    fn vacuum_ok(&self) -> bool {
        self.sim.vacuum_ok()
    }
    fn capture(&mut self, camera: CameraId) -> Result<Capture, CellError> {
        self.sim.capture(camera)
    }
    fn hold(&mut self, duration_s: f64) -> Result<(), CellError> {
        self.sim.hold(duration_s)
    }
    fn stop(&mut self) {
        self.sim.stop()
    }
    fn tool_pose(&self) -> Pose {
        self.sim.tool_pose()
    }
    fn elapsed_ticks(&self) -> u64 {
        self.sim.elapsed_ticks()
    }
    fn tick_s(&self) -> f64 {
        self.sim.tick_s()
    }
    fn can_reach(&self, poses: &[Pose]) -> bool {
        !poses.iter().any(|p| self.over_init(p))
    }
}

#[test]
fn a_pile_out_of_reach_ends_the_run_after_a_few_refused_steps_and_nothing_moves() {
    let cell = CellConfig::default();
    let sc = ScenarioConfig::default();
    let seed = 3;
    let scen = build_scenario(&cell, &sc, seed).unwrap();
    let task = PackingTask::new(&cell, &sc.object, scen.target.clone()).unwrap();
    let opts = SimCellOptions {
        noise: NoiseLevel::Low,
        seed,
        ..SimCellOptions::default()
    };
    let sim = SimCell::new(scen.world, opts).unwrap();
    let before = sim.world().object_poses();
    let (region, _) = PackingTask::bin_region(&task.init_bin, 0.0);
    // below the transit height: the arm may pass over the bin, never reach in
    let mut c = NoReachOverInit {
        sim,
        region_xy: region,
        max_z_m: task.transit_z_m() - 0.01,
        refused: 0,
    };
    for v in [PipelineVersion::V1, PipelineVersion::V5] {
        let mut pipe = scripted_pipeline(v, &task, NoiseLevel::Low, seed);
        let refused0 = c.refused;
        let log = run_policy(&mut pipe, &mut c, &task, seed, 54);
        let what = format!("{v:?}: {log:?}");
        assert_eq!(
            log.terminal_failure,
            Some(FailureReason::ObjectsOutOfReach),
            "{what}"
        );
        assert_eq!(log.steps, REFUSED_PICK_STEPS, "{what}");
        assert_eq!(log.stats.picks, 0, "{what}");
        assert_eq!(log.stats.transfers, 0, "{what}");
        // each step asked for every candidate, and was refused each time
        let asked = c.refused - refused0;
        assert!(asked >= REFUSED_PICK_STEPS, "{what}: {asked} refusals");
        assert_eq!(log.stats.failures["unreachable"], asked, "{what}");
    }
    // refusals come before any motion: the pile is where it was
    let after = c.sim.world().object_poses();
    for (a, b) in before.iter().zip(&after) {
        assert!(
            (a.translation.vector - b.translation.vector).norm() < 1e-3,
            "{a:?} -> {b:?}"
        );
    }
}
