//! Every run-time type of control-core, the whole DVRC cycle, the IIC
//! station with its learner, the data recorder and the on-target tracker
//! step 10⁶ times in steady state without a single allocator call
//! (allocation or free).

#![allow(clippy::unwrap_used)] // test helpers: a failed unwrap is a failed test

use control_core::design::{DvrcDesign, DvrcDesignParams};
use control_core::rt::{DelayLine, Fir, Pi, Sos, StateSpace};
use nalgebra::{DMatrix, DVector};
use piezod::rt::alloc_counter::{CountingAllocator, count_allocations};

#[global_allocator]
static ALLOC: CountingAllocator = CountingAllocator;

const STEPS: usize = 1_000_000;

fn input(k: usize) -> f64 {
    // Deterministic, non-trivial excitation without calling into libm.
    let x = (k.wrapping_mul(2_654_435_761) % 10_007) as f64;
    x / 10_007.0 - 0.5
}

#[test]
fn allocation_counter_sees_allocations() {
    // The counter must be able to fail: a Vec allocation is seen.
    let (_, n) = count_allocations(|| std::hint::black_box(vec![1u8; 64]));
    assert_eq!(n, 1);
}

#[test]
fn run_time_types_do_not_allocate_per_step() {
    let params = DvrcDesignParams { criterion_grid_points: 2001, ..DvrcDesignParams::default() };
    let design = DvrcDesign::new(&params).unwrap();
    let mut set = RtSet {
        fir: Fir::new(&design.q_taps).unwrap(),
        sos: design.learning.filter.to_sos().unwrap(),
        pi: params.feedback.runtime(params.sample_rate_hz).unwrap(),
        delay: DelayLine::new(2020, 2200).unwrap(),
        ss: StateSpace::new(
            &DMatrix::from_row_slice(2, 2, &[0.9, 0.2, -0.2, 0.9]),
            &DVector::from_column_slice(&[1.0, 0.0]),
            &DVector::from_column_slice(&[0.0, 1.0]),
            0.1,
        )
        .unwrap(),
    };
    // Warm-up outside the counted region, then 10⁶ counted steps of each.
    set.run(10_000);
    let (acc, allocs) = count_allocations(|| set.run(STEPS));
    assert!(acc.is_finite());
    assert_eq!(allocs, 0, "run-time filters allocated {allocs} times in {STEPS} steps");
}

struct RtSet {
    fir: Fir,
    sos: Sos,
    pi: Pi,
    delay: DelayLine,
    ss: StateSpace,
}

impl RtSet {
    fn run(&mut self, n: usize) -> f64 {
        let mut acc = 0.0;
        for k in 0..n {
            let x = input(k);
            acc += self.fir.step(x) + self.sos.step(x) + self.pi.step(x) + self.ss.step(x);
            acc += self.delay.step(x) + self.delay.delayed(k % 2200);
        }
        acc
    }
}

#[test]
fn whole_dvrc_cycle_does_not_allocate() {
    // Feedback + DVRC + actuator, closed around the simulated stage through
    // the HAL traits: the loop the daemon runs, 10⁶ cycles (250 s at 4 kHz).
    use control_core::design::{ActuatorParams, ControllerKind, build_walking_controller};
    use control_core::rt::{ControlChange, LearningFilter, QTaps};
    use hal::{CycleIo, Encoder, PiezoDac};
    use sim_hal::{WalkingPiezoSim, WalkingPiezoSimParams};

    let params = DvrcDesignParams { criterion_grid_points: 2001, ..DvrcDesignParams::default() };
    let design = DvrcDesign::new(&params).unwrap();
    let velocity_nm_s = 10_000.0;
    let (mut controller, _) =
        build_walking_controller(&params, &design, &ActuatorParams::default(), ControllerKind::Dvrc, velocity_nm_s)
            .unwrap();
    let mut stage = WalkingPiezoSim::new(&WalkingPiezoSimParams::default(), params.sample_rate_hz).unwrap();
    let ts = 1.0 / params.sample_rate_hz;
    // Changes the IPC thread hands over, built beforehand: applying and
    // dropping them is part of the counted steady state.
    let learning = LearningFilter::from_sos(&design.learning.filter.to_sos().unwrap(), 3000).unwrap();
    let mut changes = vec![
        (200_000, ControlChange::QFilter(QTaps::from_slice(&design.q_taps).unwrap())),
        (400_000, ControlChange::FeedbackGain { k: 2.8e-3, f_zc_hz: 5.0, learning: Some(learning.clone()) }),
        (600_000, ControlChange::LearningFilter(learning)),
        (800_000, ControlChange::DelayRange { min_samples: 3050, max_samples: 3238 }),
    ];
    let mut cycle = |k: usize| -> f64 {
        if changes.first().is_some_and(|c| c.0 == k) {
            controller.apply(&changes.remove(0).1).unwrap();
        }
        stage.begin_cycle().unwrap();
        let y = stage.counts().unwrap() as f64 * stage.nm_per_count();
        let out = controller.step(velocity_nm_s * k as f64 * ts, y).unwrap();
        stage.write_volts(&out.volts).unwrap();
        stage.end_cycle().unwrap();
        out.e_nm
    };
    for k in 0..40_000 {
        cycle(k);
    }
    let (sum_sq, allocs) = count_allocations(|| (40_000..40_000 + STEPS).map(|k| cycle(k).powi(2)).sum::<f64>());
    assert!(sum_sq.is_finite());
    assert!((sum_sq / STEPS as f64).sqrt() < 10.0, "DVRC must be running, not just stepping");
    assert_eq!(allocs, 0, "the DVRC cycle allocated {allocs} times in {STEPS} cycles");
}

