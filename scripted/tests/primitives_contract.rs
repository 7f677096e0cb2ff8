//! Contract tests of the primitives (`tightpack_scripted::primitives`), on a
//! mock [`Cell`] that records every command (outcome, parameters honoured,
//! refusals leave the cell unchanged) and on the simulated cell (the
//! outcome against simulator ground truth, which the primitives never see).

use nalgebra::{Point3, UnitQuaternion, Vector3};
use tightpack_env::arrangement::StableFace;
use tightpack_env::config::CellConfig;
use tightpack_env::geom::{pose_xyz_rpy, Pose};
use tightpack_env::world::SimWorld;
use tightpack_scripted::cell::{CameraId, Capture, Cell, CellError, MotionOutcome, Waypoint};
use tightpack_scripted::correction::{CorrectionAction, CorrectionKind};
use tightpack_scripted::noise::NoiseLevel;
use tightpack_scripted::perception::pose::PoseParams;
use tightpack_scripted::perception::{
    estimate_cuboid_pose, face_up, select_pick_point, FaceUp, OrganizedCloud, PickPointParams,
};
use tightpack_scripted::pick::{
    at_height, estimate_held, segments_of, tool_at, wrap_pi, yaw_of, MotionParams, MovedOnly,
};
use tightpack_scripted::pipeline::{cup_twist_lag_rad, PackingTask, PipelineParams};
use tightpack_scripted::primitives::{
    self, CorrectionOutcome, ExecParams, HeldCheck, PickOutcome, PlaceOutcome, PlaceParams,
    PlacementPlan, PushStage, Residual, ToppleOutcome, PLACE_ACTION_LEN,
};
use tightpack_scripted::sim_cell::SimCell;

mod pile_support;

// ---------------------------------------------------------------- mock cell

#[derive(Debug, Clone, PartialEq)]
enum Cmd {
    Move(Vec<Waypoint>),
    Suction(bool),
    Hold(f64),
}

/// A cell whose tool jumps to each motion's last waypoint; it refuses (before
/// moving, recording nothing) every motion with a waypoint `refuse` selects.
struct Mock {
    pose: Pose,
    vacuum: bool,
    seals: bool,
    /// The object comes off the cup during motion number `k` (0-based).
    lose_on_move: Option<usize>,
    refuse: Box<dyn Fn(&Pose) -> bool>,
    log: Vec<Cmd>,
    moves: usize,
}

impl Mock {
    fn at(pose: Pose) -> Self {
        Self {
            pose,
            vacuum: false,
            seals: true,
            lose_on_move: None,
            refuse: Box::new(|_| false),
            log: Vec::new(),
            moves: 0,
        }
    }

    fn moves(&self) -> Vec<&Vec<Waypoint>> {
        self.log
            .iter()
            .filter_map(|c| match c {
                Cmd::Move(w) => Some(w),
                _ => None,
            })
            .collect()
    }
}

impl Cell for Mock {
    fn move_through(&mut self, waypoints: &[Waypoint]) -> Result<MotionOutcome, CellError> {
        tightpack_scripted::cell::validate_waypoints(waypoints)?;
        if waypoints.iter().any(|w| (self.refuse)(&w.pose)) {
            return Err(CellError::Unreachable("mock refuses".into()));
        }
        let lost = self.vacuum && self.lose_on_move == Some(self.moves);
        if lost {
            self.vacuum = false;
        }
        self.moves += 1;
        self.log.push(Cmd::Move(waypoints.to_vec()));
        // the `Cell` contract: a motion that loses its object stops there
        // (here: at its first waypoint, the rest skipped)
        self.pose = if lost {
            waypoints[0].pose
        } else {
            waypoints.last().unwrap().pose
        };
        Ok(MotionOutcome {
            reached: !lost,
            ticks: 10,
            final_pose: self.pose,
            path_length_m: 0.0,
            lost_object: lost,
        })
    }
    fn suction(&mut self, on: bool) -> Result<bool, CellError> {
        self.log.push(Cmd::Suction(on));
        self.vacuum = on && self.seals;
        Ok(self.vacuum)
    }
    fn vacuum_ok(&self) -> bool {
        self.vacuum
    }
    fn capture(&mut self, camera: CameraId) -> Result<Capture, CellError> {
        Err(CellError::CameraUnavailable(camera))
    }
    fn hold(&mut self, duration_s: f64) -> Result<(), CellError> {
        self.log.push(Cmd::Hold(duration_s));
        Ok(())
    }
    fn stop(&mut self) {}
    fn tool_pose(&self) -> Pose {
        self.pose
    }
    fn elapsed_ticks(&self) -> u64 {
        10 * self.moves as u64
    }
    fn tick_s(&self) -> f64 {
        1.0 / 240.0
    }
    fn can_reach(&self, poses: &[Pose]) -> bool {
        !poses.iter().any(|p| (self.refuse)(p))
    }
}

fn task_of(cfg: &CellConfig) -> PackingTask {
    pile_support::soap_grid_task(cfg, 9)
}

fn over_init(task: &PackingTask, z: f64) -> Pose {
    let c = task.init_bin.pose.xyz_m;
    tool_at(&Point3::new(c[0], c[1], z), 0.0)
}

fn close(a: &Pose, b: &Pose) -> bool {
    (a.translation.vector - b.translation.vector).norm() < 1e-9
        && a.rotation.angle_to(&b.rotation) < 1e-9
}

#[test]
fn go_home_rises_straight_up_then_moves_home_at_the_transit_height() {
    let task = task_of(&CellConfig::default());
    let start = over_init(&task, 0.08);
    let mut cell = Mock::at(start);
    primitives::go_home(&mut cell, &task, &MotionParams::default()).unwrap();
    let z = task.transit_z_m().max(task.home.translation.z);
    let m = cell.moves();
    assert_eq!(m.len(), 1);
    assert!(close(&m[0][0].pose, &at_height(&start, task.transit_z_m())));
    assert!(close(&cell.pose, &at_height(&task.home, z)));
}

