//! Property: 100,000 random and adversarial policy outputs (NaN, infinities,
//! huge values, jumps, wrong lengths, values at and beyond the limits, and
//! plausible small steps) pass through the FRI client in
//! COMMANDING_ACTIVE; every command that reaches the wire is inside the
//! envelope relative to the previous one on the wire.
#![allow(clippy::needless_range_loop)]

mod common;

use common::home_q;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tightpack_hardware::fri::client::{
    ClientEvent, ClientOptions, Command, FriClient, LbrApplication, StepContext,
};
use tightpack_hardware::fri::codec::{
    CommandMessage, ConnectionInfo, ConnectionQuality, IpoData, MessageHeader, MonitorData,
    MonitoringMessage, SessionState, MONITORING_MESSAGE_ID,
};
use tightpack_hardware::kinematics::Joints;
use tightpack_hardware::safety::{EnvelopeConfig, SafetyEnvelope};

struct Adversary {
    rng: ChaCha8Rng,
    walk_v: Joints,
    prev_commanded: Option<Joints>,
    drift: Joints,
    steps: u64,
}

impl LbrApplication for Adversary {
    fn command(&mut self, ctx: &StepContext<'_>, cmd: &mut Command) {
        let lim = EnvelopeConfig::default_cell().limits;
        let r = &mut self.rng;
        let mut q: Vec<f64> = ctx.commanded.to_vec();
        // The robot's actual velocity (it follows the wire exactly).
        let actual_v: Joints = match self.prev_commanded {
            Some(p) => std::array::from_fn(|i| (ctx.commanded[i] - p[i]) / 0.005),
            None => [0.0; 7],
        };
        self.prev_commanded = Some(ctx.commanded);
        self.steps += 1;
        if self.steps % 300 == 0 {
            // A new persistent drift, up to the velocity limits: it drives
            // the tool into the box walls and the speed cap.
            // (Joint speeds of a few percent of the limits already move the
            // tool at the 0.275 m/s cap.)
            let scale = r.random_range(0.01..0.25);
            self.drift =
                std::array::from_fn(|i| r.random_range(-1.0..1.0) * scale * lim.velocity_radps[i]);
        }
        if r.random_range(0..2) == 0 {
            // Half of all steps: the drifting walk alone (long runs of
            // plausible commands between the adversarial ones).
            for i in 0..7 {
                let a_max = 0.99 * lim.acceleration_radps2[i] * 0.005;
                let toward = (self.drift[i] - actual_v[i]).clamp(-a_max, a_max);
                q[i] = ctx.commanded[i] + (actual_v[i] + toward) * 0.005;
            }
            cmd.set_joint_position(&q);
            return;
        }
        match r.random_range(0..10) {
            // Plausible policy output: a random walk in velocity from the
            // robot's actual motion, sometimes too fast or too jerky, and
            // drifting towards the limits and the box walls.
            0..=3 => {
                for i in 0..7 {
                    let a_max = lim.acceleration_radps2[i] * 0.005;
                    let toward = (self.drift[i] - actual_v[i]).clamp(-1.1 * a_max, 1.1 * a_max);
                    let jerk = if r.random_range(0..20) == 0 {
                        3.0 * a_max
                    } else {
                        0.1 * a_max
                    };
                    self.walk_v[i] = (actual_v[i] + toward + r.random_range(-jerk..jerk))
                        .clamp(-1.1 * lim.velocity_radps[i], 1.1 * lim.velocity_radps[i]);
                    q[i] = ctx.commanded[i] + self.walk_v[i] * 0.005;
                }
            }
            4 => q[r.random_range(0..7)] = f64::NAN,
            5 => {
                q[r.random_range(0..7)] = if r.random() {
                    f64::INFINITY
                } else {
                    f64::NEG_INFINITY
                }
            }
            6 => q[r.random_range(0..7)] = r.random_range(-1e300..1e300),
            7 => {
                for (i, v) in q.iter_mut().enumerate() {
                    *v = r.random_range(-1.1..1.1) * lim.position_rad[i];
                }
            }
            8 => {
                let n = r.random_range(0..15);
                q = (0..n).map(|_| r.random_range(-1.0..1.0)).collect();
            }
            _ => {
                let i = r.random_range(0..7);
                q[i] += r.random_range(-1e-3..1e-3)
                    + if r.random() { lim.position_rad[i] } else { 0.0 };
            }
        }
        cmd.set_joint_position(&q);
    }
}

