//! Print the top-down reachability map of the default cell and the annulus
//! it implies, to compare with the paper's 40-70 cm (Sec. VI-A).
//!
//! `cargo run -p tightpack-hardware --example reachability [z_tip_m]`

use tightpack_hardware::kinematics::IiwaModel;
use tightpack_hardware::reach::{GridSpec, ReachabilityMap};

fn main() {
    let z: f64 = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(0.05);
    let model = IiwaModel::iiwa14();
    let margin = 5f64.to_radians();
    let map = match ReachabilityMap::compute(&model, GridSpec::square(0.9, 0.025, z), 8, margin) {
        Ok(m) => m,
        Err(e) => {
            eprintln!("{e}");
            std::process::exit(1);
        }
    };
    println!(
        "top-down reachability at cup height z = {z} m (tool {} m, margin 5 deg, 8 yaws)",
        model.tool.length_m
    );
    println!("# all yaws, + some yaws, . none, o base\n{}", map.ascii());
    if let Ok(prof) = map.radial_profile(0.025) {
        for b in prof.iter().filter(|b| b.cells > 0 && b.r_lo_m < 0.95) {
            println!(
                "r {:.3}-{:.3} m: all yaws {:5.1} %, any yaw {:5.1} % ({} cells)",
                b.r_lo_m,
                b.r_hi_m,
                100.0 * b.all_yaws_fraction,
                100.0 * b.any_yaw_fraction,
                b.cells
            );
        }
    }
    println!(
        "annulus (>= 99 % of cells, all yaws): {:?}",
        map.annulus(0.025, 0.99)
    );
    // Default cell bins (config/cell.toml): init centre (0.5, 0.27) inner 0.30 x 0.45,
    // goal centre (0.5, -0.2) inner 0.30 x 0.22.
    println!(
        "init bin coverage {:?}, goal bin coverage {:?}",
        map.coverage((0.35, 0.65), (0.045, 0.495)),
        map.coverage((0.35, 0.65), (-0.31, -0.09))
    );
}
