//! One-head self-attention over sets, followed by a sum over the set; and plain sum pooling.
//!
//! The peer applies `SelfAttention` (q, k, v, out = Linear(h, h);
//! `out(softmax(q k^T / sqrt(h)) v)`) to every set and then sums over the set. The sum commutes
//! with the output Linear, so [`AttentionPool`] sums first and applies `out` once per set:
//!
//! ```text
//! sum_l out(O_l) = (sum_l O_l) W_out^T + L b_out,   sum_l O_l = sum_m (sum_l A_lm) v_m
//! ```
//!
//! which is the same function (up to rounding) for L times fewer output products.

use super::{ensure_len, Linear, Real};

/// Self-attention over `sets` sets of `len` elements of width `h`, summed over each set.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct AttentionPool {
    pub q: Linear,
    pub k: Linear,
    pub v: Linear,
    /// The output Linear (the peer's `dense`).
    pub out: Linear,
    pub h: usize,
}

/// Intermediates of one [`AttentionPool`] application.
#[derive(Clone, Debug, Default)]
pub struct AttentionTape<T> {
    q: Vec<T>,
    k: Vec<T>,
    v: Vec<T>,
    /// Softmax weights, (sets * len) x len: row l of set s holds A_s[l, :].
    att: Vec<T>,
    /// Column sums of each set's A: (sets x len).
    colsum: Vec<T>,
    /// sum_l O_l per set (sets x h): the input of the output Linear.
    pooled: Vec<T>,
    // Backward scratch.
    d_pooled: Vec<T>,
    dq: Vec<T>,
    dk: Vec<T>,
    dv: Vec<T>,
    g: Vec<T>,
}

/// `sum_i a_i b_i`, eight partial sums so that the compiler vectorises it.
#[inline(always)]
fn dot<T: Real>(a: &[T], b: &[T]) -> T {
    let mut acc = [T::ZERO; 8];
    let (ac, ar) = a.split_at(a.len() / 8 * 8);
    let (bc, br) = b.split_at(ac.len());
    for (x, y) in ac.chunks_exact(8).zip(bc.chunks_exact(8)) {
        for j in 0..8 {
            acc[j] += x[j] * y[j];
        }
    }
    let mut s = T::ZERO;
    for (x, y) in ar.iter().zip(br) {
        s += *x * *y;
    }
    ((acc[0] + acc[4]) + (acc[1] + acc[5])) + ((acc[2] + acc[6]) + (acc[3] + acc[7])) + s
}

/// `y += a x`.
#[inline(always)]
fn axpy<T: Real>(y: &mut [T], a: T, x: &[T]) {
    for (yi, &xi) in y.iter_mut().zip(x) {
        *yi += a * xi;
    }
}

/// Per set: softmax weights `att`, their column sums and `pooled` = sum_l O_l, from q, k, v.
fn attend_sets<T: Real>(tape: &mut AttentionTape<T>, h: usize, len: usize, sets: usize) {
    let scale = T::from_f64(1.0 / (h as f64).sqrt());
    for s in 0..sets {
        let q = &tape.q[s * len * h..(s + 1) * len * h];
        let k = &tape.k[s * len * h..(s + 1) * len * h];
        let v = &tape.v[s * len * h..(s + 1) * len * h];
        let att = &mut tape.att[s * len * len..(s + 1) * len * len];
        let colsum = &mut tape.colsum[s * len..(s + 1) * len];
        colsum.fill(T::ZERO);
        for l in 0..len {
            // Row l of softmax(q k^T * scale), max-subtracted for stability.
            let row = &mut att[l * len..(l + 1) * len];
            for m in 0..len {
                row[m] = dot(&q[l * h..(l + 1) * h], &k[m * h..(m + 1) * h]) * scale;
            }
            let mx = row.iter().fold(row[0], |a, &b| if b > a { b } else { a });
            let mut z = T::ZERO;
            for r in row.iter_mut() {
                *r = (*r - mx).exp();
                z += *r;
            }
            for (r, c) in row.iter_mut().zip(colsum.iter_mut()) {
                *r = *r / z;
                *c += *r;
            }
        }
        // pooled = sum_l sum_m A_lm v_m = sum_m colsum_m v_m.
        let pooled = &mut tape.pooled[s * h..(s + 1) * h];
        pooled.fill(T::ZERO);
        for m in 0..len {
            axpy(pooled, colsum[m], &v[m * h..(m + 1) * h]);
        }
    }
}

