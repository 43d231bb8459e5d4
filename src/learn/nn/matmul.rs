//! Row-major matrix products on the `gemm` crate, one thread.
//!
//! `gemm` picks its kernel at run time from the CPU's features (AVX-512 when the crate's
//! `x86-v4` feature is on and the CPU has it, else AVX2/FMA, else a portable scalar kernel), so
//! one binary runs everywhere; results differ between kernels only in rounding (summation
//! order). [`matmul_kernel`] names the kernel this CPU gets.

use super::Real;

/// How an operand is stored relative to the product's logical shape.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Trans {
    /// Stored as its logical shape (row-major).
    N,
    /// Stored transposed: the logical (r x c) operand is a row-major (c x r) array.
    T,
}

/// `c (m x n) = [c +] op(a) (m x k) * op(b) (k x n)`; all arrays row-major; with `accumulate`
/// the product is added to `c`, otherwise `c` is overwritten.
#[allow(clippy::too_many_arguments)]
pub fn matmul<T: Real>(
    c: &mut [T],
    accumulate: bool,
    a: &[T],
    ta: Trans,
    b: &[T],
    tb: Trans,
    m: usize,
    n: usize,
    k: usize,
) {
    assert!(c.len() >= m * n, "matmul: c too short");
    assert!(a.len() >= m * k, "matmul: a too short");
    assert!(b.len() >= k * n, "matmul: b too short");
    if m == 0 || n == 0 {
        return;
    }
    PRODUCT_FLOPS.with(|f| f.set(f.get() + 2 * (m * n * k) as u64));
    if k == 0 {
        if !accumulate {
            c[..m * n].fill(T::ZERO);
        }
        return;
    }
    // (row stride, column stride) of each logical operand.
    let (a_rs, a_cs) = match ta {
        Trans::N => (k as isize, 1),
        Trans::T => (1, m as isize),
    };
    let (b_rs, b_cs) = match tb {
        Trans::N => (n as isize, 1),
        Trans::T => (1, k as isize),
    };
    // SAFETY: the asserts above keep every index the strides reach inside the slices; `c` does
    // not alias `a` or `b` (it is a distinct `&mut`).
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            c.as_mut_ptr(),
            1,          // dst column stride
            n as isize, // dst row stride
            accumulate, // read dst: c = alpha * c + beta * a b
            a.as_ptr(),
            a_cs,
            a_rs,
            b.as_ptr(),
            b_cs,
            b_rs,
            T::ONE, // alpha (scales c, used only when read_dst)
            T::ONE, // beta (scales a b)
            false,
            false,
            false,
            gemm::Parallelism::None,
        );
    }
}

thread_local! {
    static PRODUCT_FLOPS: std::cell::Cell<u64> = const { std::cell::Cell::new(0) };
}

/// Floating-point operations (`2 m n k` a product) of every [`matmul`] this thread has run:
/// the work that `bench sac` divides by the time of an update.
pub fn product_flops() -> u64 {
    PRODUCT_FLOPS.with(|f| f.get())
}

/// Operations per second of [`matmul`] on `n x n` matrices, the best of a few runs of at least
/// `seconds / 5` each: the rate that `gemm` reaches on this core at a large square shape, the
/// ceiling the networks' smaller products are measured against.
pub fn square_product_flops_per_sec(n: usize, seconds: f64) -> f64 {
    let a: Vec<f32> = (0..n * n)
        .map(|i| ((i * 7919) % 1000) as f32 * 1e-3 - 0.5)
        .collect();
    let mut c = vec![0.0f32; n * n];
    let flops = 2.0 * (n * n * n) as f64;
    let mut best = 0.0f64;
    for _ in 0..5 {
        let start = std::time::Instant::now();
        let mut runs = 0usize;
        while runs == 0 || start.elapsed().as_secs_f64() < seconds / 5.0 {
            matmul(&mut c, false, &a, Trans::N, &a, Trans::N, n, n, n);
            runs += 1;
        }
        best = best.max(flops * runs as f64 / start.elapsed().as_secs_f64());
    }
    best
}

/// The `gemm` kernel family this CPU runs: `"avx512f"`, `"fma"` (AVX2 + FMA), `"neon"` or
/// `"scalar"`, mirroring `gemm`'s own run-time dispatch.
pub fn matmul_kernel() -> String {
    #[cfg(any(target_arch = "x86", target_arch = "x86_64"))]
    {
        // gemm is built with its `x86-v4` feature (see Cargo.toml), so AVX-512 is used when
        // present.
        if std::arch::is_x86_feature_detected!("avx512f") {
            return "avx512f".into();
        }
        if std::arch::is_x86_feature_detected!("fma") {
            return "fma".into();
        }
        "scalar".into()
    }
    #[cfg(target_arch = "aarch64")]
    {
        if std::arch::is_aarch64_feature_detected!("neon") {
            return "neon".into();
        }
        "scalar".into()
    }
    #[cfg(not(any(target_arch = "x86", target_arch = "x86_64", target_arch = "aarch64")))]
    {
        "scalar".into()
    }
}
