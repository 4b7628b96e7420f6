//! A stand-in for OpenHaptics' `libHD.so`, built as a shared library (`libhd_standin.so`) that
//! the Touch backend loads like the real one. It exports the HD functions the backend uses and
//! behaves like two Touch arms, named `Master` and `Slave` (or the comma-separated names in
//! `$HD_STANDIN_NAMES`), driven by the simulator's plant: `hdStartScheduler` starts a 1 kHz
//! thread that runs the scheduled callbacks and then integrates both arms one period with the
//! joint torques they set (mN·m). Beyond the HD API it exports, for tests:
//! `hd_standin_reset` (a new simulated pair: nobody at the master from given angles, or the
//! virtual operator's demonstration), `hd_standin_freeze`, `hd_standin_inject` (the next `hdGetError` inside a frame
//! reports an error), `hd_standin_call_log` (the HD calls so far, consecutive repeats folded)
//! and `hd_standin_last_torque` / `hd_standin_drawn_mm`. Two environment variables serve tests
//! that load it in another process (the device process, where the hooks cannot be called):
//! `HD_STANDIN_CONFIG` names a TOML config whose `[simulator]` arms (and world) the stand-in
//! simulates instead of the defaults; `HD_STANDIN_FAULT=MS:CODE` injects the HD error `CODE`
//! (e.g. `0x0200`) `MS` milliseconds after the scheduler starts; `HD_STANDIN_OPERATOR=SEED:ANGLE`
//! has the virtual operator perform demonstration `SEED` along a ruler at `ANGLE` degrees from
//! the start (instead of nobody at the master); and `HD_STANDIN_TRUTH=FILE` writes the
//! simulator's truth of every servo tick (CSV: `CLOCK_MONOTONIC` ns, the operator's phase,
//! contact force, edge and paper contact, both arms' external torques, the length drawn) to `FILE` when the
//! scheduler stops, for judging the observers of a run through the processes.
#![allow(unsafe_code)]
// An `extern "C"` library: raw pointers at the boundary, by design.
// The exported functions have the HD API's safe-looking C signatures; the pointers they take
// are the C caller's contract, as in libHD itself.
#![allow(clippy::not_unsafe_ptr_arg_deref)]

use device::sim::{Driver, Simulator};
use shared::config::Config;
use std::ffi::{c_char, c_ulong, c_void, CStr};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

const HD_SUCCESS: u32 = 0;
const HD_DEVICE_FAULT: u32 = 0x0300;
const HD_INVALID_ENUM: u32 = 0x0100;
const HD_CURRENT_JOINT_ANGLES: u32 = 0x2100;
const HD_CURRENT_JOINT_TORQUE: u32 = 0x2703;
const HD_FORCE_OUTPUT: u32 = 0x4000;
const HD_INVALID_HANDLE: u32 = 0xFFFF_FFFF;

/// `HDErrorInfo`.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default)]
pub struct HdErrorInfo {
    error_code: u32,
    internal_error_code: i32,
    hhd: u32,
}

type Callback = extern "C" fn(*mut c_void) -> u32;

struct Standin {
    sim: Simulator,
    names: Vec<String>,
    initialised: [bool; 2],
    force_enabled: [bool; 2],
    current: usize,
    in_frame: bool,
    torque_mnm: [[f64; 3]; 2],
    errors: Vec<u32>,
    inject: Option<u32>,
    log: Vec<(String, u64)>,
    callbacks: Vec<(usize, Callback, usize)>,
    next_handle: usize,
    frozen: bool,
    truth: Vec<String>,
}

struct Scheduler {
    stop: Arc<AtomicBool>,
    thread: JoinHandle<()>,
}

static STATE: Mutex<Option<Standin>> = Mutex::new(None);
static SCHEDULER: Mutex<Option<Scheduler>> = Mutex::new(None);

