//! `tightpack replay FILE --verify` over recordings of the scripted
//! pipelines: an `eval --record` episode of every version V1-V5 re-simulates
//! bit for bit from its recorded cell config, scenario, seed and
//! `/replay/log`; recording does not change the episode; a tampered command
//! fails verification naming the first diverging tick.
//!
//! The default tests use a reduced scene (2 soap bars) so that they stay
//! fast in a debug build; the full 9-bar versions are `#[ignore]`d.

use std::borrow::Cow;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use tightpack_env::record::read::read_file;
use tightpack_env::record::replay::{verify, ReplayEntry, ReplayRecord};
use tightpack_env::record::REPLAY_TOPIC;
use tightpack_env::scenario::ScenarioConfig;
use tightpack_scripted::eval::{run_episode, EpisodeResult, EvalConfig};
use tightpack_scripted::noise::NoiseLevel;
use tightpack_scripted::pipeline::PipelineVersion;

fn out_dir(name: &str) -> PathBuf {
    let d = PathBuf::from(env!("CARGO_TARGET_TMPDIR"))
        .join(format!("record-verify-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn config(v: PipelineVersion, count: usize, record: Option<PathBuf>) -> EvalConfig {
    let mut cfg = EvalConfig::new(v, NoiseLevel::Low, 1, 0);
    cfg.scenario = ScenarioConfig {
        count,
        ..ScenarioConfig::default()
    };
    cfg.record_dir = record;
    cfg
}

fn records(path: &Path) -> Vec<ReplayRecord> {
    read_file(path)
        .unwrap()
        .topic(REPLAY_TOPIC)
        .map(|m| ReplayRecord::from_json(&m.data).unwrap())
        .collect()
}

/// The episode is unchanged by recording (same metrics, log and simulated
/// time), and the recording verifies: every hash matches, the commands cover
/// the whole episode (suction on, targets) and hashes come at the recording
/// period.
fn record_and_verify(v: PipelineVersion, count: usize, seed: u64) -> (PathBuf, EpisodeResult) {
    let dir = out_dir(v.name());
    let plain = run_episode(&config(v, count, None), seed).unwrap();
    let cfg = config(v, count, Some(dir.clone()));
    let rec = run_episode(&cfg, seed).unwrap();
    assert_eq!(
        plain.metrics,
        rec.metrics,
        "{}: recording changed metrics",
        v.name()
    );
    assert_eq!(
        plain.log,
        rec.log,
        "{}: recording changed the run",
        v.name()
    );
    assert_eq!(plain.sim_time_s.to_bits(), rec.sim_time_s.to_bits());
    let path = dir.join(format!("episode_{seed:06}.mcap"));
    let report = verify(&path).unwrap();
    println!("{report}");
    assert!(report.ok(), "{}: {report}", v.name());
    assert!(report.mismatch.is_none());
    let recs = records(&path);
    let ticks_total = (rec.sim_time_s / cfg.cell.physics.dt_s).round() as u64;
    assert_eq!(
        report.final_tick, ticks_total,
        "the log reaches the end of the episode"
    );
    let hashes = recs
        .iter()
        .filter(|r| matches!(r.entry, ReplayEntry::StateHash { .. }))
        .count() as u64;
    // The log starts where build_scenario's settling ended, with at least
    // one hash per `record_every_ticks` from there (plus the first and the
    // last).
    let begin = recs[0].tick;
    assert!(matches!(recs[0].entry, ReplayEntry::Begin { .. }));
    assert!(
        hashes >= (ticks_total - begin) / cfg.record_every_ticks + 2,
        "{hashes} hashes over ticks {begin}..{ticks_total}"
    );
    assert_eq!(report.hashes_checked, hashes);
    let count_op = |f: fn(&ReplayEntry) -> bool| recs.iter().filter(|r| f(&r.entry)).count();
    assert!(count_op(|e| matches!(e, ReplayEntry::SuctionOn { attached: true })) >= 1);
    assert!(count_op(|e| matches!(e, ReplayEntry::ToolTarget { .. })) >= 4);
    assert!(count_op(|e| matches!(e, ReplayEntry::ToolSpeedLimit { .. })) >= 4);
    assert_eq!(
        report.commands as usize + hashes as usize + 1,
        recs.len(),
        "every record is a begin, a hash or a command"
    );
    let c = read_file(&path).unwrap();
    assert_eq!(c.metadata["tightpack"]["pipeline"], v.name());
    assert_eq!(c.metadata["tightpack"]["noise"], "low");
    (path, rec)
}

#[test]
fn every_pipeline_recording_verifies_on_a_two_bar_scene() {
    for v in PipelineVersion::ALL {
        let (path, res) = record_and_verify(v, 2, 3);
        println!(
            "{}: {} transfers, {:.1} s simulated",
            v.name(),
            res.log.stats.transfers,
            res.sim_time_s
        );
        std::fs::remove_dir_all(path.parent().unwrap()).unwrap();
    }
}

#[test]
#[ignore = "5 pipelines x the full 9-bar scene: several minutes in a debug build"]
fn every_pipeline_recording_verifies_on_the_nine_bar_scene() {
    for v in PipelineVersion::ALL {
        let (path, _) = record_and_verify(v, 9, 0);
        std::fs::remove_dir_all(path.parent().unwrap()).unwrap();
    }
}

/// Copies a recording record by record, passing each replay record through
/// `edit`: a well-formed file, only re-simulation can notice the change.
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
fn a_tampered_pipeline_recording_fails_at_the_first_diverging_tick() {
    let (src, _) = record_and_verify(PipelineVersion::V5, 2, 4);
    let recs = records(&src);
    // The second tool target the tool actually moves to (a target the tool
    // already sits at is replaced at the same tick and changes nothing):
    // everything before it replays identically, everything after diverges.
    let target = (0..recs.len() - 1)
        .filter(|&i| {
            matches!(recs[i].entry, ReplayEntry::ToolTarget { .. })
                && recs[i + 1].tick > recs[i].tick
        })
        .nth(1)
        .unwrap();
    let tampered_tick = recs[target].tick;
    let dst = src.with_file_name("tampered.mcap");
    rewrite(&src, &dst, |k, r| {
        if k == target {
            if let ReplayEntry::ToolTarget { xyz_m, .. } = &mut r.entry {
                xyz_m[0] += 0.005;
            }
        }
    });
    let r = verify(&dst).unwrap();
    println!("{r}");
    assert!(r.complete, "the rewritten file itself is sound");
    assert!(!r.ok());
    let m = r.mismatch.clone().unwrap();
    // The first hash after the change, within one hash period.
    let last_ok = r.last_match_tick.unwrap();
    assert!(last_ok <= tampered_tick, "{last_ok} > {tampered_tick}");
    assert!(
        m.tick >= tampered_tick && m.tick <= tampered_tick + 24,
        "divergence at {} for a change at {tampered_tick}",
        m.tick
    );
    assert!(m.what.contains("state hash"), "{}", m.what);
    let text = r.to_string();
    assert!(text.contains("FAILED"), "{text}");
    assert!(
        text.contains(&format!("first divergence at tick {}", m.tick)),
        "{text}"
    );
    std::fs::remove_dir_all(src.parent().unwrap()).unwrap();
}