#[test]
fn iic_run_time_step_and_between_trial_update_do_not_allocate() {
    use control_core::C64;
    use control_core::iic::{FeedbackControllerParams, IicTrial, IicUpdater};

    let fs = 20_000.0;
    let n = 4000;
    let cfb = FeedbackControllerParams::default().discrete(fs).unwrap().to_sos().unwrap();
    let mut trial = IicTrial::new(cfb, n).unwrap();
    let bins = n / 2 + 1;
    let g_m: Vec<C64> =
        (0..bins).map(|k| C64::from_polar(1000.0 / (1.0 + k as f64 / 100.0), -0.001 * k as f64)).collect();
    let mut rho = vec![0.6; bins];
    rho[0] = 0.0;
    let mut updater = IicUpdater::new(n, &g_m, &rho, &vec![1.0; bins], 1e9).unwrap();
    for k in 0..2 * n {
        trial.step(input(k));
    }
    // 10⁶ samples at 20 kHz (50 s), with an update at every captured trial
    // and the new feed-forward staged back: the whole IIC data path.
    let ((), allocs) = count_allocations(|| {
        for k in 0..STEPS {
            std::hint::black_box(trial.step(100.0 * input(k)));
            if trial.capture_ready() {
                updater.update(trial.capture()).unwrap();
                trial.release_capture();
                trial.load_feedforward(updater.feedforward()).unwrap();
            }
        }
    });
    assert!(trial.trials_completed() > 200, "updates must have run");
    assert_eq!(allocs, 0, "the IIC path allocated {allocs} times");
}

#[test]
fn the_iic_station_trading_buffers_with_its_learner_does_not_allocate() {
    iic_station_trading_buffers("nanopositioner-iic.toml", None);
}

#[test]
fn the_three_axis_station_trading_buffers_with_its_three_learners_does_not_allocate() {
    iic_station_trading_buffers("nanopositioner-3axis.toml", None);
}

#[test]
fn the_iic_station_learning_a_raster_and_driving_its_scan_clocks_and_triggers_does_not_allocate() {
    iic_station_trading_buffers("nanopositioner-iic.toml", Some("raster-64.toml"));
}

