//! Print the IK of a few top-down poses (a debugging aid for the tool frame).
use nalgebra::Vector3;
use tightpack_hardware::kinematics::{top_down_pose, IiwaModel};
fn main() {
    let m = IiwaModel::iiwa14();
    for yaw in [0.0f64, 1.5708, 3.1416] {
        let p = top_down_pose(Vector3::new(0.5, 0.0, 0.35), yaw);
        match m.ik_nearest(&p, &[0.0, 0.6, 0.0, -1.4, 0.0, 1.1, 0.0], 0.0, 0.1) {
            Ok(s) => println!("yaw {yaw}: q = {:?} psi {}", s.q.map(|v| (v.to_degrees() * 10.0).round() / 10.0), s.psi_rad),
            Err(e) => println!("yaw {yaw}: {e}"),
        }
    }
}
