//! The emulated rig as ethercrab's wire (`--hal ethercat-emulated`): the
//! profile's scheduled fault, foreign frames on the wire, and the terminals'
//! own clock.
//!
//! Real terminals count their SM watchdog and SYNC0 on their own clock,
//! whether frames come or not; so does this rig: a thread of the emulator's
//! (not piezod's — it stands for the hardware) runs them every millisecond and
//! writes the wire log (`emulator.wire_log`). The RT thread and that thread
//! share the rig behind a mutex held for microseconds: the lock is the
//! emulated hardware's, the stand-in for the wire's own latency, and the
//! simulator backend and real hardware have none. The clock runs at the RT
//! thread's SCHED_FIFO priority: an ordinary thread holding the rig could
//! be preempted by other real-time work and keep the RT thread from its
//! frames (a priority inversion no hardware has).

use std::io::Write;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard, PoisonError};
use std::thread::JoinHandle;
use std::time::Duration;

use ecat_emu::esc::code;
use ecat_emu::{ForeignFrames, Rig, RigParams, WireEvent, WireWhat};
use hal_ethercat::Wire;
use sim_hal::WalkingPiezoSim;

use crate::config::{EmulatedFault, EmulatedFaultKind, WalkingProfile};
use crate::error::Error;

/// How often the terminals' clock runs the watchdogs and drains the log.
const CLOCK_TICK: Duration = Duration::from_millis(1);
/// Wire-log entries between two ticks: 1 ms holds at most a few dozen
/// frames; a stalled tick loses entries (counted in the log), never waits.
const LOG_BATCH: usize = 4096;

/// The profile's fault: injected at a process-data frame, passed after its
/// duration.
#[derive(Debug, Clone, Copy)]
struct Scheduled {
    at_frame: u64,
    fault: EmulatedFault,
    /// Emulator time it passes at, once injected.
    until_ns: Option<u64>,
}

/// The emulated rig on the RT thread's side.
#[derive(Debug)]
pub struct EmulatedWire {
    rig: Arc<Mutex<Rig>>,
    fault: Option<Scheduled>,
    /// Foreign frames to deliver after each reply.
    foreign: ForeignFrames,
    clock: Option<(Arc<AtomicBool>, JoinHandle<()>)>,
}

fn lock(rig: &Mutex<Rig>) -> MutexGuard<'_, Rig> {
    rig.lock().unwrap_or_else(PoisonError::into_inner)
}

impl EmulatedWire {
    pub fn new(p: &WalkingProfile) -> Result<Self, Error> {
        let sim = WalkingPiezoSim::new(&p.sim, p.common.rate.hz()).map_err(|e| Error::design("simulator", e))?;
        let e = &p.ethercat;
        let params = RigParams {
            amplifier_gain_v_per_v: e.dac.amplifier_gain_v_per_v,
            amplifier_offset_v: e.dac.amplifier_offset_v,
            sensor_nm_per_v: e.sensor.nm_per_v,
            sensor_offset_nm: e.sensor.offset_nm,
            encoder_preset_counts: p.emulator.encoder_preset_counts,
            sync_error_limit: p.emulator.sync_error_limit,
        };
        let fault = match p.emulator.fault {
            Some(f) if usize::from(f.position) > ecat_emu::rig::ADC => {
                return Err(Error::Invalid(format!(
                    "emulator.fault.position = {} is not a terminal of the rig (0…3)",
                    f.position
                )));
            }
            Some(f) => Some(Scheduled { at_frame: p.common.rate.cycles(f.at_s), fault: f, until_ns: None }),
            None => None,
        };
        let mut rig = Rig::new(sim, params);
        if !p.emulator.esi.is_empty() {
            for note in rig.load_esi(&p.emulator.esi).map_err(|e| Error::Invalid(format!("emulator.esi: {e}")))? {
                tracing::info!("emulator: {note}");
            }
        }
        let log = match &p.emulator.wire_log {
            Some(path) => {
                rig.keep_log(LOG_BATCH);
                let file = std::fs::File::create(path)
                    .map_err(|e| Error::Setup(format!("emulator.wire_log {}: {e}", path.display())))?;
                Some(std::io::BufWriter::new(file))
            }
            None => None,
        };
        let rig = Arc::new(Mutex::new(rig));
        let priority = p.common.daemon().rt_priority;
        let stop = Arc::new(AtomicBool::new(false));
        let clock = {
            let (rig, stop) = (Arc::clone(&rig), Arc::clone(&stop));
            std::thread::Builder::new()
                .name("ecat-emu-clock".into())
                .spawn(move || {
                    // Best effort: without the privilege the RT thread runs
                    // unprivileged too, in the same class as this one.
                    let _ = crate::rt::set_fifo_priority(priority);
                    terminals_clock(&rig, &stop, log)
                })
                .map_err(|e| Error::Setup(format!("the emulator's clock thread: {e}")))?
        };
        Ok(EmulatedWire {
            rig,
            fault,
            foreign: ForeignFrames::new(p.emulator.foreign_frames),
            clock: Some((stop, clock)),
        })
    }

