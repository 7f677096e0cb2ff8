//! The replay-log records round-trip bit-exactly through their JSON form
//! (the property `replay --verify` relies on to re-apply commands with
//! identical bits).

use proptest::prelude::*;
use tightpack_env::record::replay::{pose_from, pose_parts, ReplayEntry, ReplayRecord};
use tightpack_env::TpError;

fn any_finite() -> impl Strategy<Value = f64> {
    // Every finite bit pattern: subnormals, extremes, negative zero.
    any::<u64>()
        .prop_map(f64::from_bits)
        .prop_filter("finite", |x| x.is_finite())
}

fn through_json(r: &ReplayRecord) -> ReplayRecord {
    let bytes = serde_json::to_vec(&r.to_json().unwrap()).unwrap();
    ReplayRecord::from_json(&bytes).unwrap()
}

fn bits(v: &[f64]) -> Vec<u64> {
    v.iter().map(|x| x.to_bits()).collect()
}

proptest! {
    #[test]
    fn tool_target_round_trips_bit_exactly(
        xyz in prop::array::uniform3(any_finite()),
        q in prop::array::uniform4(any_finite()),
        tick in any::<u64>(),
    ) {
        let r = ReplayRecord { tick, entry: ReplayEntry::ToolTarget { xyz_m: xyz, quat_xyzw: q } };
        let back = through_json(&r);
        prop_assert_eq!(back.tick, tick);
        match back.entry {
            ReplayEntry::ToolTarget { xyz_m, quat_xyzw } => {
                prop_assert_eq!(bits(&xyz_m), bits(&xyz));
                prop_assert_eq!(bits(&quat_xyzw), bits(&q));
            }
            other => prop_assert!(false, "wrong entry {:?}", other),
        }
    }

    #[test]
    fn velocity_and_hash_round_trip(
        lin in prop::array::uniform3(any_finite()),
        yaw in any_finite(),
        hash in any::<u64>(),
    ) {
        let r = ReplayRecord { tick: 3, entry: ReplayEntry::ToolVelocity { lin_mps: lin, yaw_rate_radps: yaw } };
        match through_json(&r).entry {
            ReplayEntry::ToolVelocity { lin_mps, yaw_rate_radps } => {
                prop_assert_eq!(bits(&lin_mps), bits(&lin));
                prop_assert_eq!(yaw_rate_radps.to_bits(), yaw.to_bits());
            }
            other => prop_assert!(false, "wrong entry {:?}", other),
        }
        let h = ReplayRecord { tick: 9, entry: ReplayEntry::state_hash(hash) };
        prop_assert_eq!(through_json(&h).entry.hash().unwrap(), Some(hash));
    }
}

#[test]
fn poses_are_rebuilt_without_renormalization() {
    let p = tightpack_env::geom::pose_xyz_rpy([0.1, -0.2, 0.3], [0.01, -0.02, 2.5]);
    let (t, q) = pose_parts(&p);
    let back = pose_from(&t, &q);
    assert_eq!(
        bits(back.rotation.coords.as_slice()),
        bits(p.rotation.coords.as_slice())
    );
    assert_eq!(
        bits(back.translation.vector.as_slice()),
        bits(p.translation.vector.as_slice())
    );
    let e = ReplayEntry::tool_target(&p).unwrap();
    assert_eq!(e.pose().unwrap(), p);
}

#[test]
fn wire_format_is_flat_and_tagged() {
    let r = ReplayRecord {
        tick: 42,
        entry: ReplayEntry::SuctionOn { attached: true },
    };
    assert_eq!(
        r.to_json().unwrap(),
        serde_json::json!({"tick": 42, "op": "suction_on", "attached": true})
    );
    let h = ReplayRecord {
        tick: 1,
        entry: ReplayEntry::state_hash(0xdead_beef),
    };
    assert_eq!(h.to_json().unwrap()["hash"], "00000000deadbeef");
}

#[test]
fn non_finite_and_malformed_records_are_refused() {
    let bad = ReplayRecord {
        tick: 0,
        entry: ReplayEntry::ToolSpeedLimit {
            speed_mps: f64::NAN,
        },
    };
    assert!(matches!(bad.to_json(), Err(TpError::Command(_))));
    let p = tightpack_env::Pose::from_parts(
        nalgebra::Translation3::new(f64::INFINITY, 0.0, 0.0),
        nalgebra::UnitQuaternion::identity(),
    );
    assert!(matches!(
        ReplayEntry::tool_target(&p),
        Err(TpError::Command(_))
    ));
    for text in [
        r#"{"tick": 1, "op": "warp_drive"}"#,
        r#"{"tick": -1, "op": "suction_off"}"#,
        r#"{"op": "suction_off"}"#,
        r#"{"tick": 1, "op": "suction_on", "attached": true, "extra": 1}"#,
        "not json",
    ] {
        assert!(
            matches!(
                ReplayRecord::from_json(text.as_bytes()),
                Err(TpError::Io(_))
            ),
            "{text}"
        );
    }
    let h = ReplayEntry::StateHash { hash: "xyz".into() };
    assert!(matches!(h.hash(), Err(TpError::Io(_))));
}
