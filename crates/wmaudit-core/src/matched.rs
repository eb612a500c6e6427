//! The matched-count random routing benchmark: for each draw and each checkpoint seed, route
//! exactly `counts[r]` rows chosen uniformly without replacement to Full
//! (`rng.choice(N_r, size=counts[r], replace=False)`), and average the routed cost over rows
//! and then over seeds.
//!
//! The draws of one generator are inherently sequential, and for `choice` rejections are too
//! frequent to guess stream offsets, so one thread replays the generator (cheap: one Lemire
//! step per swap) while a thread pool evaluates the routed costs of the chunk before.

use std::sync::Mutex;

use rayon::prelude::*;

use crate::error::{require_finite, require_nonempty, reserve, Error, InvalidInput, OutOfMemory, Result};
use crate::reduce::{mean, mean_select};
use crate::rng::{uses_tail_shuffle, Generator, SeedSequence, RNG_IDENTITY};

#[derive(Debug, Clone, PartialEq)]
pub struct MatchedCountResult {
    pub draw_costs: Vec<f64>,
    pub expected_cost: f64,
    pub tail_fraction: f64,
    pub candidate_cost: f64,
    pub draws: usize,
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

    /// The bounded draws the sampler consumes, in order; the ones that decide the chosen
    /// set are appended to `out`, which needs room for `draws_consumed` more.
    fn record_draws(&self, gen: &mut Generator, out: &mut Vec<u32>) {
        let n = self.rows();
        let size = self.count;
        let at = out.len();
        let kept = at + self.draws_recorded();
        out.resize(at + self.draws_consumed(), 0);
        let (recorded, discarded) = out[at..].split_at_mut(kept - at);
        if self.tail_shuffle {
            // Swap targets for positions n-1 down to first, each from [0, i].
            gen.lemire_batch(recorded, |k| (n - k) as u64);
        } else {
            // Floyd: for j in n-size .. n a draw from [0, j]; j = 0 consumes nothing.
            let skip = usize::from(n == size && size > 0);
            gen.lemire_batch(&mut recorded[skip..], |k| (n - size + skip + k + 1) as u64);
            // The final shuffle reorders the sample without changing the chosen set, but
            // its draws (positions size-1 down to 1) still advance the stream; they are
            // drawn past the recorded ones and cut off.
            gen.lemire_batch(discarded, |k| (size - k) as u64);
        }
        out.truncate(kept);
    }