/// piezod's nanopositioner loop as it runs: the RT side steps the station
/// through the loop's lifecycle 10⁶ times (50 s at 20 kHz), a record per
/// cycle into the flight recorder's ring, while the learner thread
/// identifies every axis in turn, learns and hands buffers back and forth;
/// with a wave from `examples/waves`, the learners play it from the start
/// and the station drives its scan clocks on the digital lines, and a
/// position-distance, a band and an on-target trigger on lines 3 to 5.
fn iic_station_trading_buffers(profile: &str, wave: Option<&str>) {
    use std::sync::Arc;
    use std::sync::atomic::{AtomicBool, Ordering};

    use piezod::assemble::{NanopositionerParts, Simulator, prepare_nanopositioner};
    use piezod::blackbox::header::Device;
    use piezod::blackbox::{Context, Order, Recorder, design, spawn};
    use piezod::config::Config;
    use piezod::rt::{CycleRecord, Lifecycle, RtStation};
    use protocol::LearnerState;

    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../deploy").join(profile);
    let cfg = Config::load(&path).unwrap();
    let profile = cfg.check().unwrap().nanopositioner().unwrap();
    let NanopositionerParts { mut station, shared, mut learners, stats } =
        prepare_nanopositioner(&profile, &Simulator, false).unwrap().parts;
    let mut n = 4000;
    if let Some(name) = wave {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples/waves");
        let file = piezoctl::wave_file::read(&dir.join(name)).unwrap();
        let wave = profile.iic.wave(&file, profile.common.rate.hz()).unwrap();
        learners.preload_wave(&wave).unwrap();
        n = learners.wave_trial_samples(wave.period_samples());
    }
    let (_requests, inbox) = std::sync::mpsc::sync_channel(1);
    let stop = Arc::new(AtomicBool::new(false));
    let learners = {
        let stop = Arc::clone(&stop);
        std::thread::spawn(move || learners.run(inbox, stop))
    };
    // The flight recorder on, as in piezod: its writer drains the ring and
    // the change log the learner writes to while it queues.
    let device = Device { backend: "sim".into(), seed: None, info: station.device_info() };
    let context = Context::new(&profile.common, "robust-iic", device, design::nanopositioner(&profile));
    let recorder = Recorder::new(context, profile.common.blackbox().cycles(profile.common.rate));
    let (orders, writer_inbox) = std::sync::mpsc::channel();
    let writer = spawn(recorder, Arc::clone(&shared), writer_inbox, std::time::Duration::ZERO).unwrap();
    let limits = piezod::rt::LifecycleLimits { stop_ramp_cycles: 0, dead_link_cycles: 1, recover_cycles: 1 };
    let mut life = Lifecycle::start(&*station, limits, 0, &shared);
    if wave.is_some() {
        use piezod::rt::LoopCommand;
        use piezod::stations::nanopositioner::{
            BandTrigger, DistanceTrigger, OnTargetTrigger, ToAxis, ToRt, TriggerSpec,
        };
        let distance = DistanceTrigger {
            measured: true,
            start_nm: -2000.0,
            step_nm: 100.0,
            stop_nm: 2000.0,
            rising: true,
            width: 1,
        };
        let band = BandTrigger { measured: false, min_nm: -500.0, max_nm: 500.0, inside: true };
        let on_target = OnTargetTrigger { window_nm: 10.0, settle_cycles: 200 };
        let specs = [TriggerSpec::Distance(distance), TriggerSpec::Band(band), TriggerSpec::OnTarget(on_target)];
        for (line, spec) in (3..).zip(specs) {
            let message = ToRt::Trigger { line, trigger: Some(spec) };
            shared.submit(LoopCommand::Station(ToAxis { axis: protocol::Axis::X, message })).unwrap();
        }
    }
    // Each trial's end gives the learner (which polls each ms) time to answer.
    let (mut pixel_pulses, mut trigger_lines) = (0u64, 0u32);
    let mut run = |cycles: usize| {
        for k in 0..cycles {
            // The RT loop's cycle without its clock: the learner's buffers
            // arrive as changes at the safe point, the record goes to the ring.
            let step = life.step(&mut *station, false, &shared);
            assert!(step.sample.is_some() && life.state() == protocol::State::Active);
            pixel_pulses += step.sample.map_or(0, |s| u64::from(s.lines & protocol::messages::LINE_PIXEL_CLOCK));
            trigger_lines |= step.sample.map_or(0, |s| s.lines & 0b11_1000);
            let record =
                CycleRecord { k: k as u64, changes: step.changes, io: station.take_io(), ..CycleRecord::default() };
            shared.blackbox.push(record);
            if k % n == n - 1 {
                std::thread::sleep(std::time::Duration::from_millis(3));
            }
        }
    };
    run(n);
    let ((), allocs) = count_allocations(|| run(STEPS));
    stop.store(true, Ordering::Release);
    learners.join().unwrap();
    orders.send(Order::Finish { dump: None }).unwrap();
    writer.join().unwrap();
    for (axis, stats) in stats.iter().enumerate() {
        let (state, iterations, rms) = (stats.state(), stats.iteration.load(Ordering::Relaxed), stats.trial_rms_nm());
        println!("axis {axis}: {state} after {iterations} iterations, trial rms {rms:.2} nm");
        assert_eq!(state, LearnerState::Learning);
        assert!(iterations >= 20 && rms < 5.0, "the learner must have worked: {iterations} iterations, {rms} nm");
    }
    assert_eq!(allocs, 0, "the RT side called the allocator {allocs} times in {STEPS} cycles");
    if wave.is_some() {
        // Learning starts after the identification (20 trials): the clocks run from then on.
        assert!(pixel_pulses > 100_000, "{pixel_pulses} cycles of pixel pulses: the clocks ran");
        // The raster's fast axis sweeps through the thresholds and the band.
        assert_eq!(trigger_lines & 0b1_1000, 0b1_1000, "the distance and band lines went high: {trigger_lines:b}");
    }
}

