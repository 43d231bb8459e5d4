//! One product of an input with three stacked weight matrices against three products, with
//! the `gemm` call of `src/learn/nn/matmul.rs` (row-major, one thread): bit-identity of every
//! output value and the time of each way, for shapes of the networks' attention projections
//! (rows = batch x edges or nodes, k = input width, h = output width).

use std::time::Instant;

/// `c (m x n) = a (m x k) b`, `b` stored as its transpose (n x k, row-major), as a Linear's
/// weight is.
fn product(c: &mut [f32], a: &[f32], b_transposed: &[f32], m: usize, n: usize, k: usize) {
    assert!(c.len() >= m * n && a.len() >= m * k && b_transposed.len() >= n * k);
    // SAFETY: the assert keeps every index inside the slices; `c` does not alias `a` or `b`.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            c.as_mut_ptr(),
            1,
            n as isize,
            false,
            a.as_ptr(),
            1,
            k as isize,
            b_transposed.as_ptr(),
            k as isize,
            1,
            1.0,
            1.0,
            false,
            false,
            false,
            gemm::Parallelism::None,
        );
    }
}

fn main() {
    let mut state = 12345u64;
    let mut uniform = || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 40) as f32 / (1u64 << 24) as f32 - 0.5
    };
    const REPEAT: usize = 20;
    let mut differing = 0;
    for (m, k, h) in [
        (256 * 20, 30, 64),
        (256 * 20, 36, 72),
        (256 * 20, 72, 72),
        (256 * 20, 50, 150),
        (256 * 20, 150, 150),
        (256 * 5, 108, 216),
        (256 * 4, 64, 128),
        (256, 256, 256),
        (256 * 20, 600, 64),
        (2048, 1000, 300),
    ] {
        let x: Vec<f32> = (0..m * k).map(|_| uniform()).collect();
        let w: Vec<f32> = (0..3 * h * k).map(|_| uniform()).collect();
        let mut fused = vec![0f32; m * 3 * h];
        let mut separate = vec![0f32; m * h];
        product(&mut fused, &x, &w, m, 3 * h, k);
        let mut identical = true;
        for part in 0..3 {
            product(&mut separate, &x, &w[part * h * k..], m, h, k);
            for i in 0..m {
                let a = &separate[i * h..(i + 1) * h];
                let b = &fused[i * 3 * h + part * h..i * 3 * h + (part + 1) * h];
                identical &= a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits());
            }
        }
        let start = Instant::now();
        for _ in 0..REPEAT {
            product(&mut fused, &x, &w, m, 3 * h, k);
        }
        let fused_secs = start.elapsed().as_secs_f64();
        let start = Instant::now();
        for _ in 0..REPEAT {
            for part in 0..3 {
                product(&mut separate, &x, &w[part * h * k..], m, h, k);
            }
        }
        let separate_secs = start.elapsed().as_secs_f64();
        println!(
            "rows {m} k {k} h {h}: bit-identical {identical}, three products / one product time {:.2}",
            separate_secs / fused_secs
        );
        differing += usize::from(!identical);
    }
    println!("{differing} shapes differ");
}
