//! Helpers shared by the integration tests.
#![allow(dead_code)]

use std::path::PathBuf;
use tightpack_hardware::fri::client::{
    ClientEvent, Command, HoldReason, LbrApplication, StepContext,
};
use tightpack_hardware::fri::codec::SessionState;
use tightpack_hardware::kinematics::{IiwaModel, JointLimits};
use tightpack_hardware::safety::{EnvelopeConfig, SafetyEnvelope};

/// The golden FRI fixtures: `$TIGHTPACK_FRI_FIXTURES`, else the first
/// `shared/fixtures/fri-1.15` found walking up from the crate. Panics (the
/// test fails) when absent: these tests must not pass without their data.
pub fn fixture_dir() -> PathBuf {
    if let Ok(p) = std::env::var("TIGHTPACK_FRI_FIXTURES") {
        return PathBuf::from(p);
    }
    let mut dir = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    loop {
        let cand = dir.join("shared/fixtures/fri-1.15");
        if cand.join("index.json").is_file() {
            return cand;
        }
        if !dir.pop() {
            panic!("FRI fixtures not found: set TIGHTPACK_FRI_FIXTURES");
        }
    }
}

pub fn index() -> serde_json::Value {
    let text = std::fs::read_to_string(fixture_dir().join("index.json")).expect("index.json");
    serde_json::from_str(&text).expect("index.json parses")
}

pub fn packet_bytes(file: &str) -> Vec<u8> {
    std::fs::read(fixture_dir().join(file)).expect("fixture file")
}

/// The reference sessions recorded with KUKA's official client
/// (`tests/fixtures/fri-1.15-*`, see the README there), sorted.
pub fn reference_sessions() -> Vec<PathBuf> {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures");
    let mut ours: Vec<PathBuf> = std::fs::read_dir(&root)
        .expect("tests/fixtures")
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.file_name()
                .is_some_and(|n| n.to_string_lossy().starts_with("fri-1.15-"))
                && p.join("index.json").is_file()
        })
        .collect();
    ours.sort();
    assert!(ours.len() >= 3, "the reference sessions are missing");
    ours
}

/// An envelope wide enough for the probe trajectory of the fixtures (its
/// sinusoid starts with a velocity step that a realistic acceleration
/// limit refuses): it still checks counts, finiteness and position limits.
pub fn wide_envelope() -> SafetyEnvelope {
    let model = IiwaModel::iiwa14();
    let mut limits = JointLimits::iiwa14();
    limits.velocity_radps = [10.0; 7];
    limits.acceleration_radps2 = [1e5; 7];
    SafetyEnvelope::new(EnvelopeConfig {
        model,
        limits,
        workspace_min_m: [-5.0; 3],
        workspace_max_m: [5.0; 3],
        cartesian_speed_mps: 100.0,
    })
    .expect("valid envelope")
}

/// One scheduled IO call of the probe.
#[derive(Debug, Clone)]
pub struct IoEvent {
    pub k: u64,
    pub kind: String,
    pub name: String,
    pub value: serde_json::Value,
}

/// The probe application of the fixtures (index.json `probe`).
pub struct Probe {
    pub k: u64,
    pub a1: f64,
    pub f1: f64,
    pub a4: f64,
    pub f4: f64,
    pub io: Vec<IoEvent>,
    pub command_calls: u64,
}

impl Probe {
    pub fn from_index(ix: &serde_json::Value) -> Self {
        let p = &ix["probe"];
        let io = p["io_events"]
            .as_array()
            .expect("io_events")
            .iter()
            .map(|e| IoEvent {
                k: e["k"].as_u64().expect("k"),
                kind: e["kind"].as_str().expect("kind").to_string(),
                name: e["name"].as_str().expect("name").to_string(),
                value: e["value"].clone(),
            })
            .collect();
        Probe {
            k: 0,
            a1: p["A1"].as_f64().expect("A1"),
            f1: p["F1"].as_f64().expect("F1"),
            a4: p["A4"].as_f64().expect("A4"),
            f4: p["F4"].as_f64().expect("F4"),
            io,
            command_calls: 0,
        }
    }

    /// The probe's joint command for step `k` (C++ `double`, left to right).
    pub fn trajectory(&self, ipo: &[f64; 7], k: u64, send_period_ms: u32) -> [f64; 7] {
        let pi = std::f64::consts::PI;
        let t = k as f64 * (f64::from(send_period_ms) * 0.001);
        let mut q = *ipo;
        q[0] = ipo[0] + self.a1 * (2.0 * pi * self.f1 * t).sin();
        q[3] = ipo[3] + self.a4 * (2.0 * pi * self.f4 * t).sin();
        q
    }
}

impl LbrApplication for Probe {
    fn on_state_change(&mut self, _old: SessionState, new: SessionState) {
        if new == SessionState::CommandingActive {
            self.k = 0;
        }
    }

    fn on_hold(&mut self, ctx: &StepContext<'_>, event: &ClientEvent) {
        // The official client calls command() in every COMMANDING_ACTIVE
        // step, a safety stop included, where this client holds without
        // calling it: count the step as the SDK probe's k does (not for the
        // probe's own hold, where the SDK's command() threw before k += 1).
        // (an envelope violation comes after command() ran and counted)
        let held_without_command =
            matches!(event, ClientEvent::Held(h) if !matches!(h, HoldReason::Application(_)));
        if ctx.state == SessionState::CommandingActive && held_without_command {
            self.k += 1;
        }
    }

