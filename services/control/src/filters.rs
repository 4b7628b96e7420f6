//! Discrete filters of the controller, backward Euler at period T: the pseudo-derivative
//! `g s / (s + g)` and the first-order low-pass `g / (s + g)` used inside both observers.

/// Velocity from angle samples: `g s / (s + g)`, i.e. `v_k = (v_{k-1} + g (θ_k - θ_{k-1})) / (1 + g T)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PseudoDerivative {
    cutoff: f64,
    period: f64,
    previous: Option<f64>,
    velocity: f64,
}

impl PseudoDerivative {
    /// A differentiator with cut-off `cutoff` (rad/s) at period `period` (s).
    pub fn new(cutoff: f64, period: f64) -> Self {
        Self {
            cutoff,
            period,
            previous: None,
            velocity: 0.0,
        }
    }

    /// Feeds one angle sample and returns the velocity estimate. The first sample gives 0.
    pub fn step(&mut self, angle: f64) -> f64 {
        if let Some(previous) = self.previous {
            self.velocity = (self.velocity + self.cutoff * (angle - previous))
                / (1.0 + self.cutoff * self.period);
        }
        self.previous = Some(angle);
        self.velocity
    }

    /// Forgets the history: the next sample starts again from rest.
    pub fn reset(&mut self) {
        self.previous = None;
        self.velocity = 0.0;
    }
}

/// First-order low-pass `g / (s + g)`: `y_k = (y_{k-1} + g T u_k) / (1 + g T)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LowPass {
    alpha: f64,
    output: f64,
}

impl LowPass {
    /// A low-pass with cut-off `cutoff` (rad/s) at period `period` (s), starting at 0.
    pub fn new(cutoff: f64, period: f64) -> Self {
        Self {
            alpha: cutoff * period,
            output: 0.0,
        }
    }

    /// Feeds one input sample and returns the output.
    pub fn step(&mut self, input: f64) -> f64 {
        self.output = (self.output + self.alpha * input) / (1.0 + self.alpha);
        self.output
    }

    /// Sets the output (and so the filter's state) to `value`.
    pub fn reset_to(&mut self, value: f64) {
        self.output = value;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pseudo_derivative_of_a_ramp_converges_to_its_slope() {
        let mut d = PseudoDerivative::new(40.0, 0.001);
        let mut v = 0.0;
        for k in 0..1000 {
            v = d.step(0.3 * k as f64 * 0.001);
        }
        assert!((v - 0.3).abs() < 1e-6, "{v}");
    }

    #[test]
    fn pseudo_derivative_lags_by_its_cutoff() {
        // After one time constant 1/g of a ramp, the estimate has reached 1 - 1/e of the slope.
        let mut d = PseudoDerivative::new(40.0, 0.001);
        let mut v = 0.0;
        for k in 0..=25 {
            v = d.step(k as f64 * 0.001);
        }
        assert!((v - (1.0 - (-1.0f64).exp())).abs() < 0.02, "{v}");
    }

    #[test]
    fn low_pass_has_unit_dc_gain() {
        let mut f = LowPass::new(40.0, 0.001);
        let mut y = 0.0;
        for _ in 0..2000 {
            y = f.step(2.5);
        }
        assert!((y - 2.5).abs() < 1e-9);
    }
}
