//! Helpers shared by the unit tests of several modules.

/// Runs `f` `runs` times; the fastest and the median wall time, milliseconds (the fastest
/// is the least disturbed by other work on the machine).
pub(crate) fn timed<T>(runs: usize, mut f: impl FnMut() -> T) -> (f64, f64, T) {
    let mut times = Vec::new();
    let mut out = None;
    for _ in 0..runs {
        let start = std::time::Instant::now();
        out = Some(f());
        times.push(start.elapsed().as_secs_f64() * 1000.0);
    }
    times.sort_by(f64::total_cmp);
    (times[0], times[runs / 2], out.expect("at least one run"))
}