#[test]
fn pick_honours_point_yaw_and_shift_and_reports_the_seal() {
    let task = task_of(&CellConfig::default());
    let m = MotionParams::default();
    let c = task.init_bin.pose.xyz_m;
    let point = Point3::new(c[0] + 0.02, c[1] - 0.03, c[2] + 0.04);
    let shift = [0.004, -0.006];
    let mut cell = Mock::at(over_init(&task, 0.4));
    let out = primitives::pick(&mut cell, &task, &point, 0.3, shift, &m).unwrap();
    assert_eq!(out, PickOutcome::Sealed);
    assert!(cell.vacuum_ok());
    let moves = cell.moves();
    let contact = moves[0].last().unwrap().pose;
    let want = tool_at(
        &Point3::new(point.x + shift[0], point.y + shift[1], point.z - m.press_m),
        0.3,
    );
    assert!(close(&contact, &want), "{contact:?} vs {want:?}");
    assert_eq!(cell.log[1], Cmd::Suction(true));
    assert!((cell.pose.translation.z - task.transit_z_m()).abs() < 1e-12);
    assert!((yaw_of(&cell.pose) - 0.3).abs() < 1e-12);

    // no seal: suction is switched off again and the tool still lifts
    let mut cell = Mock::at(over_init(&task, 0.4));
    cell.seals = false;
    let out = primitives::pick(&mut cell, &task, &point, 0.3, [0.0; 2], &m).unwrap();
    assert_eq!(out, PickOutcome::Missed);
    assert!(!cell.vacuum_ok());
    assert_eq!(cell.log[1..3], [Cmd::Suction(true), Cmd::Suction(false)]);
    assert!((cell.pose.translation.z - task.transit_z_m()).abs() < 1e-12);
}

#[test]
fn press_flat_goes_down_over_the_point_to_below_the_flat_top_and_back_up_with_the_vacuum_off() {
    let task = task_of(&CellConfig::default());
    let ex = ExecParams::default();
    let m = &ex.motion;
    let start = over_init(&task, 0.4);
    let g = task.goal_bin.pose.xyz_m;
    let point = Point3::new(g[0] + 0.05, g[1] - 0.03, 0.07);
    let (flat_top, depth) = (0.036, 0.003);
    let mut cell = Mock::at(start);
    primitives::press_flat(&mut cell, &task, &point, flat_top, depth, &ex).unwrap();
    let moves = cell.moves();
    assert_eq!(moves.len(), 1, "{:?}", cell.log);
    let w = moves[0];
    let transit = task.transit_z_m();
    let xyz = |i: usize| w[i].pose.translation.vector;
    // up to the transit height, over the point, down near it, pressed down
    // at the push speed to depth below the flat top, back up
    assert!((xyz(0).z - transit).abs() < 1e-12);
    assert!((xyz(1) - Vector3::new(point.x, point.y, transit)).norm() < 1e-12);
    assert!((xyz(2).z - (point.z + m.approach_height_m)).abs() < 1e-12);
    assert!((xyz(3) - Vector3::new(point.x, point.y, flat_top - depth)).norm() < 1e-12);
    assert_eq!(w[3].speed_mps, m.push_speed_mps);
    assert!((xyz(4) - xyz(1)).norm() < 1e-12);
    assert!(!cell.log.contains(&Cmd::Suction(true)), "{:?}", cell.log);
    assert!(close(&cell.pose, &w[4].pose));
    // out of reach: refused before moving
    let mut cell = Mock::at(start);
    cell.refuse = Box::new(|_| true);
    let e = primitives::press_flat(&mut cell, &task, &point, flat_top, depth, &ex).unwrap_err();
    assert!(matches!(e, CellError::Unreachable(_)), "{e:?}");
    assert!(cell.log.is_empty() && close(&cell.pose, &start));
}

#[test]
fn a_refused_primitive_leaves_the_cell_unchanged() {
    let task = task_of(&CellConfig::default());
    let ex = ExecParams::default();
    let start = over_init(&task, 0.4);
    let point = Point3::from(start.translation.vector - Vector3::new(0.0, 0.0, 0.3));
    // pick: refused before moving
    let mut cell = Mock::at(start);
    cell.refuse = Box::new(|_| true);
    let out = primitives::pick(&mut cell, &task, &point, 0.0, [0.0; 2], &ex.motion).unwrap();
    assert_eq!(out, PickOutcome::Refused);
    assert!(cell.log.is_empty() && close(&cell.pose, &start) && !cell.vacuum);
    // place: a held object whose transit over B_goal is refused stays held
    let mut cell = Mock::at(start);
    cell.vacuum = true;
    let goal = task.goal_bin.pose.xyz_m;
    cell.refuse = Box::new(move |p| (p.translation.x - goal[0]).abs() < 0.3);
    let tool_from_obj = Pose::from_parts(
        nalgebra::Translation3::new(0.0, 0.0, -task.size_m.min() / 2.0),
        UnitQuaternion::identity(),
    );
    let g = primitives::placement_geometry(&cell, &task, 0, &tool_from_obj);
    let plan = PlacementPlan::Params(PlaceParams::default());
    let out = primitives::place(
        &mut cell,
        &task,
        &g,
        &tool_from_obj,
        &plan,
        &Residual::default(),
        &ex,
    )
    .unwrap();
    assert_eq!(out, PlaceOutcome::Refused);
    assert!(cell.log.is_empty() && close(&cell.pose, &start) && cell.vacuum);
}

fn held_tool_from_obj(task: &PackingTask) -> Pose {
    Pose::from_parts(
        nalgebra::Translation3::new(0.0, 0.0, -task.size_m.min() / 2.0),
        UnitQuaternion::identity(),
    )
}

