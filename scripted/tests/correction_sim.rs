//! FINECORRECTION (Alg. 4) in the simulator (Sec. VI-E): a bar placed tilted
//! on its neighbour, and one placed 2 cm off its slot, end within tau of
//! their slots after the corrections, driving `SimWorld`'s tool directly with
//! the execution contract of `tightpack_scripted::correction` (Tilt: side
//! push, suction off; Pull: suction drag with yaw). Perception is the goal
//! camera's rendered depth (noise on) turned into a point cloud; ground truth
//! is read only for the final check.

use nalgebra::{Point3, Translation3, UnitQuaternion, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use tightpack_env::arrangement::{plan_grid, StableFace, TargetArrangement};
use tightpack_env::camera::{DepthCamera, RenderOptions};
use tightpack_env::geom::pose_xyz_rpy;
use tightpack_env::metrics::adi_m;
use tightpack_env::world::SimWorld;
use tightpack_env::{CellConfig, PointCloud, Pose};
use tightpack_scripted::correction::{
    CorrectionAction, CorrectionDecision, CorrectionParams, FineCorrection,
};

const TAU_M: f64 = 0.005;
/// Tick budget of one tool motion (10 s at 240 Hz).
const MOTION_TICKS: u64 = 2400;

struct Bench {
    world: SimWorld,
    camera: DepthCamera,
    target: TargetArrangement,
    rng: ChaCha8Rng,
}

impl Bench {
    fn new(seed: u64) -> Self {
        let cfg = CellConfig::default();
        let world = SimWorld::new(&cfg).unwrap();
        let camera = DepthCamera::new(&cfg.goal_camera).unwrap();
        let target = plan_grid(&cfg.goal_bin, &cfg.objects[0], StableFace::Wide, 9).unwrap();
        Self {
            world,
            camera,
            target,
            rng: ChaCha8Rng::seed_from_u64(seed),
        }
    }

    /// Slot index at grid cell (i along the bin's x, j along its y).
    fn slot(&self, i: usize, j: usize) -> usize {
        let mut xs: Vec<f64> = self
            .target
            .slots
            .iter()
            .map(|s| s.pose.translation.x)
            .collect();
        let mut ys: Vec<f64> = self
            .target
            .slots
            .iter()
            .map(|s| s.pose.translation.y)
            .collect();
        xs.sort_by(f64::total_cmp);
        ys.sort_by(f64::total_cmp);
        xs.dedup_by(|a, b| (*a - *b).abs() < 1e-6);
        ys.dedup_by(|a, b| (*a - *b).abs() < 1e-6);
        self.target
            .slots
            .iter()
            .position(|s| {
                (s.pose.translation.x - xs[i]).abs() < 1e-6
                    && (s.pose.translation.y - ys[j]).abs() < 1e-6
            })
            .unwrap()
    }

    fn capture(&mut self) -> PointCloud {
        let boxes = self.world.scene_boxes();
        let opts = RenderOptions::from_config(&self.world.config().goal_camera);
        let frame = self
            .camera
            .render(&boxes, &opts, &mut self.rng, self.world.time_s());
        self.camera.point_cloud(&frame)
    }

    fn go(&mut self, pose: Pose, speed_mps: f64) {
        self.world.set_tool_speed_limit(speed_mps).unwrap();
        self.world.set_tool_target(pose).unwrap();
        for _ in 0..MOTION_TICKS {
            self.world.step();
            if self.world.tool_at_target() {
                return;
            }
        }
        panic!("tool did not reach {pose:?}");
    }

    /// Execute one action per the module's contract, then return the tool
    /// out of the camera's view and let the scene settle.
    fn execute(&mut self, a: &CorrectionAction) {
        let transit = 0.18;
        let above = |p: &Pose| {
            Pose::from_parts(
                Translation3::new(p.translation.x, p.translation.y, transit),
                p.rotation,
            )
        };
        self.go(above(&a.start), 0.25);
        self.go(a.start, 0.05);
        if a.suction {
            assert!(
                self.world.suction_on(),
                "suction on the top face at {:?}",
                a.start
            );
        }
        let end = Pose::from_parts(
            Translation3::from(a.start.translation.vector + a.push_m),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), a.yaw_rad) * a.start.rotation,
        );
        self.go(end, 0.03);
        if a.suction {
            self.world.suction_off();
        }
        self.go(above(&end), 0.1);
        let home = self.world.config().robot.home_xyz_m;
        self.go(pose_xyz_rpy(home, [0.0; 3]), 0.25);
        self.world.settle(1200);
    }

    /// Alg. 4's loop over the slots in `filled` until NoError or the budget.
    fn correct(&mut self, filled: &[usize]) -> (usize, CorrectionDecision) {
        let mut placed = self.target.clone();
        placed.slots = filled
            .iter()
            .map(|&k| self.target.slots[k].clone())
            .collect();
        let mut fc = FineCorrection::new(CorrectionParams::default(), placed.slots.len());
        for _ in 0..4 * filled.len() {
            let cloud = self.capture();
            match fc.next_action(&cloud, &placed) {
                CorrectionDecision::Act(a) => self.execute(&a),
                other => return (fc.total(), other),
            }
        }
        (fc.total(), CorrectionDecision::BudgetExhausted)
    }

    fn place_exact(&mut self, slot: usize) -> usize {
        let p = self.target.slots[slot].pose;
        let lifted = Pose::from_parts(
            Translation3::new(p.translation.x, p.translation.y, p.translation.z + 0.0005),
            p.rotation,
        );
        self.world.add_object("soap", lifted).unwrap()
    }

    fn error_m(&self, object: usize, slot: usize) -> f64 {
        let s = &self.target.slots[slot];
        adi_m(&s.size_m, &self.world.object_pose(object), &s.pose)
    }
}