    /// Injects the fault (`on`) or undoes it.
    fn apply(rig: &mut Rig, f: EmulatedFault, on: bool) {
        let at = usize::from(f.position);
        match f.kind {
            EmulatedFaultKind::LoseFrames => match f.frames {
                Some(n) if on => rig.faults.drop_next = n,
                Some(_) => {}
                None => rig.faults.drop_frames = on,
            },
            EmulatedFaultKind::Silence => rig.segment.escs[at].silent = on,
            EmulatedFaultKind::LoseMapping if on => rig.segment.escs[at].lose_mapping(),
            EmulatedFaultKind::LoseMapping => rig.segment.escs[at].restore_mapping(),
            EmulatedFaultKind::LeaveOp => rig.segment.escs[at].leave_op(code::FATAL_SYNC_ERROR),
            EmulatedFaultKind::FreezeInputs => rig.faults.frozen[at] = on,
            EmulatedFaultKind::ClockJump => rig.segment.escs[at].jump_clock(1_000_000),
            // The terminals are reset by the clock thread (it allocates).
            EmulatedFaultKind::PowerCycle => {
                rig.faults.drop_frames = on;
                rig.faults.power_cut_due = on;
            }
        }
    }

    /// The fault's schedule at this frame (frames are counted by the rig,
    /// its end by emulator time).
    fn schedule(fault: &mut Option<Scheduled>, rig: &mut Rig, now_ns: u64) {
        let Some(s) = fault else { return };
        match s.until_ns {
            None if rig.process_frames() >= s.at_frame => {
                Self::apply(rig, s.fault, true);
                rig.note(now_ns, WireWhat::Note("fault-injected"));
                s.until_ns = Some(s.fault.for_s.map_or(u64::MAX, |d| now_ns.saturating_add((d * 1e9) as u64)));
            }
            Some(until) if now_ns >= until => {
                Self::apply(rig, s.fault, false);
                rig.note(now_ns, WireWhat::Note("fault-passed"));
                *fault = None;
            }
            _ => {}
        }
    }
}

impl Wire for EmulatedWire {
    fn pass(&mut self, frame: &mut [u8], now_ns: u64) -> bool {
        let answered = {
            let mut rig = lock(&self.rig);
            Self::schedule(&mut self.fault, &mut rig, now_ns);
            rig.pass(frame, now_ns).unwrap_or(false)
        };
        if answered {
            self.foreign.after_reply(frame);
        }
        answered
    }

    fn foreign(&mut self, buf: &mut [u8]) -> Option<usize> {
        self.foreign.next(buf)
    }
}

impl Drop for EmulatedWire {
    /// The clock's last drain: the log holds the run's last frames.
    fn drop(&mut self) {
        if let Some((stop, clock)) = self.clock.take() {
            stop.store(true, Ordering::Release);
            let _ = clock.join();
        }
    }
}

/// The terminals' clock: watchdogs on time, the wire log drained to its
/// file, until the wire is dropped.
fn terminals_clock(rig: &Mutex<Rig>, stop: &AtomicBool, mut log: Option<impl Write>) {
    let mut spare = Vec::with_capacity(if log.is_some() { LOG_BATCH } else { 0 });
    let mut written_lost = 0;
    if let Some(out) = &mut log {
        let _ = writeln!(out, "t_ns,event,frame,dac0,dac1,dac2,dac3,live,leg0_v,leg1_v,leg2_v,leg3_v");
    }
    loop {
        let last = stop.load(Ordering::Acquire);
        let (batch, lost) = {
            let mut rig = lock(rig);
            if rig.faults.power_cut_due {
                rig.cut_power();
            }
            rig.idle(hal_ethercat::link::now_ns());
            rig.take_log(std::mem::take(&mut spare))
        };
        if let Some(out) = &mut log {
            for e in &batch {
                let _ = write_event(out, e);
            }
            if lost > written_lost {
                let _ = writeln!(out, "0,lost {},0,0,0,0,0,0,0,0,0,0", lost - written_lost);
                written_lost = lost;
            }
            let _ = out.flush();
        }
        spare = batch;
        if last {
            return;
        }
        std::thread::sleep(CLOCK_TICK);
    }
}

fn write_event(out: &mut impl Write, e: &WireEvent) -> std::io::Result<()> {
    let what = match e.what {
        WireWhat::Frame => "frame",
        WireWhat::Dropped => "dropped",
        WireWhat::Note(n) => n,
    };
    let [d0, d1, d2, d3] = e.dac_counts;
    let [l0, l1, l2, l3] = e.legs_v;
    writeln!(out, "{},{what},{},{d0},{d1},{d2},{d3},{},{l0},{l1},{l2},{l3}", e.t_ns, e.frame, u8::from(e.live))
}
