//! World-level TOPPLE probe: one bar on its narrow face, the cup on its top,
//! lowered onto the floor, moved by GETOFFSET's (dx, dz) (optionally along
//! the arc with a tool tilt), released; prints the trace.
//! `cargo run -p tightpack-scripted --example topple_direct -- [--ka X] [--ta X] [--tilt RAD] [--arc N] [--press M] [--eps M]`
use nalgebra::{Translation3, UnitQuaternion, Vector3};
use tightpack_env::config::CellConfig;
use tightpack_env::geom::{pose_xyz_rpy, Pose};
use tightpack_env::world::SimWorld;
use tightpack_scripted::perception::face_up;
use tightpack_scripted::topple::get_offset;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let get = |k: &str| {
        args.iter()
            .position(|a| a == k)
            .and_then(|i| args.get(i + 1).and_then(|s| s.parse::<f64>().ok()))
    };
    let mut cfg = CellConfig::default();
    if let Some(v) = get("--ka") {
        cfg.tool.cup_angular_stiffness_nmprad = v;
    }
    if let Some(v) = get("--ta") {
        cfg.tool.cup_angular_travel_rad = v;
    }
    let tilt = get("--tilt").unwrap_or(0.0);
    let arc = get("--arc").unwrap_or(0.0) as usize;
    let press = get("--press").unwrap_or(0.003);
    let eps = get("--eps").unwrap_or(0.008);
    let wide = get("--wide").is_some();
    let mut w = SimWorld::new(&cfg).unwrap();
    let c = cfg.init_bin.pose.xyz_m;
    let (pose, z, s) = if wide {
        (
            pose_xyz_rpy([c[0], c[1], 0.019], [0.0, 0.0, 0.0]),
            0.036,
            0.068,
        )
    } else {
        (
            pose_xyz_rpy([c[0], c[1], 0.035], [std::f64::consts::FRAC_PI_2, 0.0, 0.0]),
            0.068,
            0.036,
        )
    };
    let i = w.add_object("soap", pose).unwrap();
    w.settle(2000);
    let p0 = w.object_pose(i);
    let top = p0.translation.z + z / 2.0;
    // toppling direction: world x for the wide start (68 mm along y? use the axis)
    let dir = if wide {
        // object y (68 mm) is along world y
        Vector3::y()
    } else {
        // object z (36 mm) -> world -y after roll pi/2
        (p0.rotation * Vector3::z()).normalize()
    };
    let tool0 = Pose::from_parts(
        Translation3::new(p0.translation.x, p0.translation.y, top + 0.02),
        UnitQuaternion::identity(),
    );
    // teleport-ish: move the tool there first
    w.set_tool_speed_limit(0.25).unwrap();
    let run = |w: &mut SimWorld, target: Pose, label: &str| {
        w.set_tool_target(target).unwrap();
        let mut k = 0;
        while !w.tool_at_target() && k < 5000 {
            w.step();
            k += 1;
        }
        w.step_n(24);
        let o = w.object_pose(i);
        let (ax, ang) = o
            .rotation
            .axis_angle()
            .map_or((Vector3::z(), 0.0), |(a, g)| (a.into_inner(), g));
        println!(
            "{label:>8}: ticks {k} obj ({:.4},{:.4},{:.4}) rot {:.3} rad about ({:.2},{:.2},{:.2}) cup {:?} load {:?}",
            o.translation.x, o.translation.y, o.translation.z, ang, ax.x, ax.y, ax.z,
            w.cup_deflection(), w.cup_load_n()
        );
    };
    run(&mut w, tool0, "above");
    let touch = Pose::from_parts(
        Translation3::new(tool0.translation.x, tool0.translation.y, top + 0.001),
        tool0.rotation,
    );
    run(&mut w, touch, "touch");
    println!("suction {}", w.suction_on());
    let lift = Pose::from_parts(
        Translation3::new(touch.translation.x, touch.translation.y, top + 0.03),
        touch.rotation,
    );
    run(&mut w, lift, "lift");
    let plane = Pose::from_parts(
        Translation3::new(touch.translation.x, touch.translation.y, top - press),
        touch.rotation,
    );
    run(&mut w, plane, "plane");
    let off = get_offset(s, z, eps);
    println!("offset {off:?}");
    if arc == 0 {
        let t = Pose::from_parts(
            Translation3::from(plane.translation.vector + dir * off.dx_m + Vector3::z() * off.dz_m),
            UnitQuaternion::from_axis_angle(
                &nalgebra::Unit::new_normalize(Vector3::z().cross(&dir)),
                tilt,
            ) * plane.rotation,
        );
        run(&mut w, t, "offset");
    } else {
        // the pick point rotated about the support edge
        let edge = plane.translation.vector + dir * (s / 2.0) - Vector3::z() * (z - press);
        let axis = nalgebra::Unit::new_normalize(Vector3::z().cross(&dir));
        let theta = off.theta_rad + eps / (s * s / 4.0 + z * z).sqrt();
        for k in 1..=arc {
            let f = k as f64 / arc as f64;
            let r = UnitQuaternion::from_axis_angle(&axis, theta * f);
            let p = edge + r * (plane.translation.vector - edge);
            let t = Pose::from_parts(
                Translation3::from(p),
                UnitQuaternion::from_axis_angle(&axis, tilt * f) * plane.rotation,
            );
            run(&mut w, t, &format!("arc{k}"));
        }
    }
    w.suction_off();
    let up = Pose::from_parts(
        Translation3::from(w.tool_pose().translation.vector + Vector3::z() * 0.05),
        w.tool_pose().rotation,
    );
    run(&mut w, up, "up");
    w.settle(2000);
    let o = w.object_pose(i);
    println!("final face {:?}", face_up(&w.object_info(i).size_m, &o));
}
