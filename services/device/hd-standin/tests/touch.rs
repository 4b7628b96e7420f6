//! The Touch backend against the stand-in library (`libhd_standin.so`, built from this
//! crate): the HD call sequence, the unit and joint-3 conversions, each injected error ending in
//! zero torque and a health state naming it, clear start-up errors, and bilateral
//! teleoperation through the stand-in tracking like the in-process simulator.

use control::Controller;
use device::touch::hd::codes;
use device::touch::TouchBackend;
use device::{Backend, DeviceError};
use libloading::Library;
use shared::config::TouchConfig;
use shared::frames::{device_status, ControlMode, DeviceSample, FrameHeader};
use shared::health_state::DeviceStatus;
use std::path::PathBuf;
use std::sync::{Mutex, MutexGuard};
use std::time::{Duration, Instant};

/// The stand-in keeps one global pair of arms: one test at a time.
static ONE: Mutex<()> = Mutex::new(());

fn one() -> MutexGuard<'static, ()> {
    ONE.lock().unwrap_or_else(|p| p.into_inner())
}

/// The built stand-in: `target/<profile>/libhd_standin.so`, beside this test's `deps/`.
fn standin_path() -> PathBuf {
    let exe = std::env::current_exe().unwrap();
    let deps = exe.parent().unwrap();
    [
        deps.join("libhd_standin.so"),
        deps.parent().unwrap().join("libhd_standin.so"),
    ]
    .into_iter()
    .find(|p| p.is_file())
    .expect("libhd_standin.so is built with this crate (cargo test -p bilateral-hd-standin)")
}

/// The stand-in's test hooks, from the same library instance the backend loads.
struct Hooks {
    lib: Library,
}

#[allow(unsafe_code)]
impl Hooks {
    fn open() -> Self {
        // SAFETY: the stand-in's initialisers only set up its own state.
        Self {
            lib: unsafe { Library::new(standin_path()) }.unwrap(),
        }
    }
    fn reset_nobody(&self, q: [f64; 3]) {
        // A test that failed while the arms were frozen must not leave them frozen.
        self.freeze(false);
        // SAFETY: the hooks' signatures as the stand-in defines them.
        unsafe {
            let f = self
                .lib
                .get::<unsafe extern "C" fn(u32, *const f64, u64, f64)>(b"hd_standin_reset\0")
                .unwrap();
            f(0, q.as_ptr(), 0, 0.0);
        }
    }
    fn reset_operator(&self, seed: u64, angle: f64) {
        self.freeze(false);
        // SAFETY: as above.
        unsafe {
            let f = self
                .lib
                .get::<unsafe extern "C" fn(u32, *const f64, u64, f64)>(b"hd_standin_reset\0")
                .unwrap();
            f(1, std::ptr::null(), seed, angle);
        }
    }
    fn freeze(&self, on: bool) {
        // SAFETY: as above.
        unsafe {
            self.lib
                .get::<unsafe extern "C" fn(u32)>(b"hd_standin_freeze\0")
                .unwrap()(u32::from(on))
        }
    }
    fn inject(&self, code: u32) {
        // SAFETY: as above.
        unsafe {
            self.lib
                .get::<unsafe extern "C" fn(u32)>(b"hd_standin_inject\0")
                .unwrap()(code)
        }
    }
    fn last_torque(&self, device: u32) -> [f64; 3] {
        let mut t = [f64::NAN; 3];
        // SAFETY: as above; room for 3 doubles.
        unsafe {
            self.lib
                .get::<unsafe extern "C" fn(u32, *mut f64)>(b"hd_standin_last_torque\0")
                .unwrap()(device, t.as_mut_ptr())
        };
        t
    }
    fn drawn_mm(&self) -> f64 {
        // SAFETY: as above.
        unsafe {
            self.lib
                .get::<unsafe extern "C" fn() -> f64>(b"hd_standin_drawn_mm\0")
                .unwrap()()
        }
    }
    fn call_log(&self) -> Vec<String> {
        let mut buf = vec![0u8; 1 << 16];
        // SAFETY: as above; `buf` has the capacity passed.
        let n = unsafe {
            self.lib
                .get::<unsafe extern "C" fn(*mut u8, usize) -> usize>(b"hd_standin_call_log\0")
                .unwrap()(buf.as_mut_ptr(), buf.len())
        };
        String::from_utf8_lossy(&buf[..n])
            .lines()
            .map(|l| l.rsplit_once(" x").map_or(l, |p| p.0).to_owned())
            .collect()
    }
}

