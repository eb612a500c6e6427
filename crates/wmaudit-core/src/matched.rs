//! The matched-count random routing benchmark: for each draw and each checkpoint seed, route
//! exactly `counts[r]` rows chosen uniformly without replacement to Full
//! (`rng.choice(N_r, size=counts[r], replace=False)`), and average the routed cost over rows
//! and then over seeds.
//!
//! The draws of one generator are inherently sequential, and for `choice` rejections are too
//! frequent to guess stream offsets, so one thread replays the generator (cheap: one Lemire
//! step per swap) while a thread pool evaluates the routed costs of the chunk before.

use rayon::prelude::*;

use crate::error::{require_finite, require_nonempty, InvalidInput, Result};
use crate::reduce::{mean, sum};
use crate::rng::{uses_tail_shuffle, Generator, RNG_IDENTITY};

#[derive(Debug, Clone, PartialEq)]
pub struct MatchedCountResult {
    pub draw_costs: Vec<f64>,
    pub expected_cost: f64,
    pub tail_fraction: f64,
    pub candidate_cost: f64,
    pub draws: usize,
    pub seed: u128,
    pub rng: &'static str,
}

struct SeedRows<'a> {
    medium: &'a [f64],
    full: &'a [f64],
    count: usize,
    tail_shuffle: bool,
}

impl SeedRows<'_> {
    fn rows(&self) -> usize {
        self.medium.len()
    }

    /// Raw bounded draws the sampler consumes, in order, recorded as values.
    fn record_draws(&self, gen: &mut Generator, out: &mut Vec<u32>) {
        let n = self.rows() as u64;
        let size = self.count as u64;
        if self.tail_shuffle {
            let first = n.saturating_sub(size).max(1);
            for i in (first..n).rev() {
                out.push(gen.bounded_inclusive(i) as u32);
            }
        } else {
            for j in (n - size)..n {
                out.push(gen.bounded_inclusive(j) as u32);
            }
            // The final shuffle reorders the sample without changing the chosen set, but
            // its draws still advance the stream.
            for i in (1..size).rev() {
                gen.bounded_inclusive(i);
            }
        }
    }

    fn draws_recorded(&self) -> usize {
        let n = self.rows();
        if self.tail_shuffle {
            n - n.saturating_sub(self.count).max(1)
        } else {
            self.count
        }
    }
}

/// Per-thread buffers reused across draws: a permutation, an optional visited set and
/// a copy of each seed's costs that is patched, summed and restored.
struct Scratch {
    perm: Vec<u32>,
    touched: Vec<u32>,
    seen: std::collections::HashSet<u32>,
    chosen: Vec<u32>,
    routed_medium: Vec<Vec<f64>>,
    routed_full: Vec<Vec<f64>>,
}

impl Scratch {
    fn new(seeds: &[SeedRows]) -> Self {
        let widest = seeds.iter().map(SeedRows::rows).max().unwrap_or(0);
        Self {
            perm: (0..widest as u32).collect(),
            touched: Vec::new(),
            seen: Default::default(),
            chosen: Vec::new(),
            routed_medium: seeds.iter().map(|s| s.medium.to_vec()).collect(),
            routed_full: seeds.iter().map(|s| s.full.to_vec()).collect(),
        }
    }

    /// Mean routed cost for one seed given the recorded draws.
    fn routed_mean(&mut self, r: usize, rows: &SeedRows, draws: &[u32]) -> f64 {
        let n = rows.rows();
        let size = rows.count;
        self.chosen.clear();
        if rows.tail_shuffle {
            let first = n.saturating_sub(size).max(1);
            for (i, &j) in (first..n).rev().zip(draws) {
                self.perm.swap(i, j as usize);
                self.touched.push(i as u32);
                self.touched.push(j);
            }
            // The sample is what ends up at positions n - size ..; the rest is not chosen.
            let (rest, sample) = self.perm[..n].split_at(n - size);
            if size <= n / 2 {
                self.chosen.extend_from_slice(sample);
            } else {
                self.chosen.extend_from_slice(rest);
            }
            for &t in &self.touched {
                self.perm[t as usize] = t;
            }
            self.touched.clear();
        } else {
            self.seen.clear();
            for (j, &val) in ((n - size) as u32..n as u32).zip(draws) {
                let pick = if self.seen.insert(val) { val } else {
                    self.seen.insert(j);
                    j
                };
                self.chosen.push(pick);
            }
        }
        // Floyd's branch only runs when size <= n / 50, so `chosen` is the sample there.
        let from_medium = !rows.tail_shuffle || size <= n / 2;
        let (work, patch) = if from_medium {
            (&mut self.routed_medium[r], rows.full)
        } else {
            (&mut self.routed_full[r], rows.medium)
        };
        for &c in &self.chosen {
            work[c as usize] = patch[c as usize];
        }
        let value = sum(work) / n as f64;
        let original = if from_medium { rows.medium } else { rows.full };
        for &c in &self.chosen {
            work[c as usize] = original[c as usize];
        }
        value
    }
}

