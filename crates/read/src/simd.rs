//! Runs hot loops with the CPU's wider instructions when it has them.
//!
//! The build targets baseline x86-64 (SSE2, no `popcnt`), so that one binary runs on any
//! x86-64 machine; [`vectorized`] runs a closure compiled with AVX2, FMA and `popcnt`
//! enabled when the CPU has them (detected once, through `pulp`), and as it is otherwise.
//! Only code inlined into the closure gains: keep the loop in it, or in `#[inline]`
//! functions it calls.

/// Runs `f`, with AVX2, FMA and `popcnt` enabled when this CPU has them.
#[inline]
pub(crate) fn vectorized<R>(f: impl FnOnce() -> R) -> R {
    #[cfg(target_arch = "x86_64")]
    if let Some(v3) = best() {
        return v3.vectorize(f);
    }
    f()
}

#[cfg(target_arch = "x86_64")]
fn best() -> Option<pulp::x86::V3> {
    static BEST: std::sync::OnceLock<Option<pulp::x86::V3>> = std::sync::OnceLock::new();
    *BEST.get_or_init(pulp::x86::V3::try_new)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gives_what_the_closure_gives() {
        let words = [0xffu64, 0x0f0f, u64::MAX];
        let ones = vectorized(|| words.iter().map(|w| w.count_ones()).sum::<u32>());
        assert_eq!(ones, 8 + 8 + 64);
    }
}