fn config() -> TouchConfig {
    TouchConfig {
        library: standin_path().display().to_string(),
        ..TouchConfig::default()
    }
}

/// Writes `torque` every millisecond until the stand-in's servo loop has applied `applied` to
/// both devices (at least `d`, at most 2 s: on a loaded host this thread may not run for tens of
/// milliseconds, so a fixed time proves nothing); returns whether it was applied.
fn drive_until_applied(
    b: &mut TouchBackend,
    hooks: &Hooks,
    torque: [f64; 3],
    applied: [f64; 3],
    d: Duration,
) -> bool {
    let start = Instant::now();
    loop {
        let _ = b.write(torque, torque);
        std::thread::sleep(Duration::from_millis(1));
        let done = hooks.last_torque(1) == applied && hooks.last_torque(0) == applied;
        if (done && start.elapsed() >= d) || start.elapsed() > Duration::from_secs(2) {
            return done;
        }
    }
}

/// Keeps writing `torque` to both arms every millisecond for `d` (a live command stream).
fn drive(b: &mut TouchBackend, torque: [f64; 3], d: Duration) {
    let end = Instant::now() + d;
    while Instant::now() < end {
        let _ = b.write(torque, torque);
        std::thread::sleep(Duration::from_millis(1));
    }
}

#[test]
fn calls_come_in_the_sdk_order_and_shutdown_disables_force() {
    let _one = one();
    let hooks = Hooks::open();
    hooks.reset_nobody([0.0, 0.3, 0.3]);
    let mut b = TouchBackend::open(&config()).unwrap();
    drive(&mut b, [0.0; 3], Duration::from_millis(50));
    assert!(b.frames() >= 10, "{} frames", b.frames());
    drop(b);
    let log = hooks.call_log();
    let expected = [
        "hdInitDevice(Master)",
        "hdMakeCurrentDevice",
        "hdEnable(0x4000)",
        "hdInitDevice(Slave)",
        "hdMakeCurrentDevice",
        "hdEnable(0x4000)",
        "hdStartScheduler",
        "hdScheduleAsynchronous",
        "hdMakeCurrentDevice",
        "hdBeginFrame",
        "hdGetDoublev",
        "hdSetDoublev",
        "hdEndFrame",
        "hdGetError",
        "hdUnschedule",
        "hdStopScheduler",
        "hdMakeCurrentDevice",
        "hdDisable(0x4000)",
        "hdDisableDevice",
    ];
    // Each expected call appears, in this order (others, e.g. hdGetError checks, in between).
    let mut at = 0;
    for e in expected {
        at += log[at..]
            .iter()
            .position(|c| c == e)
            .unwrap_or_else(|| panic!("{e} missing after call {at}: {log:#?}"));
        at += 1;
    }
    assert_eq!(log.iter().filter(|c| *c == "hdDisableDevice").count(), 2);
}

