//! The realtime rehearsal (`tightpack deploy --emulate --realtime`): the
//! emulated cell with both sides on the wall clock, as on the real cell.
//!
//! In the lockstep emulation ([`crate::emulated`]) the robot waits for the
//! client: nothing runs while the pipeline computes, so a rehearsal is
//! deterministic but cannot show what the robot does while perception,
//! planning or Python take their time. Here:
//!
//! * the FRI client runs on its own thread ([`RealtimeLink`], the real
//!   cell's link), answering every datagram as it comes;
//! * the robot side ([`crate::emulated::EmulatedRobot`]: the FRI emulator,
//!   the robot application, the coupling to the simulator) runs on another
//!   thread on a fixed period of the wall clock: at each period boundary
//!   (plus a random [`RealtimeOptions::jitter_ms`]) it ticks the emulator
//!   and sends the monitoring datagram, takes the client's reply until the
//!   period ends, and steps the simulator to the emulator's time. A late
//!   reply is late for the controller (it counts towards the connection
//!   quality, and a POOR quality ends COMMANDING_ACTIVE, as on the robot);
//!   a robot thread that wakes late does not catch up (the real controller
//!   does not either);
//! * the cameras render the shared world as in the lockstep emulation.
//!
//! What it measures ([`RealtimeStats`]): the controller's missed replies
//! (receive groups without an on-time reply: lost datagrams, lost or late
//! replies), the command latency (monitoring datagram sent to its reply
//! received, by the reflected sequence counter), the robot thread's own
//! overruns (a loaded host, not the client), the client's envelope
//! refusals and the controller's refused commands (both must be 0), and the
//! sessions' exits from COMMANDING_ACTIVE. The run itself is not
//! reproducible bit for bit (thread timing decides which cycle a reply
//! lands in); the report compares it with the lockstep run of the same
//! seed.

use crate::cell::link::{RealtimeLink, RobotLink, RobotSide};
use crate::cell::{HardwareCell, HardwareCellOptions};
use crate::emulated::{
    assemble, emulated_robot, EmulatedRobot, EmulationOptions, SharedWorld, SimDepthSource,
};
use crate::emulator::RobotEvent;
use crate::error::{HwError, HwResult};
use crate::fri::client::ClientEvent;
use crate::fri::codec::SessionState;
use crate::lifecycle::{Adapter, AdapterConfig};
use rand::Rng;
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};
use tightpack_cell::CellError;
use tightpack_env::world::SimWorld;
use tightpack_scripted::sim_cell::CellEventCounts;

/// Settings of the realtime robot side; defaults per field.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RealtimeOptions {
    /// Each cycle's datagram leaves up to this much after its period
    /// boundary (uniform; ms, `[0, send period)`). Default 0.5.
    pub jitter_ms: f64,
    /// The client's receive timeout (ms): a cycle it waits longer is a
    /// missed cycle on its side. Default 2 periods.
    pub receive_timeout_ms: u32,
}

impl Default for RealtimeOptions {
    fn default() -> Self {
        RealtimeOptions {
            jitter_ms: 0.5,
            receive_timeout_ms: 10,
        }
    }
}

/// Latency quantiles (ms).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct LatencyMs {
    /// Median.
    pub p50: f64,
    /// 99th percentile.
    pub p99: f64,
    /// 99.9th percentile.
    pub p999: f64,
    /// Largest.
    pub max: f64,
}

