//! How a [`super::HardwareCell`] reaches the robot controller.
//!
//! The cell never touches a socket itself: it asks a [`RobotLink`] to run
//! code on the [`Adapter`] (plan a motion, open the valve, read the vacuum)
//! and to let one robot cycle pass. Two links exist:
//!
//! * [`LockstepLink`]: the FRI client on a UDP socket, stepped on the
//!   caller's thread against a [`RobotSide`] that sends the robot's datagrams
//!   just before the client polls (the emulator on loopback). Nothing runs
//!   while the caller computes, so a rehearsal is deterministic and as fast
//!   as the simulator allows.
//! * [`RealtimeLink`]: the FRI client on its own thread, answering the real
//!   controller (or a real-time emulator) every cycle whatever the caller
//!   does; the cell waits on the cycle counter.

use crate::error::{HwError, HwResult};
use crate::fri::client::{ClientEvent, FriEndpoint, FriUdpClient, StepOutcome};
use crate::lifecycle::Adapter;
use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::Duration;

/// A way to the robot controller, for [`super::HardwareCell`].
pub trait RobotLink {
    /// Run `f` on the adapter.
    fn with_adapter<T>(&mut self, f: impl FnOnce(&mut Adapter) -> T) -> T;
    /// Run `f` on the adapter, read-only.
    fn read_adapter<T>(&self, f: impl FnOnce(&Adapter) -> T) -> T;
    /// Let one robot cycle (one send period) pass; errors are socket or
    /// thread failures, never robot faults (those latch in the adapter).
    fn wait_cycle(&mut self) -> HwResult<()>;
    /// Robot cycles passed since the link was made.
    fn cycles(&self) -> u64;
    /// Whether whatever follows the arm has caught up with it (the
    /// simulator's tool in emulation; always true on a real robot).
    fn settled(&self) -> bool {
        true
    }
    /// Client events of the cycles since the last call (state changes,
    /// holds, envelope refusals, connection loss), with their cycle.
    fn drain_events(&mut self) -> Vec<(u64, ClientEvent)>;
}

/// The robot side of a [`LockstepLink`]: it sends the datagrams of one
/// robot cycle before the client polls and takes the replies afterwards.
pub trait RobotSide {
    /// Start a robot cycle; returns how many datagrams were sent to the
    /// client (0 when none: lost, stalled, disconnected).
    fn begin_cycle(&mut self) -> HwResult<usize>;
    /// End the cycle: the client sent `replies` datagrams back.
    fn end_cycle(&mut self, replies: usize) -> HwResult<()>;
    /// Whether whatever follows the arm has caught up with it.
    fn settled(&self) -> bool {
        true
    }
}

/// The FRI client on a UDP socket stepped in lockstep with a [`RobotSide`]
/// on the caller's thread.
pub struct LockstepLink<R: RobotSide> {
    udp: FriUdpClient<Adapter>,
    robot: R,
    cycles: u64,
    reply_wait: Duration,
    events: Vec<(u64, ClientEvent)>,
}

impl<R: RobotSide> LockstepLink<R> {
    /// A link over `udp` (bound, with its configured adapter) and `robot`
    /// (which sends to `udp`'s address). `reply_wait` bounds the wait for a
    /// datagram the robot side reports as sent (loopback: effectively
    /// immediate).
    pub fn new(udp: FriUdpClient<Adapter>, robot: R, reply_wait: Duration) -> Self {
        LockstepLink {
            udp,
            robot,
            cycles: 0,
            reply_wait,
            events: Vec::new(),
        }
    }

    /// The robot side.
    pub fn robot(&self) -> &R {
        &self.robot
    }

    /// The robot side, mutably (fault injection in tests and rehearsals).
    pub fn robot_mut(&mut self) -> &mut R {
        &mut self.robot
    }

    fn note(&mut self, out: Option<StepOutcome>) -> usize {
        match out {
            Some(o) => {
                let c = self.cycles;
                self.events.extend(o.events.into_iter().map(|e| (c, e)));
                usize::from(o.reply.is_some())
            }
            None => 0,
        }
    }
}

impl<R: RobotSide> RobotLink for LockstepLink<R> {
    fn with_adapter<T>(&mut self, f: impl FnOnce(&mut Adapter) -> T) -> T {
        f(self.udp.endpoint_mut())
    }

    fn read_adapter<T>(&self, f: impl FnOnce(&Adapter) -> T) -> T {
        f(self.udp.endpoint())
    }

    fn wait_cycle(&mut self) -> HwResult<()> {
        let sent = self.robot.begin_cycle()?;
        let mut replies = 0;
        if sent == 0 {
            // Nothing is on its way: the client's receive times out now.
            let out = self.udp.poll(Duration::from_micros(1))?;
            replies += self.note(out);
        } else {
            for _ in 0..sent {
                let out = self.udp.poll(self.reply_wait)?;
                replies += self.note(out);
            }
        }
        self.robot.end_cycle(replies)?;
        self.cycles += 1;
        Ok(())
    }

