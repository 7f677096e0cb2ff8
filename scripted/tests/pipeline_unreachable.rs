//! The contract of `CellError::Unreachable` for the scripted pipelines: a
//! cell that refuses a motion before moving (out of the arm's reach) costs
//! the pipeline that target only. Here a simulated cell refuses every motion
//! with a waypoint low over one goal slot: the pipeline skips that slot
//! (counted as `unreachable`), fills the others and ends `unreachable` when
//! only the refused slot is left, without any other cell error. A pile the
//! cell cannot reach at all ends the run as `objects_out_of_reach` after
//! [`REFUSED_PICK_STEPS`] steps, not at the step budget.

use tightpack_env::config::CellConfig;
use tightpack_env::geom::Pose;
use tightpack_env::scenario::{build_scenario, ScenarioConfig};
use tightpack_scripted::cell::{CameraId, Capture, Cell, CellError, MotionOutcome, Waypoint};
use tightpack_scripted::gym::sim_env::scripted_pipeline;
use tightpack_scripted::noise::NoiseLevel;
use tightpack_scripted::pipeline::{
    run_policy, FailureReason, PackingTask, PipelineParams, PipelineVersion, ScriptedPipeline,
    REFUSED_PICK_STEPS,
};
use tightpack_scripted::sim_cell::{SimCell, SimCellOptions};

mod pile_support;

/// A [`SimCell`] that refuses, before moving, every motion with a waypoint
/// `refuses` names (as the hardware cell refuses a pose outside the arm's
/// limits); [`Cell::can_reach`] answers the same.
struct Refusing {
    inner: SimCell,
    refuses: Box<dyn Fn(&Pose) -> bool>,
    refused: usize,
}

impl Refusing {
    /// Refusing every waypoint within `radius_m` (horizontally) of `xy` and
    /// below `below_z_m`.
    fn around(inner: SimCell, xy: [f64; 2], radius_m: f64, below_z_m: f64) -> Self {
        Self::new(inner, move |p: &Pose| {
            let t = p.translation.vector;
            (t.x - xy[0]).hypot(t.y - xy[1]) < radius_m && t.z < below_z_m
        })
    }

    /// Refusing every waypoint over the region `[x0, y0, x1, y1]` below
    /// `below_z_m`.
    fn over(inner: SimCell, region: [f64; 4], below_z_m: f64) -> Self {
        Self::new(inner, move |p: &Pose| {
            let t = p.translation.vector;
            let [x0, y0, x1, y1] = region;
            t.x >= x0 && t.x <= x1 && t.y >= y0 && t.y <= y1 && t.z < below_z_m
        })
    }

    fn new(inner: SimCell, refuses: impl Fn(&Pose) -> bool + 'static) -> Self {
        Self {
            inner,
            refuses: Box::new(refuses),
            refused: 0,
        }
    }
}

