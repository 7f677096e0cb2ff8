//! Every channel of a recording decodes back (protobuf via the foxglove
//! crate's prost types, JSON via serde) to the values that were logged; log
//! times are the simulation times; metadata and attachments are present.

use std::collections::BTreeMap;
use std::path::PathBuf;

use foxglove::messages as fg;
use nalgebra::{Point3, Vector3};
use prost::Message as _;
use tightpack_env::config::CellConfig;
use tightpack_env::geom::{
    pose_xyz_rpy, BoxKind, DepthFrame, PointCloud, SceneBox, MASK_BIN, MASK_TOOL,
};
use tightpack_env::record::read::read_file;
use tightpack_env::record::{
    self, ActionRecord, DepthEncoding, PinholeIntrinsics, PrimitiveEvent, PrimitiveKind,
    RecordOptions, Recorder, RecordingMeta, RewardRecord,
};
use tightpack_env::TpError;

fn tmp(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(format!("{name}-{}.mcap", std::process::id()))
}

fn meta() -> RecordingMeta {
    let mut m = RecordingMeta::sim(
        &CellConfig::default(),
        Some("object = \"soap\"\ncount = 9\n".to_string()),
        "soap-bin",
        1234567890123,
        "V3",
    );
    m.extra.insert("note".into(), "roundtrip".into());
    m
}

/// A 5x4 frame with distinct depths, a no-return pixel and several ids.
fn frame(stamp_s: f64) -> DepthFrame {
    let (w, h) = (5, 4);
    let depth_m: Vec<f32> = (0..w * h)
        .map(|i| {
            if i == 7 {
                0.0
            } else {
                0.4 + 0.001 * i as f32 + 1e-7
            }
        })
        .collect();
    let mask: Vec<u16> = (0..w * h)
        .map(|i| match i % 4 {
            0 => 0,
            1 => 3,
            2 => MASK_BIN,
            _ => MASK_TOOL,
        })
        .collect();
    DepthFrame {
        width: w,
        height: h,
        depth_m,
        mask,
        stamp_s,
    }
}

const K: PinholeIntrinsics = PinholeIntrinsics {
    fx: 615.96,
    fy: 612.5,
    cx: 319.5,
    cy: 239.25,
};

fn decode_f32(data: &[u8]) -> Vec<f32> {
    data.chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect()
}

fn decode_u16(data: &[u8]) -> Vec<u16> {
    data.chunks_exact(2)
        .map(|c| u16::from_le_bytes([c[0], c[1]]))
        .collect()
}

fn assert_pose(p: &fg::Pose, expect: &tightpack_env::Pose) {
    let t = p.position.unwrap();
    let q = p.orientation.unwrap();
    let et = expect.translation.vector;
    let eq = expect.rotation.coords;
    assert_eq!([t.x, t.y, t.z], [et.x, et.y, et.z]);
    assert_eq!([q.x, q.y, q.z, q.w], [eq.x, eq.y, eq.z, eq.w]);
}