#[test]
fn place_with_parameters_runs_their_two_push_stages_then_lowers() {
    let task = task_of(&CellConfig::default());
    let ex = ExecParams::default();
    let m = ex.motion;
    let transit = task.transit_z_m();
    let p = PlaceParams {
        high: PushStage {
            offset_m: [0.012, -0.005],
            raise_m: 0.05,
            push_m: [-0.012, 0.004],
        },
        low: PushStage {
            offset_m: [0.008, 0.003],
            raise_m: 0.009,
            push_m: [-0.008, -0.003],
        },
        yaw_correction_rad: 0.0,
    };
    for slot in [0, 4, 8] {
        let mut cell = Mock::at(over_init(&task, transit));
        cell.vacuum = true;
        let tfo = held_tool_from_obj(&task);
        let g = primitives::placement_geometry(&cell, &task, slot, &tfo);
        let out = primitives::place(
            &mut cell,
            &task,
            &g,
            &tfo,
            &PlacementPlan::Params(p),
            &Residual::default(),
            &ex,
        )
        .unwrap();
        assert_eq!(out, PlaceOutcome::Placed { knocked_off: false });
        let moves = cell.moves();
        assert_eq!(moves.len(), 3, "transit, placement, rise");
        assert_eq!(
            moves[0],
            &vec![Waypoint::new(g.above_goal, m.transit_speed_mps)]
        );
        let w = moves[1];
        assert_eq!(w.len(), 7, "per stage: over, down, push; then the lowering");
        let slot_c = task.target.slots[slot].pose.translation.vector;
        let (c, s) = (g.slot_yaw_rad.cos(), g.slot_yaw_rad.sin());
        let rot = |v: [f64; 2]| Vector3::new(c * v[0] - s * v[1], s * v[0] + c * v[1], 0.0);
        // the object's centre (tool pose plus the grasp) at each stage's
        // pre-push point, then pushed by the stage's push, in the slot frame
        let obj = |wp: &Waypoint| (wp.pose * Point3::from(tfo.translation.vector)).coords;
        for (k, st) in [p.high, p.low].iter().enumerate() {
            let pre = slot_c + rot(st.offset_m) + Vector3::z() * st.raise_m;
            assert!(
                (obj(&w[3 * k + 1]) - pre).norm() < 1e-12,
                "stage {k} pre-push"
            );
            let d = w[3 * k + 2].pose.translation.vector - w[3 * k + 1].pose.translation.vector;
            assert!((d - rot(st.push_m)).norm() < 1e-12, "stage {k} push");
            assert_eq!(w[3 * k + 2].speed_mps, m.push_speed_mps);
            // from above: never lower than the previous waypoint before the descent
            assert!(w[3 * k].pose.translation.z >= w[3 * k + 1].pose.translation.z);
        }
        // the push length the plan reports (Fig. 9's push displacement) is
        // the stages' analytic planar lengths, and what the tool travelled
        // at push speed
        let analytic = (0.012f64.hypot(0.004)) + (0.008f64.hypot(0.003));
        let travelled: f64 = (0..2)
            .map(|k| {
                (w[3 * k + 2].pose.translation.vector - w[3 * k + 1].pose.translation.vector)
                    .xy()
                    .norm()
            })
            .sum();
        let reported = PlacementPlan::Params(p).push_distance_m(&g);
        assert!(
            (reported - analytic).abs() < 1e-12,
            "{reported} vs {analytic}"
        );
        assert!((reported - travelled).abs() < 1e-12);
        assert_eq!(PlacementPlan::Lower.push_distance_m(&g), 0.0);
        // lowered at the last push's end to the release height
        let last = &w[6].pose.translation.vector;
        assert!((last.xy() - w[5].pose.translation.vector.xy()).norm() < 1e-12);
        assert!((last.z - g.tool_target.translation.z - m.place_gap_m).abs() < 1e-12);
        // released, settled, risen straight up
        let i = cell
            .log
            .iter()
            .position(|c| *c == Cmd::Suction(false))
            .unwrap();
        assert_eq!(cell.log[i + 1], Cmd::Hold(ex.settle_s));
        assert!(close(&cell.pose, &at_height(&w[6].pose, transit)));
        assert!(!cell.vacuum);
    }
}

/// The pipeline's own TIGHTPUSHPLACE plans, encoded as parameters (and as
/// the f32 action), run the same waypoints within 1e-6 m: the scripted
/// action is no point of discontinuity for a learned placement. A yaw
/// correction turns the tool about the held object's centre.
#[test]
fn tight_push_place_plans_round_trip_through_the_parameters_and_the_action() {
    let task = task_of(&CellConfig::default());
    let ex = ExecParams::default();
    let tfo = Pose::from_parts(
        nalgebra::Translation3::new(0.004, -0.003, -task.size_m.min() / 2.0),
        UnitQuaternion::identity(),
    );
    let run = |plan: &PlacementPlan, slot: usize| {
        let mut cell = Mock::at(over_init(&task, task.transit_z_m()));
        cell.vacuum = true;
        let g = primitives::placement_geometry(&cell, &task, slot, &tfo);
        primitives::place(&mut cell, &task, &g, &tfo, plan, &Residual::default(), &ex).unwrap();
        (g, cell.moves().into_iter().cloned().collect::<Vec<_>>())
    };
    for slot in [0, 5, 7] {
        let g0 = primitives::placement_geometry(
            &Mock::at(over_init(&task, task.transit_z_m())),
            &task,
            slot,
            &tfo,
        );
        let sp = task.target.slots[slot].pose;
        let t = g0.variant.translation.vector;
        let plan = |dx: f64, dy: f64, dz: f64, px: f64, py: f64| {
            let pre = t + Vector3::new(dx, dy, dz);
            let push = Vector3::new(px, py, 0.0);
            tightpack_scripted::push::PushPlan {
                pre_push: Pose::from_parts(pre.into(), g0.variant.rotation),
                push_m: push,
                end: Pose::from_parts((pre + push).into(), g0.variant.rotation),
                expansion_m: 0.0125,
                iterations: 3,
            }
        };
        let plans = vec![
            plan(0.021, -0.013, 0.046, -0.021, 0.013),
            plan(0.011, 0.007, 0.009, -0.011, -0.007),
        ];
        let own = PlacementPlan::Pushes(plans.clone());
        let params = PlaceParams::from_plan(&own, &sp, g0.slot_yaw_rad);
        let mut a = [0.0f32; PLACE_ACTION_LEN];
        params.to_action(&mut a);
        let decoded = PlaceParams::from_action(&a);
        let (_, want) = run(&own, slot);
        for p in [params, decoded] {
            let (_, got) = run(&PlacementPlan::Params(p), slot);
            assert_eq!(got.len(), want.len());
            for (x, y) in got.iter().flatten().zip(want.iter().flatten()) {
                let d = (x.pose.translation.vector - y.pose.translation.vector).norm();
                assert!(d < 1e-6, "slot {slot}: {d} m apart");
                assert!(x.pose.rotation.angle_to(&y.pose.rotation) < 1e-9);
                assert_eq!(x.speed_mps, y.speed_mps);
            }
        }
        // a yaw correction keeps each pre-push point of the object's centre
        let turned = PlaceParams {
            yaw_correction_rad: 0.15,
            ..params
        };
        let (g, got) = run(&PlacementPlan::Params(turned), slot);
        let obj = |wp: &Waypoint| (wp.pose * Point3::from(tfo.translation.vector)).coords;
        for k in 0..2 {
            let (x, y) = (&got[1][3 * k + 1], &want[1][3 * k + 1]);
            assert!((obj(x) - obj(y)).norm() < 1e-6);
            let turn = y.pose.rotation.inverse() * x.pose.rotation;
            assert!((turn.angle() - 0.15).abs() < 1e-9, "{}", turn.angle());
        }
        assert_eq!(g.slot, slot);
    }
}

