//! The part of the OpenHaptics HD API (`libHD.so`) the Touch backend uses, loaded at run time
//! with libloading, so building needs no SDK. Types, constants and signatures are those of
//! `HD/hdDefines.h` and `HD/hd.h`; angles are radians, joint torques mN·m.

use libloading::Library;
use std::ffi::{c_char, c_void, CStr};
use std::path::{Path, PathBuf};

/// Device handle.
pub type Hhd = u32;
/// Parameter, capability or error code.
pub type HdEnum = u32;
/// `HDCallbackCode`.
pub type HdCallbackCode = u32;
/// `HDSchedulerHandle` (an unsigned long).
pub type HdSchedulerHandle = std::ffi::c_ulong;
/// `HDSchedulerCallback`.
pub type HdCallback = extern "C" fn(*mut c_void) -> HdCallbackCode;

/// `HDErrorInfo`, returned by value from `hdGetError`.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct HdErrorInfo {
    /// `HD_SUCCESS` or an error code.
    pub error_code: HdEnum,
    /// The driver's own code.
    pub internal_error_code: i32,
    /// The device it concerns.
    pub hhd: Hhd,
}

/// Constants of `hdDefines.h`.
pub mod codes {
    use super::HdEnum;
    /// No error.
    pub const HD_SUCCESS: HdEnum = 0x0000;
    /// Motors too warm: force output is being limited.
    pub const HD_WARM_MOTORS: HdEnum = 0x0200;
    /// A force above the device's maximum was commanded.
    pub const HD_EXCEEDED_MAX_FORCE: HdEnum = 0x0201;
    /// Device fault.
    pub const HD_DEVICE_FAULT: HdEnum = 0x0300;
    /// Communication with the device failed.
    pub const HD_COMM_ERROR: HdEnum = 0x0302;
    /// Current joint angles, 3 doubles (rad), joint 3 absolute.
    pub const HD_CURRENT_JOINT_ANGLES: HdEnum = 0x2100;
    /// Joint torques to output, 3 doubles (mN·m).
    pub const HD_CURRENT_JOINT_TORQUE: HdEnum = 0x2703;
    /// Capability: force output.
    pub const HD_FORCE_OUTPUT: HdEnum = 0x4000;
    /// Callback return: keep scheduling.
    pub const HD_CALLBACK_CONTINUE: u32 = 1;
    /// Callback return: unschedule.
    pub const HD_CALLBACK_DONE: u32 = 0;
    /// Highest scheduler priority (`USHRT_MAX`).
    pub const HD_MAX_SCHEDULER_PRIORITY: u16 = u16::MAX;
    /// A failed `hdInitDevice`.
    pub const HD_INVALID_HANDLE: u32 = 0xFFFF_FFFF;
}

/// The name of an HD error code.
pub fn error_name(code: HdEnum) -> &'static str {
    shared::health_state::hd_error_name(code)
}

/// Why the library could not be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LoadError {
    /// dlopen failed.
    #[error("cannot load the OpenHaptics HD library {path}: {reason} (install OpenHaptics and the Touch driver, or set device.touch.library to libHD.so's path)")]
    Library {
        /// What was opened.
        path: PathBuf,
        /// dlopen's message.
        reason: String,
    },
    /// A function is missing: not the HD library, or a version without it.
    #[error("{path} has no function {symbol}: not OpenHaptics' libHD.so, or a version without it")]
    Symbol {
        /// The library.
        path: PathBuf,
        /// The function.
        symbol: &'static str,
    },
}