    fn cycles(&self) -> u64 {
        self.cycles
    }

    fn settled(&self) -> bool {
        self.robot.settled()
    }

    fn drain_events(&mut self) -> Vec<(u64, ClientEvent)> {
        std::mem::take(&mut self.events)
    }
}

/// The adapter shared between the FRI thread and the cell.
#[derive(Clone)]
struct Shared(Arc<Mutex<Adapter>>);

impl Shared {
    fn lock(&self) -> MutexGuard<'_, Adapter> {
        // A panic on the FRI thread while holding the lock leaves the adapter
        // as it was at the panic; it is still the best state there is.
        self.0.lock().unwrap_or_else(|p| p.into_inner())
    }
}

impl FriEndpoint for Shared {
    fn handle_datagram(&mut self, datagram: &[u8]) -> StepOutcome {
        self.lock().handle_datagram(datagram)
    }

    fn handle_timeout(&mut self) -> Option<ClientEvent> {
        self.lock().handle_timeout()
    }
}

#[derive(Default)]
struct Clock {
    cycles: u64,
    events: Vec<(u64, ClientEvent)>,
    error: Option<HwError>,
}

/// The FRI client on its own thread: every datagram of the robot is
/// answered as it arrives, whatever the cell's caller is doing (perception,
/// planning, Python); a receive timeout counts as a missed cycle.
pub struct RealtimeLink {
    adapter: Shared,
    clock: Arc<(Mutex<Clock>, Condvar)>,
    quit: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
    cycle_timeout: Duration,
    local: SocketAddr,
}

impl RealtimeLink {
    /// Bind the client to `addr` (30200 on a real cell) and start its
    /// thread. `receive_timeout` is the wait for one datagram (a missed
    /// cycle after it); [`RobotLink::wait_cycle`] fails when no cycle
    /// completes within `cycle_timeout`.
    pub fn start(
        addr: SocketAddr,
        adapter: Adapter,
        receive_timeout: Duration,
        cycle_timeout: Duration,
    ) -> HwResult<Self> {
        let shared = Shared(Arc::new(Mutex::new(adapter)));
        let mut udp = FriUdpClient::bind(addr, shared.clone())?;
        let local = udp.local_addr()?;
        let clock: Arc<(Mutex<Clock>, Condvar)> = Arc::default();
        let quit = Arc::new(AtomicBool::new(false));
        let (c2, q2) = (clock.clone(), quit.clone());
        let thread = std::thread::Builder::new()
            .name("fri-client".into())
            .spawn(move || {
                while !q2.load(Ordering::Relaxed) {
                    let r = udp.poll(receive_timeout);
                    let (m, cv) = &*c2;
                    let mut c = m.lock().unwrap_or_else(|p| p.into_inner());
                    match r {
                        Ok(out) => {
                            let cyc = c.cycles;
                            if let Some(o) = out {
                                c.events.extend(o.events.into_iter().map(|e| (cyc, e)));
                            }
                        }
                        Err(e) => {
                            c.error.get_or_insert(e);
                        }
                    }
                    c.cycles += 1;
                    cv.notify_all();
                }
            })
            .map_err(|e| HwError::Io(format!("cannot start the FRI thread: {e}")))?;
        Ok(RealtimeLink {
            adapter: shared,
            clock,
            quit,
            thread: Some(thread),
            cycle_timeout,
            local,
        })
    }

    /// The client's bound address.
    pub fn local_addr(&self) -> SocketAddr {
        self.local
    }
}

impl Drop for RealtimeLink {
    fn drop(&mut self) {
        self.quit.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl RobotLink for RealtimeLink {
    fn with_adapter<T>(&mut self, f: impl FnOnce(&mut Adapter) -> T) -> T {
        f(&mut self.adapter.lock())
    }

    fn read_adapter<T>(&self, f: impl FnOnce(&Adapter) -> T) -> T {
        f(&self.adapter.lock())
    }

    fn wait_cycle(&mut self) -> HwResult<()> {
        let (m, cv) = &*self.clock;
        let mut c = m.lock().unwrap_or_else(|p| p.into_inner());
        let start = c.cycles;
        while c.cycles == start {
            let (g, t) = cv
                .wait_timeout(c, self.cycle_timeout)
                .unwrap_or_else(|p| p.into_inner());
            c = g;
            if t.timed_out() && c.cycles == start {
                return Err(HwError::Io(format!(
                    "the FRI thread completed no cycle in {:?}",
                    self.cycle_timeout
                )));
            }
        }
        match c.error.take() {
            Some(e) => Err(e),
            None => Ok(()),
        }
    }

    fn cycles(&self) -> u64 {
        let (m, _) = &*self.clock;
        m.lock().unwrap_or_else(|p| p.into_inner()).cycles
    }

    fn drain_events(&mut self) -> Vec<(u64, ClientEvent)> {
        let (m, _) = &*self.clock;
        std::mem::take(&mut m.lock().unwrap_or_else(|p| p.into_inner()).events)
    }
}
