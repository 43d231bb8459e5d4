//! Adam (PyTorch semantics) and the Polyak average of target networks.

use super::Real;

/// Adam's settings; the defaults are PyTorch's with the reference's learning rate.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AdamConfig {
    pub lr: f64,
    pub beta1: f64,
    pub beta2: f64,
    pub eps: f64,
}

impl Default for AdamConfig {
    fn default() -> Self {
        AdamConfig {
            lr: 1e-3,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
        }
    }
}

/// Adam over one flat parameter vector; no weight decay, no amsgrad.
#[derive(Clone, Debug)]
pub struct Adam<T> {
    pub config: AdamConfig,
    /// Steps taken so far.
    pub t: u64,
    m: Vec<T>,
    v: Vec<T>,
}

impl<T: Real> Adam<T> {
    pub fn new(len: usize, config: AdamConfig) -> Adam<T> {
        Adam {
            config,
            t: 0,
            m: vec![T::ZERO; len],
            v: vec![T::ZERO; len],
        }
    }

    /// First and second moments (checkpoints).
    pub fn moments(&self) -> (&[T], &[T]) {
        (&self.m, &self.v)
    }

    /// Restores the step count and both moments (checkpoints); panics on a length mismatch.
    pub fn set_moments(&mut self, t: u64, m: &[T], v: &[T]) {
        assert_eq!(m.len(), self.m.len(), "adam m");
        assert_eq!(v.len(), self.v.len(), "adam v");
        self.t = t;
        self.m.copy_from_slice(m);
        self.v.copy_from_slice(v);
    }

    /// One step, as `torch.optim.Adam` (single-tensor path):
    /// `m = lerp(m, g, 1 - b1)`, `v = b2 v + (1 - b2) g^2`,
    /// `p -= lr / (1 - b1^t) * m / (sqrt(v) / sqrt(1 - b2^t) + eps)`.
    pub fn step(&mut self, params: &mut [T], grads: &[T]) {
        assert_eq!(params.len(), self.m.len());
        assert_eq!(grads.len(), self.m.len());
        let step = self.advance();
        step.apply(params, grads, &mut self.m, &mut self.v);
    }

    /// The first half of [`Adam::step`]: counts the step and returns its coefficients, for
    /// [`AdamStep::apply`] on every part of the parameters (in parallel, on disjoint parts,
    /// with [`Adam::moments_mut`]); each value is updated exactly as `step` updates it.
    pub fn advance(&mut self) -> AdamStep<T> {
        self.t += 1;
        let c = self.config;
        let t = self.t as i32;
        // Bias corrections in double precision, as PyTorch computes them in Python floats.
        let bc1 = 1.0 - c.beta1.powi(t);
        let bc2_sqrt = (1.0 - c.beta2.powi(t)).sqrt();
        AdamStep {
            step_size: T::from_f64(c.lr / bc1),
            inv_bc2_sqrt: T::from_f64(1.0 / bc2_sqrt),
            w1: T::from_f64(1.0 - c.beta1),
            b2: T::from_f64(c.beta2),
            w2: T::from_f64(1.0 - c.beta2),
            eps: T::from_f64(c.eps),
        }
    }

    /// Both moments, to split with the parameters for [`AdamStep::apply`].
    pub fn moments_mut(&mut self) -> (&mut [T], &mut [T]) {
        (&mut self.m, &mut self.v)
    }
}

/// The coefficients of one Adam step ([`Adam::advance`]).
#[derive(Clone, Copy, Debug)]
pub struct AdamStep<T> {
    step_size: T,
    inv_bc2_sqrt: T,
    w1: T,
    b2: T,
    w2: T,
    eps: T,
}

impl<T: Real> AdamStep<T> {
    /// The step on `params` with their `grads` and moments `m`, `v` (all of one length): any
    /// part of the vectors, the same values as the whole.
    pub fn apply(&self, params: &mut [T], grads: &[T], m: &mut [T], v: &mut [T]) {
        let n = params.len();
        assert!(
            grads.len() == n && m.len() == n && v.len() == n,
            "adam part"
        );
        let AdamStep {
            step_size,
            inv_bc2_sqrt,
            w1,
            b2,
            w2,
            eps,
        } = *self;
        for i in 0..n {
            let g = grads[i];
            let mi = m[i];
            m[i] = mi + w1 * (g - mi);
            v[i] = v[i] * b2 + w2 * g * g;
            // eps is added *after* the bias correction of sqrt(v) (PyTorch's order).
            let denom = v[i].sqrt() * inv_bc2_sqrt + eps;
            params[i] -= step_size * m[i] / denom;
        }
    }
}

/// `target = polyak * target + (1 - polyak) * online` (the reference's polyak is 0.95).
pub fn polyak<T: Real>(target: &mut [T], online: &[T], polyak: f64) {
    let (a, b) = (T::from_f64(polyak), T::from_f64(1.0 - polyak));
    for (t, &p) in target.iter_mut().zip(online) {
        *t = b * p + a * *t;
    }
}