/// What a realtime rehearsal measured.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct RealtimeStats {
    /// Send period (ms).
    pub period_ms: f64,
    /// Jitter of the send instant (ms, uniform after the boundary).
    pub jitter_ms: f64,
    /// Probability that a datagram is lost, each direction.
    pub packet_loss: f64,
    /// Robot cycles run.
    pub cycles: u64,
    /// Cycles in COMMANDING_ACTIVE.
    pub commanding_cycles: u64,
    /// Receive groups without an on-time reply (the controller's count:
    /// lost datagrams and lost or late replies), whole session.
    pub missed_replies: u64,
    /// The same while COMMANDING_ACTIVE.
    pub missed_replies_commanding: u64,
    /// Replies that arrived after their period ended (late; counted as
    /// missed by the controller too).
    pub late_replies: u64,
    /// Replies received and matched to the datagram they answer.
    pub replies: u64,
    /// Monitoring datagram sent to its reply received (an upper bound:
    /// from just before the robot's tick to when its thread read the
    /// reply).
    pub command_latency_ms: LatencyMs,
    /// Robot cycles whose datagram left more than one period after its
    /// boundary (the host was too busy for the robot thread itself; these
    /// say nothing about the client).
    pub robot_overruns: u64,
    /// The robot thread's worst wake-up delay after its (jittered) send
    /// instant (ms).
    pub robot_wake_late_max_ms: f64,
    /// Commands the client's envelope refused (replaced by braking steps).
    /// Must be 0.
    pub envelope_violations: u64,
    /// Commands the controller refused (limit breaches: a safety stop).
    /// Must be 0.
    pub controller_refusals: u64,
    /// Times the session left COMMANDING_ACTIVE.
    pub commanding_exits: u64,
    /// Why the robot thread stopped before the run ended (a socket or
    /// simulator error); `None` when it ran to the end.
    pub robot_error: Option<String>,
}

fn quantile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return 0.0;
    }
    let i = ((sorted.len() - 1) as f64 * q).round() as usize;
    sorted[i.min(sorted.len() - 1)]
}

/// Move the decodable `arrivals` into `pending` as `(instant, reflected
/// counter, late)`: late when it answers another datagram than the last one
/// sent (the emulator's `next` counter less one), whose period has ended.
fn tag(
    arrivals: &mut Vec<(Instant, Option<u32>)>,
    pending: &mut Vec<(Instant, u32, bool)>,
    next: u32,
) {
    let current = next.wrapping_sub(1);
    pending.extend(
        arrivals
            .drain(..)
            .filter_map(|(at, seq)| seq.map(|k| (at, k, k != current))),
    );
}

