//! Rollout recording in the batch layer (`GymBatch::record_to`): one MCAP
//! file per episode with exactly the observations, actions, rewards, reward
//! terms and done flags the batch wrote into its buffers; recording does not
//! change the rollout.

use std::path::PathBuf;

use foxglove::messages as fg;
use prost::Message;
use tightpack_env::record::read::read_file;
use tightpack_env::record::replay::verify;
use tightpack_env::record::{ACTION_TOPIC, REWARD_TOPIC};
use tightpack_env::TpError;
use tightpack_scripted::gym::batch::{GymBatch, OwnedBuffers};
use tightpack_scripted::gym::record::{observation_image_topic, RolloutConfig, OBSERVATION_TOPIC};
use tightpack_scripted::gym::{registry, Dtype};

const OPTS: &str = r#"{"scenario": {"count": 2}, "image_size": 12, "max_episode_steps": 3}"#;
const ID: &str = "tightpack/PackMotion-v0";

fn batch(n: usize) -> GymBatch {
    let envs = (0..n)
        .map(|_| registry::make_env(ID, OPTS).unwrap())
        .collect();
    GymBatch::new(envs, 1).unwrap()
}

/// One row of what the batch returned for env `i` after a reset or step:
/// (f32 fields, u8 fields, reward, done), flattened per field.
type Row = (Vec<Vec<f32>>, Vec<Vec<u8>>, f32, bool);

fn row(b: &GymBatch, buf: &OwnedBuffers, i: usize, final_obs: bool) -> Row {
    let spec = b.spec();
    let (f32s, u8s) = if final_obs {
        (&buf.final_f32, &buf.final_u8)
    } else {
        (&buf.f32_fields, &buf.u8_fields)
    };
    let mut f = Vec::new();
    let mut u = Vec::new();
    for (k, fs) in spec.obs.iter().enumerate() {
        let n = fs.len();
        match fs.dtype {
            Dtype::F32 => f.push(f32s[k][i * n..(i + 1) * n].to_vec()),
            Dtype::U8 => u.push(u8s[k][i * n..(i + 1) * n].to_vec()),
        }
    }
    (f, u, buf.reward[i], buf.terminated[i] || buf.truncated[i])
}

/// Runs 2 envs for 7 steps (step limit 3: two finished episodes and an open
/// one each) and returns, per env, the observation each action answered,
/// the action, reward and done flag.
fn rollout(record: Option<PathBuf>) -> Vec<Vec<(Row, Vec<f32>)>> {
    let mut b = batch(2);
    let recording = record.is_some();
    if let Some(dir) = record {
        let cfg = RolloutConfig::new(dir, b.spec(), OPTS).unwrap();
        b.record_to(cfg).unwrap();
    }
    let mut buf = OwnedBuffers::new(b.spec(), 2);
    buf.reset(&mut b, &[Some(7), Some(8)]).unwrap();
    let mut out = vec![Vec::new(), Vec::new()];
    for t in 0..7 {
        let actions: Vec<f32> = (0..10)
            .map(|j| (((t * 10 + j) as f32) * 0.37).sin())
            .collect();
        let before: Vec<Row> = (0..2).map(|i| row(&b, &buf, i, false)).collect();
        buf.step(&mut b, &actions, true).unwrap();
        for i in 0..2 {
            let after = row(&b, &buf, i, false);
            out[i].push((
                (before[i].0.clone(), before[i].1.clone(), after.2, after.3),
                actions[i * 5..(i + 1) * 5].to_vec(),
            ));
        }
    }
    // The third episode of each env is still open: stop_recording finishes it.
    let open = b.stop_recording().unwrap();
    assert_eq!(open.len(), if recording { 2 } else { 0 });
    assert!(!b.recording());
    out
}

#[test]
fn rollout_files_hold_exactly_what_the_batch_returned() {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR"))
        .join(format!("gym-record-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let plain = rollout(None);
    let rec = rollout(Some(dir.clone()));
    for (a, b) in plain.iter().zip(&rec) {
        for (x, y) in a.iter().zip(b) {
            assert_eq!(x.0 .0, y.0 .0, "recording changed the observations");
            assert_eq!(x.0 .2.to_bits(), y.0 .2.to_bits());
            assert_eq!(x.0 .3, y.0 .3);
        }
    }
    let spec = batch(1).spec().clone();
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    files.sort();
    assert_eq!(files.len(), 6, "{files:?}");
    for (i, want) in rec.iter().enumerate() {
        let mine: Vec<&PathBuf> = files
            .iter()
            .filter(|p| {
                p.file_name()
                    .unwrap()
                    .to_string_lossy()
                    .contains(&format!("_env{i:03}_"))
            })
            .collect();
        assert_eq!(mine.len(), 3);
        let mut k = 0;
        for p in mine {
            let c = read_file(p).unwrap();
            assert!(c.finished, "{}", p.display());
            let meta = &c.metadata["tightpack"];
            assert_eq!(meta["recording_kind"], "rollout");
            assert_eq!(meta["env_id"], ID);
            let obs: Vec<serde_json::Value> = c
                .topic(OBSERVATION_TOPIC)
                .map(|m| serde_json::from_slice(&m.data).unwrap())
                .collect();
            let acts: Vec<serde_json::Value> = c
                .topic(ACTION_TOPIC)
                .map(|m| serde_json::from_slice(&m.data).unwrap())
                .collect();
            let rews: Vec<serde_json::Value> = c
                .topic(REWARD_TOPIC)
                .map(|m| serde_json::from_slice(&m.data).unwrap())
                .collect();
            assert_eq!(
                obs.len(),
                acts.len() + 1,
                "one observation more than actions"
            );
            let depth: Vec<fg::RawImage> = c
                .topic(&observation_image_topic("depth"))
                .map(|m| fg::RawImage::decode(m.data.as_slice()).unwrap())
                .collect();
            assert_eq!(depth.len(), obs.len());
            for (s, a) in acts.iter().enumerate() {
                let ((f, u, r, d), act) = &want[k];
                k += 1;
                assert_eq!(a["step"], s as u64);
                let got: Vec<f32> = a["vector"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|x| x.as_f64().unwrap() as f32)
                    .collect();
                assert_eq!(&got, act);
                assert_eq!(rews[s]["reward"].as_f64().unwrap() as f32, *r);
                let done = rews[s]["terminated"].as_bool().unwrap()
                    || rews[s]["truncated"].as_bool().unwrap();
                assert_eq!(done, *d);
                assert!(rews[s]["terms"].get("time").is_some());
                // non-image fields, exact
                let mut fi = 0;
                for fs in &spec.obs {
                    if fs.is_image {
                        continue;
                    }
                    let vals: Vec<f32> = obs[s]["fields"][&fs.name]
                        .as_array()
                        .unwrap()
                        .iter()
                        .map(|x| x.as_f64().unwrap() as f32)
                        .collect();
                    // depth is the only u8/image field; the rest are f32 in order
                    assert_eq!(vals, f[fi], "{}", fs.name);
                    fi += 1;
                }
                assert_eq!(depth[s].data.as_ref(), u[0].as_slice());
                assert_eq!(depth[s].encoding, "mono8");
                assert_eq!((depth[s].width, depth[s].height), (12, 24));
            }
        }
        assert_eq!(k, want.len(), "every step of env {i} is in its files");
    }
    // A rollout has no replay log: verify says so instead of passing.
    assert!(matches!(verify(&files[0]), Err(TpError::NotFound(_))));
    std::fs::remove_dir_all(&dir).unwrap();
}