#[test]
fn place_reports_lost_and_knocked_off_objects() {
    let task = task_of(&CellConfig::default());
    let ex = ExecParams::default();
    let tfo = held_tool_from_obj(&task);
    for (k, want) in [
        (0, PlaceOutcome::Lost),
        (1, PlaceOutcome::Placed { knocked_off: true }),
    ] {
        let mut cell = Mock::at(over_init(&task, task.transit_z_m()));
        cell.vacuum = true;
        cell.lose_on_move = Some(k);
        let g = primitives::placement_geometry(&cell, &task, 0, &tfo);
        let out = primitives::place(
            &mut cell,
            &task,
            &g,
            &tfo,
            &PlacementPlan::Lower,
            &Residual::default(),
            &ex,
        )
        .unwrap();
        assert_eq!(out, want);
        assert!(cell.log.contains(&Cmd::Suction(false)));
        if k == 1 {
            // knocked off while lowering, the cell stopped at the first
            // waypoint: vacuum off, then the rest of the planned lowering
            // from the segment it stopped on, then release and up
            let lowering = match &cell.log[1] {
                Cmd::Move(w) => w.clone(),
                c => panic!("{c:?}"),
            };
            assert_eq!(cell.log[2], Cmd::Suction(false));
            let Cmd::Move(finish) = &cell.log[3] else {
                panic!("{:?}", cell.log[3]);
            };
            assert_eq!(finish.last(), lowering.last());
            assert!(finish.len() <= lowering.len());
            let up = cell.moves().last().unwrap()[0].pose;
            let end = lowering.last().unwrap().pose;
            assert!((up.translation.vector.xy() - end.translation.vector.xy()).norm() < 1e-12);
            assert!((up.translation.z - task.transit_z_m()).abs() < 1e-12);
        }
    }
}

#[test]
fn a_zero_residual_changes_no_waypoint_and_a_placement_residual_shifts_them_all() {
    let task = task_of(&CellConfig::default());
    let ex = ExecParams::default();
    let tfo = held_tool_from_obj(&task);
    let run = |r: &Residual| {
        let mut cell = Mock::at(over_init(&task, task.transit_z_m()));
        cell.vacuum = true;
        let g = primitives::placement_geometry(&cell, &task, 3, &tfo);
        primitives::place(&mut cell, &task, &g, &tfo, &PlacementPlan::Lower, r, &ex).unwrap();
        (cell.log, g)
    };
    let (base, g) = run(&Residual::default());
    let (zero, _) = run(&Residual {
        place_xy_m: [0.0, -0.0],
        ..Residual::default()
    });
    assert_eq!(base, zero, "bit for bit");
    let r = Residual {
        place_xy_m: [0.01, -0.005],
        place_z_m: 0.004,
        ..Residual::default()
    };
    let (shifted, _) = run(&r);
    let (c, s) = (g.slot_yaw_rad.cos(), g.slot_yaw_rad.sin());
    let d = Vector3::new(c * 0.01 + s * 0.005, s * 0.01 - c * 0.005, 0.0);
    let transit = task.transit_z_m();
    // the transit and the lowering (the first two motions) are shifted
    for (a, b) in base.iter().zip(&shifted).take(2) {
        let (Cmd::Move(a), Cmd::Move(b)) = (a, b) else {
            panic!("{a:?}")
        };
        for (wa, wb) in a.iter().zip(b) {
            let mut want = wa.pose.translation.vector + d;
            if wa.pose.translation.z < transit - 0.005 {
                want.z += 0.004;
            }
            assert!((wb.pose.translation.vector - want).norm() < 1e-12);
        }
    }
}

#[test]
fn a_pull_drags_with_suction_and_turns_and_a_refused_one_releases_the_cup() {
    let task = task_of(&CellConfig::default());
    let ex = ExecParams::default();
    let g = task.goal_bin.pose.xyz_m;
    let start = tool_at(&Point3::new(g[0] + 0.03, g[1], g[2] + 0.03), 0.2);
    let action = CorrectionAction {
        kind: CorrectionKind::Pull,
        slot: 0,
        start,
        push_m: Vector3::new(-0.01, 0.004, 0.0),
        yaw_rad: -0.05,
        suction: true,
        error: 0.004,
        overshoot_m: 0.0,
        yaw_overshoot_rad: 0.0,
    };
    let shift = [0.002, 0.001];
    let mut cell = Mock::at(at_height(&start, task.transit_z_m()));
    let out = primitives::correct(&mut cell, &task, &action, shift, &ex).unwrap();
    assert_eq!(out, CorrectionOutcome::Done);
    let s = start.translation.vector + Vector3::new(shift[0], shift[1], 0.0);
    let Cmd::Move(down) = &cell.log[0] else {
        panic!()
    };
    assert!((down[1].pose.translation.vector - s).norm() < 1e-12);
    assert_eq!(cell.log[1], Cmd::Suction(true));
    let Cmd::Move(drag) = &cell.log[2] else {
        panic!()
    };
    assert!((drag[0].pose.translation.vector - (s + action.push_m)).norm() < 1e-12);
    assert!((wrap_pi(yaw_of(&drag[0].pose) - 0.2 + 0.05)).abs() < 1e-12);
    assert_eq!(cell.log[3], Cmd::Suction(false));
    assert_eq!(cell.log.last(), Some(&Cmd::Hold(ex.settle_s)));

    // the drag is refused after the cup sealed: the cup is released
    let end = s + action.push_m;
    let mut cell = Mock::at(at_height(&start, task.transit_z_m()));
    cell.refuse = Box::new(move |p| (p.translation.vector - end).norm() < 1e-6);
    let out = primitives::correct(&mut cell, &task, &action, shift, &ex).unwrap();
    assert_eq!(out, CorrectionOutcome::Refused);
    assert!(!cell.vacuum_ok());
    assert_eq!(cell.log.last(), Some(&Cmd::Suction(false)));
}