#[test]
fn angles_pass_unchanged_and_torques_go_out_in_millinewton_metres_clamped() {
    let _one = one();
    let hooks = Hooks::open();
    // Multiples of the simulated encoder's 0.4 mrad, so they read back exactly.
    let q = [0.1, 0.3, 0.5];
    hooks.reset_nobody(q);
    hooks.freeze(true);
    let mut b = TouchBackend::open(&config()).unwrap();
    // Until both arms got it (a loaded full run of 20 Dec caught the stand-in's servo loop
    // zeroing after a fixed 30 ms of writes, the writer held up for more than 3 frames).
    let mnm = [100.0, -350.0, 50.0];
    assert!(
        drive_until_applied(
            &mut b,
            &hooks,
            [0.1, -0.5, 0.05],
            mnm,
            Duration::from_millis(30)
        ),
        "torque applied: master {:?}, slave {:?}",
        hooks.last_torque(0),
        hooks.last_torque(1)
    );
    let r = b.read().unwrap();
    for i in 0..3 {
        assert!(
            (r.master_angle[i] - q[i]).abs() < 1e-12,
            "{:?}",
            r.master_angle
        );
        assert!(
            (r.slave_angle[i] - q[i]).abs() < 1e-12,
            "{:?}",
            r.slave_angle
        );
    }
    // No new command for more than 3 frames: zero torque (waited for, at most 2 s, as the
    // servo loop may itself be held up).
    let start = Instant::now();
    while hooks.last_torque(0) != [0.0; 3] && start.elapsed() < Duration::from_secs(2) {
        std::thread::sleep(Duration::from_millis(1));
    }
    assert_eq!(hooks.last_torque(0), [0.0; 3]);
    assert_eq!(hooks.last_torque(1), [0.0; 3]);
    drop(b);
    hooks.freeze(false);
}

#[test]
fn each_injected_error_ends_in_zero_torque_and_a_named_health_state() {
    let _one = one();
    let hooks = Hooks::open();
    for (code, name) in [
        (codes::HD_COMM_ERROR, "HD_COMM_ERROR"),
        (codes::HD_WARM_MOTORS, "HD_WARM_MOTORS"),
        (codes::HD_EXCEEDED_MAX_FORCE, "HD_EXCEEDED_MAX_FORCE"),
    ] {
        hooks.reset_nobody([0.0, 0.3, 0.3]);
        hooks.freeze(true);
        let mut b = TouchBackend::open(&config()).unwrap();
        assert!(
            drive_until_applied(
                &mut b,
                &hooks,
                [0.05; 3],
                [50.0; 3],
                Duration::from_millis(20)
            ),
            "{name}: torque before the error: {:?}",
            hooks.last_torque(1)
        );
        hooks.inject(code);
        // Writing on: the error zeroes both arms whatever is written (waited for, at most 2 s).
        drive_until_applied(
            &mut b,
            &hooks,
            [0.05; 3],
            [0.0; 3],
            Duration::from_millis(20),
        );
        assert_eq!(
            hooks.last_torque(0),
            [0.0; 3],
            "{name}: master torque after the error"
        );
        assert_eq!(
            hooks.last_torque(1),
            [0.0; 3],
            "{name}: slave torque after the error"
        );
        assert_eq!(b.fault_code(), code);
        match b.read() {
            Err(DeviceError::Fault(m)) => assert!(m.contains(name), "{m}"),
            other => panic!("{name}: read gave {other:?}"),
        }
        let health = device_status::DEVICE_ERROR | (b.fault_code() << 16);
        let words = DeviceStatus::describe(health);
        assert!(
            words.contains(name) && words.contains("device error"),
            "{words}"
        );
        drop(b);
    }
    hooks.freeze(false);
}

#[test]
fn start_up_errors_name_what_to_fix() {
    let _one = one();
    let missing = TouchConfig {
        library: "/nonexistent/libHD.so".into(),
        ..TouchConfig::default()
    };
    let e = TouchBackend::open(&missing).unwrap_err().to_string();
    assert!(
        e.contains("cannot load the OpenHaptics HD library") && e.contains("device.touch.library"),
        "{e}"
    );
    let wrong = TouchConfig {
        library: "libc.so.6".into(),
        ..TouchConfig::default()
    };
    let e = TouchBackend::open(&wrong).unwrap_err().to_string();
    assert!(e.contains("no function hdInitDevice"), "{e}");
    let hooks = Hooks::open();
    hooks.reset_nobody([0.0, 0.3, 0.3]);
    let unknown = TouchConfig {
        slave: "Right Touch".into(),
        ..config()
    };
    let e = TouchBackend::open(&unknown).unwrap_err().to_string();
    assert!(
        e.contains("\"Right Touch\"")
            && e.contains("Touch Setup")
            && e.contains("device.touch.slave"),
        "{e}"
    );
    // The master, opened before the slave failed, is released again.
    let log = hooks.call_log();
    let tail: Vec<&str> = log.iter().rev().take(3).rev().map(String::as_str).collect();
    assert_eq!(
        tail,
        [
            "hdMakeCurrentDevice",
            "hdDisable(0x4000)",
            "hdDisableDevice"
        ],
        "{log:#?}"
    );
}

