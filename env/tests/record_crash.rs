//! Crash safety: a recording whose writer dies without `finish()` (abort,
//! SIGKILL, truncation) reads back up to the last complete message, with its
//! metadata and attachments; a panic still finishes the file.
//!
//! The abort and kill cases run this test binary again as a child process
//! (the ignored test `crash_child`), which writes messages and then dies.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use tightpack_env::config::CellConfig;
use tightpack_env::geom::DepthFrame;
use tightpack_env::record::read::{read_bytes, read_file};
use tightpack_env::record::{
    FlushPolicy, PinholeIntrinsics, RecordOptions, Recorder, RecordingMeta,
};

const N_STEPS: u64 = 40;
const CHILD_PATH: &str = "TP_RECORD_CRASH_PATH";
const CHILD_MODE: &str = "TP_RECORD_CRASH_MODE";

fn tmp(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(format!("{name}-{}.mcap", std::process::id()))
}

fn meta() -> RecordingMeta {
    RecordingMeta::sim(&CellConfig::default(), None, "crash", 77, "V1")
}

fn frame(k: u64) -> DepthFrame {
    let (w, h) = (16, 12);
    DepthFrame {
        width: w,
        height: h,
        depth_m: (0..w * h)
            .map(|i| 0.5 + (i as f32) * 1e-4 + k as f32 * 1e-3)
            .collect(),
        mask: (0..w * h).map(|i| (i % 7) as u16).collect(),
        stamp_s: k as f64 * 0.1,
    }
}

const K: PinholeIntrinsics = PinholeIntrinsics {
    fx: 20.0,
    fy: 20.0,
    cx: 7.5,
    cy: 5.5,
};

/// Writes N_STEPS steps: a JSON step message and a depth frame (4 messages).
fn write_steps(rec: &mut Recorder) {
    for k in 0..N_STEPS {
        rec.log_json("/step", k as f64 * 0.1, &serde_json::json!({"k": k}))
            .unwrap();
        rec.log_depth("goal", &frame(k), &tightpack_env::Pose::identity(), &K)
            .unwrap();
    }
}

/// Checks that a crashed file holds exactly the N_STEPS steps.
fn check_all_steps(path: &Path) {
    let c = read_file(path).unwrap();
    assert!(!c.finished, "a crashed file has no summary");
    let steps = c.json("/step").unwrap();
    assert_eq!(steps.len() as u64, N_STEPS);
    for (k, (ns, v)) in steps.iter().enumerate() {
        assert_eq!(v["k"], k as u64);
        assert_eq!(*ns, (k as f64 * 0.1 * 1e9).round() as u64);
    }
    let depth = c
        .decode::<foxglove::messages::RawImage>("/camera/goal/depth")
        .unwrap();
    assert_eq!(depth.len() as u64, N_STEPS);
    let last = &depth.last().unwrap().1;
    let expect: Vec<u8> = frame(N_STEPS - 1)
        .depth_m
        .iter()
        .flat_map(|d| d.to_le_bytes())
        .collect();
    assert_eq!(last.data.as_ref(), expect.as_slice());
    assert_eq!(c.meta().unwrap()["seed"], "77");
    assert!(c.attachment_text("cell.toml").unwrap().contains("[tool]"));
}

/// Child process body (run by the tests below, ignored otherwise).
#[test]
#[ignore = "child process of the crash tests"]
fn crash_child() {
    let path = std::env::var(CHILD_PATH).expect("run by crash tests only");
    let mode = std::env::var(CHILD_MODE).unwrap();
    let mut rec = Recorder::create(&path, &meta()).unwrap();
    write_steps(&mut rec);
    match mode.as_str() {
        // No unwinding, no destructors, no buffered-writer flush.
        "abort" => std::process::abort(),
        "kill" => {
            // libtest may prefix the line with `test crash_child ... `.
            println!("READY");
            std::thread::sleep(std::time::Duration::from_secs(120));
            unreachable!("the parent kills this process");
        }
        other => panic!("unknown mode {other}"),
    }
}

fn spawn_child(path: &Path, mode: &str) -> std::process::Child {
    Command::new(std::env::current_exe().unwrap())
        .args([
            "--ignored",
            "--exact",
            "crash_child",
            "--nocapture",
            "--test-threads=1",
        ])
        .env(CHILD_PATH, path)
        .env(CHILD_MODE, mode)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap()
}