/// The configuration the simulated pair comes from: `$HD_STANDIN_CONFIG`'s, or the defaults
/// (a file that does not load is reported on stderr, and the defaults are used).
fn base_config() -> Config {
    match std::env::var_os("HD_STANDIN_CONFIG") {
        Some(path) => Config::load(std::path::Path::new(&path)).unwrap_or_else(|e| {
            eprintln!("hd-standin: HD_STANDIN_CONFIG: {e}; simulating the default arms");
            Config::default()
        }),
        None => Config::default(),
    }
}

fn pair(driver: Driver, angle_deg: Option<f64>) -> Simulator {
    let mut config = base_config();
    if let Some(angle) = angle_deg {
        config.simulator.world.ruler_angle_deg = angle;
    }
    Simulator::new(&config.simulator, config.control.period_s, driver)
}

/// `$HD_STANDIN_OPERATOR` (`SEED:ANGLE`): the demonstration the virtual operator performs
/// from the start.
fn scheduled_operator() -> Option<(u64, f64)> {
    let text = std::env::var("HD_STANDIN_OPERATOR").ok()?;
    let (seed, angle) = text.split_once(':')?;
    Some((seed.trim().parse().ok()?, angle.trim().parse().ok()?))
}

/// One servo tick's truth as a CSV line (see the crate's doc).
fn truth_line(sim: &Simulator) -> String {
    let now = nix::time::clock_gettime(nix::time::ClockId::CLOCK_MONOTONIC).map_or(0, |t| {
        t.tv_sec() as u64 * 1_000_000_000 + t.tv_nsec() as u64
    });
    let t = sim.truth(0, now);
    let phase = sim.phase().map_or(0, |p| p as u32);
    let f = |v: [f64; 3]| format!("{},{},{}", v[0], v[1], v[2]);
    format!(
        "{now},{phase},{},{},{},{},{},{}",
        f(t.contact_force),
        t.touching_edge,
        t.pencil_on_paper,
        f(t.slave_external_torque),
        f(t.master_external_torque),
        sim.drawn_length_m()
    )
}

/// `$HD_STANDIN_FAULT` (`MS:CODE`, the code in hex with `0x` or decimal): the HD error to
/// inject and after how many scheduler ticks.
fn scheduled_fault() -> Option<(u32, u32)> {
    let text = std::env::var("HD_STANDIN_FAULT").ok()?;
    let (ms, code) = text.split_once(':')?;
    let code = code.trim();
    let code = match code.strip_prefix("0x") {
        Some(hex) => u32::from_str_radix(hex, 16).ok()?,
        None => code.parse().ok()?,
    };
    Some((ms.trim().parse().ok()?, code))
}

fn state() -> MutexGuard<'static, Option<Standin>> {
    let mut g = STATE.lock().unwrap_or_else(|p| p.into_inner());
    if g.is_none() {
        let names = std::env::var("HD_STANDIN_NAMES")
            .unwrap_or_else(|_| "Master,Slave".into())
            .split(',')
            .map(|s| s.trim().to_owned())
            .collect();
        *g = Some(Standin {
            sim: match scheduled_operator() {
                Some((seed, angle)) => pair(
                    Driver::Operator {
                        config: base_config().operator,
                        seed,
                    },
                    Some(angle),
                ),
                None => pair(
                    Driver::Nobody {
                        start: [0.0, 0.3, 0.3],
                    },
                    None,
                ),
            },
            names,
            initialised: [false; 2],
            force_enabled: [false; 2],
            current: 0,
            in_frame: false,
            torque_mnm: [[0.0; 3]; 2],
            errors: Vec::new(),
            inject: None,
            log: Vec::new(),
            callbacks: Vec::new(),
            next_handle: 1,
            frozen: false,
            truth: Vec::new(),
        });
    }
    g
}

fn with<R>(call: &str, f: impl FnOnce(&mut Standin) -> R) -> R {
    let mut g = state();
    let s = g.as_mut().expect("initialised above");
    match s.log.last_mut() {
        Some((last, n)) if last == call => *n += 1,
        _ => s.log.push((call.to_owned(), 1)),
    }
    f(s)
}

