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

use std::panic::{catch_unwind, AssertUnwindSafe};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

use super::generator::{lemire_threshold_u32, Generator};

/// `count` draws of `integers(0, n)`, with `1 <= n <= 2^32`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Segment {
    pub n: u64,
    pub count: usize,
}

/// Expected rejections per window we aim for; a miss costs one recomputed part.
const TARGET_REJECTIONS_PER_WINDOW: f64 = 0.05;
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

/// A helper's share of one window: where in the stream it started, and where it ended.
struct Part<R> {
    start: u64,
    results: Vec<R>,
    end: Generator,
}

/// A worker's reusable memory: its consumer scratch and one unit's draws.
struct Worker<T> {
    scratch: T,
    draws: Vec<u32>,
}

impl<T> Worker<T> {
    fn new(program: &[Segment], init: &impl Fn() -> T) -> Self {
        Self { scratch: init(), draws: vec![0u32; program.iter().map(|s| s.count).sum()] }
    }

    /// Append the results of `units` units drawn from `gen` to `results`; the generator after them.
    fn run<R>(
        &mut self,
        mut gen: Generator,
        program: &[Segment],
        units: usize,
        work: &impl Fn(&mut T, &[u32]) -> R,
        results: &mut Vec<R>,
    ) -> Generator {
        for _ in 0..units {
            let mut at = 0;
            for seg in program {
                gen.indices_into(seg.n, &mut self.draws[at..at + seg.count]);
                at += seg.count;
            }
            results.push(work(&mut self.scratch, &self.draws));
        }
        gen
    }
}

/// Run `units` repetitions of `program` from `gen`, apply `work` to each unit's draws
/// (concatenated in program order, with a per-thread scratch from `init`), append the results
/// to `results` in unit order, and advance `gen` exactly as the sequential run would. The
/// thread count is rayon's (`RAYON_NUM_THREADS`).
///
/// Nothing else allocated here grows with `units`: the caller reserves `results` beforehand,
/// so that a count too large for memory is its error to report, not an abort.
pub fn run_units<R, T>(
    gen: &mut Generator,
    program: &[Segment],
    units: usize,
    results: &mut Vec<R>,
    init: impl Fn() -> T + Sync,
    work: impl Fn(&mut T, &[u32]) -> R + Sync,
) where
    R: Send,
{
    let per_unit = draws_per_unit(program).max(1);
    let threads = rayon::current_num_threads().max(1);
    let by_rejections = TARGET_REJECTIONS_PER_WINDOW / rejections_per_unit(program).max(1e-300);
    let by_size = (MAX_DRAWS_PER_WINDOW / per_unit) as f64;
    let window = by_rejections.min(by_size).max(1.0) as usize;
    let parts = threads.min((window as u64 * per_unit / MIN_DRAWS_PER_PART) as usize).max(1);
    run_windows(gen, program, units, window, parts, results, init, work);
}

const STOP: usize = usize::MAX;

/// Windows are short (tens of microseconds), so workers wait by spinning rather than
/// sleeping: waking a parked thread costs more than a window's work on a small VM.
fn wait_for(mut ready: impl FnMut() -> bool) {
    let mut spins = 0u32;
    while !ready() {
        if spins < 1 << 16 {
            std::hint::spin_loop();
            spins += 1;
        } else {
            std::thread::yield_now();
        }
    }
}

/// Shared between the coordinating thread (part 0 of every window, and the checks) and the
/// helpers (part `h` of every window).
struct Board<R> {
    /// 1 + index of the window now published, or `STOP`.
    window: AtomicUsize,
    base: Mutex<Option<Generator>>,
    slots: Vec<Mutex<Option<std::thread::Result<Part<R>>>>>,
    finished: Vec<AtomicUsize>,
}

/// Stops the helpers however the coordinator leaves (including by panicking).
struct StopOnDrop<'a>(&'a AtomicUsize);

impl Drop for StopOnDrop<'_> {
    fn drop(&mut self) {
        self.0.store(STOP, Ordering::Release);
    }
}

fn part_bounds(window_units: usize, parts: usize, p: usize) -> (usize, usize) {
    (p * window_units / parts, (p + 1) * window_units / parts)
}

