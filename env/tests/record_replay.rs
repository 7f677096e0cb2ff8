//! `replay --verify`: a recorded episode re-simulates bit for bit from its
//! config and command log; a tampered file fails.

use std::borrow::Cow;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use nalgebra::Vector3;
use tightpack_env::config::CellConfig;
use tightpack_env::geom::pose_xyz_rpy;
use tightpack_env::record::read::read_file;
use tightpack_env::record::replay::{verify, ReplayEntry, ReplayInit, ReplayLogger, ReplayRecord};
use tightpack_env::record::{RecordOptions, Recorder, RecordingMeta, REPLAY_TOPIC};
use tightpack_env::world::{SimWorld, WorldLayout};
use tightpack_env::TpError;

fn tmp(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(format!("{name}-{}.mcap", std::process::id()))
}

/// Records a short episode: three soaps dropped into B_init, a tool move
/// with suction, a velocity command, a snapshot/restore and a pusher.
/// Returns the state hash sequence logged.
fn record_episode(path: &Path, compress: bool) -> Vec<u64> {
    let cell = CellConfig::default();
    let meta = RecordingMeta::sim(&cell, None, "replay-test", 5, "scripted");
    let opts = RecordOptions {
        compress,
        ..Default::default()
    };
    let mut rec = Recorder::create_with_options(path, &meta, opts).unwrap();
    let layout = WorldLayout::default();
    let mut w = SimWorld::with_layout(&cell, layout).unwrap();
    let mut log = ReplayLogger::start(&w, &mut rec, ReplayInit::World(layout), 40).unwrap();
    let c = cell.init_bin.pose.xyz_m;
    for i in 0..3 {
        let p = pose_xyz_rpy(
            [c[0] - 0.06 + 0.06 * i as f64, c[1], 0.03 + 0.04 * i as f64],
            [0.1 * i as f64, 0.0, 0.3 * i as f64],
        );
        log.add_object(&mut w, &mut rec, "soap", p).unwrap();
    }
    log.step_n(&mut w, &mut rec, 150).unwrap();
    let top = w.object_pose(0).translation.vector;
    log.set_tool_speed_limit(&mut w, &mut rec, 0.3).unwrap();
    log.set_tool_target(
        &mut w,
        &mut rec,
        pose_xyz_rpy([top.x, top.y, top.z + 0.1], [0.0, 0.0, 0.2]),
    )
    .unwrap();
    // A refused command is not logged and changes nothing.
    let nan = pose_xyz_rpy([f64::NAN, 0.0, 0.0], [0.0; 3]);
    assert!(matches!(
        log.set_tool_target(&mut w, &mut rec, nan),
        Err(TpError::Command(_))
    ));
    log.step_n(&mut w, &mut rec, 120).unwrap();
    log.suction_on(&mut w, &mut rec).unwrap();
    // Stepping the world directly is fine: ticks carry the step count.
    w.step_n(30);
    log.set_tool_velocity(&mut w, &mut rec, Vector3::new(0.0, 0.02, 0.05), 0.1)
        .unwrap();
    let (id, snap) = log.snapshot(&w, &mut rec).unwrap();
    log.step_n(&mut w, &mut rec, 60).unwrap();
    log.suction_off(&mut w, &mut rec).unwrap();
    log.step_n(&mut w, &mut rec, 25).unwrap();
    log.restore(&mut w, &mut rec, id, &snap).unwrap();
    let pusher = log
        .add_pusher(
            &mut w,
            &mut rec,
            Vector3::new(0.01, 0.05, 0.02),
            pose_xyz_rpy([c[0] + 0.12, c[1], 0.02], [0.0; 3]),
        )
        .unwrap();
    log.set_pusher_velocity(&mut w, &mut rec, pusher, Vector3::new(-0.05, 0.0, 0.0))
        .unwrap();
    log.step_n(&mut w, &mut rec, 90).unwrap();
    log.finish(&w, &mut rec).unwrap();
    rec.finish().unwrap();
    hashes(path)
}

fn records(path: &Path) -> Vec<ReplayRecord> {
    read_file(path)
        .unwrap()
        .topic(REPLAY_TOPIC)
        .map(|m| ReplayRecord::from_json(&m.data).unwrap())
        .collect()
}

