//! Exact parallel replay of one sequential stream of bounded-integer draws.
//!
//! A run is `units` repetitions of one fixed program of draws (for a bootstrap: one replicate,
//! i.e. `count` draws from `[0, n)` for each segment). NumPy draws them one after another
//! from one generator. Lemire's method consumes one 32-bit value per draw except on a rare
//! rejection, so the 32-bit offset at which a unit starts is known only up to the rejections
//! before it. We split each window of units across threads, let every part start where it
//! would if nothing before it had been rejected (a PCG64 jump), and then check the parts in
//! order: a part whose guessed start was wrong is recomputed from the true one. The result
//! is the sequential one bit for bit whatever the thread count; windows are sized so that a
//! recomputation is rare.

use rayon::prelude::*;

use super::generator::{lemire_threshold_u32, Generator};

/// `count` draws of `integers(0, n)`, with `1 <= n <= 2^32`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Segment {
    pub n: u64,
    pub count: usize,
}

/// Expected rejections per window we aim for; a miss costs one recomputed part.
const TARGET_REJECTIONS_PER_WINDOW: f64 = 0.02;
/// Below this many draws per part, threads cost more than they save.
const MIN_DRAWS_PER_PART: u64 = 1 << 15;
const MAX_DRAWS_PER_WINDOW: u64 = 1 << 22;

fn draws_per_unit(program: &[Segment]) -> u64 {
    program.iter().filter(|s| s.n > 1).map(|s| s.count as u64).sum()
}

fn rejections_per_unit(program: &[Segment]) -> f64 {
    program
        .iter()
        .filter(|s| s.n > 1 && s.n < 1u64 << 32)
        .map(|s| s.count as f64 * f64::from(lemire_threshold_u32(s.n)) / 4_294_967_296.0)
        .sum()
}

struct Part<R> {
    start: u64,
    results: Vec<R>,
    end: Generator,
}

fn run_part<R, T>(
    mut gen: Generator,
    program: &[Segment],
    units: usize,
    init: &(impl Fn() -> T + Sync),
    work: &(impl Fn(&mut T, &[u32]) -> R + Sync),
) -> Part<R> {
    let start = gen.taken_u32();
    let mut scratch = init();
    let mut draws = vec![0u32; program.iter().map(|s| s.count).sum()];
    let mut results = Vec::with_capacity(units);
    for _ in 0..units {
        let mut at = 0;
        for seg in program {
            gen.indices_into(seg.n, &mut draws[at..at + seg.count]);
            at += seg.count;
        }
        results.push(work(&mut scratch, &draws));
    }
    Part { start, results, end: gen }
}

/// Run `units` repetitions of `program` from `gen`, apply `work` to each unit's draws
/// (concatenated in program order, with a per-thread scratch from `init`), and advance `gen`
/// exactly as the sequential run would.
pub fn run_units<R, T>(
    gen: &mut Generator,
    program: &[Segment],
    units: usize,
    init: impl Fn() -> T + Sync,
    work: impl Fn(&mut T, &[u32]) -> R + Sync,
) -> Vec<R>
where
    R: Send,
{
    let per_unit = draws_per_unit(program).max(1);
    let threads = rayon::current_num_threads().max(1);
    let by_rejections = TARGET_REJECTIONS_PER_WINDOW / rejections_per_unit(program).max(1e-300);
    let by_size = (MAX_DRAWS_PER_WINDOW / per_unit) as f64;
    let window = by_rejections.min(by_size).max(1.0) as usize;
    let parts = threads.min((window as u64 * per_unit / MIN_DRAWS_PER_PART) as usize).max(1);
    run_windows(gen, program, units, window, parts, init, work)
}

/// `run_units` with explicit window (units per window) and parts per window.
fn run_windows<R, T>(
    gen: &mut Generator,
    program: &[Segment],
    units: usize,
    window: usize,
    parts_wanted: usize,
    init: impl Fn() -> T + Sync,
    work: impl Fn(&mut T, &[u32]) -> R + Sync,
) -> Vec<R>
where
    R: Send,
{
    let per_unit = draws_per_unit(program);
    let mut results = Vec::with_capacity(units);
    let mut done = 0;
    while done < units {
        let w = window.min(units - done);
        let parts = parts_wanted.min(w);
        if parts <= 1 {
            let part = run_part(gen.clone(), program, w, &init, &work);
            *gen = part.end;
            results.extend(part.results);
            done += w;
            continue;
        }
        let base = gen.clone();
        let bounds: Vec<(usize, usize)> = (0..parts).map(|p| (p * w / parts, (p + 1) * w / parts)).collect();
        let guessed: Vec<Part<R>> = bounds
            .par_iter()
            .map(|&(lo, hi)| run_part(base.skip_u32(lo as u64 * per_unit), program, hi - lo, &init, &work))
            .collect();
        let mut expected = base;
        for (part, &(lo, hi)) in guessed.into_iter().zip(&bounds) {
            let part = if part.start == expected.taken_u32() {
                part
            } else {
                run_part(expected.clone(), program, hi - lo, &init, &work)
            };
            results.extend(part.results);
            expected = part.end;
        }
        *gen = expected;
        done += w;
    }
    results
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sequential(seed: u128, program: &[Segment], units: usize) -> (Vec<Vec<u32>>, Generator) {
        let mut gen = Generator::from_seed(seed);
        let mut out = Vec::new();
        for _ in 0..units {
            let mut unit = Vec::new();
            for seg in program {
                let mut buf = vec![0u32; seg.count];
                gen.indices_into(seg.n, &mut buf);
                unit.extend(buf);
            }
            out.push(unit);
        }
        (out, gen)
    }

    #[test]
    fn parallel_equals_sequential_with_frequent_rejections() {
        // n close to 2^31 rejects about half the time: every guessed start is wrong.
        let program = [
            Segment { n: (1u64 << 31) + 1, count: 3 },
            Segment { n: 1, count: 2 },
            Segment { n: 7, count: 5 },
        ];
        for threads in [1, 2, 3] {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            let (want, want_gen) = sequential(42, &program, 5000);
            let mut gen = Generator::from_seed(42);
            let got = pool.install(|| run_units(&mut gen, &program, 5000, || (), |_, d| d.to_vec()));
            assert_eq!(got, want);
            assert_eq!(gen, want_gen);
            // Small windows split across parts: most guessed starts are wrong and get redone.
            let mut gen = Generator::from_seed(42);
            let got = pool.install(|| run_windows(&mut gen, &program, 5000, 37, 3, || (), |_, d| d.to_vec()));
            assert_eq!(got, want);
            assert_eq!(gen, want_gen);
        }
    }
}
