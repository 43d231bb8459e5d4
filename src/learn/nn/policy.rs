//! The tanh-squashed Gaussian policy head and the mean-squared error.

use super::{ensure_len, Real};

/// Log-std clamp of the policy head (docs/learning.md#policy-head).
pub const LOG_STD_MIN: f64 = -20.0;
pub const LOG_STD_MAX: f64 = 2.0;
/// Inside the log of the tanh correction: `log(1 - tanh(x)^2 + EPS)`.
pub const TANH_EPS: f64 = 1e-6;

/// What [`tanh_gaussian_sample`] keeps for its backward pass, and its outputs.
#[derive(Clone, Debug, Default)]
pub struct SampleTape<T> {
    /// a = tanh(x), rows x dim.
    pub action: Vec<T>,
    /// sum over the action dimensions of log N(x; mean, std) - log(1 - a^2 + 1e-6), rows.
    pub logp: Vec<T>,
    std: Vec<T>,
    eps: Vec<T>,
    /// Whether the raw log-std was inside the clamp range (the clamp passes gradient there).
    in_range: Vec<bool>,
}

/// Reparameterised sample of the tanh-Gaussian policy with external standard-normal noise
/// `eps` (rows x dim): `log_std = clamp(log_std_raw, -20, 2)`, `x = mean + eps * exp(log_std)`,
/// `a = tanh(x)`, `logp = sum_d [log N(x; mean, std) - log(1 - a^2 + 1e-6)]`.
pub fn tanh_gaussian_sample<T: Real>(
    mean: &[T],
    log_std_raw: &[T],
    eps: &[T],
    rows: usize,
    dim: usize,
    tape: &mut SampleTape<T>,
) {
    let n = rows * dim;
    ensure_len(&mut tape.action, n);
    ensure_len(&mut tape.logp, rows);
    ensure_len(&mut tape.std, n);
    ensure_len(&mut tape.eps, n);
    tape.in_range.resize(n.max(tape.in_range.len()), false);
    let (lo, hi) = (T::from_f64(LOG_STD_MIN), T::from_f64(LOG_STD_MAX));
    let half_ln_2pi = T::from_f64(0.5 * (2.0 * std::f64::consts::PI).ln());
    let half = T::from_f64(0.5);
    let tanh_eps = T::from_f64(TANH_EPS);
    for r in 0..rows {
        let mut logp = T::ZERO;
        for d in 0..dim {
            let i = r * dim + d;
            let raw = log_std_raw[i];
            // PyTorch's clamp passes the gradient where min <= raw <= max (inclusive).
            tape.in_range[i] = raw >= lo && raw <= hi;
            let log_std = if raw < lo {
                lo
            } else if raw > hi {
                hi
            } else {
                raw
            };
            let std = log_std.exp();
            let x = mean[i] + eps[i] * std;
            let a = x.tanh();
            // log N(x; mean, std) = -((x - mean) / std)^2 / 2 - log std - log sqrt(2 pi), and
            // (x - mean) / std = eps.
            let normal = -half * eps[i] * eps[i] - log_std - half_ln_2pi;
            logp += normal - (T::ONE - a * a + tanh_eps).ln();
            tape.action[i] = a;
            tape.std[i] = std;
            tape.eps[i] = eps[i];
        }
        tape.logp[r] = logp;
    }
}

#[allow(clippy::needless_range_loop)]
/// Backward of [`tanh_gaussian_sample`] given `d_action` (rows x dim) and `d_logp` (rows):
/// writes `d_mean` and `d_log_std_raw` (rows x dim).
pub fn tanh_gaussian_backward<T: Real>(
    tape: &SampleTape<T>,
    d_action: &[T],
    d_logp: &[T],
    rows: usize,
    dim: usize,
    d_mean: &mut [T],
    d_log_std_raw: &mut [T],
) {
    let two = T::from_f64(2.0);
    let tanh_eps = T::from_f64(TANH_EPS);
    for r in 0..rows {
        for d in 0..dim {
            let i = r * dim + d;
            let a = tape.action[i];
            let one_minus_a2 = T::ONE - a * a; // tanh'(x), as PyTorch computes it
                                               // d/dx of -log(1 - tanh(x)^2 + 1e-6) = 2 a (1 - a^2) / (1 - a^2 + 1e-6).
            let dcorr = two * a * one_minus_a2 / (one_minus_a2 + tanh_eps);
            let dx = d_action[i] * one_minus_a2 + d_logp[r] * dcorr;
            // The Gaussian term's total derivative (through x and directly) is 0 with respect
            // to the mean and -1 with respect to log std; x = mean + eps exp(log std).
            d_mean[i] = dx;
            d_log_std_raw[i] = if tape.in_range[i] {
                dx * tape.eps[i] * tape.std[i] - d_logp[r]
            } else {
                T::ZERO
            };
        }
    }
}

/// `mean((x - y)^2)` over `x.len()` values (PyTorch's `F.mse_loss`).
pub fn mse<T: Real>(x: &[T], y: &[T]) -> T {
    let mut s = 0.0f64;
    for (&a, &b) in x.iter().zip(y) {
        let d = (a - b).to_f64();
        s += d * d;
    }
    T::from_f64(s / x.len() as f64)
}

/// Gradient of [`mse`] with respect to `x`: `2 (x - y) / n`, written to `dx`.
pub fn mse_backward<T: Real>(x: &[T], y: &[T], dx: &mut [T]) {
    let k = T::from_f64(2.0 / x.len() as f64);
    for ((d, &a), &b) in dx.iter_mut().zip(x).zip(y) {
        *d = k * (a - b);
    }
}