/// The HD functions, resolved from the library (kept loaded as long as this lives).
#[derive(Debug)]
pub struct HdApi {
    _lib: Library,
    /// The library's path.
    pub path: PathBuf,
    /// `HHD hdInitDevice(HDstring name)`.
    pub init_device: unsafe extern "C" fn(*const c_char) -> Hhd,
    /// `void hdDisableDevice(HHD)`.
    pub disable_device: unsafe extern "C" fn(Hhd),
    /// `void hdMakeCurrentDevice(HHD)`.
    pub make_current_device: unsafe extern "C" fn(Hhd),
    /// `void hdEnable(HDenum)`.
    pub enable: unsafe extern "C" fn(HdEnum),
    /// `void hdDisable(HDenum)`.
    pub disable: unsafe extern "C" fn(HdEnum),
    /// `void hdStartScheduler(void)`.
    pub start_scheduler: unsafe extern "C" fn(),
    /// `void hdStopScheduler(void)`.
    pub stop_scheduler: unsafe extern "C" fn(),
    /// `HDSchedulerHandle hdScheduleAsynchronous(cb, data, priority)`.
    pub schedule_asynchronous:
        unsafe extern "C" fn(HdCallback, *mut c_void, u16) -> HdSchedulerHandle,
    /// `void hdUnschedule(HDSchedulerHandle)`.
    pub unschedule: unsafe extern "C" fn(HdSchedulerHandle),
    /// `void hdBeginFrame(HHD)`.
    pub begin_frame: unsafe extern "C" fn(Hhd),
    /// `void hdEndFrame(HHD)`.
    pub end_frame: unsafe extern "C" fn(Hhd),
    /// `void hdGetDoublev(HDenum, HDdouble*)`.
    pub get_doublev: unsafe extern "C" fn(HdEnum, *mut f64),
    /// `void hdSetDoublev(HDenum, const HDdouble*)`.
    pub set_doublev: unsafe extern "C" fn(HdEnum, *const f64),
    /// `HDErrorInfo hdGetError(void)`.
    pub get_error: unsafe extern "C" fn() -> HdErrorInfo,
    /// `HDstring hdGetErrorString(HDerror)`.
    pub get_error_string: unsafe extern "C" fn(HdEnum) -> *const c_char,
}

impl HdApi {
    /// Loads the library at `path` and resolves every function.
    #[allow(unsafe_code)]
    pub fn load(path: &Path) -> Result<Self, LoadError> {
        // SAFETY: loading a shared library runs its initialisers; libHD's (or the stand-in's)
        // only set up their own state. The symbols below are resolved with the signatures of
        // hd.h and used only through these typed pointers while `_lib` is alive.
        unsafe {
            let lib = Library::new(path).map_err(|e| LoadError::Library {
                path: path.to_path_buf(),
                reason: e.to_string(),
            })?;
            macro_rules! sym {
                ($name:literal) => {
                    *lib.get(concat!($name, "\0").as_bytes())
                        .map_err(|_| LoadError::Symbol {
                            path: path.to_path_buf(),
                            symbol: $name,
                        })?
                };
            }
            Ok(Self {
                init_device: sym!("hdInitDevice"),
                disable_device: sym!("hdDisableDevice"),
                make_current_device: sym!("hdMakeCurrentDevice"),
                enable: sym!("hdEnable"),
                disable: sym!("hdDisable"),
                start_scheduler: sym!("hdStartScheduler"),
                stop_scheduler: sym!("hdStopScheduler"),
                schedule_asynchronous: sym!("hdScheduleAsynchronous"),
                unschedule: sym!("hdUnschedule"),
                begin_frame: sym!("hdBeginFrame"),
                end_frame: sym!("hdEndFrame"),
                get_doublev: sym!("hdGetDoublev"),
                set_doublev: sym!("hdSetDoublev"),
                get_error: sym!("hdGetError"),
                get_error_string: sym!("hdGetErrorString"),
                path: path.to_path_buf(),
                _lib: lib,
            })
        }
    }

    /// The library's description of `code`, or its name.
    #[allow(unsafe_code)]
    pub fn describe(&self, code: HdEnum) -> String {
        // SAFETY: hdGetErrorString returns a static NUL-terminated string or NULL.
        let text = unsafe {
            let p = (self.get_error_string)(code);
            (!p.is_null()).then(|| CStr::from_ptr(p).to_string_lossy().into_owned())
        };
        match text {
            Some(t) if !t.is_empty() => format!("{} (0x{code:04x}): {t}", error_name(code)),
            _ => format!("{} (0x{code:04x})", error_name(code)),
        }
    }
}
