//! Break-even compute price of a comparison with frozen escalation masks.
//!
//! With thresholds held at their primary-price values, a candidate-minus-reference difference
//! is linear in the price: `D(λ) = ΔR + λ ΔL` (regret and latency differences, ms). Where the
//! candidate is slower (`ΔL > 0`) the difference changes sign at `λ* = −ΔR / ΔL`. Both
//! differences are bootstrapped under the same scheme and seed, so replicate `b` of each uses the
//! same resampled states (the index stream of a scheme depends on its seed and shapes only), and
//! `λ*_b = −ΔR_b / ΔL_b` is the root of replicate `b`'s line. Equal bit for bit to
//! `wmaudit.stats.reference.break_even`.

use crate::bootstrap::{self, ArrayView, BootstrapSummary, Levels, Scheme};
use crate::error::{reserve, Error, InvalidInput, Result};
use crate::quantile::quantile_sorted;
use crate::rng::SeedSequence;

#[derive(Debug, Clone, PartialEq)]
pub struct BreakEven {
    pub regret: BootstrapSummary,
    pub latency: BootstrapSummary,
    /// `−ΔR_b / ΔL_b` per replicate; NaN where `ΔL_b <= 0` (no root on the line's slope).
    pub roots: Vec<f64>,
    /// Replicates whose latency difference is positive.
    pub defined: usize,
    /// Replicates with a crossing at a positive price (`ΔL_b > 0` and `ΔR_b < 0`).
    pub crossing: usize,
    /// Percentile interval of the roots; `None` unless every replicate has `ΔL_b > 0`.
    pub interval: Option<(f64, f64)>,
}

fn run(
    scheme: Scheme,
    banks: &[ArrayView],
    reps: usize,
    seed: &SeedSequence,
    levels: Levels,
) -> Result<BootstrapSummary, Error> {
    match scheme {
        // One bank: `break_even` checks it before reserving anything.
        Scheme::Clustered => bootstrap::clustered(banks[0], reps, seed, levels),
        Scheme::Stratified => bootstrap::stratified(banks, reps, seed, levels),
        Scheme::Crossed => bootstrap::crossed(banks, reps, seed, levels),
    }
}

/// Bootstrap the regret and latency differences with the same resampled states and the roots
/// of every replicate's line; `interval` gives the percentile levels of the roots.
pub fn break_even(
    scheme: Scheme,
    regret: &[ArrayView],
    latency: &[ArrayView],
    reps: usize,
    seed: &SeedSequence,
    interval: (f64, f64),
) -> Result<BreakEven, Error> {
    if regret.len() != latency.len() {
        return Err(InvalidInput::new(
            "latency",
            format!("has {} banks, the regret differences have {}", latency.len(), regret.len()),
        )
        .into());
    }
    for (b, (r, l)) in regret.iter().zip(latency).enumerate() {
        if r.shape != l.shape {
            return Err(InvalidInput::new(
                "latency",
                format!("banks[{b}] has shape {:?}, the regret differences {:?}", l.shape, r.shape),
            )
            .into());
        }
    }
    if scheme == Scheme::Clustered && regret.len() != 1 {
        let problem = format!("the state-clustered scheme takes one bank, got {}", regret.len());
        return Err(InvalidInput::new("banks", problem).into());
    }
    let levels = Levels::new(interval, 0.05, 1)?;
    // Each bootstrap reserves its own buffers before its work; these before either.
    let mut roots = reserve("reps", reps, "the break-even roots")?;
    let mut sorted = reserve("reps", reps, "the sorted break-even roots")?;
    let regret = run(scheme, regret, reps, seed, levels)?;
    let latency = run(scheme, latency, reps, seed, levels)?;
    roots.extend(
        regret.replicates.iter().zip(&latency.replicates).map(|(&r, &l)| if l > 0.0 { -r / l } else { f64::NAN }),
    );
    let defined = latency.replicates.iter().filter(|&&l| l > 0.0).count();
    let crossing = regret.replicates.iter().zip(&latency.replicates).filter(|(&r, &l)| l > 0.0 && r < 0.0).count();
    let interval = (defined == reps).then(|| {
        sorted.extend_from_slice(&roots);
        sorted.sort_unstable_by(f64::total_cmp);
        (quantile_sorted(&sorted, levels.low), quantile_sorted(&sorted, levels.high))
    });
    Ok(BreakEven { regret, latency, roots, defined, crossing, interval })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_line_with_a_known_root() {
        // Every state has ΔR = -0.004 and ΔL = 0.4 ms: the root is 0.01 in every replicate.
        let regret = vec![-0.004; 30];
        let latency = vec![0.4; 30];
        let shape = [30usize];
        let out = break_even(
            Scheme::Clustered,
            &[ArrayView::new(&regret, &shape)],
            &[ArrayView::new(&latency, &shape)],
            50,
            &SeedSequence::from_u128(7),
            (0.025, 0.975),
        )
        .unwrap();
        assert_eq!((out.defined, out.crossing), (50, 50));
        assert!(out.roots.iter().all(|&r| (r - 0.01).abs() < 1e-15));
        let (low, high) = out.interval.unwrap();
        assert!((low - 0.01).abs() < 1e-15 && (high - 0.01).abs() < 1e-15);
    }

    #[test]
    fn no_interval_when_a_replicate_is_not_slower() {
        let regret = vec![-0.01, 0.02, -0.03, 0.01];
        let latency = vec![1.0, -3.0, 0.5, 0.2];
        let shape = [4usize];
        let out = break_even(
            Scheme::Clustered,
            &[ArrayView::new(&regret, &shape)],
            &[ArrayView::new(&latency, &shape)],
            200,
            &SeedSequence::from_u128(1),
            (0.025, 0.975),
        )
        .unwrap();
        assert!(out.defined < 200 && out.interval.is_none());
        assert!(out.roots.iter().any(|r| r.is_nan()));
    }

    #[test]
    fn shapes_must_match() {
        let a = vec![0.0; 4];
        let err = break_even(
            Scheme::Clustered,
            &[ArrayView::new(&a, &[4])],
            &[ArrayView::new(&a[..3], &[3])],
            10,
            &SeedSequence::from_u128(0),
            (0.025, 0.975),
        )
        .unwrap_err();
        assert!(err.to_string().contains("latency"));
    }
}