#[test]
fn aborted_writer_leaves_all_complete_messages() {
    let path = tmp("abort");
    let status = spawn_child(&path, "abort").wait().unwrap();
    assert!(!status.success(), "the child must have died");
    check_all_steps(&path);
    std::fs::remove_file(&path).unwrap();
}

#[test]
fn killed_writer_leaves_all_complete_messages() {
    let path = tmp("kill");
    let mut child = spawn_child(&path, "kill");
    let mut line = String::new();
    let mut out = BufReader::new(child.stdout.take().unwrap());
    loop {
        line.clear();
        assert!(out.read_line(&mut line).unwrap() > 0, "child ended early");
        if line.contains("READY") {
            break;
        }
    }
    child.kill().unwrap(); // SIGKILL
    let status = child.wait().unwrap();
    assert!(!status.success());
    check_all_steps(&path);
    std::fs::remove_file(&path).unwrap();
}

#[test]
fn panicking_writer_thread_still_finishes_the_file() {
    let path = tmp("panic");
    let p = path.clone();
    let r = std::thread::spawn(move || {
        let mut rec = Recorder::create(&p, &meta()).unwrap();
        write_steps(&mut rec);
        panic!("simulated failure mid-episode");
    })
    .join();
    assert!(r.is_err());
    let c = read_file(&path).unwrap();
    assert!(c.finished, "Drop during unwinding writes the summary");
    assert_eq!(c.json("/step").unwrap().len() as u64, N_STEPS);
    std::fs::remove_file(&path).unwrap();
}

/// A file that does not start like MCAP is an error, however short; one
/// that is a prefix of the magic (or empty) is a crashed recording.
#[test]
fn only_a_prefix_of_the_magic_reads_as_an_empty_crashed_recording() {
    for bad in [
        &b"P"[..],
        b"PK\x03\x04",
        b"\x89MCAP0\rX",
        b"not an mcap file at all",
    ] {
        let e = read_bytes(bad).unwrap_err().to_string();
        assert!(e.contains("bad magic"), "{bad:?}: {e}");
    }
    for n in 0..8 {
        let c = read_bytes(&mcap::MAGIC[..n]).unwrap();
        assert!(
            c.truncated && !c.finished && c.messages.is_empty(),
            "{n} bytes"
        );
    }
}

/// Cutting a finished file at every length yields a prefix of its messages,
/// never an error, and a cut at a message's end keeps that message.
#[test]
fn every_truncation_reads_a_prefix() {
    for (name, flush) in [
        ("trunc-each", FlushPolicy::EveryMessage),
        ("trunc-chunk", FlushPolicy::ChunkBytes(4096)),
    ] {
        let path = tmp(name);
        let opts = RecordOptions {
            flush,
            ..Default::default()
        };
        let mut rec = Recorder::create_with_options(&path, &meta(), opts).unwrap();
        // Remember the file length after each complete message.
        let mut ends = Vec::new();
        for k in 0..N_STEPS {
            rec.log_json("/step", k as f64 * 0.1, &serde_json::json!({"k": k}))
                .unwrap();
            if flush == FlushPolicy::EveryMessage {
                ends.push(std::fs::metadata(&path).unwrap().len() as usize);
            }
        }
        rec.finish().unwrap();
        let full = std::fs::read(&path).unwrap();
        let all = read_bytes(&full).unwrap();
        assert!(all.finished);
        assert_eq!(all.messages.len() as u64, N_STEPS);
        let mut prev = 0;
        // from 0 bytes: a kill before the magic is complete (an empty file
        // included) reads as a recording with no messages yet
        for len in (0..8)
            .chain((8..=full.len()).step_by(7))
            .chain([full.len()])
        {
            let c = read_bytes(&full[..len]).unwrap();
            let n = c.messages.len();
            assert!(n >= prev, "more bytes never give fewer messages");
            assert_eq!(c.messages[..], all.messages[..n], "a prefix, in order");
            assert_eq!(c.finished, len == full.len());
            prev = n;
        }
        for (k, &end) in ends.iter().enumerate() {
            let c = read_bytes(&full[..end]).unwrap();
            assert_eq!(c.messages.len(), k + 1, "cut right after message {k}");
            assert!(!c.finished);
            assert_eq!(c.meta().unwrap()["seed"], "77");
        }
        std::fs::remove_file(&path).unwrap();
    }
}
