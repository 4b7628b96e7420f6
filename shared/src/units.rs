//! SI units used everywhere in the runtime: radians, rad/s, newton-metres, metres, newtons and
//! nanoseconds of a monotonic clock. Conversions to the units of the paper's tables (mN·m,
//! 10^-3 kg·m²) and of the Touch's HD API (mN·m) live here so they are written once.

/// One value per joint of a 3-DOF Touch arm: index 0 is the base yaw, 1 the shoulder, 2 the
/// elbow (measured absolutely, as the HD API reports it: link 3's angle from the vertical).
pub type Joint3 = [f64; 3];

/// Nanoseconds of a monotonic clock (virtual or real).
pub type Nanos = u64;

/// Nanoseconds in one second.
pub const NANOS_PER_SECOND: u64 = 1_000_000_000;

/// Newton-metres from milli-newton-metres (the paper's torque unit and the HD API's).
pub fn nm_from_mnm(mnm: f64) -> f64 {
    mnm * 1e-3
}

/// Milli-newton-metres from newton-metres.
pub fn mnm_from_nm(nm: f64) -> f64 {
    nm * 1e3
}

/// Seconds to nanoseconds, rounded to the nearest nanosecond. Negative inputs give 0.
pub fn nanos_from_seconds(seconds: f64) -> Nanos {
    if seconds <= 0.0 {
        0
    } else {
        (seconds * NANOS_PER_SECOND as f64).round() as Nanos
    }
}

/// Nanoseconds to seconds.
pub fn seconds_from_nanos(nanos: Nanos) -> f64 {
    nanos as f64 / NANOS_PER_SECOND as f64
}

/// True when every element of a joint vector is a finite number.
pub fn all_finite(values: &[f64]) -> bool {
    values.iter().all(|v| v.is_finite())
}

/// Clamps each joint value into `[-limit, limit]`. A non-finite value becomes 0, so whatever
/// comes out of this function can be sent to a motor.
pub fn saturate(values: Joint3, limit: Joint3) -> Joint3 {
    let mut out = [0.0; 3];
    for i in 0..3 {
        out[i] = if values[i].is_finite() {
            values[i].clamp(-limit[i], limit[i])
        } else {
            0.0
        };
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn conversions_round_trip() {
        assert!((nm_from_mnm(350.0) - 0.35).abs() < 1e-15);
        assert_eq!(mnm_from_nm(0.2), 200.0);
        assert_eq!(nanos_from_seconds(0.001), 1_000_000);
        assert_eq!(nanos_from_seconds(-1.0), 0);
        assert_eq!(seconds_from_nanos(2_500_000_000), 2.5);
    }

    #[test]
    fn saturate_clamps_and_removes_nan() {
        let out = saturate([1.0, f64::NAN, -0.5], [0.2, 0.35, 0.2]);
        assert_eq!(out, [0.2, 0.0, -0.2]);
        let out = saturate([f64::INFINITY, f64::NEG_INFINITY, 0.1], [0.2, 0.35, 0.2]);
        assert_eq!(out, [0.0, 0.0, 0.1]);
    }
}