fn hashes(path: &Path) -> Vec<u64> {
    records(path)
        .iter()
        .filter_map(|r| r.entry.hash().unwrap())
        .collect()
}

/// Copies a finished recording record by record, passing each replay
/// record through `edit` (a well-formed file with valid CRCs: only the
/// re-simulation can notice the change).
fn rewrite(src: &Path, dst: &Path, edit: impl Fn(usize, &mut ReplayRecord)) {
    let c = read_file(src).unwrap();
    let mut w =
        mcap::Writer::new(std::io::BufWriter::new(std::fs::File::create(dst).unwrap())).unwrap();
    for (name, kv) in &c.metadata {
        w.write_metadata(&mcap::records::Metadata {
            name: name.clone(),
            metadata: kv.clone(),
        })
        .unwrap();
    }
    for (name, data) in &c.attachments {
        w.attach(&mcap::Attachment {
            log_time: 0,
            create_time: 0,
            name: name.clone(),
            media_type: "application/toml".into(),
            data: Cow::Borrowed(data),
        })
        .unwrap();
    }
    let mut schemas: BTreeMap<String, u16> = BTreeMap::new();
    let mut channels: BTreeMap<String, u16> = BTreeMap::new();
    let mut k = 0;
    for m in &c.messages {
        if !channels.contains_key(&m.topic) {
            let s = &c.schemas[&m.schema_name];
            let sid = match schemas.get(&s.name) {
                Some(&id) => id,
                None => {
                    let id = w.add_schema(&s.name, &s.encoding, &s.data).unwrap();
                    schemas.insert(s.name.clone(), id);
                    id
                }
            };
            let cid = w
                .add_channel(sid, &m.topic, &m.message_encoding, &BTreeMap::new())
                .unwrap();
            channels.insert(m.topic.clone(), cid);
        }
        let mut data = m.data.clone();
        if m.topic == REPLAY_TOPIC {
            let mut r = ReplayRecord::from_json(&m.data).unwrap();
            edit(k, &mut r);
            k += 1;
            data = serde_json::to_vec(&r.to_json().unwrap()).unwrap();
        }
        let header = mcap::records::MessageHeader {
            channel_id: channels[&m.topic],
            sequence: m.sequence,
            log_time: m.log_time_ns,
            publish_time: m.publish_time_ns,
        };
        w.write_to_known_channel(&header, &data).unwrap();
    }
    w.finish().unwrap();
}

#[test]
fn recorded_episode_verifies_and_is_deterministic() {
    let a = tmp("replay-a");
    let b = tmp("replay-b");
    let ha = record_episode(&a, true);
    let hb = record_episode(&b, false);
    assert_eq!(ha, hb, "same commands, same hashes");
    assert!(ha.len() >= 10, "periodic hashes: {}", ha.len());
    assert!(ha.windows(2).any(|w| w[0] != w[1]), "the state evolves");

    let recs = records(&a);
    assert!(matches!(recs[0].entry, ReplayEntry::Begin { .. }));
    let ops: Vec<&ReplayEntry> = recs.iter().map(|r| &r.entry).collect();
    assert_eq!(
        ops.iter()
            .filter(|e| matches!(e, ReplayEntry::ToolTarget { .. }))
            .count(),
        1,
        "the refused NaN target is not logged"
    );
    assert!(ops
        .iter()
        .any(|e| matches!(e, ReplayEntry::Restore { id: 0 })));

    for p in [&a, &b] {
        let r = verify(p).unwrap();
        assert!(r.ok(), "{r}");
        assert_eq!(r.hashes_checked as usize, ha.len());
        assert_eq!(r.records as usize, recs.len());
        assert!(r.commands >= 10);
        assert!(r.to_string().contains("VERIFIED"));
    }
    // A faithful copy still verifies (the rewriter itself changes nothing).
    let copy = tmp("replay-copy");
    rewrite(&a, &copy, |_, _| {});
    let rc = verify(&copy).unwrap();
    assert!(rc.ok(), "{rc}");
    for p in [a, b, copy] {
        std::fs::remove_file(p).unwrap();
    }
}

/// A change to the k-th replay record.
type Edit = dyn Fn(usize, &mut ReplayRecord);