/// `HHD hdInitDevice(HDstring)`.
#[no_mangle]
pub extern "C" fn hdInitDevice(name: *const c_char) -> u32 {
    let name = if name.is_null() {
        String::new()
    } else {
        // SAFETY: the caller passes a NUL-terminated string (or NULL for the default device).
        unsafe { CStr::from_ptr(name) }
            .to_string_lossy()
            .into_owned()
    };
    with(&format!("hdInitDevice({name})"), |s| {
        match s.names.iter().position(|n| *n == name).filter(|i| *i < 2) {
            Some(i) => {
                s.initialised[i] = true;
                s.current = i;
                i as u32
            }
            None => {
                s.errors.push(HD_DEVICE_FAULT);
                HD_INVALID_HANDLE
            }
        }
    })
}

/// `void hdMakeCurrentDevice(HHD)`.
#[no_mangle]
pub extern "C" fn hdMakeCurrentDevice(h: u32) {
    with("hdMakeCurrentDevice", |s| s.current = (h as usize).min(1));
}

/// `void hdEnable(HDenum)`.
#[no_mangle]
pub extern "C" fn hdEnable(cap: u32) {
    with(&format!("hdEnable(0x{cap:04x})"), |s| {
        if cap == HD_FORCE_OUTPUT {
            s.force_enabled[s.current] = true;
        }
    });
}

/// `void hdDisable(HDenum)`.
#[no_mangle]
pub extern "C" fn hdDisable(cap: u32) {
    with(&format!("hdDisable(0x{cap:04x})"), |s| {
        if cap == HD_FORCE_OUTPUT {
            s.force_enabled[s.current] = false;
            s.torque_mnm[s.current] = [0.0; 3];
        }
    });
}

/// `void hdDisableDevice(HHD)`.
#[no_mangle]
pub extern "C" fn hdDisableDevice(h: u32) {
    with("hdDisableDevice", |s| {
        if let Some(i) = s.initialised.get_mut(h as usize) {
            *i = false;
        }
    });
}

/// `void hdBeginFrame(HHD)`.
#[no_mangle]
pub extern "C" fn hdBeginFrame(h: u32) {
    with("hdBeginFrame", |s| {
        s.current = (h as usize).min(1);
        s.in_frame = true;
    });
}

/// `void hdEndFrame(HHD)`.
#[no_mangle]
pub extern "C" fn hdEndFrame(_h: u32) {
    with("hdEndFrame", |s| s.in_frame = false);
}

/// `void hdGetDoublev(HDenum, HDdouble*)`.
#[no_mangle]
pub extern "C" fn hdGetDoublev(what: u32, out: *mut f64) {
    with("hdGetDoublev", |s| {
        if what != HD_CURRENT_JOINT_ANGLES || out.is_null() {
            s.errors.push(HD_INVALID_ENUM);
            return;
        }
        let r = s.sim.read();
        let q = if s.current == 0 {
            r.master_angle
        } else {
            r.slave_angle
        };
        // SAFETY: the caller passes room for 3 doubles, as for the real call.
        unsafe { std::ptr::copy_nonoverlapping(q.as_ptr(), out, 3) };
    });
}

/// `void hdSetDoublev(HDenum, const HDdouble*)`.
#[no_mangle]
pub extern "C" fn hdSetDoublev(what: u32, values: *const f64) {
    with("hdSetDoublev", |s| {
        if what != HD_CURRENT_JOINT_TORQUE || values.is_null() {
            s.errors.push(HD_INVALID_ENUM);
            return;
        }
        let mut t = [0.0; 3];
        // SAFETY: the caller passes 3 doubles.
        unsafe { std::ptr::copy_nonoverlapping(values, t.as_mut_ptr(), 3) };
        s.torque_mnm[s.current] = t;
        if s.in_frame {
            if let Some(code) = s.inject.take() {
                s.errors.push(code);
            }
        }
    });
}

