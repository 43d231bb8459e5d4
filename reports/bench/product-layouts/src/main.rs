//! GFLOP/s of `gemm` on the products of a Linear layer (`y = x W^T`, `dW += dy^T x`,
//! `dx = dy W`) at the shapes of the SAC updates, each operand stored either way.

use std::time::Instant;

/// A row-major (rows x cols) matrix, or its transpose stored row-major.
#[derive(Clone, Copy)]
struct View<'a> {
    data: &'a [f32],
    /// Logical shape.
    rows: usize,
    cols: usize,
    /// Stored as the transpose (cols x rows, row-major).
    transposed: bool,
}

impl View<'_> {
    /// (row stride, column stride) of the logical matrix.
    fn strides(&self) -> (isize, isize) {
        if self.transposed {
            (1, self.rows as isize)
        } else {
            (self.cols as isize, 1)
        }
    }
}

/// `c (m x n) [+]= a (m x k) b (k x n)`, c row-major or (`c_transposed`) column-major.
fn product(c: &mut [f32], c_transposed: bool, accumulate: bool, a: View, b: View) {
    let (m, k, n) = (a.rows, a.cols, b.cols);
    assert_eq!(b.rows, k);
    assert!(c.len() >= m * n && a.data.len() >= m * k && b.data.len() >= k * n);
    let (a_rs, a_cs) = a.strides();
    let (b_rs, b_cs) = b.strides();
    let (c_rs, c_cs) = if c_transposed { (1, m as isize) } else { (n as isize, 1) };
    // SAFETY: the asserts keep every index the strides reach inside the slices; `c` is a
    // distinct `&mut`.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            c.as_mut_ptr(),
            c_cs,
            c_rs,
            accumulate,
            a.data.as_ptr(),
            a_cs,
            a_rs,
            b.data.as_ptr(),
            b_cs,
            b_rs,
            1.0,
            1.0,
            false,
            false,
            false,
            gemm::Parallelism::None,
        );
    }
}

/// `data` as a logical (rows x cols) matrix, stored as its transpose when `transposed`.
fn view(data: &[f32], rows: usize, cols: usize, transposed: bool) -> View<'_> {
    View {
        data,
        rows,
        cols,
        transposed,
    }
}

fn random(n: usize, state: &mut u64) -> Vec<f32> {
    (0..n)
        .map(|_| {
            *state ^= *state << 13;
            *state ^= *state >> 7;
            *state ^= *state << 17;
            (*state >> 40) as f32 / (1u64 << 24) as f32 - 0.5
        })
        .collect()
}

/// Best GFLOP/s of `f` (which does `flops` floating-point operations) over a few timed runs of
/// at least 50 ms each.
fn gflops(flops: f64, mut f: impl FnMut()) -> f64 {
    f();
    let mut best = 0.0f64;
    for _ in 0..5 {
        let start = Instant::now();
        let mut n = 0usize;
        while n == 0 || start.elapsed().as_secs_f64() < 0.05 {
            f();
            n += 1;
        }
        best = best.max(flops * n as f64 / start.elapsed().as_secs_f64() / 1e9);
    }
    best
}

fn main() {
    let mut state = 12345u64;
    let big = 1024;
    let (a, b) = (random(big * big, &mut state), random(big * big, &mut state));
    let mut c = vec![0.0f32; big * big];
    let peak = gflops(2.0 * (big * big * big) as f64, || {
        product(&mut c, false, false, view(&a, big, big, false), view(&b, big, big, false))
    });
    println!("square 1024: {peak:.1} GFLOP/s");
    println!(
        "rows in out | y=xW^T: W as stored (out x in) / W^T stored | dW+=dy^T x: row-major dW / dW^T | dx=dy W: W / W^T stored"
    );
    for (rows, inp, out) in [
        (5120, 22, 256),
        (5120, 18, 256),
        (5120, 256, 54),
        (5120, 54, 54),
        (5120, 46, 256),
        (5120, 256, 150),
        (1280, 108, 216),
        (1024, 64, 128),
        (256, 119, 256),
        (256, 256, 256),
        (256, 256, 8),
        (256, 256, 1),
    ] {
        let x = random(rows * inp, &mut state);
        let w = random(out * inp, &mut state);
        let wt = random(out * inp, &mut state);
        let dy = random(rows * out, &mut state);
        let mut y = vec![0.0f32; rows * out];
        let mut dw = vec![0.0f32; out * inp];
        let mut dx = vec![0.0f32; rows * inp];
        let flops = 2.0 * (rows * inp * out) as f64;
        let m = view;
        // y (rows x out) = x (rows x in) W^T: W stored (out x in) is W^T transposed.
        let f1 = gflops(flops, || product(&mut y, false, false, m(&x, rows, inp, false), m(&w, inp, out, true)));
        let f2 = gflops(flops, || product(&mut y, false, false, m(&x, rows, inp, false), m(&wt, inp, out, false)));
        // y stored column-major (y^T row-major), then transposed into y.
        let mut yt = vec![0.0f32; rows * out];
        let f3 = gflops(flops, || {
            product(&mut yt, true, false, m(&x, rows, inp, false), m(&w, inp, out, true));
            for r in 0..rows {
                for o in 0..out {
                    y[r * out + o] = yt[o * rows + r];
                }
            }
        });
        // dW (out x in) += dy^T (out x rows) x (rows x in); or dW^T (in x out) += x^T dy.
        let b1 = gflops(flops, || product(&mut dw, false, true, m(&dy, out, rows, true), m(&x, rows, inp, false)));
        let b2 = gflops(flops, || product(&mut dw, false, true, m(&x, inp, rows, true), m(&dy, rows, out, false)));
        // dx (rows x in) = dy (rows x out) W (out x in).
        let d1 = gflops(flops, || product(&mut dx, false, false, m(&dy, rows, out, false), m(&w, out, inp, false)));
        let d2 = gflops(flops, || product(&mut dx, false, false, m(&dy, rows, out, false), m(&wt, out, inp, true)));
        println!("{rows} {inp} {out} | {f1:.1} / {f2:.1} / {f3:.1} (y col-major, transposed) | {b1:.1} / {b2:.1} | {d1:.1} / {d2:.1}");
    }
}
