//! Linear layers, ReLU and multi-layer perceptrons.

use super::{ensure_len, matmul, Real, Trans};

/// `y = x W^T + b`, with `W` (out x in) and `b` (out) at offsets `w` and `b` of the parameter
/// vector (PyTorch's `nn.Linear` layout).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Linear {
    pub inp: usize,
    pub out: usize,
    /// Offset of the weight (out x in, row-major).
    pub w: usize,
    /// Offset of the bias (out).
    pub b: usize,
}

impl Linear {
    fn weight<'a, T>(&self, p: &'a [T]) -> &'a [T] {
        &p[self.w..self.w + self.out * self.inp]
    }

    /// `y (rows x out) = x (rows x in) W^T + b`.
    pub fn forward<T: Real>(&self, p: &[T], x: &[T], rows: usize, y: &mut [T]) {
        self.forward_act(p, x, rows, y, false);
    }

    /// `y = relu(x W^T + b)`.
    pub fn forward_relu<T: Real>(&self, p: &[T], x: &[T], rows: usize, y: &mut [T]) {
        self.forward_act(p, x, rows, y, true);
    }

    fn forward_act<T: Real>(&self, p: &[T], x: &[T], rows: usize, y: &mut [T], relu: bool) {
        // y = x W^T; W stored out x in is W^T stored transposed.
        matmul(
            y,
            false,
            x,
            Trans::N,
            self.weight(p),
            Trans::T,
            rows,
            self.out,
            self.inp,
        );
        // Then the bias, and the ReLU, in one pass over y.
        let bias = &p[self.b..self.b + self.out];
        for row in y[..rows * self.out].chunks_exact_mut(self.out) {
            for (v, &b) in row.iter_mut().zip(bias) {
                let z = *v + b;
                // A select rather than a branch, so that the loop vectorises.
                *v = if relu && z <= T::ZERO { T::ZERO } else { z };
            }
        }
    }

    /// Backward of [`Linear::forward`] given `dy` (rows x out): with `grad`, adds
    /// `dW += dy^T x` and `db += sum_rows dy` at the layer's offsets; with `dx`, writes (or with
    /// `accumulate_dx` adds) `dx (rows x in) = dy W`.
    #[allow(clippy::too_many_arguments)]
    pub fn backward<T: Real>(
        &self,
        p: &[T],
        grad: Option<&mut [T]>,
        x: &[T],
        dy: &[T],
        rows: usize,
        dx: Option<&mut [T]>,
        accumulate_dx: bool,
    ) {
        if let Some(g) = grad {
            let (gw, gb) = (self.w, self.b);
            matmul(
                &mut g[gw..gw + self.out * self.inp],
                true,
                dy,
                Trans::T,
                x,
                Trans::N,
                self.out,
                self.inp,
                rows,
            );
            let db = &mut g[gb..gb + self.out];
            for row in dy[..rows * self.out].chunks_exact(self.out) {
                for (d, &v) in db.iter_mut().zip(row) {
                    *d += v;
                }
            }
        }
        if let Some(dx) = dx {
            matmul(
                dx,
                accumulate_dx,
                dy,
                Trans::N,
                self.weight(p),
                Trans::N,
                rows,
                self.inp,
                self.out,
            );
        }
    }
}

/// `x = max(x, 0)` in place.
pub fn relu_inplace<T: Real>(x: &mut [T]) {
    // A select rather than a branch, so that the loop vectorises.
    for v in x {
        *v = if *v > T::ZERO { *v } else { T::ZERO };
    }
}

/// ReLU backward from its *output* `y`: `dy` is zeroed where `y <= 0` (equivalently where the
/// input was <= 0, as in PyTorch, whose ReLU gradient at 0 is 0).
pub fn relu_backward<T: Real>(y: &[T], dy: &mut [T]) {
    for (d, &v) in dy.iter_mut().zip(y) {
        *d = if v > T::ZERO { *d } else { T::ZERO };
    }
}

/// Linear layers with a ReLU after every layer but the last, and after the last too when
/// `relu_last` (the peer's edge and node MLPs `Linear-ReLU-Linear-ReLU`).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Mlp {
    pub layers: Vec<Linear>,
    pub relu_last: bool,
}

/// Activations and gradients of one [`Mlp`] application.
#[derive(Clone, Debug, Default)]
pub struct MlpTape<T> {
    /// Output of each layer (after its ReLU where there is one).
    pub acts: Vec<Vec<T>>,
    /// Gradient with respect to each layer's output (scratch for the backward pass).
    pub grads: Vec<Vec<T>>,
}

impl Mlp {
    pub fn inp(&self) -> usize {
        self.layers[0].inp
    }

    pub fn out(&self) -> usize {
        self.layers[self.layers.len() - 1].out
    }

    fn has_relu(&self, i: usize) -> bool {
        i + 1 < self.layers.len() || self.relu_last
    }

    /// Forward over `rows` rows of `x` (rows x in); returns the output (rows x out), kept in
    /// the tape for the backward pass.
    pub fn forward<'t, T: Real>(
        &self,
        p: &[T],
        x: &[T],
        rows: usize,
        tape: &'t mut MlpTape<T>,
    ) -> &'t [T] {
        let n = self.layers.len();
        tape.acts.resize_with(n, Vec::new);
        tape.grads.resize_with(n, Vec::new);
        for (i, layer) in self.layers.iter().enumerate() {
            ensure_len(&mut tape.acts[i], rows * layer.out);
            ensure_len(&mut tape.grads[i], rows * layer.out);
            let (before, after) = tape.acts.split_at_mut(i);
            let input: &[T] = if i == 0 { x } else { &before[i - 1] };
            let y = &mut after[0][..rows * layer.out];
            if self.has_relu(i) {
                layer.forward_relu(p, input, rows, y);
            } else {
                layer.forward(p, input, rows, y);
            }
        }
        &tape.acts[n - 1][..rows * self.out()]
    }

    /// Backward given `d_out` (rows x out) and the same `x` as the forward pass: adds the
    /// parameter gradients to `grad` (when given) and writes, or adds, `dx` (when given).
    #[allow(clippy::too_many_arguments)]
    pub fn backward<T: Real>(
        &self,
        p: &[T],
        mut grad: Option<&mut [T]>,
        x: &[T],
        rows: usize,
        tape: &mut MlpTape<T>,
        d_out: &[T],
        dx: Option<&mut [T]>,
        accumulate_dx: bool,
    ) {
        let n = self.layers.len();
        tape.grads[n - 1][..rows * self.out()].copy_from_slice(&d_out[..rows * self.out()]);
        let mut dx = dx;
        for i in (0..n).rev() {
            let layer = &self.layers[i];
            let m = rows * layer.out;
            let (gbefore, gafter) = tape.grads.split_at_mut(i);
            let dy = &mut gafter[0][..m];
            if self.has_relu(i) {
                relu_backward(&tape.acts[i][..m], dy);
            }
            let input: &[T] = if i == 0 { x } else { &tape.acts[i - 1] };
            if i == 0 {
                layer.backward(
                    p,
                    grad.as_deref_mut(),
                    input,
                    dy,
                    rows,
                    dx.take(),
                    accumulate_dx,
                );
            } else {
                let dprev = &mut gbefore[i - 1][..rows * layer.inp];
                layer.backward(p, grad.as_deref_mut(), input, dy, rows, Some(dprev), false);
            }
        }
    }
}
