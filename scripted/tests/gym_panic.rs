//! Panic safety of the batch on a real env: one `PackMotion-v0` env of a
//! batch of 4 panics inside a step (the `fault_injection` option); the call
//! reports it naming the env and the call, that env needs a reset, and the
//! other three are bit-identical to a batch where nothing panicked, that
//! step and the following ones.

use tightpack_env::TpError;
use tightpack_scripted::gym::batch::{GymBatch, OwnedBuffers};
use tightpack_scripted::gym::options::EnvOptions;
use tightpack_scripted::gym::{registry, Dtype};

const ID: &str = "tightpack/PackMotion-v0";
const OPTS: &str = r#"{"scenario": {"count": 2}, "image_size": 12, "max_episode_steps": 4}"#;
/// Env 2 of a batch reset with seeds 10..14 panics in step 2 of its first episode.
const FAULTY: &str = r#"{"scenario": {"count": 2}, "image_size": 12, "max_episode_steps": 4,
    "fault_injection": {"seed": 12, "panic_at_step": 2}}"#;

fn batch(opts: &str, threads: usize) -> GymBatch {
    let envs = (0..4)
        .map(|_| registry::make_env(ID, opts).unwrap())
        .collect();
    GymBatch::new(envs, threads).unwrap()
}

/// Env `i`'s rows of every output buffer (observation fields as bits,
/// reward bits, done flags, info bits).
fn rows(b: &GymBatch, buf: &OwnedBuffers, i: usize) -> Vec<Vec<u64>> {
    let spec = b.spec();
    let mut out = Vec::new();
    for (k, f) in spec.obs.iter().enumerate() {
        let n = f.len();
        out.push(match f.dtype {
            Dtype::F32 => buf.f32_fields[k][i * n..(i + 1) * n]
                .iter()
                .map(|x| u64::from(x.to_bits()))
                .collect(),
            Dtype::U8 => buf.u8_fields[k][i * n..(i + 1) * n]
                .iter()
                .map(|&x| u64::from(x))
                .collect(),
        });
    }
    let ki = spec.info_keys.len();
    out.push(vec![
        u64::from(buf.reward[i].to_bits()),
        u64::from(buf.terminated[i]),
        u64::from(buf.truncated[i]),
    ]);
    out.push(
        buf.info[i * ki..(i + 1) * ki]
            .iter()
            .map(|x| x.to_bits())
            .collect(),
    );
    out
}

#[test]
fn one_env_panics_the_other_three_are_bit_identical() {
    let mut faulty = batch(FAULTY, 2);
    let mut clean = batch(OPTS, 2);
    let spec = faulty.spec().clone();
    let mut fb = OwnedBuffers::new(&spec, 4);
    let mut cb = OwnedBuffers::new(&spec, 4);
    let seeds: Vec<Option<u64>> = (10..14).map(Some).collect();
    fb.reset(&mut faulty, &seeds).unwrap();
    cb.reset(&mut clean, &seeds).unwrap();
    let a = spec.action_dim();
    for t in 0..7 {
        // A different, in-range action per env and step.
        let actions: Vec<f32> = (0..4 * a)
            .map(|j| {
                let (lo, hi) = (spec.action_low[j % a], spec.action_high[j % a]);
                lo + (hi - lo) * (((t * 5 + j * 3) % 7) as f32 / 6.0)
            })
            .collect();
        let r = fb.step(&mut faulty, &actions, true);
        cb.step(&mut clean, &actions, true).unwrap();
        if t == 1 {
            let e = r.unwrap_err();
            let m = e.to_string();
            assert!(matches!(e, TpError::Internal(_)), "{m}");
            assert!(
                m.contains("tightpack/PackMotion-v0 env 2 (of 4): `step` panicked")
                    && m.contains("panic in step 2 of the episode seeded 12"),
                "{m}"
            );
            assert_eq!(faulty.needs_reset(), &[false, false, true, false]);
            assert!(fb.truncated[2] && !fb.terminated[2] && fb.reward[2] == 0.0);
        } else {
            r.unwrap();
        }
        for i in [0, 1, 3] {
            assert_eq!(
                rows(&faulty, &fb, i),
                rows(&clean, &cb, i),
                "env {i}, t = {t}"
            );
        }
    }
    assert!(faulty.needs_reset().iter().all(|&x| !x));
    // A reset recovers every env: the same seeds, the same first observations
    // (env 2 panics again in step 2 of that episode: it is the same seed).
    fb.reset(&mut faulty, &seeds).unwrap();
    cb.reset(&mut clean, &seeds).unwrap();
    for i in 0..4 {
        // A reset writes the observation and info rows (not reward and done).
        let (mut f, mut c) = (rows(&faulty, &fb, i), rows(&clean, &cb, i));
        let step_row = f.len() - 2;
        f.remove(step_row);
        c.remove(step_row);
        assert_eq!(f, c, "env {i} after reset");
    }
}

