//! Romano–Wolf stepdown over the joint bootstrap replicates of a family of comparisons, with
//! each comparison's replicates balanced through their own upper-tail ranks (Beran 1988), so
//! that every one-sided upper bound is a percentile of its own replicates, as Bonferroni's is.
//!
//! For comparison `j` and replicate `k`, `v[j][k] = #{l : y[j][l] >= y[j][k]}`. With the active
//! set `A`, the per-comparison tail level is the largest `a` whose family tail, the share of
//! replicates with `min_{j in A} v[j][k] <= a·R`, is at most `alpha`: `a = t / R` with
//! `t = s_K − 1`, `s` the sorted minima and `K = floor(alpha·R)`, or Bonferroni's `alpha / |A|`
//! where that is larger (it is always feasible: the union bound holds for the empirical measure),
//! and never above `alpha` (ties can make the ranks coarser than the levels; one comparison alone
//! is then exactly its unadjusted bound).
//! Each active bound is `quantile(y[j], 1 − a)`; a hypothesis `theta_j >= bound_j` is rejected
//! when its bound is strictly below `bound_j`, the rejected leave `A`, and the step repeats until
//! none is rejected. `a` only grows as `A` shrinks, so every bound is at most Bonferroni's at the
//! family size and the rejections are a superset of Bonferroni's.

use crate::error::{reserve, Error, InvalidInput, Result};
use crate::quantile::quantile_sorted;

/// Per comparison: the quantile level of its upper bound, the bound, the step that decided it
/// (1-based: the step it was rejected at, or the last step) and whether it was rejected.
#[derive(Debug, Clone, PartialEq)]
pub struct Stepdown {
    pub level: Vec<f64>,
    pub upper: Vec<f64>,
    pub step: Vec<u32>,
    pub rejected: Vec<bool>,
}

fn check(replicates: &[f64], members: usize, bounds: &[f64], alpha: f64) -> Result<usize> {
    if members == 0 {
        return Err(InvalidInput::new("replicates", "needs at least one comparison"));
    }
    if replicates.is_empty() || replicates.len() % members != 0 {
        return Err(InvalidInput::new(
            "replicates",
            format!(
                "must hold the same positive number of replicates per comparison, got {} values for {members}",
                replicates.len()
            ),
        ));
    }
    crate::error::require_finite("replicates", replicates)?;
    if bounds.len() != members {
        return Err(InvalidInput::new(
            "bounds",
            format!("needs one bound per comparison ({members}), got {}", bounds.len()),
        ));
    }
    if let Some(i) = bounds.iter().position(|b| b.is_nan()) {
        return Err(InvalidInput::new("bounds", format!("is NaN at index {i}")));
    }
    if !(alpha > 0.0 && alpha < 1.0) {
        return Err(InvalidInput::new("alpha", format!("must be in (0, 1), got {alpha}")));
    }
    Ok(replicates.len() / members)
}