    /// The draws recorded, plus those of Floyd's final shuffle.
    fn draws_consumed(&self) -> usize {
        if self.tail_shuffle {
            self.draws_recorded()
        } else {
            self.count + self.count.saturating_sub(1)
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

/// Per-thread buffers reused across draws: the shuffled `arange`, a visited set for Floyd's
/// algorithm, and the escalation mask.
struct Scratch {
    /// `epoch << 32 | value` for positions written during the current epoch; any other entry
    /// means the position still holds its own index. A new epoch per use replaces a reset pass.
    perm: Vec<u64>,
    epoch: u32,
    seen: std::collections::HashSet<u32>,
    /// `0xFF` where the row goes to Full, else 0 (a byte mask; see `mean_select`).
    escalate: Vec<u8>,
}

impl Scratch {
    fn new(seeds: &[SeedRows]) -> Result<Self, OutOfMemory> {
        let widest = seeds.iter().map(SeedRows::rows).max().unwrap_or(0);
        let floyd = seeds.iter().filter(|s| !s.tail_shuffle).map(|s| s.count).max().unwrap_or(0);
        let mut perm = reserve("cost_medium", widest, "a worker's permutation")?;
        perm.resize(widest, 0);
        let mut escalate = reserve("cost_medium", widest, "a worker's escalation mask")?;
        escalate.resize(widest, 0);
        let mut seen = std::collections::HashSet::new();
        seen.try_reserve(floyd).map_err(|_| OutOfMemory::of::<u32>("counts", floyd, "a worker's sampled rows"))?;
        Ok(Self { perm, epoch: 0, seen, escalate })
    }

    fn next_epoch(&mut self) {
        if self.epoch == u32::MAX {
            self.perm.fill(0);
            self.epoch = 0;
        }
        self.epoch += 1;
    }

    /// Mark the rows the recorded draws send to Full in `self.escalate[..n]`.
    fn mark_sample(&mut self, rows: &SeedRows, draws: &[u32]) {
        let n = rows.rows();
        let size = rows.count;
        if rows.tail_shuffle {
            self.next_epoch();
        }
        let escalate = &mut self.escalate[..n];
        if rows.tail_shuffle {
            // Step i swaps positions i and j <= i and never touches position i again, so the
            // value it leaves there (a sampled row) is final and need not be stored.
            let first = n.saturating_sub(size).max(1);
            let mark_sampled = size <= n / 2;
            if !mark_sampled {
                escalate.fill(FULL);
            }
            let (perm, tag) = (&mut self.perm[..n], u64::from(self.epoch) << 32);
            let at = |perm: &[u64], p: usize| {
                let entry = perm[p];
                if entry >> 32 == tag >> 32 {
                    entry as u32
                } else {
                    p as u32
                }
            };
            for (i, &j) in (first..n).rev().zip(draws) {
                let j = j as usize;
                let at_i = at(perm, i);
                let at_j = at(perm, j);
                perm[j] = tag | u64::from(at_i);
                if mark_sampled {
                    escalate[at_j as usize] = FULL;
                }
            }
            if !mark_sampled {
                // Positions below n - size hold the rows left to Medium.
                for p in 0..n - size {
                    escalate[at(perm, p) as usize] = 0;
                }
            }
        } else {
            self.seen.clear();
            for (j, &val) in ((n - size) as u32..n as u32).zip(draws) {
                let pick = if self.seen.insert(val) {
                    val
                } else {
                    self.seen.insert(j);
                    j
                };
                escalate[pick as usize] = FULL;
            }
        }
    }

    /// `routed.mean()` of the routed cost vector of one seed and draw.
    fn routed_mean(&mut self, rows: &SeedRows, draws: &[u32]) -> f64 {
        self.mark_sample(rows, draws);
        let n = rows.rows();
        let value = mean_select(&self.escalate[..n], rows.full, rows.medium);
        self.escalate[..n].fill(0);
        value
    }
}

const DRAWS_PER_CHUNK: usize = 64;
const FULL: u8 = 0xFF;

/// Costs of draws `draws` of a chunk, priced seed by seed so that one seed's arrays stay in
/// cache across the draws.
fn price_draws(
    scratch: &mut Scratch,
    seeds: &[SeedRows],
    recorded: &[u32],
    per_draw: usize,
    draws: std::ops::Range<usize>,
) -> Vec<f64> {
    let mut per_seed = vec![vec![0.0f64; seeds.len()]; draws.len()];
    let mut at = 0;
    for (r, rows) in seeds.iter().enumerate() {
        let k = rows.draws_recorded();
        for (slot, d) in per_seed.iter_mut().zip(draws.clone()) {
            let start = d * per_draw + at;
            slot[r] = scratch.routed_mean(rows, &recorded[start..start + k]);
        }
        at += k;
    }
    per_seed.iter().map(|v| mean(v)).collect()
}

pub fn matched_count(
    cost_medium: &[&[f64]],
    cost_full: &[&[f64]],
    counts: &[u64],
    candidate_cost: f64,
    draws: usize,
    seed: &SeedSequence,
) -> Result<MatchedCountResult, Error> {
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
        )
        .into());
    }
    if draws < 1 {
        return Err(InvalidInput::new("draws", "must be at least 1").into());
    }
    if !candidate_cost.is_finite() {
        return Err(InvalidInput::new("candidate_cost", format!("must be finite, got {candidate_cost}")).into());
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
            )
            .into());
        }
        if medium.len() > u32::MAX as usize {
            return Err(InvalidInput::new(format!("cost_medium[{r}]"), "has more than 2^32 - 1 rows").into());
        }
        if count > medium.len() as u64 {
            return Err(InvalidInput::new(
                format!("counts[{r}]"),
                format!("{count} exceeds the {} rows of seed {r}", medium.len()),
            )
            .into());
        }
        seeds.push(SeedRows {
            medium,
            full,
            count: count as usize,
            tail_shuffle: uses_tail_shuffle(medium.len() as u64, count),
        });
    }

    let per_draw: usize = seeds.iter().map(SeedRows::draws_recorded).sum();
    let longest_chunk = DRAWS_PER_CHUNK.min(draws);
    // Every buffer of the run, reserved before the first draw: the costs, two chunks of
    // recorded draws (the one priced, the one recorded meanwhile), and one scratch per part.
    let mut draw_costs = reserve("draws", draws, "the draw costs")?;
    let chunk_room = (longest_chunk * per_draw)
        .saturating_add(seeds.iter().map(|s| s.draws_consumed() - s.draws_recorded()).max().unwrap_or(0));
    let mut recorded = reserve::<u32>("counts", chunk_room, "a chunk of recorded draws")?;
    let mut upcoming = reserve::<u32>("counts", chunk_room, "a chunk of recorded draws")?;
    // More parts than threads, so work stealing evens out the thread that also records.
    let scratches: Vec<Mutex<Scratch>> = (0..(4 * rayon::current_num_threads().max(1)).min(longest_chunk))
        .map(|_| Scratch::new(&seeds).map(Mutex::new))
        .collect::<Result<_, _>>()?;
    let record_chunk = |gen: &mut Generator, chunk: usize, out: &mut Vec<u32>| {
        out.clear();
        for _ in 0..chunk {
            for rows in &seeds {
                rows.record_draws(gen, out);
            }
        }
    };
    let mut gen = Generator::from_seed_sequence(seed);
    record_chunk(&mut gen, longest_chunk, &mut recorded);
    let mut done = 0;
    while done < draws {
        let chunk = DRAWS_PER_CHUNK.min(draws - done);
        let following = (draws - done - chunk).min(DRAWS_PER_CHUNK);
        // Record the next chunk's draws while the pool prices this one.
        let (costs, ()) = rayon::join(
            || {
                let parts = scratches.len().min(chunk);
                (0..parts)
                    .into_par_iter()
                    .map(|p| {
                        let mut scratch = scratches[p].lock().unwrap();
                        price_draws(
                            &mut scratch,
                            &seeds,
                            &recorded,
                            per_draw,
                            p * chunk / parts..(p + 1) * chunk / parts,
                        )
                    })
                    .collect::<Vec<_>>()
                    .concat()
            },
            || record_chunk(&mut gen, following, &mut upcoming),
        );
        draw_costs.extend(costs);
        std::mem::swap(&mut recorded, &mut upcoming);
        done += chunk;
    }
    let at_or_below = draw_costs.iter().filter(|&&c| c <= candidate_cost).count();
    Ok(MatchedCountResult {
        expected_cost: mean(&draw_costs),
        tail_fraction: (1 + at_or_below) as f64 / (draws + 1) as f64,
        candidate_cost,
        draw_costs,
        draws,
        rng: RNG_IDENTITY,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn mask_after(scratch: &mut Scratch, rows: &SeedRows, draws: &[u32]) -> Vec<u8> {
        scratch.mark_sample(rows, draws);
        let mask = scratch.escalate[..rows.rows()].to_vec();
        scratch.escalate.fill(0);
        mask
    }

    #[test]
    fn epoch_wrap_keeps_the_permutation_identity() {
        let (medium, full) = (vec![0.0; 20_000], vec![1.0; 20_000]);
        for count in [3_000, 15_000] {
            let rows = SeedRows { medium: &medium, full: &full, count, tail_shuffle: true };
            let mut gen = Generator::from_seed(9);
            let mut draws = Vec::new();
            rows.record_draws(&mut gen, &mut draws);
            let mut fresh = Scratch::new(std::slice::from_ref(&rows)).unwrap();
            let want = mask_after(&mut fresh, &rows, &draws);
            assert_eq!(want.iter().filter(|&&m| m == FULL).count(), count);
            let mut wrapping = Scratch::new(std::slice::from_ref(&rows)).unwrap();
            wrapping.epoch = u32::MAX - 1;
            for _ in 0..3 {
                assert_eq!(mask_after(&mut wrapping, &rows, &draws), want);
            }
        }
    }
}