fn monitoring(seq: u32, reflected: u32, commanded: &Joints, ipo: &Joints) -> Vec<u8> {
    MonitoringMessage {
        header: MessageHeader {
            message_identifier: MONITORING_MESSAGE_ID,
            sequence_counter: seq,
            reflected_sequence_counter: reflected,
        },
        monitor_data: Some(MonitorData {
            measured_joint_position: Some(commanded.to_vec()),
            commanded_joint_position: Some(commanded.to_vec()),
            ..MonitorData::default()
        }),
        connection_info: Some(ConnectionInfo {
            session_state: SessionState::CommandingActive,
            quality: ConnectionQuality::Excellent,
            send_period_ms: Some(5),
            receive_multiplier: Some(1),
        }),
        ipo_data: Some(IpoData {
            joint_position: Some(ipo.to_vec()),
            ..IpoData::default()
        }),
        ..MonitoringMessage::default()
    }
    .encode()
}

#[test]
fn no_command_outside_the_envelope_reaches_the_socket() {
    let cfg = EnvelopeConfig::default_cell();
    let env = SafetyEnvelope::new(cfg).unwrap();
    let home = home_q();
    let app = Adversary {
        rng: ChaCha8Rng::seed_from_u64(2024),
        walk_v: [0.0; 7],
        prev_commanded: None,
        drift: [0.0; 7],
        steps: 0,
    };
    let mut client = FriClient::new(app, env, ClientOptions::default());
    let dt = 0.005;
    let lim = cfg.limits;
    let mut commanded = home;
    let mut prev_v = [0.0; 7];
    let (mut refused, mut accepted) = (0usize, 0usize);
    let tol = 1e-9;
    let (mut max_out_m, mut max_speed_ratio) = (f64::NEG_INFINITY, 0.0f64);
    let mut near_wall = 0usize;
    for seq in 0..100_000u32 {
        let out = client.step(&monitoring(seq, seq.wrapping_sub(1), &commanded, &home));
        refused += out
            .events
            .iter()
            .filter(|e| matches!(e, ClientEvent::EnvelopeViolation(_)))
            .count();
        let reply = CommandMessage::decode(&out.reply.expect("one reply per message")).unwrap();
        let q = reply.command_data.unwrap().joint_position.unwrap();
        assert_eq!(q.len(), 7, "step {seq}");
        let mut v = [0.0; 7];
        for i in 0..7 {
            assert!(q[i].is_finite(), "step {seq}: joint {i} not finite");
            assert!(
                q[i].abs() <= lim.position_rad[i] + tol,
                "step {seq}: joint {i} position"
            );
            v[i] = (q[i] - commanded[i]) / dt;
            assert!(
                v[i].abs() <= lim.velocity_radps[i] * (1.0 + 1e-9),
                "step {seq}: joint {i} velocity {}",
                v[i]
            );
            let a = (v[i] - prev_v[i]) / dt;
            assert!(
                a.abs() <= lim.acceleration_radps2[i] * (1.0 + 1e-6),
                "step {seq}: joint {i} accel {a}"
            );
        }
        let qa: Joints = q.clone().try_into().unwrap();
        let p = cfg.model.fk_tool(&qa).translation.vector;
        let p0 = cfg.model.fk_tool(&commanded).translation.vector;
        if (0..3)
            .any(|k| p[k] - cfg.workspace_min_m[k] < 0.01 || cfg.workspace_max_m[k] - p[k] < 0.01)
        {
            near_wall += 1;
        }
        for k in 0..3 {
            max_out_m = max_out_m
                .max(cfg.workspace_min_m[k] - p[k])
                .max(p[k] - cfg.workspace_max_m[k]);
            assert!(
                p[k] >= cfg.workspace_min_m[k] && p[k] <= cfg.workspace_max_m[k],
                "step {seq}: tool {p:?} outside the box"
            );
        }
        max_speed_ratio = max_speed_ratio.max((p - p0).norm() / dt / cfg.cartesian_speed_mps);
        assert!(
            (p - p0).norm() / dt <= cfg.cartesian_speed_mps * (1.0 + 1e-9),
            "step {seq}: tool speed"
        );
        if v.iter().any(|x| *x != 0.0) {
            accepted += 1;
        }
        prev_v = v;
        commanded = qa; // the robot follows exactly
    }
    eprintln!("refused {refused}, moving {accepted}, near a wall {near_wall}, worst box excursion {max_out_m:.2e} m, worst speed / cap {max_speed_ratio:.4}");
    assert!(near_wall > 1000, "the walls were tested");
    assert!(max_speed_ratio > 0.9, "the speed cap was tested");
    // The adversary is not toothless: many outputs were refused, many moved.
    assert!(refused > 30_000, "refused {refused}");
    assert!(accepted > 10_000, "moving steps {accepted}");
}