#[test]
fn tampered_recordings_fail_verification() {
    let src = tmp("replay-src");
    record_episode(&src, true);
    let recs = records(&src);
    let target = recs
        .iter()
        .position(|r| matches!(r.entry, ReplayEntry::ToolTarget { .. }))
        .unwrap();
    let hash_at = recs
        .iter()
        .rposition(|r| matches!(r.entry, ReplayEntry::StateHash { .. }))
        .unwrap();
    let speed = recs
        .iter()
        .position(|r| matches!(r.entry, ReplayEntry::ToolSpeedLimit { .. }))
        .unwrap();
    let suction = recs
        .iter()
        .position(|r| matches!(r.entry, ReplayEntry::SuctionOn { .. }))
        .unwrap();

    let cases: Vec<(&str, Box<Edit>)> = vec![
        (
            "tool target moved by one ulp",
            Box::new(move |k, r| {
                if k == target {
                    if let ReplayEntry::ToolTarget { xyz_m, .. } = &mut r.entry {
                        xyz_m[0] = f64::from_bits(xyz_m[0].to_bits() + 1);
                    }
                }
            }),
        ),
        (
            "speed limit changed",
            Box::new(move |k, r| {
                if k == speed {
                    r.entry = ReplayEntry::ToolSpeedLimit { speed_mps: 0.2 };
                }
            }),
        ),
        (
            "command one tick later",
            Box::new(move |k, r| {
                if k == target {
                    r.tick += 1;
                }
            }),
        ),
        (
            "suction result flipped",
            Box::new(move |k, r| {
                if k == suction {
                    if let ReplayEntry::SuctionOn { attached } = &mut r.entry {
                        *attached = !*attached;
                    }
                }
            }),
        ),
        (
            "final hash edited",
            Box::new(move |k, r| {
                if k == hash_at {
                    let h = r.entry.hash().unwrap().unwrap();
                    r.entry = ReplayEntry::state_hash(h ^ 1);
                }
            }),
        ),
    ];
    for (what, edit) in cases {
        let dst = tmp("replay-tampered");
        rewrite(&src, &dst, edit);
        let r = verify(&dst).unwrap();
        assert!(r.complete, "{what}: the rewritten file itself is sound");
        assert!(!r.ok(), "{what}: must fail\n{r}");
        assert!(r.mismatch.is_some(), "{what}");
        assert!(r.to_string().contains("FAILED"));
        std::fs::remove_file(&dst).unwrap();
    }

    // A flipped byte inside a compressed chunk: the chunk CRC stops the
    // reader, the file counts as damaged and verification fails.
    let mut bytes = std::fs::read(&src).unwrap();
    let mid = bytes.len() / 2;
    bytes[mid] ^= 0x40;
    let dst = tmp("replay-flipped");
    std::fs::write(&dst, &bytes).unwrap();
    match verify(&dst) {
        Ok(r) => assert!(!r.ok() && !r.complete, "{r}"),
        Err(e) => assert!(matches!(e, TpError::Io(_) | TpError::NotFound(_)), "{e}"),
    }
    std::fs::remove_file(&dst).unwrap();

    // A recording without a replay log cannot be verified.
    let plain = tmp("replay-none");
    let rec = Recorder::create(
        &plain,
        &RecordingMeta::sim(&CellConfig::default(), None, "x", 0, "x"),
    )
    .unwrap();
    rec.finish().unwrap();
    assert!(matches!(verify(&plain), Err(TpError::NotFound(_))));
    std::fs::remove_file(&plain).unwrap();
    std::fs::remove_file(&src).unwrap();
}