const DRAWS_PER_CHUNK: usize = 64;

pub fn matched_count(
    cost_medium: &[&[f64]],
    cost_full: &[&[f64]],
    counts: &[u64],
    candidate_cost: f64,
    draws: usize,
    seed: u128,
) -> Result<MatchedCountResult> {
    require_nonempty("cost_medium", cost_medium.len())?;
    if cost_full.len() != cost_medium.len() || counts.len() != cost_medium.len() {
        return Err(InvalidInput::new(
            "counts",
            format!(
                "cost_medium, cost_full and counts need one entry per seed: got {}, {} and {}",
                cost_medium.len(),
                cost_full.len(),
                counts.len()
            ),
        ));
    }
    if draws < 1 {
        return Err(InvalidInput::new("draws", "must be at least 1"));
    }
    if !candidate_cost.is_finite() {
        return Err(InvalidInput::new("candidate_cost", format!("must be finite, got {candidate_cost}")));
    }
    let mut seeds = Vec::with_capacity(counts.len());
    for (r, ((&medium, &full), &count)) in cost_medium.iter().zip(cost_full).zip(counts).enumerate() {
        require_nonempty(&format!("cost_medium[{r}]"), medium.len())?;
        require_finite(&format!("cost_medium[{r}]"), medium)?;
        require_finite(&format!("cost_full[{r}]"), full)?;
        if full.len() != medium.len() {
            return Err(InvalidInput::new(
                format!("cost_full[{r}]"),
                format!("has {} rows but cost_medium[{r}] has {}", full.len(), medium.len()),
            ));
        }
        if medium.len() > u32::MAX as usize {
            return Err(InvalidInput::new(format!("cost_medium[{r}]"), "has more than 2^32 - 1 rows"));
        }
        if count > medium.len() as u64 {
            return Err(InvalidInput::new(
                format!("counts[{r}]"),
                format!("{count} exceeds the {} rows of seed {r}", medium.len()),
            ));
        }
        seeds.push(SeedRows { medium, full, count: count as usize, tail_shuffle: uses_tail_shuffle(medium.len() as u64, count) });
    }

    let per_draw: usize = seeds.iter().map(SeedRows::draws_recorded).sum();
    let mut gen = Generator::from_seed(seed);
    let mut draw_costs = Vec::with_capacity(draws);
    let mut next: Option<Vec<u32>> = None;
    let record_chunk = |gen: &mut Generator, chunk: usize| {
        let mut recorded = Vec::with_capacity(chunk * per_draw);
        for _ in 0..chunk {
            for rows in &seeds {
                rows.record_draws(gen, &mut recorded);
            }
        }
        recorded
    };
    let mut done = 0;
    while done < draws {
        let chunk = DRAWS_PER_CHUNK.min(draws - done);
        let recorded = next.take().unwrap_or_else(|| record_chunk(&mut gen, chunk));
        let following = (draws - done - chunk).min(DRAWS_PER_CHUNK);
        // Record the next chunk's draws while the pool prices this one.
        let (costs, upcoming) = rayon::join(
            || {
                (0..chunk)
                    .into_par_iter()
                    .map_init(
                        || Scratch::new(&seeds),
                        |scratch, d| {
                            let one_draw = &recorded[d * per_draw..(d + 1) * per_draw];
                            let mut at = 0;
                            let per_seed: Vec<f64> = seeds
                                .iter()
                                .enumerate()
                                .map(|(r, rows)| {
                                    let k = rows.draws_recorded();
                                    let value = scratch.routed_mean(r, rows, &one_draw[at..at + k]);
                                    at += k;
                                    value
                                })
                                .collect();
                            mean(&per_seed)
                        },
                    )
                    .collect::<Vec<f64>>()
            },
            || (following > 0).then(|| record_chunk(&mut gen, following)),
        );
        draw_costs.extend(costs);
        next = upcoming;
        done += chunk;
    }
    let at_or_below = draw_costs.iter().filter(|&&c| c <= candidate_cost).count();
    Ok(MatchedCountResult {
        expected_cost: mean(&draw_costs),
        tail_fraction: (1 + at_or_below) as f64 / (draws + 1) as f64,
        candidate_cost,
        draw_costs,
        draws,
        seed,
        rng: RNG_IDENTITY,
    })
}