#[test]
fn envelope_rules_one_by_one() {
    use tightpack_hardware::safety::Violation;
    let cfg = EnvelopeConfig::default_cell();
    let lim = cfg.limits;
    let mut env = SafetyEnvelope::new(cfg).unwrap();
    let home = home_q();
    let dt = 0.005;
    // No reference before reset.
    assert_eq!(env.check(&home, dt), Err(Violation::NoReference));
    env.reset(&home);
    assert!(env.check(&home, dt).is_ok());
    assert_eq!(env.check(&home[..6], dt), Err(Violation::JointCount(6)));
    assert_eq!(env.check(&home, 0.0), Err(Violation::Period));
    // Velocity is checked before acceleration: a step of 1.01 v_max dt is a
    // velocity violation; 0.5 v_max dt from rest an acceleration one.
    let mut q = home;
    q[6] += 1.01 * lim.velocity_radps[6] * dt;
    assert!(matches!(
        env.check(&q, dt),
        Err(Violation::Velocity { joint: 6, .. })
    ));
    let mut q = home;
    q[6] += 0.5 * lim.velocity_radps[6] * dt;
    assert!(matches!(
        env.check(&q, dt),
        Err(Violation::Acceleration { joint: 6, .. })
    ));
    // Accelerate joint 7 at 90 % of its limit and brake: every step passes,
    // braking brings it to rest within v / a + one period.
    let mut q = home;
    let mut v = 0.0;
    for _ in 0..40 {
        v += 0.9 * lim.acceleration_radps2[6] * dt;
        q[6] += v * dt;
        let (sent, viol) = env.filter(&q, dt);
        assert!(viol.is_none(), "{viol:?}");
        assert_eq!(sent.unwrap(), q);
    }
    let v_top = env.last_velocity()[6];
    let t_stop = v_top / lim.acceleration_radps2[6];
    let mut steps = 0;
    while !env.at_rest() {
        let before = env.last_velocity()[6];
        env.brake(dt).unwrap();
        let after = env.last_velocity()[6];
        assert!(
            after <= before && (before - after) / dt <= lim.acceleration_radps2[6] * (1.0 + 1e-12)
        );
        steps += 1;
        assert!(steps as f64 * dt <= t_stop + dt + 1e-12);
    }
    // Stopping distance: at 1 mrad from the joint 7 limit, moving towards it
    // fast enough that braking overshoots, the command is refused.
    let mut near = home;
    near[6] = lim.position_rad[6] - 0.03;
    env.reset(&near);
    let mut q = near;
    let mut refused = None;
    let mut v = 0.0;
    for _ in 0..200 {
        v += 0.9 * lim.acceleration_radps2[6] * dt;
        q[6] += v * dt;
        if let (_, Some(vi)) = env.filter(&q, dt) {
            refused = Some(vi);
            break;
        }
    }
    assert!(
        matches!(
            refused,
            Some(Violation::StoppingDistance { joint: 6 })
                | Some(Violation::Position { joint: 6, .. })
        ),
        "{refused:?}"
    );
    // Braking from there stays inside the limit.
    for _ in 0..200 {
        let q = env.brake(dt).unwrap();
        assert!(q[6] <= lim.position_rad[6]);
    }
    // Workspace: the tool below the bin floors is refused.
    let m = cfg.model;
    let low = m
        .ik_nearest(&common::td(0.5, 0.0, -0.01), &home, 0.0, 0.05)
        .unwrap()
        .q;
    assert!(matches!(
        env.check_static(&low),
        Err(Violation::Workspace { .. })
    ));
}

#[test]
fn default_cell_box_surrounds_both_bins() {
    let c = EnvelopeConfig::default_cell();
    // Init bin x 0.35-0.65, y 0.045-0.495; goal bin y -0.31 - -0.09; plus 0.1 m.
    let expect_lo = [0.25, -0.41, 0.005];
    let expect_hi = [0.75, 0.595, 0.7];
    for k in 0..3 {
        assert!(
            (c.workspace_min_m[k] - expect_lo[k]).abs() < 1e-12,
            "min[{k}] {}",
            c.workspace_min_m[k]
        );
        assert!(
            (c.workspace_max_m[k] - expect_hi[k]).abs() < 1e-12,
            "max[{k}] {}",
            c.workspace_max_m[k]
        );
    }
    assert!(
        tightpack_hardware::safety::EnvelopeConfig::around_bins(&[], 0.1, 0.0, 0.7, 0.2).is_err()
    );
    // Home (0.5, 0, 0.35) lies inside.
    let env = SafetyEnvelope::new(c).unwrap();
    assert!(env.check_static(&home_q()).is_ok());
}