/// The stepdown of `members` comparisons whose replicates are the rows of `replicates`
/// (row-major, `members × R`, the same resamples in every row), each tested against `bounds[j]`
/// (`-inf`: never rejected) at family-wise level `alpha`.
pub fn stepdown(replicates: &[f64], members: usize, bounds: &[f64], alpha: f64) -> Result<Stepdown, Error> {
    let reps = check(replicates, members, bounds, alpha)?;
    let mut sorted = reserve::<f64>("replicates", replicates.len(), "sorted replicates")?;
    sorted.extend_from_slice(replicates);
    for row in sorted.chunks_exact_mut(reps) {
        row.sort_unstable_by(f64::total_cmp);
    }
    // Upper-tail counts; `<` (not total order) so that -0.0 and 0.0 count as equal, as in NumPy.
    let mut tail = reserve::<u64>("replicates", replicates.len(), "upper-tail counts")?;
    for (row, srt) in replicates.chunks_exact(reps).zip(sorted.chunks_exact(reps)) {
        tail.extend(row.iter().map(|&y| (reps - srt.partition_point(|&s| s < y)) as u64));
    }
    let keep = (alpha * reps as f64).floor() as usize;
    let mut minima = reserve::<u64>("replicates", reps, "family minima")?;
    minima.resize(reps, 0);

    let mut out = Stepdown {
        level: vec![f64::NAN; members],
        upper: vec![f64::NAN; members],
        step: vec![0; members],
        rejected: vec![false; members],
    };
    let mut active: Vec<usize> = (0..members).collect();
    let mut step = 1u32;
    loop {
        minima.fill(u64::MAX);
        for &j in &active {
            for (m, &v) in minima.iter_mut().zip(&tail[j * reps..(j + 1) * reps]) {
                *m = (*m).min(v);
            }
        }
        minima.sort_unstable();
        let t = if keep >= reps { reps as u64 } else { minima[keep] - 1 };
        let ranked = t as f64 / reps as f64;
        let level = if ranked >= alpha {
            1.0 - alpha
        } else if ranked > alpha / active.len() as f64 {
            1.0 - ranked
        } else {
            1.0 - alpha / active.len() as f64
        };
        let uppers: Vec<f64> =
            active.iter().map(|&j| quantile_sorted(&sorted[j * reps..(j + 1) * reps], level)).collect();
        let any = active.iter().zip(&uppers).any(|(&j, &u)| u < bounds[j]);
        let mut still = Vec::with_capacity(active.len());
        for (&j, &u) in active.iter().zip(&uppers) {
            let rejected = u < bounds[j];
            if rejected || !any {
                out.level[j] = level;
                out.upper[j] = u;
                out.step[j] = step;
                out.rejected[j] = rejected;
            }
            if !rejected {
                still.push(j);
            }
        }
        if !any || still.is_empty() {
            return Ok(out);
        }
        active = still;
        step += 1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::quantile::quantiles;

    fn bonferroni_upper(row: &[f64], alpha: f64, family: usize) -> f64 {
        quantiles(row, &[1.0 - alpha / family as f64]).unwrap()[0]
    }

    #[test]
    fn one_comparison_is_the_unadjusted_bound() {
        let row: Vec<f64> = (0..1000).map(|i| ((i * 7919) % 1000) as f64 / 100.0 - 3.0).collect();
        let s = stepdown(&row, 1, &[0.0], 0.05).unwrap();
        assert_eq!(s.level, vec![1.0 - 0.05]);
        assert_eq!(s.upper[0].to_bits(), bonferroni_upper(&row, 0.05, 1).to_bits());
        assert_eq!(s.step, vec![1]);
    }

    #[test]
    fn identical_rows_take_the_unadjusted_level_and_bounds_never_exceed_bonferroni() {
        let row: Vec<f64> = (0..2000).map(|i| ((i * 104729) % 2000) as f64 / 1000.0 - 1.5).collect();
        let y: Vec<f64> = row.iter().chain(&row).chain(&row).copied().collect();
        let s = stepdown(&y, 3, &[f64::NEG_INFINITY; 3], 0.05).unwrap();
        // Perfectly dependent comparisons need no correction at all.
        assert!(s.level.iter().all(|&l| (l - 0.95).abs() < 1e-3), "{:?}", s.level);
        for &u in &s.upper {
            assert!(u <= bonferroni_upper(&row, 0.05, 3));
        }
    }

    fn uniform_rows(members: usize, reps: usize, mut state: u64) -> Vec<f64> {
        (0..members * reps)
            .map(|_| {
                state ^= state << 13;
                state ^= state >> 7;
                state ^= state << 17;
                (state >> 11) as f64 / (1u64 << 53) as f64
            })
            .collect()
    }

    #[test]
    fn rejections_step_down() {
        // Independent uniform rows: step 1 faces three comparisons (level near 1 − 0.017), step 2
        // two (near 1 − 0.025), step 3 one (exactly 1 − 0.05).
        let reps = 20_000;
        let mut y = uniform_rows(3, reps, 0x9e37_79b9_7f4a_7c15);
        for v in &mut y[..reps] {
            *v -= 10.0;
        }
        let s = stepdown(&y, 3, &[0.0, 0.979, f64::NEG_INFINITY], 0.05).unwrap();
        assert!(s.rejected[0] && s.step[0] == 1, "{s:?}");
        assert!(s.rejected[1] && s.step[1] == 2, "{s:?}");
        assert!(!s.rejected[2] && s.step[2] == 3 && s.level[2] == 1.0 - 0.05, "{s:?}");
        assert!(s.level[0] > s.level[1] && s.level[1] > s.level[2]);
        assert!(s.level[0] <= 1.0 - 0.05 / 3.0);
    }

    #[test]
    fn ties_never_lift_a_lone_comparison_above_its_unadjusted_level() {
        let row =
            [0.9, 0.1, -0.7, 1.5, 1.5, 1.5, 2.0, 0.3, -0.2, 0.8, 1.3, -1.0, 0.2, 0.4, -0.5, 1.5, 0.0, 0.6, -0.3, 1.1];
        let s = stepdown(&row, 1, &[f64::INFINITY], 0.05).unwrap();
        assert_eq!(s.level, vec![1.0 - 0.05]);
        assert_eq!(s.upper[0].to_bits(), bonferroni_upper(&row, 0.05, 1).to_bits());
    }

    #[test]
    fn refuses_bad_input() {
        assert!(stepdown(&[1.0, 2.0, 3.0], 2, &[0.0, 0.0], 0.05).is_err());
        assert!(stepdown(&[1.0, f64::NAN], 1, &[0.0], 0.05).is_err());
        assert!(stepdown(&[1.0, 2.0], 1, &[f64::NAN], 0.05).is_err());
        assert!(stepdown(&[1.0, 2.0], 1, &[0.0], 0.0).is_err());
        assert!(stepdown(&[], 0, &[], 0.05).is_err());
    }
}
