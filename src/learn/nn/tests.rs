//! Finite-difference checks of every backward pass, in f64 on tiny inputs.
#![allow(clippy::needless_range_loop)]

use super::*;
use crate::sim::rng::Rng;

fn randn(rng: &mut Rng, n: usize, scale: f64) -> Vec<f64> {
    (0..n).map(|_| rng.normal_f32() as f64 * scale).collect()
}

fn dotf(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// Central differences of `f` at `x`, compared with `analytic`: max |fd - an| / (1 + |fd|).
fn fd_error(mut f: impl FnMut(&[f64]) -> f64, x: &[f64], analytic: &[f64]) -> f64 {
    assert_eq!(x.len(), analytic.len());
    let h = 1e-6;
    let mut xp = x.to_vec();
    let mut worst = 0.0f64;
    for i in 0..x.len() {
        xp[i] = x[i] + h;
        let fp = f(&xp);
        xp[i] = x[i] - h;
        let fm = f(&xp);
        xp[i] = x[i];
        let fd = (fp - fm) / (2.0 * h);
        let err = (fd - analytic[i]).abs() / (1.0 + fd.abs());
        if err >= FD_TOL {
            eprintln!(
                "fd check: element {i}: finite difference {fd}, analytic {}",
                analytic[i]
            );
        }
        worst = worst.max(err);
    }
    worst
}

const FD_TOL: f64 = 1e-6;

#[test]
fn matmul_matches_naive_for_every_transpose() {
    let mut rng = Rng::new(1);
    let (m, n, k) = (5, 7, 3);
    let a = randn(&mut rng, m * k, 1.0);
    let b = randn(&mut rng, k * n, 1.0);
    // Logical a (m x k) and b (k x n); their transposed storage.
    let at: Vec<f64> = (0..k * m).map(|idx| a[(idx % m) * k + idx / m]).collect();
    let bt: Vec<f64> = (0..n * k).map(|idx| b[(idx % k) * n + idx / k]).collect();
    let mut want = vec![0.0; m * n];
    for i in 0..m {
        for j in 0..n {
            want[i * n + j] = (0..k).map(|l| a[i * k + l] * b[l * n + j]).sum();
        }
    }
    for (ta, aa) in [(Trans::N, &a), (Trans::T, &at)] {
        for (tb, bb) in [(Trans::N, &b), (Trans::T, &bt)] {
            let mut c = vec![1.0; m * n];
            matmul(&mut c, false, aa, ta, bb, tb, m, n, k);
            for (x, y) in c.iter().zip(&want) {
                assert!((x - y).abs() < 1e-12, "{ta:?} {tb:?}");
            }
            matmul(&mut c, true, aa, ta, bb, tb, m, n, k);
            for (x, y) in c.iter().zip(&want) {
                assert!((x - 2.0 * y).abs() < 1e-12, "accumulate {ta:?} {tb:?}");
            }
        }
    }
    let kernel = matmul_kernel();
    assert!(["avx512f", "fma", "neon", "scalar"].contains(&kernel.as_str()));
}

#[test]
fn linear_backward_matches_finite_differences() {
    let mut rng = Rng::new(2);
    let mut layout = Layout::new();
    let lin = layout.linear("l", 4, 3, false);
    let rows = 5;
    let p = randn(&mut rng, layout.len(), 0.7);
    let x = randn(&mut rng, rows * 4, 1.0);
    let r = randn(&mut rng, rows * 3, 1.0); // loss = sum(y * r)
    let loss = |p: &[f64], x: &[f64]| {
        let mut y = vec![0.0; rows * 3];
        lin.forward(p, x, rows, &mut y);
        dotf(&y, &r)
    };
    let mut grad = vec![0.0; layout.len()];
    let mut dx = vec![0.0; rows * 4];
    lin.backward(&p, Some(&mut grad), &x, &r, rows, Some(&mut dx), false);
    assert!(fd_error(|p| loss(p, &x), &p, &grad) < FD_TOL);
    assert!(fd_error(|x| loss(&p, x), &x, &dx) < FD_TOL);
    // Gradients accumulate; dx can accumulate too.
    let mut dx2 = dx.clone();
    lin.backward(&p, Some(&mut grad), &x, &r, rows, Some(&mut dx2), true);
    let mut g1 = vec![0.0; layout.len()];
    lin.backward(&p, Some(&mut g1), &x, &r, rows, None, false);
    for i in 0..grad.len() {
        assert!((grad[i] - 2.0 * g1[i]).abs() < 1e-12);
    }
    for i in 0..dx.len() {
        assert!((dx2[i] - 2.0 * dx[i]).abs() < 1e-12);
    }
}

#[test]
fn mlp_backward_matches_finite_differences() {
    let mut rng = Rng::new(3);
    for relu_last in [false, true] {
        let mut layout = Layout::new();
        let mlp = Mlp {
            layers: vec![
                layout.linear("a", 3, 6, false),
                layout.linear("b", 6, 5, false),
                layout.linear("c", 5, 2, false),
            ],
            relu_last,
        };
        let rows = 4;
        let mut p = layout.init::<f64>(&mut rng);
        for v in &mut p {
            *v += rng.normal_f32() as f64 * 0.1; // non-zero biases
        }
        let x = randn(&mut rng, rows * 3, 1.0);
        let r = randn(&mut rng, rows * 2, 1.0);
        let mut tape = MlpTape::default();
        let loss = |p: &[f64], x: &[f64], tape: &mut MlpTape<f64>| {
            let y = mlp.forward(p, x, rows, tape);
            dotf(y, &r)
        };
        loss(&p, &x, &mut tape);
        let mut grad = vec![0.0; layout.len()];
        let mut dx = vec![0.0; rows * 3];
        mlp.backward(
            &p,
            Some(&mut grad),
            &x,
            rows,
            &mut tape,
            &r,
            Some(&mut dx),
            false,
        );
        let mut t2 = MlpTape::default();
        assert!(fd_error(|p| loss(p, &x, &mut t2), &p, &grad) < FD_TOL);
        assert!(fd_error(|x| loss(&p, x, &mut t2), &x, &dx) < FD_TOL);
    }
}

#[test]
fn attention_pool_backward_matches_finite_differences() {
    let mut rng = Rng::new(4);
    let (sets, len, h) = (3, 4, 5);
    let mut layout = Layout::new();
    let att = AttentionPool {
        q: layout.linear("q", h, h, true),
        k: layout.linear("k", h, h, true),
        v: layout.linear("v", h, h, true),
        out: layout.linear("dense", h, h, true),
        h,
    };
    let p = randn(&mut rng, layout.len(), 0.8);
    let x = randn(&mut rng, sets * len * h, 1.0);
    let r = randn(&mut rng, sets * h, 1.0);
    let loss = |p: &[f64], x: &[f64]| {
        let mut tape = AttentionTape::default();
        let mut y = vec![0.0; sets * h];
        att.forward(p, x, sets, len, &mut tape, &mut y);
        dotf(&y, &r)
    };
    // The pooled attention equals the peer's form: out(softmax(q k^T / sqrt h) v) summed.
    let mut tape = AttentionTape::default();
    let mut y = vec![0.0; sets * h];
    att.forward(&p, &x, sets, len, &mut tape, &mut y);
    let lin = |l: &Linear, xr: &[f64]| -> Vec<f64> {
        let mut o = vec![0.0; h];
        l.forward(&p, xr, 1, &mut o);
        o
    };
    for s in 0..sets {
        let rows: Vec<&[f64]> = (0..len)
            .map(|l| &x[(s * len + l) * h..(s * len + l + 1) * h])
            .collect();
        let (q, k, v): (Vec<_>, Vec<_>, Vec<_>) = (
            rows.iter().map(|r| lin(&att.q, r)).collect(),
            rows.iter().map(|r| lin(&att.k, r)).collect(),
            rows.iter().map(|r| lin(&att.v, r)).collect(),
        );
        let mut want = vec![0.0; h];
        for l in 0..len {
            let sc: Vec<f64> = (0..len)
                .map(|m| dotf(&q[l], &k[m]) / (h as f64).sqrt())
                .collect();
            let z: f64 = sc.iter().map(|v| v.exp()).sum();
            let mut o = vec![0.0; h];
            for m in 0..len {
                for c in 0..h {
                    o[c] += sc[m].exp() / z * v[m][c];
                }
            }
            for (w, d) in want.iter_mut().zip(lin(&att.out, &o)) {
                *w += d;
            }
        }
        for c in 0..h {
            assert!((y[s * h + c] - want[c]).abs() < 1e-12);
        }
    }
    let mut grad = vec![0.0; layout.len()];
    let mut dx = vec![0.0; x.len()];
    att.backward(
        &p,
        Some(&mut grad),
        &x,
        sets,
        len,
        &mut tape,
        &r,
        Some(&mut dx),
        false,
    );
    assert!(fd_error(|p| loss(p, &x), &p, &grad) < FD_TOL);
    assert!(fd_error(|x| loss(&p, x), &x, &dx) < FD_TOL);
}

#[test]
fn sum_pool_backward_matches_finite_differences() {
    let mut rng = Rng::new(5);
    let (sets, len, h) = (2, 3, 4);
    let x = randn(&mut rng, sets * len * h, 1.0);
    let r = randn(&mut rng, sets * h, 1.0);
    let loss = |x: &[f64]| {
        let mut y = vec![0.0; sets * h];
        sum_pool(x, sets, len, h, &mut y);
        dotf(&y, &r)
    };
    let mut dx = vec![0.0; x.len()];
    sum_pool_backward(&r, sets, len, h, &mut dx);
    assert!(fd_error(loss, &x, &dx) < FD_TOL);
}

#[test]
fn tanh_gaussian_backward_matches_finite_differences() {
    let mut rng = Rng::new(6);
    let (rows, dim) = (3, 4);
    let n = rows * dim;
    let mean = randn(&mut rng, n, 1.0);
    let mut log_std = randn(&mut rng, n, 1.0);
    log_std[1] = 2.5; // clamped: no gradient
    log_std[5] = -21.0; // clamped: no gradient
    let mut eps = randn(&mut rng, n, 1.0);
    // Keep x = mean + eps std moderate where std = e^2: near |tanh| = 1, 1 - a^2 cancels and
    // finite differences turn to noise.
    eps[1] = 0.1;
    let ra = randn(&mut rng, n, 1.0);
    let rl = randn(&mut rng, rows, 1.0);
    // loss = sum(a * ra) + sum(logp * rl), a function of (mean, log_std) stacked.
    let loss = |ml: &[f64]| {
        let mut tape = SampleTape::default();
        tanh_gaussian_sample(&ml[..n], &ml[n..], &eps, rows, dim, &mut tape);
        dotf(&tape.action[..n], &ra) + dotf(&tape.logp[..rows], &rl)
    };
    let mut tape = SampleTape::default();
    tanh_gaussian_sample(&mean, &log_std, &eps, rows, dim, &mut tape);
    // logp against the closed form written out directly.
    for r in 0..rows {
        let mut want = 0.0;
        for d in 0..dim {
            let i = r * dim + d;
            let ls = log_std[i].clamp(-20.0, 2.0);
            let s = ls.exp();
            let x = mean[i] + eps[i] * s;
            let z = (x - mean[i]) / s;
            want += -z * z / 2.0 - ls - (2.0 * std::f64::consts::PI).sqrt().ln();
            want -= (1.0 - x.tanh().powi(2) + 1e-6).ln();
            assert!((tape.action[i] - x.tanh()).abs() < 1e-12);
        }
        // Loose: with std = exp(-20) the closed form's (x - mean) / std keeps ~7 digits only.
        assert!((tape.logp[r] - want).abs() < 1e-6 * (1.0 + want.abs()));
    }
    let mut dm = vec![0.0; n];
    let mut dl = vec![0.0; n];
    tanh_gaussian_backward(&tape, &ra, &rl, rows, dim, &mut dm, &mut dl);
    assert_eq!(dl[1], 0.0);
    assert_eq!(dl[5], 0.0);
    let ml: Vec<f64> = mean.iter().chain(&log_std).copied().collect();
    let an: Vec<f64> = dm.iter().chain(&dl).copied().collect();
    assert!(fd_error(loss, &ml, &an) < FD_TOL);
}

#[test]
fn mse_backward_matches_finite_differences() {
    let mut rng = Rng::new(7);
    let x = randn(&mut rng, 6, 1.0);
    let y = randn(&mut rng, 6, 1.0);
    let mut dx = vec![0.0; 6];
    mse_backward(&x, &y, &mut dx);
    assert!(fd_error(|x| mse(x, &y), &x, &dx) < FD_TOL);
}

#[test]
fn adam_follows_the_pytorch_formula() {
    let cfg = AdamConfig::default();
    let mut opt = Adam::<f64>::new(3, cfg);
    let mut p = vec![1.0, -2.0, 0.5];
    let gs = [[0.3, -1e-3, 0.0], [0.1, 2.0, -0.5]];
    let (mut m, mut v) = ([0.0f64; 3], [0.0f64; 3]);
    let mut want = p.clone();
    for (t, g) in gs.iter().enumerate() {
        opt.step(&mut p, g);
        let t = t as i32 + 1;
        for i in 0..3 {
            m[i] = 0.9 * m[i] + 0.1 * g[i];
            v[i] = 0.999 * v[i] + 0.001 * g[i] * g[i];
            let mh = m[i] / (1.0 - 0.9f64.powi(t));
            let vh = v[i] / (1.0 - 0.999f64.powi(t));
            want[i] -= 1e-3 * mh / (vh.sqrt() + 1e-8);
        }
        for i in 0..3 {
            assert!((p[i] - want[i]).abs() < 1e-12, "step {t} {i}");
        }
    }
    // A fresh Adam's first step moves every parameter with a non-negligible gradient by lr.
    let mut opt = Adam::<f32>::new(2, cfg);
    let mut q = vec![0.0f32, 0.0];
    opt.step(&mut q, &[5.0, -0.01]);
    assert!((q[0] + 1e-3).abs() < 1e-9 && (q[1] - 1e-3).abs() < 1e-9);
}

#[test]
fn polyak_mixes_target_and_online() {
    let mut t = vec![1.0f64, 0.0];
    polyak(&mut t, &[0.0, 1.0], 0.95);
    assert!((t[0] - 0.95).abs() < 1e-12 && (t[1] - 0.05).abs() < 1e-12);
}

#[test]
fn layout_init_is_xavier_uniform_with_zero_biases_and_deterministic() {
    let mut layout = Layout::new();
    let lin = layout.linear("l1", 100, 50, false);
    let att = layout.linear("q", 16, 16, true);
    assert_eq!(layout.len(), 100 * 50 + 50 + 16 * 16 + 16);
    assert_eq!(layout.find("l1.weight").unwrap().shape, vec![50, 100]);
    let p = layout.init::<f32>(&mut Rng::new(9));
    assert_eq!(p, layout.init::<f32>(&mut Rng::new(9)));
    let bound = (6.0f32 / 150.0).sqrt();
    let w = &p[lin.w..lin.w + 5000];
    assert!(w.iter().all(|v| v.abs() <= bound));
    assert!(w.iter().any(|v| v.abs() > 0.9 * bound));
    // Xavier-uniform variance is bound^2 / 3.
    let var: f32 = w.iter().map(|v| v * v).sum::<f32>() / 5000.0;
    assert!((var / (bound * bound / 3.0) - 1.0).abs() < 0.1);
    assert!(p[lin.b..lin.b + 50].iter().all(|&v| v == 0.0));
    // PyTorch's default init for the attention layers: biases drawn too.
    assert!(p[att.b..att.b + 16].iter().any(|&v| v != 0.0));
    assert!(p[att.w..att.w + 256].iter().all(|v| v.abs() <= 0.25));
}

#[test]
fn product_flops_count_2_m_n_k_of_each_product_on_this_thread() {
    let before = product_flops();
    let (a, b) = (vec![1.0f32; 3 * 4], vec![1.0f32; 4 * 5]);
    let mut c = vec![0.0f32; 3 * 5];
    matmul(&mut c, false, &a, Trans::N, &b, Trans::N, 3, 5, 4);
    matmul(&mut c, true, &a, Trans::N, &b, Trans::N, 3, 5, 4);
    assert_eq!(product_flops() - before, 2 * 2 * 3 * 5 * 4);
    // Another thread's products are its own.
    std::thread::spawn(move || {
        let mut c = vec![0.0f32; 3 * 5];
        matmul(&mut c, false, &a, Trans::N, &b, Trans::N, 3, 5, 4);
    })
    .join()
    .unwrap();
    assert_eq!(product_flops() - before, 2 * 2 * 3 * 5 * 4);
}