#[test]
fn the_walking_station_through_ethercrab_and_the_emulator_does_not_allocate() {
    // The whole DVRC cycle on the EtherCAT backend as `--hal
    // ethercat-emulated` runs it: ethercrab's LRW + FRMW + state checks per
    // cycle, pumped through the in-process emulator, 10⁶ cycles — with four
    // foreign frames on the wire after every reply (a duplicate, VLAN-tagged,
    // truncated, an unknown index), which must reach neither ethercrab's
    // error log nor the allocator.
    use piezod::assemble::{WalkingParts, prepare_walking};
    use piezod::config::Config;
    use piezod::ethercat::{Emulator, Ethercat};
    use piezod::rt::RtStation;

    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../deploy/walking-piezo-ethercat.toml");
    let mut cfg = Config::load(std::path::Path::new(path)).unwrap();
    cfg.emulator.foreign_frames = 4;
    // The terminals' sync check off: this thread is an ordinary one beside
    // the other tests' busy loops, off the CPU for milliseconds, and what
    // is counted here is the allocator, not this host's scheduling.
    cfg.emulator.sync_error_limit = 0;
    let profile = cfg.check().unwrap().walking().unwrap();
    let WalkingParts { mut station, .. } =
        prepare_walking(&profile, &Ethercat::<Emulator>::new(), false).unwrap().parts;
    // OP, as the RT thread enters it before its first cycle.
    station.start().unwrap();
    let mut run = |cycles: usize| {
        for _ in 0..cycles {
            station.run_cycle(0).unwrap();
        }
    };
    run(10_000);
    let ((), allocs) = count_allocations(|| run(STEPS));
    assert_eq!(allocs, 0, "the EtherCAT cycle allocated {allocs} times in {STEPS} cycles");
}

#[test]
fn the_data_recorder_copying_and_watching_its_trigger_does_not_allocate() {
    use piezod::rt::recording::{Cycle, Order, RecordSpec, Recorder, RecorderShared};
    use protocol::messages::{RECORD_SIGNALS, TelemetrySample};
    use protocol::signals::{Signal, StageShape, Stamps, Trigger};

    let shape = StageShape { walking: false, axes: 3 };
    let list = Signal::parse_list("r_nm,y_nm,e_nm,u_v,ff_v,state,flags,wake_us,exec_us,trial", shape).unwrap();
    let mut signals = [list[0]; RECORD_SIGNALS];
    signals[..list.len()].copy_from_slice(&list);
    let trigger = Trigger::parse("z.e_nm<>0.4", shape).unwrap();
    let shared = RecorderShared::new(20_000);
    let mut recorder = Recorder::default();
    let step = |recorder: &mut Recorder, k: usize| {
        let mut sample = TelemetrySample { e_nm: input(k), trial: k as u64 / 4000, ..Default::default() };
        sample.more_axes[1].e_nm = input(k + 7);
        let stamps = Stamps { wake_late_ns: (k % 5000) as i64, exec_ns: 3000, state: 2, fault: 0 };
        recorder.cycle(&Cycle { k: k as u64, t_ns: k as i64 * 50_000, sample: &sample, stamps }, &shared);
        // The IPC thread's side, emptying the ring now and then.
        if k.is_multiple_of(64) {
            while shared.rows.pop().is_some() {}
        }
    };
    let spec = RecordSpec { session: 1, signals, n: list.len(), divider: 1, trigger };
    shared.orders.push(Order::Arm(spec)).unwrap();
    (0..10_000).for_each(|k| step(&mut recorder, k));
    let ((), allocs) = count_allocations(|| (10_000..10_000 + STEPS).for_each(|k| step(&mut recorder, k)));
    assert_eq!(shared.armed(), 1, "recording throughout");
    assert_eq!(allocs, 0, "the recorder allocated {allocs} times in {STEPS} cycles");
}

#[test]
fn the_on_target_tracker_of_three_axes_does_not_allocate() {
    use piezod::rt::on_target::{OnTarget, OnTargetShared};
    use protocol::messages::{FLAG_ON_TARGET_X, TelemetrySample};

    let shared = OnTargetShared::default();
    shared.configure(3, 1.0, 0.001, 20_000.0);
    let mut tracker = OnTarget::default();
    let mut on = 0u64;
    // A reference held for 0.1 s, then stepped: each axis settles, is on
    // target, and starts over at the next step.
    let mut step = |k: usize| {
        let r = (k / 2000) as f64 * 100.0;
        let mut sample = TelemetrySample { k: k as u64, t_ns: k as i64 * 50_000, r_nm: r, ..Default::default() };
        sample.y_nm = r + input(k);
        for a in &mut sample.more_axes {
            (a.r_nm, a.y_nm) = (r, r + input(k + 3));
        }
        tracker.update(&mut sample, &shared);
        on += u64::from(sample.flags & FLAG_ON_TARGET_X != 0);
    };
    (0..10_000).for_each(&mut step);
    let ((), allocs) = count_allocations(|| (10_000..10_000 + STEPS).for_each(&mut step));
    assert!(on > 0, "the tracker found x on target");
    assert_eq!(allocs, 0, "the on-target tracker allocated {allocs} times in {STEPS} cycles");
}