    fn command(&mut self, ctx: &StepContext<'_>, cmd: &mut Command) {
        self.command_calls += 1;
        // The SDK's getIpoJointPosition() throws without ipoData (the step
        // then sends nothing and k does not advance); this client's
        // applications have no exceptions: the probe holds instead.
        let Some(ipo) = ctx.ipo() else {
            cmd.hold("IPO joint position not available");
            return;
        };
        let sp = ctx
            .msg
            .connection_info
            .and_then(|c| c.send_period_ms)
            .unwrap_or(0);
        let q = self.trajectory(&ipo, self.k, sp);
        cmd.set_joint_position(&q);
        for e in self.io.clone().iter().filter(|e| e.k == self.k) {
            let r = match e.kind.as_str() {
                "setBooleanIOValue" => {
                    cmd.set_boolean_io(&e.name, e.value.as_bool().expect("bool"))
                }
                "setDigitalIOValue" => cmd.set_digital_io(&e.name, e.value.as_u64().expect("u64")),
                "setAnalogIOValue" => cmd.set_analog_io(&e.name, e.value.as_f64().expect("f64")),
                other => panic!("unknown probe IO call {other}"),
            };
            r.expect("probe IO write accepted");
        }
        self.k += 1;
    }
}

use nalgebra::Vector3;
use tightpack_hardware::emulator::{EmulatorConfig, Faults, FriEmulator};

use tightpack_hardware::kinematics::{top_down_pose, Joints, Pose};
use tightpack_hardware::lifecycle::{Adapter, AdapterConfig};

/// Joints of the home pose of the default cell: cup at (0.5, 0, 0.35), top down.
pub fn home_q() -> Joints {
    let m = IiwaModel::iiwa14();
    m.ik_nearest(
        &top_down_pose(Vector3::new(0.5, 0.0, 0.35), 0.0),
        &[0.0, 0.6, 0.0, -1.4, 0.0, 1.1, 0.0],
        0.0,
        0.1,
    )
    .expect("home reachable")
    .q
}

/// A top-down tool pose.
pub fn td(x: f64, y: f64, z: f64) -> Pose {
    top_down_pose(Vector3::new(x, y, z), 0.0)
}

/// Emulator + adapter, stepped in process (deterministic).
pub struct Rig {
    pub emu: FriEmulator,
    pub adapter: Adapter,
    /// Every client event `(tick, event)`.
    pub events: Vec<(u64, ClientEvent)>,
    /// Every reply the client sent `(tick, state of the answered message, joints)`.
    pub sent: Vec<(u64, SessionState, Vec<f64>)>,
}

impl Rig {
    pub fn new(faults: Faults, seed: u64, cfg: AdapterConfig) -> Self {
        Rig::with_emulator(
            EmulatorConfig {
                initial_q: home_q(),
                seed,
                faults,
                ..EmulatorConfig::default()
            },
            cfg,
        )
    }

    pub fn with_emulator(emu_cfg: EmulatorConfig, cfg: AdapterConfig) -> Self {
        let emu = FriEmulator::new(emu_cfg).expect("emulator");
        let mut adapter = Adapter::new();
        adapter.configure(cfg).expect("configure");
        Rig {
            emu,
            adapter,
            events: Vec::new(),
            sent: Vec::new(),
        }
    }

    /// One send period.
    pub fn cycle(&mut self) {
        let tick = self.emu.tick_count();
        let datagrams = self.emu.tick();
        if datagrams.is_empty() {
            if let Some(e) = self.adapter.on_receive_timeout().expect("configured") {
                self.events.push((tick, e));
            }
        }
        for d in datagrams {
            let out = self.adapter.step(&d).expect("configured");
            for e in out.events {
                self.events.push((tick, e));
            }
            if let Some(r) = out.reply {
                let m = tightpack_hardware::fri::codec::CommandMessage::decode(&r)
                    .expect("own reply decodes");
                let jp = m
                    .command_data
                    .and_then(|c| c.joint_position)
                    .unwrap_or_default();
                self.sent
                    .push((tick, out.state.expect("replied => state"), jp));
                self.emu.deliver(&r);
            }
        }
    }

    pub fn run_until(&mut self, max: usize, f: impl Fn(&Rig) -> bool) -> bool {
        for _ in 0..max {
            if f(self) {
                return true;
            }
            self.cycle();
        }
        f(self)
    }

    /// Open the session, wait for MONITORING_READY, start the overlay
    /// motion, wait for COMMANDING_ACTIVE, arm.
    pub fn bring_up(&mut self) {
        self.emu.open_session();
        assert!(
            self.run_until(400, |r| r.emu.state() == SessionState::MonitoringReady),
            "ready"
        );
        self.emu.start_motion();
        assert!(
            self.run_until(200, |r| r.adapter.fri().unwrap().state()
                == SessionState::CommandingActive),
            "commanding"
        );
        self.adapter.arm().expect("arm");
    }
}