#[test]
fn every_channel_round_trips() {
    let path = tmp("roundtrip");
    let mut rec = Recorder::create(&path, &meta()).unwrap();
    let cam_pose = pose_xyz_rpy([0.55, -0.2, 0.65], [3.1, 0.05, 1.5]);
    let f0 = frame(0.125);
    rec.log_depth("goal", &f0, &cam_pose, &K).unwrap();

    let cloud = PointCloud {
        points_m: vec![
            Point3::new(0.5, -0.2, 0.01),
            Point3::new(0.25, 0.125, 0.0625),
        ],
        mask: vec![4, MASK_BIN],
    };
    rec.log_point_cloud("goal", 0.125, &cloud).unwrap();

    let boxes = vec![
        SceneBox {
            pose: pose_xyz_rpy([0.5, 0.27, 0.02], [0.0, 0.0, 0.3]),
            half_extents_m: Vector3::new(0.0475, 0.034, 0.0165),
            mask_id: 1,
            kind: BoxKind::Object,
        },
        SceneBox {
            pose: pose_xyz_rpy([0.5, 0.0, 0.055], [0.0, 0.0, 0.0]),
            half_extents_m: Vector3::new(0.16, 0.005, 0.055),
            mask_id: MASK_BIN,
            kind: BoxKind::Bin,
        },
        SceneBox {
            pose: pose_xyz_rpy([0.5, 0.5, 0.055], [0.0, 0.0, 0.0]),
            half_extents_m: Vector3::new(0.16, 0.005, 0.055),
            mask_id: MASK_BIN,
            kind: BoxKind::Bin,
        },
        SceneBox {
            pose: pose_xyz_rpy([0.4, 0.1, 0.3], [0.0, 0.0, -0.7]),
            half_extents_m: Vector3::new(0.01, 0.01, 0.05),
            mask_id: MASK_TOOL,
            kind: BoxKind::Tool,
        },
    ];
    rec.log_scene(0.25, &boxes).unwrap();

    let tool = pose_xyz_rpy([0.4, 0.1, 0.3], [0.0, 0.0, -0.7]);
    let obj = pose_xyz_rpy([0.5, 0.27, 0.02], [0.0, 0.0, 0.3]);
    rec.log_transforms(0.25, &[("tool", tool), ("object_0", obj)])
        .unwrap();

    let action = ActionRecord {
        step: 0,
        abstraction: "primitive".into(),
        vector: vec![0.1, -0.25, 1.0 / 3.0],
        params: serde_json::json!({"object": 2}),
    };
    rec.log_action(0.25, &action).unwrap();
    let mut terms = BTreeMap::new();
    terms.insert("transfer".to_string(), 1.0);
    terms.insert("time".to_string(), -0.01);
    let reward = RewardRecord {
        step: 0,
        reward: 0.99,
        terms,
        terminated: false,
        truncated: true,
    };
    rec.log_reward(1.5, &reward).unwrap();
    let event = PrimitiveEvent {
        kind: PrimitiveKind::Topple,
        start_s: 0.5,
        end_s: 1.25,
        object: Some(2),
        params: serde_json::json!({"push_m": 0.03}),
        success: true,
        outcome: "toppled onto wide face".into(),
    };
    rec.log_primitive(&event).unwrap();
    let metrics = serde_json::json!({"transfer_success": 1.0, "volumetric_error_pct": 3.5});
    rec.log_metrics(2.0, &metrics).unwrap();

    let s = rec.finish().unwrap();
    // depth, mask, calibration, tf (camera), points, scene, tf, action,
    // reward, primitive, metrics
    assert_eq!(s.messages, 11);
    assert_eq!(s.messages_per_topic["/tf"], 2);
    assert_eq!(s.time_range_ns, Some((125_000_000, 2_000_000_000)));
    assert_eq!(s.bytes, std::fs::metadata(&path).unwrap().len());

    let c = read_file(&path).unwrap();
    assert!(c.finished && !c.truncated);
    assert_eq!(c.messages.len(), 11);
    // Sequence numbers follow file order.
    let seqs: Vec<u32> = c.messages.iter().map(|m| m.sequence).collect();
    assert_eq!(seqs, (0..11).collect::<Vec<_>>());

    // Depth: lossless 32FC1 metres, sim-time stamp.
    let depth = c.decode::<fg::RawImage>("/camera/goal/depth").unwrap();
    assert_eq!(depth.len(), 1);
    let (t, img) = &depth[0];
    assert_eq!(*t, 125_000_000);
    let ts = img.timestamp.unwrap();
    assert_eq!((ts.sec(), ts.nsec()), (0, 125_000_000));
    assert_eq!((img.width, img.height, img.step), (5, 4, 20));
    assert_eq!(img.encoding, "32FC1");
    assert_eq!(img.frame_id, "camera_goal");
    let back = decode_f32(&img.data);
    assert_eq!(
        back.iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
        f0.depth_m.iter().map(|x| x.to_bits()).collect::<Vec<_>>()
    );
    let mask = c.decode::<fg::RawImage>("/camera/goal/mask").unwrap();
    assert_eq!(mask[0].1.encoding, "mono16");
    assert_eq!(mask[0].1.step, 10);
    assert_eq!(decode_u16(&mask[0].1.data), f0.mask);

    let cal = c
        .decode::<fg::CameraCalibration>("/camera/goal/calibration")
        .unwrap();
    let cal = &cal[0].1;
    assert_eq!(cal.k, vec![K.fx, 0.0, K.cx, 0.0, K.fy, K.cy, 0.0, 0.0, 1.0]);
    assert_eq!(cal.p[0..4], [K.fx, 0.0, K.cx, 0.0]);
    assert_eq!((cal.width, cal.height), (5, 4));

    let tf = c.decode::<fg::FrameTransforms>("/tf").unwrap();
    assert_eq!(tf.len(), 2);
    let cam_tf = &tf[0].1.transforms[0];
    assert_eq!(
        (
            cam_tf.parent_frame_id.as_str(),
            cam_tf.child_frame_id.as_str()
        ),
        ("world", "camera_goal")
    );
    assert_pose(
        &fg::Pose {
            position: cam_tf.translation,
            orientation: cam_tf.rotation,
        },
        &cam_pose,
    );
    let names: Vec<&str> = tf[1]
        .1
        .transforms
        .iter()
        .map(|t| t.child_frame_id.as_str())
        .collect();
    assert_eq!(names, ["tool", "object_0"]);
    assert_pose(
        &fg::Pose {
            position: tf[1].1.transforms[1].translation,
            orientation: tf[1].1.transforms[1].rotation,
        },
        &obj,
    );

    // Point cloud: x, y, z f32 + instance u16, stride 16.
    let pc = c.decode::<fg::PointCloud>("/camera/goal/points").unwrap();
    let pc = &pc[0].1;
    assert_eq!(pc.point_stride, 16);
    assert_eq!(pc.frame_id, "world");
    let fields: Vec<(&str, u32)> = pc
        .fields
        .iter()
        .map(|f| (f.name.as_str(), f.offset))
        .collect();
    assert_eq!(fields, [("x", 0), ("y", 4), ("z", 8), ("instance", 12)]);
    assert_eq!(pc.data.len(), 32);
    for (i, (p, id)) in cloud.points_m.iter().zip(&cloud.mask).enumerate() {
        let b = &pc.data[i * 16..(i + 1) * 16];
        let xyz = decode_f32(&b[0..12]);
        assert_eq!(xyz, [p.x as f32, p.y as f32, p.z as f32]);
        assert_eq!(u16::from_le_bytes([b[12], b[13]]), *id);
    }

    // Scene: one cube per box, full size = 2 * half extents.
    let scene = c.decode::<fg::SceneUpdate>("/scene").unwrap();
    let ents = &scene[0].1.entities;
    let ids: Vec<&str> = ents.iter().map(|e| e.id.as_str()).collect();
    assert_eq!(ids, ["object_0", "bin_wall_0", "bin_wall_1", "tool"]);
    for (e, b) in ents.iter().zip(&boxes) {
        let cube = &e.cubes[0];
        let size = cube.size.unwrap();
        assert_eq!(
            [size.x, size.y, size.z],
            [
                2.0 * b.half_extents_m.x,
                2.0 * b.half_extents_m.y,
                2.0 * b.half_extents_m.z
            ]
        );
        assert_pose(cube.pose.as_ref().unwrap(), &b.pose);
        let mask_kv = e.metadata.iter().find(|kv| kv.key == "mask_id").unwrap();
        assert_eq!(mask_kv.value, b.mask_id.to_string());
    }

    // JSON channels decode to the logged values.
    let a = c.json("/action").unwrap();
    assert_eq!(a[0].0, 250_000_000);
    assert_eq!(
        serde_json::from_value::<ActionRecord>(a[0].1.clone()).unwrap(),
        action
    );
    let r = c.json("/reward").unwrap();
    assert_eq!(r[0].0, 1_500_000_000);
    assert_eq!(
        serde_json::from_value::<RewardRecord>(r[0].1.clone()).unwrap(),
        reward
    );
    let p = c.json("/primitive").unwrap();
    assert_eq!(p[0].0, 1_250_000_000, "primitive logged at its end time");
    assert_eq!(
        serde_json::from_value::<PrimitiveEvent>(p[0].1.clone()).unwrap(),
        event
    );
    assert_eq!(p[0].1["kind"], "topple");
    assert_eq!(c.json("/metrics").unwrap()[0].1, metrics);

    // Schemas: protobuf FileDescriptorSets naming the foxglove type; JSON
    // channels carry their jsonschema.
    let raw = &c.schemas["foxglove.RawImage"];
    assert_eq!(raw.encoding, "protobuf");
    let fds = prost_types::FileDescriptorSet::decode(raw.data.as_slice()).unwrap();
    assert!(fds
        .file
        .iter()
        .any(|f| f.message_type.iter().any(|m| m.name() == "RawImage")));
    let js = &c.schemas["tightpack.Reward"];
    assert_eq!(js.encoding, "jsonschema");
    let js: serde_json::Value = serde_json::from_slice(&js.data).unwrap();
    assert_eq!(js["title"], "tightpack.Reward");

    // Metadata and attachments.
    let m = c.meta().unwrap();
    assert_eq!(m["seed"], "1234567890123");
    assert_eq!(m["scenario"], "soap-bin");
    assert_eq!(m["policy"], "V3");
    assert_eq!(m["source"], "sim");
    assert_eq!(m["depth_encoding"], "32FC1");
    assert_eq!(m["time_base"], "simulation_ns");
    assert_eq!(m["format_version"], record::FORMAT_VERSION.to_string());
    assert_eq!(m["tightpack_env_version"], env!("CARGO_PKG_VERSION"));
    assert_eq!(m["note"], "roundtrip");
    let cell =
        CellConfig::from_toml_str(c.attachment_text(record::CELL_ATTACHMENT).unwrap()).unwrap();
    assert_eq!(cell, CellConfig::default());
    assert_eq!(
        c.attachment_text(record::SCENARIO_ATTACHMENT).unwrap(),
        "object = \"soap\"\ncount = 9\n"
    );

    // The summary of a finished file.
    let sum = record::read::summary(&path).unwrap();
    assert!(sum.finished);
    assert_eq!(sum.messages, 11);
    assert_eq!(sum.channels["/tf"].messages, 2);
    assert_eq!(
        sum.channels["/camera/goal/depth"].schema,
        "foxglove.RawImage"
    );
    assert_eq!(
        sum.channels["/camera/goal/depth"].bytes as usize,
        depth_msg_len(&c)
    );
    let text = sum.to_string();
    assert!(text.contains("seed = 1234567890123") && text.contains("/camera/goal/mask"));
    std::fs::remove_file(&path).unwrap();
}

