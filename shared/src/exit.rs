//! The exit codes of `bilateral` and of every service binary, one set for all, and the class of
//! failure each stands for, so that scripts and supervisors can tell a refused argument from a
//! run that did not succeed and from a resource that could not be had.

use std::process::ExitCode;

/// Exit code: success, or a clean shutdown.
pub const EXIT_OK: u8 = 0;
/// Exit code: it ran but did not succeed (nothing drawn, frames lost, no service answered, a
/// model refused, a service failed while running).
pub const EXIT_FAILURE: u8 = 1;
/// Exit code: bad arguments or configuration; the message names the argument or key.
pub const EXIT_CONFIG: u8 = 2;
/// Exit code: a resource could not be set up or written (shared memory, device, file).
pub const EXIT_RESOURCE: u8 = 3;

/// What kind of failure an error is, which decides the exit code.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ExitClass {
    /// It ran but did not succeed ([`EXIT_FAILURE`]).
    Failed,
    /// Bad arguments or configuration ([`EXIT_CONFIG`]).
    BadInput,
    /// A resource could not be set up or written ([`EXIT_RESOURCE`]).
    Resource,
}

impl ExitClass {
    /// The exit code of this class.
    pub fn code(self) -> u8 {
        match self {
            ExitClass::Failed => EXIT_FAILURE,
            ExitClass::BadInput => EXIT_CONFIG,
            ExitClass::Resource => EXIT_RESOURCE,
        }
    }

    /// The process exit code of this class.
    pub fn exit_code(self) -> ExitCode {
        ExitCode::from(self.code())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn classes_have_distinct_documented_codes() {
        assert_eq!(ExitClass::Failed.code(), 1);
        assert_eq!(ExitClass::BadInput.code(), 2);
        assert_eq!(ExitClass::Resource.code(), 3);
        assert_eq!(EXIT_OK, 0);
    }
}