#[test]
fn drop_back_put_back_and_set_down_release_where_they_say() {
    let task = task_of(&CellConfig::default());
    let ex = ExecParams::default();
    let wall_top = task.init_bin.pose.xyz_m[2] + task.init_bin.wall_height_m;
    let mut cell = Mock::at(over_init(&task, 0.4));
    cell.vacuum = true;
    primitives::drop_back(&mut cell, &task, &ex).unwrap();
    assert!((cell.pose.translation.z - (wall_top + task.size_m.max() * 0.5)).abs() < 1e-12);
    assert_eq!(cell.log[1..], [Cmd::Suction(false), Cmd::Hold(ex.settle_s)]);

    let g = task.goal_bin.pose.xyz_m;
    let mut cell = Mock::at(tool_at(&Point3::new(g[0], g[1], 0.4), 0.7));
    cell.vacuum = true;
    primitives::put_back(&mut cell, &task, &ex).unwrap();
    let c = task.init_bin.pose.xyz_m;
    let over = cell.moves()[0].last().unwrap().pose;
    assert!((over.translation.x - c[0]).abs() < 1e-12 && (over.translation.y - c[1]).abs() < 1e-12);
    assert!(!cell.vacuum_ok());

    let cur = over_init(&task, 0.3);
    let mut cell = Mock::at(cur);
    cell.vacuum = true;
    primitives::set_down(&mut cell, 0.05, &ex.motion).unwrap();
    assert!((cell.moves()[0][0].pose.translation.z - 0.053).abs() < 1e-12);
    assert!(close(&cell.pose, &cur) && !cell.vacuum_ok());
}

// ---------------------------------------------------------- simulated cell

/// A simulated cell with one soap bar resting at `pose` in B_init.
fn sim_with_bar(cfg: &CellConfig, rpy: [f64; 3], z: f64) -> SimCell {
    let mut world = SimWorld::new(cfg).unwrap();
    let c = cfg.init_bin.pose.xyz_m;
    world
        .add_object(
            "soap",
            pose_xyz_rpy([c[0] + 0.01, c[1] - 0.02, c[2] + z], rpy),
        )
        .unwrap();
    world.settle(2400);
    pile_support::sim_cell(world, 3, NoiseLevel::None)
}

/// Sense B_init and pick its highest object (the pipeline's sensing).
fn sense_and_pick(
    cell: &mut SimCell,
    task: &PackingTask,
) -> (PickOutcome, tightpack_scripted::perception::CuboidEstimate) {
    let m = MotionParams::default();
    primitives::go_home(cell, task, &m).unwrap();
    let cap = cell.capture(CameraId::Init).unwrap();
    let oc = OrganizedCloud::from_capture(&cap);
    let (region, floor) = PackingTask::bin_region(&task.init_bin, 0.0);
    let segs = segments_of(&cap, &oc, floor, region, 200);
    assert!(!segs.is_empty());
    let est = estimate_cuboid_pose(&oc, &segs[0], &task.size_m, &PoseParams::default()).unwrap();
    let pick = select_pick_point(&oc, &est, &PickPointParams::for_cup(task.cup_radius_m)).unwrap();
    let out = primitives::pick(
        cell,
        task,
        &pick.position_m,
        wrap_pi(yaw_of(&est.pose)),
        [0.0; 2],
        &m,
    )
    .unwrap();
    (out, est)
}

#[test]
fn on_the_simulator_pick_check_and_place_put_the_bar_into_its_slot() {
    let cfg = CellConfig::default();
    let task = task_of(&cfg);
    let pp = PipelineParams::paper(&task, NoiseLevel::None);
    let mut cell = sim_with_bar(&cfg, [0.0, 0.0, 0.4], task.size_m.min() / 2.0 + 0.002);
    let (out, pre) = sense_and_pick(&mut cell, &task);
    assert_eq!(out, PickOutcome::Sealed);
    assert_eq!(
        cell.world().attached(),
        Some(0),
        "ground truth: the bar is on the cup"
    );
    let HeldCheck::Held { estimate, .. } =
        primitives::check_held(&mut cell, &task, &pp.held_check(), None).unwrap()
    else {
        panic!("not held")
    };
    let tool = cell.tool_pose();
    let held = primitives::held_pose(estimate.as_ref(), &pre, &tool);
    let truth = cell.world().object_pose(0);
    assert!(
        (held.translation.vector - truth.translation.vector).norm() < 0.005,
        "held estimate {held:?} vs truth {truth:?}"
    );
    let tfo = tool.inverse() * held;
    let slot = 4;
    let g = primitives::placement_geometry(&cell, &task, slot, &tfo);
    let plan = PlacementPlan::Params(PlaceParams {
        high: PushStage {
            raise_m: 0.03,
            ..PushStage::default()
        },
        low: PushStage {
            raise_m: 0.01,
            ..PushStage::default()
        },
        ..PlaceParams::default()
    });
    let out = primitives::place(
        &mut cell,
        &task,
        &g,
        &tfo,
        &plan,
        &Residual::default(),
        &pp.exec(),
    )
    .unwrap();
    assert_eq!(out, PlaceOutcome::Placed { knocked_off: false });
    let placed = cell.world().object_pose(0);
    let want = task.target.slots[slot].pose;
    let err = (placed.translation.vector - want.translation.vector).norm();
    assert!(err < 0.006, "placed {err} m from its slot");
    assert_eq!(face_up(&task.size_m, &placed).0, FaceUp::Wide);
    assert!(!cell.vacuum_ok());
}

#[test]
fn on_the_simulator_topple_turns_a_bar_on_its_side_onto_its_wide_face() {
    let cfg = CellConfig::default();
    let task = task_of(&cfg);
    let pp = PipelineParams::paper(&task, NoiseLevel::None);
    // on its side: the narrow face up
    let mut cell = sim_with_bar(
        &cfg,
        [std::f64::consts::FRAC_PI_2, 0.0, 0.3],
        task.size_m[1] / 2.0 + 0.002,
    );
    assert_eq!(
        face_up(&task.size_m, &cell.world().object_pose(0)).0,
        FaceUp::Narrow
    );
    let (out, pre) = sense_and_pick(&mut cell, &task);
    assert_eq!(out, PickOutcome::Sealed);
    let HeldCheck::Held { estimate, capture } =
        primitives::check_held(&mut cell, &task, &pp.held_check(), None).unwrap()
    else {
        panic!("not held")
    };
    let tool = cell.tool_pose();
    let held = primitives::held_pose(estimate.as_ref(), &pre, &tool);
    assert_ne!(face_up(&task.size_m, &held).0, FaceUp::Wide);
    let (hash, ticks) = (cell.world().state_hash(), cell.elapsed_ticks());
    let plan =
        primitives::plan_topple_on(&cell, &task, &capture, &held, &tool, &pp.topple, &pp.motion)
            .unwrap();
    assert!(!plan.tool_arc.is_empty(), "APPLYOFFSET moves along the arc");
    assert_eq!(
        (hash, ticks),
        (cell.world().state_hash(), cell.elapsed_ticks()),
        "planning moves nothing"
    );
    let out = primitives::execute_topple(&mut cell, &task, &plan, &pp.exec()).unwrap();
    assert_eq!(out, ToppleOutcome::Toppled);
    assert_eq!(
        face_up(&task.size_m, &cell.world().object_pose(0)).0,
        FaceUp::Wide
    );
    assert!(!cell.vacuum_ok());
}