/// `run_units` with explicit window (units per window) and parts per window.
#[allow(clippy::too_many_arguments)]
fn run_windows<R, T>(
    gen: &mut Generator,
    program: &[Segment],
    units: usize,
    window: usize,
    parts: usize,
    results: &mut Vec<R>,
    init: impl Fn() -> T + Sync,
    work: impl Fn(&mut T, &[u32]) -> R + Sync,
) where
    R: Send,
{
    let mut coordinator = Worker::new(program, &init);
    if parts <= 1 || units <= 1 {
        *gen = coordinator.run(gen.clone(), program, units, &work, results);
        return;
    }
    let per_unit = draws_per_unit(program);
    let window_size = |w: usize| window.min(units - w * window);
    let board = Board {
        window: AtomicUsize::new(0),
        base: Mutex::new(None),
        slots: (0..parts).map(|_| Mutex::new(None)).collect(),
        finished: (0..parts).map(|_| AtomicUsize::new(0)).collect(),
    };
    std::thread::scope(|scope| {
        for h in 1..parts {
            let (board, window_size, init, work) = (&board, &window_size, &init, &work);
            scope.spawn(move || {
                let mut worker = Worker::new(program, init);
                let mut seen = 0;
                loop {
                    wait_for(|| board.window.load(Ordering::Acquire) != seen);
                    seen = board.window.load(Ordering::Acquire);
                    if seen == STOP {
                        return;
                    }
                    let base = board.base.lock().unwrap().clone().expect("window published without a base");
                    let (lo, hi) = part_bounds(window_size(seen - 1), parts, h);
                    let outcome = catch_unwind(AssertUnwindSafe(|| {
                        let from = base.skip_u32(lo as u64 * per_unit);
                        let start = from.taken_u32();
                        let mut results = Vec::with_capacity(hi - lo);
                        let end = worker.run(from, program, hi - lo, work, &mut results);
                        Part { start, results, end }
                    }));
                    *board.slots[h].lock().unwrap() = Some(outcome);
                    board.finished[h].store(seen, Ordering::Release);
                }
            });
        }
        let _stop = StopOnDrop(&board.window);
        for w in 0..units.div_ceil(window) {
            let size = window_size(w);
            let base = gen.clone();
            *board.base.lock().unwrap() = Some(base.clone());
            board.window.store(w + 1, Ordering::Release);
            let (lo, hi) = part_bounds(size, parts, 0);
            let mut end = coordinator.run(base, program, hi - lo, &work, results);
            for h in 1..parts {
                wait_for(|| board.finished[h].load(Ordering::Acquire) == w + 1);
                let part = match board.slots[h].lock().unwrap().take().expect("finished part without a result") {
                    Ok(part) => part,
                    Err(panic) => std::panic::resume_unwind(panic),
                };
                end = if part.start == end.taken_u32() {
                    results.extend(part.results);
                    part.end
                } else {
                    let (lo, hi) = part_bounds(size, parts, h);
                    coordinator.run(end, program, hi - lo, &work, results)
                };
            }
            *gen = end;
        }
    });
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
        let program =
            [Segment { n: (1u64 << 31) + 1, count: 3 }, Segment { n: 1, count: 2 }, Segment { n: 7, count: 5 }];
        for threads in [1, 2, 3] {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            let (want, want_gen) = sequential(42, &program, 5000);
            let mut gen = Generator::from_seed(42);
            let mut got = Vec::new();
            pool.install(|| run_units(&mut gen, &program, 5000, &mut got, || (), |_, d| d.to_vec()));
            assert_eq!(got, want);
            assert_eq!(gen, want_gen);
            // Small windows split across parts: most guessed starts are wrong and get redone.
            let mut gen = Generator::from_seed(42);
            let mut got = vec![vec![7]];
            pool.install(|| run_windows(&mut gen, &program, 5000, 37, 3, &mut got, || (), |_, d| d.to_vec()));
            assert_eq!(got[0], [7], "appends after what results held");
            assert_eq!(got[1..], want);
            assert_eq!(gen, want_gen);
        }
    }
}