/// What the robot thread shares with the link.
struct Shared {
    stats: RealtimeStats,
    latencies_ms: Vec<f64>,
    fired: Vec<(u64, String)>,
    events: CellEventCounts,
    error: Option<HwError>,
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

/// The robot side on its own thread (see the module docs).
struct RobotThread {
    shared: Arc<Mutex<Shared>>,
    quit: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl RobotThread {
    fn spawn(
        mut robot: EmulatedRobot,
        opts: RealtimeOptions,
        emu_opts: &EmulationOptions,
    ) -> HwResult<Self> {
        let seed = emu_opts.seed;
        let period_s = robot.emulator().send_period_s();
        let period = Duration::from_secs_f64(period_s);
        let shared = Arc::new(Mutex::new(Shared {
            stats: RealtimeStats {
                period_ms: period_s * 1e3,
                jitter_ms: opts.jitter_ms,
                packet_loss: emu_opts.faults.loss_to_client,
                ..RealtimeStats::default()
            },
            latencies_ms: Vec::new(),
            fired: Vec::new(),
            events: CellEventCounts::default(),
            error: None,
        }));
        let quit = Arc::new(AtomicBool::new(false));
        let (sh, q) = (shared.clone(), quit.clone());
        let jitter = Duration::from_secs_f64(opts.jitter_ms * 1e-3);
        let thread = std::thread::Builder::new()
            .name("fri-robot".into())
            .spawn(move || {
                let mut rng =
                    tightpack_env::seeds::rng(seed, tightpack_env::seeds::Stream::RealtimeJitter);
                // send instants of the last datagrams by sequence counter
                let mut sent: VecDeque<(u32, Instant)> = VecDeque::new();
                let mut arrivals = Vec::new();
                let mut pending = Vec::new();
                let mut boundary = Instant::now() + period;
                let mut events_seen = 0usize;
                while !q.load(Ordering::Relaxed) {
                    let offset = jitter.mul_f64(rng.random::<f64>());
                    let due = boundary + offset;
                    let now = Instant::now();
                    if due > now {
                        std::thread::sleep(due - now);
                    }
                    let woke = Instant::now();
                    // the thread's own lateness (beyond its jittered send
                    // instant); an overrun once past the period's end
                    let late = woke.saturating_duration_since(due);
                    let overrun = woke > boundary + period;
                    let r = (|| -> HwResult<()> {
                        let seq = robot.emulator().next_sequence_counter();
                        // before the tick: the client may answer before
                        // `send_to` has even returned here
                        let t_sent = Instant::now();
                        let n = robot.begin_cycle()?;
                        if robot.emulator().state() != SessionState::Idle {
                            sent.push_back((seq, t_sent));
                            while sent.len() > 512 {
                                sent.pop_front();
                            }
                        }
                        let end = boundary + period;
                        robot.udp_mut().collect_until(n, end, Some(&mut arrivals))?;
                        tag(
                            &mut arrivals,
                            &mut pending,
                            robot.emulator().next_sequence_counter(),
                        );
                        robot.couple()?;
                        // tallied before the stragglers are waited for, so
                        // that what the cell reacts to (a state change) is
                        // in the figures at once
                        let mut s = lock(&sh);
                        for (at, seq, late) in pending.drain(..) {
                            if let Some((_, t0)) = sent.iter().rev().find(|(k, _)| *k == seq) {
                                let dt = at.saturating_duration_since(*t0).as_secs_f64();
                                s.latencies_ms.push(dt * 1e3);
                                s.stats.replies += 1;
                                s.stats.late_replies += u64::from(late);
                            }
                        }
                        let e = robot.emulator();
                        s.stats.cycles += 1;
                        if e.state() == SessionState::CommandingActive {
                            s.stats.commanding_cycles += 1;
                        }
                        let m = e.missed_replies();
                        s.stats.missed_replies = m.total;
                        s.stats.missed_replies_commanding = m.commanding;
                        let ev = e.events();
                        for (_, x) in &ev[events_seen..] {
                            match x {
                                RobotEvent::CommandRefused(_) => s.stats.controller_refusals += 1,
                                RobotEvent::State(SessionState::CommandingActive, _) => {
                                    s.stats.commanding_exits += 1
                                }
                                _ => {}
                            }
                        }
                        events_seen = ev.len();
                        if overrun {
                            s.stats.robot_overruns += 1;
                        }
                        let lm = late.as_secs_f64() * 1e3;
                        if lm > s.stats.robot_wake_late_max_ms {
                            s.stats.robot_wake_late_max_ms = lm;
                        }
                        // rebuilt only when a fault fired (not every cycle)
                        if robot.fired().len() != s.fired.len() {
                            s.fired = robot
                                .fired()
                                .iter()
                                .map(|(t, f)| (*t, format!("{f:?}")))
                                .collect();
                        }
                        s.events = robot.event_counts();
                        drop(s);
                        // stragglers until the period ends (tallied with the
                        // next cycle)
                        robot
                            .udp_mut()
                            .collect_until(usize::MAX, end, Some(&mut arrivals))?;
                        tag(
                            &mut arrivals,
                            &mut pending,
                            robot.emulator().next_sequence_counter(),
                        );
                        Ok(())
                    })();
                    if let Err(e) = r {
                        lock(&sh).error.get_or_insert(e);
                        break;
                    }
                    // the next boundary; a late cycle does not catch up
                    boundary += period;
                    let now = Instant::now();
                    if boundary + period < now {
                        boundary = now;
                    }
                }
            })
            .map_err(|e| HwError::Io(format!("cannot start the robot thread: {e}")))?;
        Ok(RobotThread {
            shared,
            quit,
            thread: Some(thread),
        })
    }

    fn stop(&mut self) {
        self.quit.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl Drop for RobotThread {
    fn drop(&mut self) {
        self.stop();
    }
}

/// The link of the realtime emulated cell: the real cell's
/// [`RealtimeLink`] with the emulated robot on its own thread behind it.
pub struct RealtimeEmulatedLink {
    link: RealtimeLink,
    robot: RobotThread,
    world: SharedWorld,
    envelope_violations: u64,
}

impl RealtimeEmulatedLink {
    /// What was measured so far (latency quantiles over every reply).
    pub fn stats(&self) -> RealtimeStats {
        let s = lock(&self.robot.shared);
        let mut st = s.stats.clone();
        st.robot_error = s.error.as_ref().map(|e| e.to_string());
        let mut l = s.latencies_ms.clone();
        drop(s);
        l.sort_by(f64::total_cmp);
        st.command_latency_ms = LatencyMs {
            p50: quantile(&l, 0.5),
            p99: quantile(&l, 0.99),
            p999: quantile(&l, 0.999),
            max: l.last().copied().unwrap_or(0.0),
        };
        st.envelope_violations = self.envelope_violations;
        st
    }

    /// Robot-side faults fired `(cycle, fault)`.
    pub fn fired(&self) -> Vec<(u64, String)> {
        lock(&self.robot.shared).fired.clone()
    }

    /// The simulator's event tally (ground truth, for metrics only).
    pub fn event_counts(&self) -> CellEventCounts {
        lock(&self.robot.shared).events
    }

    /// Stop the robot thread (the controller goes silent); the statistics
    /// stay readable.
    pub fn stop_robot(&mut self) {
        self.robot.stop();
    }
}

impl RobotLink for RealtimeEmulatedLink {
    fn with_adapter<T>(&mut self, f: impl FnOnce(&mut Adapter) -> T) -> T {
        self.link.with_adapter(f)
    }

    fn read_adapter<T>(&self, f: impl FnOnce(&Adapter) -> T) -> T {
        self.link.read_adapter(f)
    }

    fn wait_cycle(&mut self) -> HwResult<()> {
        if let Some(e) = &lock(&self.robot.shared).error {
            return Err(HwError::Io(format!("the emulated robot stopped: {e}")));
        }
        self.link.wait_cycle()
    }

    fn cycles(&self) -> u64 {
        self.link.cycles()
    }

    fn settled(&self) -> bool {
        self.world
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .tool_at_target()
    }

    fn drain_events(&mut self) -> Vec<(u64, ClientEvent)> {
        let ev = self.link.drain_events();
        self.envelope_violations += ev
            .iter()
            .filter(|(_, e)| matches!(e, ClientEvent::EnvelopeViolation(_)))
            .count() as u64;
        ev
    }
}

/// The realtime emulated cell.
pub type RealtimeEmulatedCell = HardwareCell<RealtimeEmulatedLink, SimDepthSource>;

/// Build the realtime emulated cell around `world` (a built scenario): the
/// client on its own thread on loopback, the emulated robot on another,
/// the cameras; brought up and armed. Returns the cell and the shared world
/// (ground truth for metrics).
pub fn realtime_emulated_cell(
    world: SimWorld,
    adapter: AdapterConfig,
    cell_opts: HardwareCellOptions,
    emu_opts: &EmulationOptions,
    rt: RealtimeOptions,
) -> Result<(RealtimeEmulatedCell, SharedWorld), CellError> {
    let dev = |e: HwError| CellError::Device(e.to_string());
    let period_ms = f64::from(emu_opts.send_period_ms);
    if !(rt.jitter_ms.is_finite() && rt.jitter_ms >= 0.0 && rt.jitter_ms < period_ms) {
        return Err(dev(HwError::config(
            "hardware.emulator.jitter_ms",
            rt.jitter_ms,
            format!("[0, {period_ms}) (less than the send period)"),
        )));
    }
    let model = adapter.envelope.model;
    let mut a = Adapter::new();
    a.configure(adapter).map_err(dev)?;
    let loopback = std::net::SocketAddr::from(([127, 0, 0, 1], 0));
    let link = RealtimeLink::start(
        loopback,
        a,
        Duration::from_millis(u64::from(rt.receive_timeout_ms.max(1))),
        Duration::from_secs(2),
    )
    .map_err(dev)?;
    let shared: SharedWorld = Arc::new(Mutex::new(world));
    let robot = emulated_robot(
        &shared,
        model,
        &cell_opts.world_from_base,
        emu_opts,
        link.local_addr(),
    )?;
    let thread = RobotThread::spawn(robot, rt, emu_opts).map_err(dev)?;
    // dropping the link (on any error below) stops the robot thread
    let link = RealtimeEmulatedLink {
        link,
        robot: thread,
        world: shared.clone(),
        envelope_violations: 0,
    };
    let cell = assemble(link, &shared, cell_opts, emu_opts)?;
    Ok((cell, shared))
}