/// `reachable_off_centre_pick` (pulling an object beyond the arm's reach
/// inwards): it moves nothing, tries points along the top face's long axis
/// nearest the centre first, keeps the cup `margin` inside the face, and
/// returns the first point whose approach, contact and lift poses the cell
/// can reach (or none).
#[test]
fn an_off_centre_pick_point_is_the_nearest_reachable_one_on_the_top_face() {
    let task = task_of(&CellConfig::default());
    let ex = ExecParams::default();
    let start = over_init(&task, 0.4);
    // a soap bar on its wide face, long axis along world x, top at z = 0.036
    let c = Point3::new(0.6, 0.3, task.size_m.min() / 2.0);
    let est = tightpack_scripted::perception::CuboidEstimate {
        pose: Pose::from_parts(c.coords.into(), UnitQuaternion::identity()),
        face_up: FaceUp::Wide,
        tilt_rad: 0.0,
        top_pixels: vec![],
        top_normal: Vector3::z(),
        top_center_m: Point3::new(c.x, c.y, task.size_m.min()),
        rms_m: 0.0,
        num_points: 0,
        outline_cost_m: 0.0,
        model: 0,
    };
    let margin = 0.005;
    let reach = task.size_m.x / 2.0 - task.cup_radius_m - margin;
    // only x <= limit is reachable (the base lies towards -x)
    let run = |limit: f64| {
        let mut cell = Mock::at(start);
        cell.refuse = Box::new(move |p| p.translation.x > limit + 1e-12);
        let p = primitives::reachable_off_centre_pick(&cell, &task, &est, 0.0, &ex.motion, margin);
        assert!(
            cell.log.is_empty() && close(&cell.pose, &start),
            "moves nothing"
        );
        p.map(|(p, yaw)| {
            assert_eq!(yaw, 0.0, "the yaw asked for when it is reachable");
            p
        })
    };
    // the centre is reachable: the nearest tried point is half way, towards -x
    // (the +x one is refused)
    let p = run(0.6).unwrap();
    assert!(
        (p.x - (0.6 - 0.5 * reach)).abs() < 1e-12 && p.y == 0.3,
        "{p:?}"
    );
    assert_eq!(p.z, task.size_m.min());
    // only the far end of the face is reachable
    let p = run(0.6 - 0.9 * reach).unwrap();
    assert!((p.x - (0.6 - reach)).abs() < 1e-12, "{p:?}");
    // beyond the cup's reach on the face: none
    assert!(run(0.6 - 1.01 * reach).is_none());
    // a face too short for the cup and the margin: none
    let big = task.size_m.x;
    let mut cell = Mock::at(start);
    cell.refuse = Box::new(|_| false);
    assert!(
        primitives::reachable_off_centre_pick(&cell, &task, &est, 0.0, &ex.motion, big).is_none()
    );
}

/// `pull_inwards`: over the point at the pull height, down, suction, back
/// up, over B_init's centre at that height, dropped back there; a refused
/// first motion leaves the cell unchanged; a cup that does not seal is
/// released and nothing is carried.
#[test]
fn pull_inwards_picks_low_and_drops_the_object_over_the_bin_centre() {
    let task = task_of(&CellConfig::default());
    let ex = ExecParams::default();
    let m = &ex.motion;
    let start = over_init(&task, 0.4);
    let low = primitives::pull_height_m(&task);
    assert!(low < task.transit_z_m() && low > task.init_bin.wall_height_m + task.size_m.max());
    let p = Point3::new(0.62, 0.4, 0.036);
    let mut cell = Mock::at(start);
    let out = primitives::pull_inwards(&mut cell, &task, &p, 0.3, &ex).unwrap();
    assert_eq!(out, PickOutcome::Sealed);
    let moves = cell.moves();
    let first = moves[0];
    assert!(close(
        &first[0].pose,
        &tool_at(&Point3::new(p.x, p.y, low), 0.3)
    ));
    assert!(close(
        &first[1].pose,
        &tool_at(&Point3::new(p.x, p.y, p.z + m.approach_height_m), 0.3)
    ));
    assert!(close(
        &first[2].pose,
        &tool_at(&Point3::new(p.x, p.y, p.z - m.press_m), 0.3)
    ));
    assert_eq!(cell.log[1], Cmd::Suction(true));
    assert!(close(
        &moves[1][0].pose,
        &tool_at(&Point3::new(p.x, p.y, low), 0.3)
    ));
    let c = task.init_bin.pose.xyz_m;
    assert!(close(
        &moves[2][0].pose,
        &tool_at(&Point3::new(c[0], c[1], low), 0.3)
    ));
    // then drop_back: lowered over the centre and released
    assert!(cell.log.contains(&Cmd::Suction(false)) && !cell.vacuum);
    let last = cell.pose.translation.vector;
    assert!((last.x - c[0]).abs() < 1e-12 && (last.y - c[1]).abs() < 1e-12 && last.z < low);
    // refused before moving
    let mut cell = Mock::at(start);
    cell.refuse = Box::new(move |q| q.translation.x > 0.6);
    assert_eq!(
        primitives::pull_inwards(&mut cell, &task, &p, 0.3, &ex).unwrap(),
        PickOutcome::Refused
    );
    assert!(cell.log.is_empty() && close(&cell.pose, &start));
    // no seal: released, back up over the point, nothing carried
    let mut cell = Mock::at(start);
    cell.seals = false;
    assert_eq!(
        primitives::pull_inwards(&mut cell, &task, &p, 0.3, &ex).unwrap(),
        PickOutcome::Missed
    );
    assert_eq!(cell.moves().len(), 2);
    assert!(close(&cell.pose, &tool_at(&Point3::new(p.x, p.y, low), 0.3)) && !cell.vacuum);
}