#[test]
fn fault_injection_options_are_validated_naming_the_field() {
    let ok =
        EnvOptions::from_json(r#"{"fault_injection": {"seed": 3, "panic_at_step": 0}}"#).unwrap();
    assert_eq!(
        ok.fault_injection.map(|f| (f.seed, f.panic_at_step)),
        Some((3, 0))
    );
    assert!(EnvOptions::from_json(r#"{"fault_injection": null}"#)
        .unwrap()
        .fault_injection
        .is_none());
    for (json, want) in [
        (
            r#"{"fault_injection": {"seed": 1, "panic_at": 2}}"#,
            "unknown field `panic_at`",
        ),
        (
            r#"{"fault_injection": {"seed": 1}}"#,
            "missing field `panic_at_step`",
        ),
        (
            r#"{"fault_injection": {"seed": -1, "panic_at_step": 2}}"#,
            "-1",
        ),
        (r#"{"fault_injection": 5}"#, "invalid type"),
    ] {
        let e = EnvOptions::from_json(json).unwrap_err();
        let m = e.to_string();
        assert!(matches!(e, TpError::Parse(_)), "{m}");
        assert!(
            m.contains("fault_injection: ") && m.contains(want),
            "{json}: {m}"
        );
    }
}

#[test]
fn the_panicked_episode_recording_is_finished_and_readable() {
    use tightpack_env::record::read::read_file;
    use tightpack_env::record::ACTION_TOPIC;
    use tightpack_scripted::gym::record::RolloutConfig;

    let dir = std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("gym_panic_recording");
    let _ = std::fs::remove_dir_all(&dir);
    let mut b = batch(FAULTY, 1);
    b.record_to(RolloutConfig::new(&dir, b.spec(), FAULTY).unwrap())
        .unwrap();
    let spec = b.spec().clone();
    let mut buf = OwnedBuffers::new(&spec, 4);
    buf.reset(&mut b, &(10..14).map(Some).collect::<Vec<_>>())
        .unwrap();
    let mid: Vec<f32> = (0..4)
        .flat_map(|_| {
            spec.action_low
                .iter()
                .zip(&spec.action_high)
                .map(|(l, h)| 0.5 * (l + h))
        })
        .collect();
    buf.step(&mut b, &mid, true).unwrap();
    let e = buf.step(&mut b, &mid, true).unwrap_err().to_string();
    assert!(
        e.contains("env 2 (of 4)") && e.contains("ends at the last step before the panic"),
        "{e}"
    );
    // Env 2's first episode file holds its one completed step.
    let file = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.to_string_lossy().contains("_env002_ep000000_seed12"))
        .expect("env 2's episode file");
    let rec = read_file(&file).unwrap();
    assert_eq!(rec.topic(ACTION_TOPIC).count(), 1);
    // The next step starts env 2's next episode, recorded in a new file.
    buf.step(&mut b, &mid, true).unwrap();
    let open = b.stop_recording().unwrap();
    assert_eq!(open.len(), 4);
    assert!(open
        .iter()
        .any(|p| p.to_string_lossy().contains("_env002_ep000001_")));
}