/// Ground-truth world state and a rendered depth frame read back exactly.
#[test]
fn world_state_and_rendered_depth_read_back_exactly() {
    use foxglove::messages as fg;
    use rand::SeedableRng;
    use tightpack_env::camera::{DepthCamera, RenderOptions};
    use tightpack_env::record::replay::log_world_state;
    use tightpack_env::record::PinholeIntrinsics;

    let cell = CellConfig::default();
    let path = tmp("world-state");
    let mut rec =
        Recorder::create(&path, &RecordingMeta::sim(&cell, None, "state", 1, "none")).unwrap();
    let mut w = SimWorld::new(&cell).unwrap();
    let c = cell.init_bin.pose.xyz_m;
    for i in 0..2 {
        w.add_object(
            "soap",
            pose_xyz_rpy(
                [c[0], c[1] - 0.05 + 0.1 * i as f64, 0.05],
                [0.0, 0.0, 0.4 * i as f64],
            ),
        )
        .unwrap();
    }
    let cam = DepthCamera::new(&cell.init_camera)
        .unwrap()
        .with_resolution(48, 36)
        .unwrap();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let mut truth = Vec::new();
    for _ in 0..3 {
        w.step_n(40);
        log_world_state(&mut rec, &w).unwrap();
        let boxes = w.scene_boxes();
        let f = cam.render(
            &boxes,
            &RenderOptions::from_config(&cell.init_camera),
            &mut rng,
            w.time_s(),
        );
        rec.log_depth(
            "init",
            &f,
            &cam.world_from_camera(),
            &PinholeIntrinsics::from(cam.intrinsics()),
        )
        .unwrap();
        truth.push((
            w.ticks(),
            w.time_s(),
            w.tool_pose(),
            w.object_poses(),
            boxes,
            f,
        ));
    }
    rec.finish().unwrap();
    let c = read_file(&path).unwrap();
    let tfs: Vec<(u64, fg::FrameTransforms)> = c
        .decode::<fg::FrameTransforms>("/tf")
        .unwrap()
        .into_iter()
        .filter(|(_, m)| m.transforms[0].child_frame_id == "tool")
        .collect();
    let scenes = c.decode::<fg::SceneUpdate>("/scene").unwrap();
    let depths = c.decode::<fg::RawImage>("/camera/init/depth").unwrap();
    assert_eq!((tfs.len(), scenes.len(), depths.len()), (3, 3, 3));
    let pose_of = |t: &fg::FrameTransform| {
        let (p, q) = (t.translation.unwrap(), t.rotation.unwrap());
        [p.x, p.y, p.z, q.x, q.y, q.z, q.w]
    };
    let arr = |p: &tightpack_env::Pose| {
        let (t, q) = (p.translation.vector, p.rotation.coords);
        [t.x, t.y, t.z, q.x, q.y, q.z, q.w]
    };
    for (k, (_ticks, t_s, tool, objs, boxes, frame)) in truth.iter().enumerate() {
        let ns = (t_s * 1e9).round() as u64;
        assert_eq!(tfs[k].0, ns, "log time = world.time_s()");
        let tr = &tfs[k].1.transforms;
        assert_eq!(pose_of(&tr[0]), arr(tool));
        for (i, p) in objs.iter().enumerate() {
            assert_eq!(tr[i + 1].child_frame_id, format!("object_{i}"));
            assert_eq!(pose_of(&tr[i + 1]), arr(p));
        }
        let ents = &scenes[k].1.entities;
        assert_eq!(ents.len(), boxes.len());
        for (e, b) in ents.iter().zip(boxes) {
            let cube = &e.cubes[0];
            let p = cube.pose.unwrap();
            let (pp, pq) = (p.position.unwrap(), p.orientation.unwrap());
            assert_eq!([pp.x, pp.y, pp.z, pq.x, pq.y, pq.z, pq.w], arr(&b.pose));
            assert_eq!(cube.size.unwrap().z, 2.0 * b.half_extents_m.z);
        }
        let bytes: Vec<u8> = frame.depth_m.iter().flat_map(|d| d.to_le_bytes()).collect();
        assert_eq!(depths[k].1.data.as_ref(), bytes.as_slice());
        assert_eq!(depths[k].0, ns);
    }
    std::fs::remove_file(&path).unwrap();
}

/// A forged tick (far in the future, or not matching its log time) is
/// reported without stepping through it.
#[test]
fn forged_ticks_are_reported_quickly() {
    let src = tmp("replay-forge-src");
    record_episode(&src, true);
    let dst = tmp("replay-forge");
    rewrite(&src, &dst, |k, r| {
        if k == 2 {
            r.tick = 1 << 40;
        }
    });
    let t0 = std::time::Instant::now();
    let r = verify(&dst).unwrap();
    assert!(!r.ok() && r.mismatch.is_some(), "{r}");
    assert!(
        t0.elapsed().as_secs() < 30,
        "no stepping through 2^40 ticks"
    );
    std::fs::remove_file(&dst).unwrap();
    std::fs::remove_file(&src).unwrap();
}