/// The post-pick check's second look (issue 15's double-lift retry loop):
/// a box standing beside the picked bar, its top above B_init's rim near the
/// tool, is in the held segment and fails the paper's one-box test, but it
/// did not move since the pick's sensing capture, so with that capture the
/// check holds the bar (and estimates it without the bystander); a box that
/// rose with the bar (a rider) is still a double lift.
#[test]
fn on_the_simulator_a_static_bystander_is_no_double_lift_but_a_rider_is() {
    let cfg = CellConfig::default();
    let task = task_of(&cfg);
    let pp = PipelineParams::paper(&task, NoiseLevel::None);
    let mut world = SimWorld::new(&cfg).unwrap();
    let c = cfg.init_bin.pose.xyz_m;
    let bar_z = task.size_m.min() / 2.0 + 0.002;
    world
        .add_object("soap", pose_xyz_rpy([c[0], c[1], c[2] + bar_z], [0.0; 3]))
        .unwrap();
    // a toothpaste box (0.19 m long) standing on its end 7.5 cm beside it
    let tooth = world
        .add_object(
            "toothpaste",
            pose_xyz_rpy(
                [c[0], c[1] + 0.075, c[2] + 0.095 + 0.002],
                [0.0, std::f64::consts::FRAC_PI_2, 0.0],
            ),
        )
        .unwrap();
    world.settle(2400);
    let standing = world.object_pose(tooth);
    let tooth_size = world.object_info(tooth).size_m;
    assert_eq!(
        face_up(&tooth_size, &standing).0,
        FaceUp::End,
        "set-up: it stands"
    );
    let wall_top = c[2] + cfg.init_bin.wall_height_m;
    assert!(
        standing.translation.z + 0.09 > wall_top + 0.05,
        "set-up: above the rim"
    );
    let mut cell = pile_support::sim_cell(world, 3, NoiseLevel::None);
    // sense and pick the bar (the lowest segment, not the standing box)
    let m = MotionParams::default();
    primitives::go_home(&mut cell, &task, &m).unwrap();
    let before = cell.capture(CameraId::Init).unwrap();
    let oc = OrganizedCloud::from_capture(&before);
    let (region, floor) = PackingTask::bin_region(&task.init_bin, 0.0);
    let segs = segments_of(&before, &oc, floor, region, 200);
    let seg = segs
        .iter()
        .min_by(|a, b| a.mean_z_m.total_cmp(&b.mean_z_m))
        .unwrap();
    let est = estimate_cuboid_pose(&oc, seg, &task.size_m, &PoseParams::default()).unwrap();
    let pick = select_pick_point(&oc, &est, &PickPointParams::for_cup(task.cup_radius_m)).unwrap();
    let yaw = wrap_pi(yaw_of(&est.pose));
    let out = primitives::pick(&mut cell, &task, &pick.position_m, yaw, [0.0; 2], &m).unwrap();
    assert_eq!(out, PickOutcome::Sealed);
    assert_eq!(
        cell.world().attached(),
        Some(0),
        "ground truth: the bar alone"
    );
    let hc = pp.held_check();
    let held_view = |cell: &mut SimCell, moved: Option<MovedOnly<'_>>| {
        estimate_held(
            cell,
            CameraId::Init,
            &task.size_m,
            region,
            wall_top + 0.005,
            task.tool_body_radius_m,
            &hc.pose,
            moved,
        )
        .unwrap()
    };
    // the paper's check: the standing box's top is in the held segment
    let raw = held_view(&mut cell, None);
    assert!(
        raw.outside_fraction > hc.max_outside_fraction,
        "set-up: the one-box test fails ({})",
        raw.outside_fraction
    );
    assert!(matches!(
        primitives::check_held(&mut cell, &task, &hc, None).unwrap(),
        HeldCheck::DoubleLift
    ));
    // the second look drops the pixels that read the same depth as before
    let moved = MovedOnly {
        before: &before.frame,
        max_outside_fraction: hc.max_outside_fraction,
    };
    let second = held_view(&mut cell, Some(moved));
    assert!(second.static_pixels > 0);
    assert!(second.outside_fraction <= hc.max_outside_fraction);
    let HeldCheck::Held { estimate, .. } =
        primitives::check_held(&mut cell, &task, &hc, Some(&before)).unwrap()
    else {
        panic!("the bar is held alone")
    };
    let truth = cell.world().object_pose(0);
    let e = estimate.expect("the bar's segment");
    assert!(
        (e.pose.translation.vector - truth.translation.vector).norm() < 0.005,
        "estimated {:?} vs truth {:?}",
        e.pose.translation,
        truth.translation
    );
    // below the threshold nothing changes: the bar alone, no bystander
    cell.world_mut()
        .place_object(tooth, pose_xyz_rpy([c[0] + 2.0, c[1], 0.02], [0.0; 3]))
        .unwrap();
    let alone = held_view(&mut cell, None);
    let alone_moved = held_view(&mut cell, Some(moved));
    assert!(alone.outside_fraction <= hc.max_outside_fraction);
    assert_eq!(alone_moved.outside_fraction, alone.outside_fraction);
    assert_eq!(alone_moved.static_pixels, 0);
    // a rider: the box lying on the held bar's top beside the cup rose with
    // it, so its pixels moved: still a double lift with the second look
    let tool = cell.tool_pose();
    let rider = Pose::from_parts(
        nalgebra::Translation3::new(
            tool.translation.x,
            tool.translation.y + 0.035,
            tool.translation.z + tooth_size.min() / 2.0 + 0.001,
        ),
        UnitQuaternion::identity(),
    );
    cell.world_mut().place_object(tooth, rider).unwrap();
    let riding = held_view(&mut cell, Some(moved));
    assert_eq!(riding.static_pixels, 0, "nothing of it was there before");
    assert!(matches!(
        primitives::check_held(&mut cell, &task, &hc, Some(&before)).unwrap(),
        HeldCheck::DoubleLift
    ));
}

/// The `Cell` contract on the simulator: a motion that knocks its object
/// off the cup stops there. The held bar is pressed 2 cm into the floor of
/// B_init (past the cup's travel: the seal breaks), and the motion's next
/// waypoint, 10 cm to the side, is never started: the tool brakes to rest
/// near the press, `lost_object` is set and `reached` is not.
#[test]
fn on_the_simulator_a_motion_that_loses_its_object_stops_there() {
    let cfg = CellConfig::default();
    let task = task_of(&cfg);
    let mut cell = sim_with_bar(&cfg, [0.0, 0.0, 0.4], task.size_m.min() / 2.0 + 0.002);
    let (out, _) = sense_and_pick(&mut cell, &task);
    assert_eq!(out, PickOutcome::Sealed);
    let tool = cell.tool_pose();
    let bar = cell.world().object_pose(0);
    // the bar's lowest point below the tool, pressed 2 cm into the floor
    let below = tool.translation.z - (bar.translation.z - task.size_m.min() / 2.0);
    let press = at_height(&tool, below - 0.02);
    let mut aside = press;
    aside.translation.x += 0.10;
    let out = cell
        .move_through(&[Waypoint::new(press, 0.05), Waypoint::new(aside, 0.05)])
        .unwrap();
    assert!(out.lost_object && !out.reached, "{out:?}");
    assert!(!cell.vacuum_ok());
    let at = cell.tool_pose().translation.vector;
    assert!(
        (at.x - press.translation.x).abs() < 0.005,
        "the tool went on towards the next waypoint: x {} vs press {}",
        at.x,
        press.translation.x
    );
    let (v, w) = cell.world().tool_velocity();
    assert!(v.norm() == 0.0 && w.norm() == 0.0, "not at rest: {v} {w}");
    assert_eq!(out.final_pose, cell.tool_pose());
}