/// Per set: dq, dk, dv from d_pooled (the backward of [`attend_sets`]).
fn attend_sets_backward<T: Real>(tape: &mut AttentionTape<T>, h: usize, len: usize, sets: usize) {
    let scale = T::from_f64(1.0 / (h as f64).sqrt());
    for s in 0..sets {
        let blk = s * len * h..(s + 1) * len * h;
        let (q, k, v) = (
            &tape.q[blk.clone()],
            &tape.k[blk.clone()],
            &tape.v[blk.clone()],
        );
        let (dq, dk, dv) = (
            &mut tape.dq[blk.clone()],
            &mut tape.dk[blk.clone()],
            &mut tape.dv[blk],
        );
        let att = &tape.att[s * len * len..(s + 1) * len * len];
        let colsum = &tape.colsum[s * len..(s + 1) * len];
        let dp = &tape.d_pooled[s * h..(s + 1) * h];
        // Every O_l receives the same gradient dp, so
        //   dV_m = (sum_l A_lm) dp   and   dA_lm = dp . v_m =: g_m (the same for every l).
        let g = &mut tape.g[..len];
        for m in 0..len {
            let vm = &v[m * h..(m + 1) * h];
            g[m] = dot(dp, vm);
            let dvm = &mut dv[m * h..(m + 1) * h];
            for (d, &pp) in dvm.iter_mut().zip(dp) {
                *d = colsum[m] * pp;
            }
        }
        dq.fill(T::ZERO);
        dk.fill(T::ZERO);
        for l in 0..len {
            let row = &att[l * len..(l + 1) * len];
            // Softmax backward: dS_lm = A_lm (g_m - sum_m' A_lm' g_m').
            let mean_g = dot(row, g);
            let ql = &q[l * h..(l + 1) * h];
            for m in 0..len {
                let ds = row[m] * (g[m] - mean_g) * scale;
                // S_lm = scale q_l . k_m.
                axpy(&mut dq[l * h..(l + 1) * h], ds, &k[m * h..(m + 1) * h]);
                axpy(&mut dk[m * h..(m + 1) * h], ds, ql);
            }
        }
    }
}

impl AttentionPool {
    /// `x`: (sets * len) x h, set s in rows s*len .. s*len + len. Returns (sets x h) in `y`.
    pub fn forward<T: Real>(
        &self,
        p: &[T],
        x: &[T],
        sets: usize,
        len: usize,
        tape: &mut AttentionTape<T>,
        y: &mut [T],
    ) {
        let (h, rows) = (self.h, sets * len);
        for buf in [&mut tape.q, &mut tape.k, &mut tape.v] {
            ensure_len(buf, rows * h);
        }
        ensure_len(&mut tape.att, rows * len);
        ensure_len(&mut tape.colsum, sets * len);
        ensure_len(&mut tape.pooled, sets * h);
        self.q.forward(p, x, rows, &mut tape.q);
        self.k.forward(p, x, rows, &mut tape.k);
        self.v.forward(p, x, rows, &mut tape.v);
        attend_sets(tape, h, len, sets);
        // y = pooled W_out^T + len * b_out: the sum over the set counts the bias len times.
        self.out.forward(p, &tape.pooled, sets, y);
        let bias = &p[self.out.b..self.out.b + h];
        let extra = T::from_f64(len as f64 - 1.0);
        for row in y[..sets * h].chunks_exact_mut(h) {
            axpy(row, extra, bias);
        }
    }

    /// Backward given `dy` (sets x h) and the forward's `x`: adds parameter gradients to `grad`
    /// (when given) and writes `dx` ((sets * len) x h, when given; overwritten, or added to
    /// with `accumulate_dx`).
    #[allow(clippy::too_many_arguments)]
    pub fn backward<T: Real>(
        &self,
        p: &[T],
        mut grad: Option<&mut [T]>,
        x: &[T],
        sets: usize,
        len: usize,
        tape: &mut AttentionTape<T>,
        dy: &[T],
        dx: Option<&mut [T]>,
        accumulate_dx: bool,
    ) {
        let (h, rows) = (self.h, sets * len);
        for buf in [&mut tape.dq, &mut tape.dk, &mut tape.dv] {
            ensure_len(buf, rows * h);
        }
        ensure_len(&mut tape.d_pooled, sets * h);
        ensure_len(&mut tape.g, len);
        // Output Linear; its bias was counted len times.
        self.out.backward(
            p,
            grad.as_deref_mut(),
            &tape.pooled,
            dy,
            sets,
            Some(&mut tape.d_pooled),
            false,
        );
        if let Some(g) = grad.as_deref_mut() {
            let extra = T::from_f64(len as f64 - 1.0);
            let db = &mut g[self.out.b..self.out.b + h];
            for row in dy[..sets * h].chunks_exact(h) {
                axpy(db, extra, row);
            }
        }
        attend_sets_backward(tape, h, len, sets);
        // q, k and v all read x: their input gradients add up.
        let mut dx = dx;
        self.q.backward(
            p,
            grad.as_deref_mut(),
            x,
            &tape.dq,
            rows,
            dx.as_deref_mut(),
            accumulate_dx,
        );
        self.k.backward(
            p,
            grad.as_deref_mut(),
            x,
            &tape.dk,
            rows,
            dx.as_deref_mut(),
            true,
        );
        self.v.backward(p, grad, x, &tape.dv, rows, dx, true);
    }
}

/// Sum pooling (the attention ablation): `y[s] = sum_l x[s * len + l]`, rows of width `h`.
pub fn sum_pool<T: Real>(x: &[T], sets: usize, len: usize, h: usize, y: &mut [T]) {
    for s in 0..sets {
        let out = &mut y[s * h..(s + 1) * h];
        out.fill(T::ZERO);
        for l in 0..len {
            axpy(out, T::ONE, &x[(s * len + l) * h..(s * len + l + 1) * h]);
        }
    }
}

/// Backward of [`sum_pool`]: every element of a set receives the set's gradient.
pub fn sum_pool_backward<T: Real>(dy: &[T], sets: usize, len: usize, h: usize, dx: &mut [T]) {
    for s in 0..sets {
        for l in 0..len {
            dx[(s * len + l) * h..(s * len + l + 1) * h].copy_from_slice(&dy[s * h..(s + 1) * h]);
        }
    }
}