fn depth_msg_len(c: &record::read::RecordingContents) -> usize {
    c.topic("/camera/goal/depth").map(|m| m.data.len()).sum()
}

#[test]
fn depth_16uc1_is_rounded_in_depth_units() {
    let path = tmp("u16");
    let unit_m = 0.000125;
    let opts = RecordOptions {
        depth_encoding: DepthEncoding::Uint16Units { unit_m },
        compress: false,
        ..Default::default()
    };
    let mut rec = Recorder::create_with_options(&path, &meta(), opts).unwrap();
    let mut f = frame(3.0);
    f.depth_m[0] = 9.0; // beyond 65535 units = 8.19 m: saturates
    rec.log_depth("init", &f, &tightpack_env::Pose::identity(), &K)
        .unwrap();
    rec.finish().unwrap();
    let c = read_file(&path).unwrap();
    assert_eq!(c.meta().unwrap()["depth_encoding"], "16UC1");
    assert_eq!(
        c.meta().unwrap()["depth_unit_m"].parse::<f64>().unwrap(),
        unit_m
    );
    let img = &c.decode::<fg::RawImage>("/camera/init/depth").unwrap()[0];
    assert_eq!(img.0, 3_000_000_000);
    assert_eq!((img.1.encoding.as_str(), img.1.step), ("16UC1", 10));
    let units = decode_u16(&img.1.data);
    assert_eq!(units[0], u16::MAX);
    assert_eq!(units[7], 0, "no return stays 0");
    assert_eq!(units.len(), f.depth_m.len());
    for (i, (&got, &d)) in units.iter().zip(&f.depth_m).enumerate().skip(1) {
        let expect = (f64::from(d) / unit_m).round() as u16;
        assert_eq!(got, expect, "pixel {i}");
        // Quantization error at most half a unit.
        assert!((f64::from(got) * unit_m - f64::from(d)).abs() <= unit_m / 2.0 + 1e-9);
    }
    std::fs::remove_file(&path).unwrap();
}