#[test]
fn the_cup_twist_lag_is_the_friction_torque_at_the_footprints_corners_over_the_cups_stiffness() {
    // soap 9.5 x 6.8 x 3.6 cm, 0.1 kg, mu 0.5 on a floor of 0.7: mu = 0.6
    let size = Vector3::new(0.095, 0.068, 0.036);
    let lag = |face, g: f64, k: f64| cup_twist_lag_rad(&size, face, 0.1, 0.5, 0.7, g, k);
    let want = |a: f64, b: f64| 0.6 * 0.1 * 9.81 * 0.5 * a.hypot(b) / 0.5;
    assert!((lag(StableFace::Wide, -9.81, 0.5) - want(0.095, 0.068)).abs() < 1e-15);
    assert!((lag(StableFace::Narrow, -9.81, 0.5) - want(0.095, 0.036)).abs() < 1e-15);
    assert!((lag(StableFace::End, -9.81, 0.5) - want(0.068, 0.036)).abs() < 1e-15);
    // the catalog order of the sides does not matter; the sign of g neither
    let turned = Vector3::new(0.036, 0.095, 0.068);
    let w = cup_twist_lag_rad(&turned, StableFace::Wide, 0.1, 0.5, 0.7, 9.81, 0.5);
    assert!((w - want(0.095, 0.068)).abs() < 1e-15);
    // half the gravity, half the lag; a stiffer cup, a smaller one
    assert!((lag(StableFace::Wide, -4.905, 0.5) - 0.5 * want(0.095, 0.068)).abs() < 1e-15);
    assert!((lag(StableFace::Wide, -9.81, 1.0) - 0.5 * want(0.095, 0.068)).abs() < 1e-15);
    // no stiffness to wind, or bad input: no lag
    for k in [0.0, -1.0, f64::NAN, f64::INFINITY] {
        assert_eq!(lag(StableFace::Wide, -9.81, k), 0.0, "k {k}");
    }
    assert_eq!(
        cup_twist_lag_rad(&size, StableFace::Wide, f64::NAN, 0.5, 0.5, -9.81, 0.5),
        0.0
    );
}

/// Yaw of a resting object's long (x) axis about z (rad).
fn long_axis_yaw(p: &Pose) -> f64 {
    let x = p.rotation * Vector3::x();
    x.y.atan2(x.x)
}

/// How far one pull without a drag turns `object`, resting on its wide face
/// on B_goal's floor, for a turn of `turn` rad past by `overshoot` rad and
/// back (rad, truth).
fn sim_turn(cfg: &CellConfig, object: &str, turn: f64, overshoot: f64) -> f64 {
    let task = task_of(cfg);
    let mut world = SimWorld::new(cfg).unwrap();
    let g = cfg.goal_bin.pose.xyz_m;
    world
        .add_object(
            object,
            pose_xyz_rpy([g[0], g[1], g[2] + 0.04], [0.0, 0.0, 1.3]),
        )
        .unwrap();
    world.settle(2400);
    let before = world.object_pose(0);
    let height = cfg.object(object).unwrap().size_m[2];
    let c = before.translation.vector;
    let start = tool_at(&Point3::new(c.x, c.y, c.z + height / 2.0), 0.0);
    let mut cell = pile_support::sim_cell(world, 3, NoiseLevel::None);
    let action = CorrectionAction {
        kind: CorrectionKind::Pull,
        slot: 0,
        start,
        push_m: Vector3::zeros(),
        yaw_rad: turn,
        suction: true,
        error: 0.006,
        overshoot_m: 0.0,
        yaw_overshoot_rad: overshoot,
    };
    cell.move_through(&[Waypoint::new(at_height(&start, task.transit_z_m()), 0.25)])
        .unwrap();
    let out = primitives::correct(&mut cell, &task, &action, [0.0; 2], &ExecParams::default());
    assert_eq!(out.unwrap(), CorrectionOutcome::Done);
    let after = cell.world().object_pose(0);
    wrap_pi(long_axis_yaw(&after) - long_axis_yaw(&before))
}

#[test]
fn on_the_simulator_a_pull_turns_a_box_only_past_the_cups_twist_lag_and_the_yaw_overshoot_makes_up_for_it(
) {
    // the compliant cup is a torsion spring: while static friction holds
    // the box, the first degrees of a turn only wind it
    // (CorrectionParams::pull_yaw_overshoot_fraction)
    let cfg = CellConfig::default();
    let deg = |d: f64| d.to_radians();
    for object in ["soap", "toothpaste", "tea", "cube"] {
        let o = cfg.object(object).unwrap();
        let size = Vector3::new(o.size_m[0], o.size_m[1], o.size_m[2]);
        let lag = cup_twist_lag_rad(
            &size,
            StableFace::Wide,
            o.mass_kg,
            o.friction,
            cfg.goal_bin.friction,
            cfg.physics.gravity_z_mps2,
            cfg.tool.cup_angular_stiffness_nmprad,
        );
        // the lag the simulator shows: what a 10 deg turn falls short by
        let shown = deg(10.0) - sim_turn(&cfg, object, deg(10.0), 0.0);
        assert!(
            (lag - shown).abs() < 0.12 * shown,
            "{object}: model lag {:.2} deg, simulator {:.2} deg",
            lag.to_degrees(),
            shown.to_degrees()
        );
        // a turn under the lag leaves the box where it was; past by the
        // model's lag and back, it turns the box by the commanded angle
        let small = 0.8 * lag;
        assert!(
            sim_turn(&cfg, object, small, 0.0).abs() < deg(0.1),
            "{object}"
        );
        let past = sim_turn(&cfg, object, deg(5.0), lag);
        assert!(
            (past - deg(5.0)).abs() < deg(0.75),
            "{object}: a 5 deg turn past by the lag turned the box {:.2} deg",
            past.to_degrees()
        );
    }
}