#[test]
fn tilted_bar_ends_within_tau() {
    let mut b = Bench::new(1);
    let (sa, sb) = (b.slot(0, 0), b.slot(1, 0));
    let a = b.place_exact(sa);
    // Bar B: its -x end 15 mm up on A's top face, its +x bottom edge on the
    // floor (tilt asin(36 / 95) = 22°).
    let pa = b.target.slots[sa].pose.translation.vector;
    let size = b.target.slots[sb].size_m;
    let (hx, hz) = (size.x / 2.0, size.z / 2.0);
    let th = (2.0 * hz / (2.0 * hx)).asin();
    let edge = Point3::new(pa.x + hx - 0.015, pa.y, 2.0 * hz + 0.001);
    let c = edge
        - Vector3::new(
            -hx * th.cos() - hz * th.sin(),
            0.0,
            hx * th.sin() - hz * th.cos(),
        );
    let bar = b
        .world
        .add_object("soap", pose_xyz_rpy([c.x, c.y, c.z], [0.0, th, 0.0]))
        .unwrap();
    assert!(b.world.settle(2400));
    let tilt0 = (b.world.object_pose(bar).rotation * Vector3::z()).z.acos();
    println!(
        "initial tilt {:.1}°, error {:.1} mm",
        tilt0.to_degrees(),
        1e3 * b.error_m(bar, sb)
    );
    assert!(
        tilt0 > 10f64.to_radians(),
        "the bar rests tilted on its neighbour"
    );
    let (n, d) = b.correct(&[sa, sb]);
    let (ea, eb) = (b.error_m(a, sa), b.error_m(bar, sb));
    println!(
        "{n} corrections ({d:?}); ADI A {:.2} mm, B {:.2} mm",
        1e3 * ea,
        1e3 * eb
    );
    assert_eq!(d, CorrectionDecision::Done);
    assert!(ea <= TAU_M && eb <= TAU_M, "A {ea} B {eb}");
}

#[test]
fn offset_bar_ends_within_tau() {
    let mut b = Bench::new(2);
    let filled: Vec<usize> = [(0, 0), (1, 0), (2, 0), (0, 1), (1, 1)]
        .iter()
        .map(|&(i, j)| b.slot(i, j))
        .collect();
    let mut objs = Vec::new();
    for &s in &filled[..4] {
        objs.push(b.place_exact(s));
    }
    // The centre bar 2 cm off towards the still empty slot on its +x side.
    let sc = filled[4];
    let p = b.target.slots[sc].pose;
    let off = Pose::from_parts(
        Translation3::new(
            p.translation.x + 0.02,
            p.translation.y,
            p.translation.z + 0.0005,
        ),
        p.rotation,
    );
    let bar = b.world.add_object("soap", off).unwrap();
    objs.push(bar);
    assert!(b.world.settle(2400));
    let e0 = b.error_m(bar, sc);
    assert!(e0 > 0.015, "starts 2 cm off: {e0}");
    let (n, d) = b.correct(&filled);
    println!("{n} corrections ({d:?})");
    assert_eq!(d, CorrectionDecision::Done);
    for (o, s) in objs.iter().zip(&filled) {
        let e = b.error_m(*o, *s);
        println!("slot {s}: ADI {:.2} mm", 1e3 * e);
        assert!(e <= TAU_M, "slot {s}: {e}");
    }
}