#[test]
fn log_times_are_simulation_times() {
    let path = tmp("simtime");
    let mut rec = Recorder::create(&path, &meta()).unwrap();
    // 240 Hz ticks: t = k / 240 s.
    let ticks = [0_u64, 1, 2, 239, 240, 24_000];
    for &k in &ticks {
        let t_s = k as f64 / 240.0;
        rec.log_json("/custom", t_s, &serde_json::json!({"tick": k}))
            .unwrap();
    }
    rec.finish().unwrap();
    let c = read_file(&path).unwrap();
    let got = c.json("/custom").unwrap();
    assert_eq!(got.len(), ticks.len());
    for ((ns, v), &k) in got.iter().zip(&ticks) {
        assert_eq!(v["tick"], k);
        assert_eq!(*ns, (k as f64 / 240.0 * 1e9).round() as u64);
        let m = c.messages.iter().find(|m| m.log_time_ns == *ns).unwrap();
        assert_eq!(m.publish_time_ns, *ns);
    }
    assert_eq!(got[5].0, 100_000_000_000, "tick 24000 at 240 Hz is 100 s");
    assert_eq!(c.schemas["tightpack.Json"].encoding, "jsonschema");
    std::fs::remove_file(&path).unwrap();
}

#[test]
fn bad_input_is_an_error_and_leaves_the_file_intact() {
    let path = tmp("bad");
    let mut rec = Recorder::create(&path, &meta()).unwrap();
    let good = frame(0.5);
    let mut short = good.clone();
    short.depth_m.pop();
    let mut nan = good.clone();
    nan.depth_m[3] = f32::NAN;
    let id = tightpack_env::Pose::identity();
    assert!(matches!(
        rec.log_depth("goal", &short, &id, &K),
        Err(TpError::Command(_))
    ));
    assert!(matches!(
        rec.log_depth("goal", &nan, &id, &K),
        Err(TpError::Command(_))
    ));
    assert!(matches!(
        rec.log_depth("a/b", &good, &id, &K),
        Err(TpError::Command(_))
    ));
    assert!(matches!(
        rec.log_depth("", &good, &id, &K),
        Err(TpError::Command(_))
    ));
    let bad_k = PinholeIntrinsics { fx: 0.0, ..K };
    assert!(matches!(
        rec.log_depth("goal", &good, &id, &bad_k),
        Err(TpError::Command(_))
    ));
    assert!(matches!(
        rec.log_json("/x", -1.0, &serde_json::json!({})),
        Err(TpError::Command(_))
    ));
    assert!(matches!(
        rec.log_json("/x", f64::NAN, &serde_json::json!({})),
        Err(TpError::Command(_))
    ));
    assert!(matches!(
        rec.log_json("x", 0.0, &serde_json::json!({})),
        Err(TpError::Command(_))
    ));
    assert!(matches!(
        rec.log_json("/x", 0.0, &serde_json::json!([1])),
        Err(TpError::Command(_))
    ));
    let nan_reward = RewardRecord {
        step: 0,
        reward: f64::NAN,
        terms: BTreeMap::new(),
        terminated: false,
        truncated: false,
    };
    assert!(matches!(
        rec.log_reward(0.0, &nan_reward),
        Err(TpError::Command(_))
    ));
    let inf_action = ActionRecord {
        step: 0,
        abstraction: "x".into(),
        vector: vec![f64::INFINITY],
        params: serde_json::Value::Null,
    };
    assert!(matches!(
        rec.log_action(0.0, &inf_action),
        Err(TpError::Command(_))
    ));
    let cloud = PointCloud {
        points_m: vec![Point3::new(0.0, f64::NAN, 0.0)],
        mask: vec![1],
    };
    assert!(matches!(
        rec.log_point_cloud("goal", 0.0, &cloud),
        Err(TpError::Command(_))
    ));
    let backwards = PrimitiveEvent {
        kind: PrimitiveKind::Pick,
        start_s: 2.0,
        end_s: 1.0,
        object: None,
        params: serde_json::Value::Null,
        success: false,
        outcome: String::new(),
    };
    assert!(matches!(
        rec.log_primitive(&backwards),
        Err(TpError::Command(_))
    ));
    assert_eq!(rec.messages(), 0);
    rec.log_depth("goal", &good, &id, &K).unwrap();
    let s = rec.finish().unwrap();
    assert_eq!(s.messages, 4);
    let c = read_file(&path).unwrap();
    assert!(c.finished);
    assert_eq!(c.messages.len(), 4);

    // Reserved metadata keys and bad options are refused before the file exists.
    let mut m = meta();
    m.extra.insert("seed".into(), "1".into());
    let p2 = tmp("reserved");
    assert!(matches!(
        Recorder::create(&p2, &m),
        Err(TpError::Command(_))
    ));
    let opts = RecordOptions {
        depth_encoding: DepthEncoding::Uint16Units { unit_m: 0.0 },
        ..Default::default()
    };
    assert!(matches!(
        Recorder::create_with_options(&p2, &meta(), opts),
        Err(TpError::Command(_))
    ));
    assert!(!p2.exists());
    assert!(matches!(read_file(&p2), Err(TpError::Io(_))));
    std::fs::write(&p2, b"not an mcap file").unwrap();
    assert!(matches!(read_file(&p2), Err(TpError::Io(_))));
    std::fs::remove_file(&p2).unwrap();
    std::fs::remove_file(&path).unwrap();
}