/// `HDErrorInfo hdGetError(void)`: the oldest pending error, or `HD_SUCCESS`.
#[no_mangle]
pub extern "C" fn hdGetError() -> HdErrorInfo {
    with("hdGetError", |s| {
        let code = if s.errors.is_empty() {
            HD_SUCCESS
        } else {
            s.errors.remove(0)
        };
        HdErrorInfo {
            error_code: code,
            internal_error_code: 0,
            hhd: s.current as u32,
        }
    })
}

/// `HDstring hdGetErrorString(HDerror)`.
#[no_mangle]
pub extern "C" fn hdGetErrorString(code: u32) -> *const c_char {
    let text: &'static CStr = match code {
        0x0200 => c"motors are too warm (stand-in)",
        0x0201 => c"the maximum force was exceeded (stand-in)",
        0x0300 => c"device fault (stand-in)",
        0x0302 => c"communication error (stand-in)",
        _ => c"error (stand-in)",
    };
    text.as_ptr()
}

/// SCHED_FIFO priority of the servo thread (above the device loop's default 40, as HD's is).
const SERVO_PRIORITY: u8 = 45;

/// `void hdStartScheduler(void)`: the 1 kHz servo thread.
#[no_mangle]
pub extern "C" fn hdStartScheduler() {
    with("hdStartScheduler", |_| ());
    let mut sched = SCHEDULER.lock().unwrap_or_else(|p| p.into_inner());
    if sched.is_some() {
        return;
    }
    let stop = Arc::new(AtomicBool::new(false));
    let flag = stop.clone();
    let thread = std::thread::spawn(move || {
        // Like OpenHaptics' servo thread, the scheduler runs at a real-time priority when it may
        // (root, CAP_SYS_NICE), so a busy host does not stretch the simulated servo loop.
        let _ = shared::realtime::pin_this_thread(SERVO_PRIORITY, None);
        let start = Instant::now();
        let mut tick = 0u32;
        let fault = scheduled_fault();
        let record_truth = std::env::var_os("HD_STANDIN_TRUTH").is_some();
        while !flag.load(Ordering::Relaxed) {
            if let Some((_, code)) = fault.filter(|(at, _)| *at == tick) {
                if let Some(s) = state().as_mut() {
                    s.inject = Some(code);
                }
            }
            let callbacks: Vec<(Callback, usize)> = state()
                .as_ref()
                .map(|s| s.callbacks.iter().map(|(_, f, d)| (*f, *d)).collect())
                .unwrap_or_default();
            for (f, data) in callbacks {
                f(data as *mut c_void);
            }
            {
                let mut g = state();
                let s = g.as_mut().expect("initialised");
                let on = |d: usize| -> [f64; 3] {
                    if s.force_enabled[d] && s.initialised[d] {
                        s.torque_mnm[d].map(|t| t / 1000.0)
                    } else {
                        [0.0; 3]
                    }
                };
                let (m, sl) = (on(0), on(1));
                if !s.frozen {
                    s.sim.write(m, sl);
                    if record_truth {
                        let line = truth_line(&s.sim);
                        s.truth.push(line);
                    }
                }
            }
            tick += 1;
            let next = start + Duration::from_millis(u64::from(tick));
            std::thread::sleep(next.saturating_duration_since(Instant::now()));
        }
    });
    *sched = Some(Scheduler { stop, thread });
}

/// `void hdStopScheduler(void)`.
#[no_mangle]
pub extern "C" fn hdStopScheduler() {
    with("hdStopScheduler", |_| ());
    let taken = SCHEDULER.lock().unwrap_or_else(|p| p.into_inner()).take();
    if let Some(s) = taken {
        s.stop.store(true, Ordering::Relaxed);
        let _ = s.thread.join();
    }
    if let Some(path) = std::env::var_os("HD_STANDIN_TRUTH") {
        let lines = std::mem::take(&mut state().as_mut().expect("initialised").truth);
        let mut text = lines.join("\n");
        text.push('\n');
        if let Err(e) = std::fs::write(&path, text) {
            eprintln!("hd-standin: HD_STANDIN_TRUTH: cannot write {path:?}: {e}");
        }
    }
}

