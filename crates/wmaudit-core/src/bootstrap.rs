//! The protocol's bootstrap schemes, each equal bit for bit to its NumPy reference
//! (`wmaudit.stats.reference`): state-clustered, bank-stratified, and crossed seed × state.

use crate::error::{require_finite, require_nonempty, reserve, Error, InvalidInput, OutOfMemory, Result};
use crate::quantile::{check_level, quantile_sorted};
use crate::reduce::{mean, mean_columns, mean_gather, mean_gather_sequential, mean_rows};
use crate::rng::{run_units, Generator, SeedSequence, Segment, RNG_IDENTITY};

/// A borrowed C-contiguous float64 array with its shape.
#[derive(Debug, Clone, Copy)]
pub struct ArrayView<'a> {
    pub data: &'a [f64],
    pub shape: &'a [usize],
}

impl<'a> ArrayView<'a> {
    pub fn new(data: &'a [f64], shape: &'a [usize]) -> Self {
        Self { data, shape }
    }
}

/// Quantile levels of a bootstrap summary: the two-sided interval and the one-sided upper
/// bound at `1 - alpha / family_size` (Bonferroni).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Levels {
    pub low: f64,
    pub high: f64,
    pub upper: f64,
}

impl Levels {
    pub fn new(interval: (f64, f64), alpha: f64, family_size: u64) -> Result<Self> {
        check_level("interval", interval.0)?;
        check_level("interval", interval.1)?;
        if interval.0 > interval.1 {
            return Err(InvalidInput::new(
                "interval",
                format!("low level {} exceeds high level {}", interval.0, interval.1),
            ));
        }
        if !(alpha > 0.0 && alpha < 1.0) {
            return Err(InvalidInput::new("alpha", format!("must lie in (0, 1), got {alpha}")));
        }
        if family_size < 1 {
            return Err(InvalidInput::new("family_size", "must be at least 1"));
        }
        Ok(Self { low: interval.0, high: interval.1, upper: 1.0 - alpha / family_size as f64 })
    }
}