impl Cell for Refusing {
    fn move_through(&mut self, waypoints: &[Waypoint]) -> Result<MotionOutcome, CellError> {
        if let Some(i) = waypoints.iter().position(|w| (self.refuses)(&w.pose)) {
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
    fn can_reach(&self, poses: &[Pose]) -> bool {
        !poses.iter().any(|p| (self.refuses)(p))
    }
}

/// The default task's pile of `seed` on a simulated cell at low noise.
fn default_task_on_sim(
    cell: &CellConfig,
    sc: &ScenarioConfig,
    seed: u64,
) -> (PackingTask, SimCell) {
    let scen = build_scenario(cell, sc, seed).unwrap();
    let task = PackingTask::new(cell, &sc.object, scen.target.clone()).unwrap();
    let opts = SimCellOptions {
        noise: NoiseLevel::Low,
        seed,
        ..SimCellOptions::default()
    };
    (task, SimCell::new(scen.world, opts).unwrap())
}

fn run(v: PipelineVersion, count: usize, seed: u64, refused_slot: usize) {
    let cfg = CellConfig::default();
    let world = pile_support::random_pile(&cfg, count, seed);
    let task = pile_support::soap_grid_task(&cfg, count);
    let slot = task.target.slots[refused_slot].pose.translation.vector;
    let inner = pile_support::sim_cell(world, seed, NoiseLevel::None);
    let mut cell = Refusing::around(inner, [slot.x, slot.y], 0.01, task.transit_z_m() - 0.005);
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

/// Objects the arm cannot reach end the run with a typed reason, not with
/// the step budget. Reference: `cargo run --release -p tightpack-hardware
/// --example deploy_parity -- --seeds 20` (config/cell-deploy.toml, low
/// noise): on seeds 0, 5 and 9 a bar lies in the far corner of B_init, about
/// 0.80 m from the base axis, beyond the arm's 0.70 m; every step the cell
/// refused its pick before moving and the pipeline asked again until the
/// budget of 54 steps (42-49 refusals). The simulator's free tool reaches
/// everywhere, so simulated runs never take this branch. Here the cell
/// refuses every pose low over B_init.
#[test]
fn a_pile_out_of_reach_ends_the_run_after_a_few_refused_steps_and_nothing_moves() {
    let cell = CellConfig::default();
    let sc = ScenarioConfig::default();
    let seed = 3;
    let (task, sim) = default_task_on_sim(&cell, &sc, seed);
    let before = sim.world().object_poses();
    let (region, _) = PackingTask::bin_region(&task.init_bin, 0.0);
    // below the transit height: the arm may pass over the bin, never reach in
    let mut c = Refusing::over(sim, region, task.transit_z_m() - 0.01);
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
    let after = c.inner.world().object_poses();
    for (a, b) in before.iter().zip(&after) {
        assert!(
            (a.translation.vector - b.translation.vector).norm() < 1e-3,
            "{a:?} -> {b:?}"
        );
    }
}

/// An object whose centre lies beyond the arm's reach, with a reachable
/// end, is pulled inwards (an off-centre pick at its reachable end, put
/// back over B_init's centre) instead of ending the run as
/// `objects_out_of_reach`; then every slot is filled. The cell refuses every
/// pose low over B_init farther than `r` from the base axis, with `r` set
/// just inside the farthest object's centre (the pile is chosen, among
/// seeds 0..40, so that this object alone is beyond `r` and its long axis
/// points roughly at the base). Reference, on the emulated deploy cell:
/// `cargo run --release -p tightpack-hardware --example deploy_parity`.
#[test]
fn an_object_beyond_reach_is_pulled_inwards_by_its_reachable_end() {
    let cell = CellConfig::default();
    let sc = ScenarioConfig::default();
    let (seed, r_lim) = (0..40u64)
        .find_map(|seed| {
            let w = build_scenario(&cell, &sc, seed).unwrap().world;
            let mut d: Vec<(f64, Pose)> = w
                .object_poses()
                .into_iter()
                .map(|p| (p.translation.vector.xy().norm(), p))
                .collect();
            d.sort_by(|a, b| b.0.total_cmp(&a.0));
            let (far, pose) = (d[0].0, d[0].1);
            let x = pose.rotation * nalgebra::Vector3::x();
            let radial = pose.translation.vector.xy().normalize();
            let along = (x.xy().dot(&radial)).abs() / x.xy().norm().max(1e-9);
            (d[0].0 - d[1].0 > 0.04 && along > 0.8 && x.z.abs() < 0.3)
                .then_some((seed, far - 0.012))
        })
        .expect("a pile with one far object");
    let (task, sim) = default_task_on_sim(&cell, &sc, seed);
    let (region, _) = PackingTask::bin_region(&task.init_bin, 0.0);
    let low = task.transit_z_m() - 0.01;
    let mut c = Refusing::new(sim, move |p: &Pose| {
        let t = p.translation.vector;
        let [x0, y0, x1, y1] = region;
        t.x >= x0 && t.x <= x1 && t.y >= y0 && t.y <= y1 && t.z < low && t.xy().norm() > r_lim
    });
    let mut pipe = scripted_pipeline(PipelineVersion::V1, &task, NoiseLevel::Low, seed);
    let log = run_policy(&mut pipe, &mut c, &task, seed, 54);
    let what = format!("seed {seed}, r {r_lim:.3}: {log:?}");
    let f = &log.stats.failures;
    assert!(f.get("pulled_inwards").copied().unwrap_or(0) >= 1, "{what}");
    assert_ne!(
        log.terminal_failure,
        Some(FailureReason::ObjectsOutOfReach),
        "{what}"
    );
    assert!(!f.contains_key("cell_error"), "{what}");
    assert_eq!(log.stats.transfers, 9, "{what}");
}