/// `HDSchedulerHandle hdScheduleAsynchronous(cb, data, priority)`.
#[no_mangle]
pub extern "C" fn hdScheduleAsynchronous(
    cb: Callback,
    data: *mut c_void,
    _priority: u16,
) -> c_ulong {
    with("hdScheduleAsynchronous", |s| {
        let h = s.next_handle;
        s.next_handle += 1;
        s.callbacks.push((h, cb, data as usize));
        h as c_ulong
    })
}

/// `void hdUnschedule(HDSchedulerHandle)`.
#[no_mangle]
pub extern "C" fn hdUnschedule(h: c_ulong) {
    with("hdUnschedule", |s| {
        s.callbacks.retain(|(id, _, _)| *id as c_ulong != h)
    });
}

/// Test hook: a new simulated pair. With `operator` 0 nobody holds the master and both arms
/// start at `start` (3 doubles, rad); otherwise the virtual operator performs demonstration
/// `seed` along a ruler at `angle_deg`. Clears errors, injections and the call log.
#[no_mangle]
pub extern "C" fn hd_standin_reset(operator: u32, start: *const f64, seed: u64, angle_deg: f64) {
    let driver = if operator == 0 && !start.is_null() {
        let mut q = [0.0; 3];
        // SAFETY: the caller passes 3 doubles.
        unsafe { std::ptr::copy_nonoverlapping(start, q.as_mut_ptr(), 3) };
        Driver::Nobody { start: q }
    } else {
        Driver::Operator {
            config: Config::default().operator,
            seed,
        }
    };
    let mut g = state();
    let s = g.as_mut().expect("initialised");
    s.sim = pair(driver, Some(angle_deg));
    s.errors.clear();
    s.inject = None;
    s.log.clear();
    s.torque_mnm = [[0.0; 3]; 2];
}

/// Test hook: with `on` non-zero the arms stop moving (the callbacks still run), so the
/// angles they report stay those they were reset to.
#[no_mangle]
pub extern "C" fn hd_standin_freeze(on: u32) {
    state().as_mut().expect("initialised").frozen = on != 0;
}

/// Test hook: the next `hdGetError` after a torque is set inside a frame reports `code`.
#[no_mangle]
pub extern "C" fn hd_standin_inject(code: u32) {
    state().as_mut().expect("initialised").inject = Some(code);
}

/// Test hook: the call log, one `name xN` per line, into `buf` (at most `cap` bytes); returns
/// the bytes written.
#[no_mangle]
pub extern "C" fn hd_standin_call_log(buf: *mut u8, cap: usize) -> usize {
    let text: String = state()
        .as_ref()
        .expect("initialised")
        .log
        .iter()
        .map(|(c, n)| format!("{c} x{n}\n"))
        .collect();
    let n = text.len().min(cap);
    if !buf.is_null() {
        // SAFETY: the caller passes `cap` writable bytes.
        unsafe { std::ptr::copy_nonoverlapping(text.as_ptr(), buf, n) };
    }
    n
}

/// Test hook: the joint torques device `h` (0 master, 1 slave) last set (mN·m), into 3 doubles.
#[no_mangle]
pub extern "C" fn hd_standin_last_torque(h: u32, out: *mut f64) {
    let t = state().as_ref().expect("initialised").torque_mnm[(h as usize).min(1)];
    if !out.is_null() {
        // SAFETY: the caller passes room for 3 doubles.
        unsafe { std::ptr::copy_nonoverlapping(t.as_ptr(), out, 3) };
    }
}

/// Test hook: length drawn along the ruler by the simulated slave so far (mm).
#[no_mangle]
pub extern "C" fn hd_standin_drawn_mm() -> f64 {
    state().as_ref().expect("initialised").sim.drawn_length_m() * 1e3
}
