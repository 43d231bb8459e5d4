//! The networks' own loops (attention, bias and ReLU, Adam, the Polyak average) compiled twice:
//! for the baseline x86-64 the binary targets (SSE2, 4 lanes) and for AVX2 (8 lanes), chosen at
//! run time, as `gemm` chooses its kernels. Both versions perform the same IEEE operations in
//! the same order on each value: Rust never fuses a multiply and an add into one rounding
//! (no FMA without an explicit `mul_add`), and the compiler reorders no floating-point sum, so
//! only the number of lanes differs and the bits are the same. The test
//! `wide_loops_give_the_bits_of_the_narrow_ones` (`learn::agent::tests_options`) compares whole
//! SAC updates of both.

/// Whether this CPU runs the AVX2 versions.
#[inline]
pub fn has_avx2() -> bool {
    #[cfg(test)]
    if NARROW.with(|n| n.get()) {
        return false;
    }
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx2")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

#[cfg(test)]
thread_local! {
    static NARROW: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

/// Runs `f` with the baseline versions of the loops on this thread (tests).
#[cfg(test)]
pub fn narrow<R>(f: impl FnOnce() -> R) -> R {
    NARROW.with(|n| n.set(true));
    let r = f();
    NARROW.with(|n| n.set(false));
    r
}

/// `fn name<T: Real>(args) { body }`, with the body compiled for the baseline and for AVX2
/// and the AVX2 copy run where the CPU has it. The body and what it calls must be
/// `#[inline(always)]` to be compiled wide (a call out of it runs the baseline code).
macro_rules! wide_fn {
    (
        $(#[$attr:meta])*
        $vis:vis fn $name:ident<$T:ident: Real>($($arg:ident: $ty:ty),* $(,)?) $body:block
    ) => {
        $(#[$attr])*
        $vis fn $name<$T: Real>($($arg: $ty),*) {
            #[inline(always)]
            fn body<$T: Real>($($arg: $ty),*) $body
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx2")]
                unsafe fn wide<$T: Real>($($arg: $ty),*) {
                    body::<$T>($($arg),*)
                }
                if $crate::learn::nn::wide::has_avx2() {
                    // SAFETY: the CPU has AVX2, checked at run time just above.
                    return unsafe { wide::<$T>($($arg),*) };
                }
            }
            body::<$T>($($arg),*)
        }
    };
}
pub(crate) use wide_fn;