impl Default for Levels {
    fn default() -> Self {
        Self { low: 0.025, high: 0.975, upper: 1.0 - 0.05 }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Scheme {
    Clustered,
    Stratified,
    Crossed,
}

impl Scheme {
    pub fn name(self) -> &'static str {
        match self {
            Scheme::Clustered => "state-clustered",
            Scheme::Stratified => "bank-stratified",
            Scheme::Crossed => "crossed-seed-state",
        }
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct BootstrapSummary {
    pub scheme: Scheme,
    pub point: f64,
    pub low: f64,
    pub high: f64,
    pub upper: f64,
    pub replicates: Vec<f64>,
    pub reps: usize,
    pub rng: &'static str,
}

/// Room for the replicates and for their sorted copy, reserved before any is drawn.
struct Buffers {
    replicates: Vec<f64>,
    sorted: Vec<f64>,
}

impl Buffers {
    fn reserve(reps: usize) -> Result<Self, OutOfMemory> {
        Ok(Self {
            replicates: reserve("reps", reps, "the replicates")?,
            sorted: reserve("reps", reps, "the sorted replicates")?,
        })
    }
}

fn summarize(scheme: Scheme, point: f64, buffers: Buffers, levels: Levels) -> BootstrapSummary {
    let Buffers { replicates, mut sorted } = buffers;
    sorted.extend_from_slice(&replicates);
    sorted.sort_unstable_by(f64::total_cmp);
    BootstrapSummary {
        scheme,
        point,
        low: quantile_sorted(&sorted, levels.low),
        high: quantile_sorted(&sorted, levels.high),
        upper: quantile_sorted(&sorted, levels.upper),
        reps: replicates.len(),
        replicates,
        rng: RNG_IDENTITY,
    }
}

fn check_reps(reps: usize) -> Result<()> {
    if reps < 1 {
        Err(InvalidInput::new("reps", "must be at least 1"))
    } else {
        Ok(())
    }
}

fn check_array(argument: &str, view: ArrayView) -> Result<()> {
    let expected: usize = view.shape.iter().product();
    if expected != view.data.len() {
        return Err(InvalidInput::new(
            argument,
            format!("shape {:?} does not match {} values", view.shape, view.data.len()),
        ));
    }
    if view.shape.contains(&0) {
        return Err(InvalidInput::new(argument, format!("is empty (shape {:?})", view.shape)));
    }
    if u64::try_from(view.data.len()).map_or(true, |n| n > u64::from(u32::MAX)) {
        return Err(InvalidInput::new(argument, "has more than 2^32 - 1 entries"));
    }
    require_finite(argument, view.data)
}

/// State effects of a `(n_states,)` or `(n_seeds, n_states, n_tasks)` array:
/// `effects.mean(axis=2).mean(axis=0)` for the latter.
pub fn state_effects(argument: &str, view: ArrayView) -> Result<Vec<f64>> {
    check_array(argument, view)?;
    match *view.shape {
        [_] => Ok(view.data.to_vec()),
        [_, states, tasks] => Ok(mean_columns(&mean_rows(view.data, tasks), states)),
        _ => Err(InvalidInput::new(
            argument,
            format!("must be 1-D (n_states,) or 3-D (n_seeds, n_states, n_tasks), got shape {:?}", view.shape),
        )),
    }
}

/// `(n_seeds, n_states)` seed-by-state effects of a 2-D array, or of a 3-D one with tasks averaged.
pub fn seed_state_effects(argument: &str, view: ArrayView) -> Result<(usize, usize, Vec<f64>)> {
    check_array(argument, view)?;
    match *view.shape {
        [seeds, states] => Ok((seeds, states, view.data.to_vec())),
        [seeds, states, tasks] => Ok((seeds, states, mean_rows(view.data, tasks))),
        _ => Err(InvalidInput::new(
            argument,
            format!("must be 2-D (n_seeds, n_states) or 3-D (n_seeds, n_states, n_tasks), got shape {:?}", view.shape),
        )),
    }
}

/// State-clustered bootstrap of the mean state effect.
pub fn clustered(
    effects: ArrayView,
    reps: usize,
    seed: &SeedSequence,
    levels: Levels,
) -> Result<BootstrapSummary, Error> {
    check_reps(reps)?;
    let state = state_effects("effects", effects)?;
    let mut buffers = Buffers::reserve(reps)?;
    let n = state.len();
    let mut gen = Generator::from_seed_sequence(seed);
    let program = [Segment { n: n as u64, count: n }];
    run_units(&mut gen, &program, reps, &mut buffers.replicates, || (), |_, idx| mean_gather(&state, idx));
    Ok(summarize(Scheme::Clustered, mean(&state), buffers, levels))
}

/// State-clustered bootstraps of several effect arrays over the same states, on one draw of
/// resamples: the indices depend only on the seed and the state count, so each summary equals
/// [`clustered`] of that array alone with the same seed, bit for bit, at one draw's cost.
pub fn clustered_many(
    effects: &[ArrayView],
    reps: usize,
    seed: &SeedSequence,
    levels: &[Levels],
) -> Result<Vec<BootstrapSummary>, Error> {
    check_reps(reps)?;
    require_nonempty("effects", effects.len())?;
    if levels.len() != effects.len() {
        return Err(InvalidInput::new(
            "levels",
            format!("{} level sets for {} effect arrays", levels.len(), effects.len()),
        )
        .into());
    }
    let states: Vec<Vec<f64>> =
        effects.iter().enumerate().map(|(j, v)| state_effects(&format!("effects[{j}]"), *v)).collect::<Result<_>>()?;
    let n = states[0].len();
    if let Some((j, s)) = states.iter().enumerate().find(|(_, s)| s.len() != n) {
        return Err(InvalidInput::new(
            format!("effects[{j}]"),
            format!("has {} states, effects[0] has {n}: one resample needs one state count", s.len()),
        )
        .into());
    }
    let mut buffers: Vec<Buffers> = (0..states.len()).map(|_| Buffers::reserve(reps)).collect::<Result<_, _>>()?;
    let mut rows: Vec<Vec<f64>> = reserve("reps", reps, "the replicates of every array")?;
    let mut gen = Generator::from_seed_sequence(seed);
    let program = [Segment { n: n as u64, count: n }];
    run_units(
        &mut gen,
        &program,
        reps,
        &mut rows,
        || (),
        |_, idx| states.iter().map(|s| mean_gather(s, idx)).collect(),
    );
    for row in &rows {
        for (b, &value) in buffers.iter_mut().zip(row) {
            b.replicates.push(value);
        }
    }
    drop(rows);
    Ok(buffers
        .into_iter()
        .zip(&states)
        .zip(levels)
        .map(|((b, s), &l)| summarize(Scheme::Clustered, mean(s), b, l))
        .collect())
}

fn check_banks(banks: &[ArrayView]) -> Result<()> {
    require_nonempty("banks", banks.len())
}

/// Bank-stratified bootstrap: states resampled within each bank, banks weighted equally.
pub fn stratified(
    banks: &[ArrayView],
    reps: usize,
    seed: &SeedSequence,
    levels: Levels,
) -> Result<BootstrapSummary, Error> {
    check_reps(reps)?;
    check_banks(banks)?;
    let states: Vec<Vec<f64>> =
        banks.iter().enumerate().map(|(b, v)| state_effects(&format!("banks[{b}]"), *v)).collect::<Result<_>>()?;
    let mut buffers = Buffers::reserve(reps)?;
    let program: Vec<Segment> = states.iter().map(|s| Segment { n: s.len() as u64, count: s.len() }).collect();
    let mut gen = Generator::from_seed_sequence(seed);
    run_units(
        &mut gen,
        &program,
        reps,
        &mut buffers.replicates,
        || vec![0.0f64; states.len()],
        |bank_means, idx| {
            let mut at = 0;
            for (slot, s) in bank_means.iter_mut().zip(&states) {
                *slot = mean_gather(s, &idx[at..at + s.len()]);
                at += s.len();
            }
            mean(bank_means)
        },
    );
    let point = mean(&states.iter().map(|s| mean(s)).collect::<Vec<_>>());
    Ok(summarize(Scheme::Stratified, point, buffers, levels))
}

/// Crossed bootstrap: seed positions resampled once per replicate and shared by all banks; in
/// each bank one state-index vector shared by all sampled seeds.
pub fn crossed(
    banks: &[ArrayView],
    reps: usize,
    seed: &SeedSequence,
    levels: Levels,
) -> Result<BootstrapSummary, Error> {
    check_reps(reps)?;
    check_banks(banks)?;
    let matrices: Vec<(usize, usize, Vec<f64>)> =
        banks.iter().enumerate().map(|(b, v)| seed_state_effects(&format!("banks[{b}]"), *v)).collect::<Result<_>>()?;
    let seeds = matrices[0].0;
    if let Some((b, m)) = matrices.iter().enumerate().find(|(_, m)| m.0 != seeds) {
        return Err(InvalidInput::new(
            "banks",
            format!("every bank needs the same number of seeds: banks[0] has {seeds}, banks[{b}] has {}", m.0),
        )
        .into());
    }
    let mut buffers = Buffers::reserve(reps)?;
    let mut program = vec![Segment { n: seeds as u64, count: seeds }];
    program.extend(matrices.iter().map(|m| Segment { n: m.1 as u64, count: m.1 }));
    let mut gen = Generator::from_seed_sequence(seed);
    run_units(
        &mut gen,
        &program,
        reps,
        &mut buffers.replicates,
        || (vec![0.0f64; seeds], vec![0.0f64; matrices.len()]),
        |(row_means, bank_means), idx| {
            let (seed_idx, mut rest) = idx.split_at(seeds);
            for ((states, cols, data), bank_slot) in
                matrices.iter().map(|m| (m.1, m.1, &m.2)).zip(bank_means.iter_mut())
            {
                let (state_idx, tail) = rest.split_at(states);
                rest = tail;
                // NumPy's `E[s][:, v]` is Fortran-ordered, so with more than one seed its row
                // means accumulate state by state rather than pairwise.
                let row_mean = if seeds == 1 { mean_gather } else { mean_gather_sequential };
                for (slot, &r) in row_means.iter_mut().zip(seed_idx) {
                    let row = &data[r as usize * cols..(r as usize + 1) * cols];
                    *slot = row_mean(row, state_idx);
                }
                *bank_slot = mean(row_means);
            }
            mean(bank_means)
        },
    );
    let point = mean(&matrices.iter().map(|(_, s, d)| mean(&mean_rows(d, *s))).collect::<Vec<_>>());
    Ok(summarize(Scheme::Crossed, point, buffers, levels))
}