#[test]
fn teleoperation_through_the_standin_tracks_like_the_simulator() {
    let _one = one();
    let hooks = Hooks::open();
    hooks.reset_operator(1, 30.0);
    let cfg = shared::Config::default();
    let mut b = TouchBackend::open(&config()).unwrap();
    let mut c = Controller::new(&cfg.control);
    c.set_mode(ControlMode::Teleoperation);
    // The test is the device loop here: real-time priority when it may, as the device's.
    let granted = shared::realtime::pin_this_thread(40, None);
    let mut late_ticks = 0u32;
    let start = Instant::now();
    let (mut sq, mut n) = (0.0f64, 0u64);
    let mut seq = 0;
    // 10 s in real time: the operator's demonstration, as `sim teleop --angle 30 --seed 1`.
    while start.elapsed() < Duration::from_secs(10) {
        let tick = start + Duration::from_millis(seq + 1);
        let r = b.read().unwrap();
        let sample = DeviceSample {
            header: FrameHeader::new(seq, seq * 1_000_000),
            master_angle: r.master_angle,
            slave_angle: r.slave_angle,
            ..DeviceSample::default()
        };
        let out = c.step(&sample, None, seq * 1_000_000);
        b.write(out.command.master_torque, out.command.slave_torque)
            .unwrap();
        if start.elapsed() > Duration::from_secs(6) {
            for i in 0..3 {
                sq += (r.master_angle[i] - r.slave_angle[i]).powi(2);
            }
            n += 3;
        }
        seq += 1;
        let now = Instant::now();
        if now > tick + Duration::from_micros(300) {
            late_ticks += 1;
        }
        std::thread::sleep(tick.saturating_duration_since(now));
    }
    // Back to normal scheduling for the rest of the test thread's life.
    let _ = shared::realtime::pin_this_thread(0, None);
    drop(b);
    let rms_mrad = (sq / n as f64).sqrt() * 1e3;
    let drawn = hooks.drawn_mm();

    // The same demonstration on the in-process harness, in virtual time, measured the same way.
    let mut world = cfg.clone();
    world.simulator.world.ruler_angle_deg = 30.0;
    let (mut hsq, mut hn) = (0.0f64, 0u64);
    let report = harness::teleop::run(&world, 1, 10.0, |t| {
        if t.time_s > 6.0 {
            for i in 0..3 {
                hsq += (t.sample.master_angle[i] - t.sample.slave_angle[i]).powi(2);
            }
            hn += 3;
        }
    });
    let harness_mrad = (hsq / hn as f64).sqrt() * 1e3;
    let harness_mm = report.drawn_length_m * 1e3;
    println!(
        "RMS(theta_m - theta_s) after 6 s: {rms_mrad:.2} mrad through the stand-in, {harness_mrad:.2} on the harness; drawn {drawn:.1} mm and {harness_mm:.1} mm; loop {granted}, {late_ticks} of {seq} ticks over 300 us late"
    );
    assert!(
        rms_mrad < 1.5 * harness_mrad + 1.0,
        "stand-in {rms_mrad:.2} mrad, harness {harness_mrad:.2}"
    );
    assert!(
        (drawn - harness_mm).abs() < 0.2 * harness_mm,
        "drew {drawn:.1} mm, the harness {harness_mm:.1}"
    );
}
