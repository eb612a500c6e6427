//! Validation-only threshold selection for a score router.
//!
//! Candidates, in this order: the two constant endpoints (`+inf`: never escalate, `-inf`:
//! always escalate), then the float32-rounded `np.quantile(scores, np.linspace(0, 1, k))` of the
//! validation scores. Each candidate's priced cost is the mean over rows of the escalated cost
//! where `score > threshold` (float32, strict) and the default cost elsewhere; the first
//! candidate with the lowest cost wins (NumPy's `argmin` convention).

use crate::error::{require_finite, require_nonempty, reserve, Error, InvalidInput, Result};
use crate::quantile::quantile_sorted;
use crate::reduce::mean_select;

#[derive(Debug, Clone, PartialEq)]
pub struct Selection {
    /// Index into `candidates` of the chosen threshold.
    pub chosen: usize,
    pub candidates: Vec<f32>,
    pub costs: Vec<f64>,
    pub escalations: Vec<usize>,
}

/// Level `i` of `np.linspace(0, 1, k)`: `i * (1 / (k - 1))`, the last exactly 1.
fn linspace_level(i: usize, k: usize) -> f64 {
    if k == 1 {
        0.0
    } else if i == k - 1 {
        1.0
    } else {
        i as f64 * (1.0 / (k - 1) as f64) + 0.0
    }
}

pub fn select_threshold(
    scores: &[f32],
    escalated: &[f64],
    default: &[f64],
    quantiles: usize,
) -> Result<Selection, Error> {
    require_nonempty("scores", scores.len())?;
    if let Some(i) = scores.iter().position(|s| !s.is_finite()) {
        let problem = format!("contains a non-finite value ({}) at index {i}", scores[i]);
        return Err(InvalidInput::new("scores", problem).into());
    }
    for (name, costs) in [("cost_escalated", escalated), ("cost_default", default)] {
        if costs.len() != scores.len() {
            let problem = format!("has {} rows but scores has {}", costs.len(), scores.len());
            return Err(InvalidInput::new(name, problem).into());
        }
        require_finite(name, costs)?;
    }
    let rows = scores.len();
    let candidate_count = quantiles.saturating_add(2);
    let mut sorted = reserve("scores", rows, "the sorted scores")?;
    let mut mask = reserve("scores", rows, "the escalation mask")?;
    let mut candidates = reserve("quantiles", candidate_count, "the candidate thresholds")?;
    let mut costs = reserve("quantiles", candidate_count, "the candidates' costs")?;
    let mut escalations = reserve("quantiles", candidate_count, "the candidates' escalations")?;

    sorted.extend(scores.iter().map(|&s| f64::from(s)));
    sorted.sort_unstable_by(f64::total_cmp);
    candidates.extend([f32::INFINITY, f32::NEG_INFINITY]);
    candidates.extend((0..quantiles).map(|i| quantile_sorted(&sorted, linspace_level(i, quantiles)) as f32));
    mask.resize(rows, 0u8);
    for &threshold in &candidates {
        let mut count = 0;
        for (m, &s) in mask.iter_mut().zip(scores) {
            let up = s > threshold;
            *m = if up { 0xFF } else { 0 };
            count += usize::from(up);
        }
        costs.push(mean_select(&mask, escalated, default));
        escalations.push(count);
    }
    // First minimum, as np.argmin.
    let chosen = costs.iter().enumerate().fold(0, |best, (i, &c)| if c < costs[best] { i } else { best });
    Ok(Selection { chosen, candidates, costs, escalations })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn endpoints_first_and_first_minimum_wins() {
        let scores = [0.1f32, 0.2, 0.3, 0.4];
        // Escalating is always worse: "never escalate" (+inf, index 0) wins, and the equal-cost
        // top quantile (nothing is strictly above the maximum) does not displace it.
        let s = select_threshold(&scores, &[1.0; 4], &[0.0; 4], 5).unwrap();
        assert_eq!((s.chosen, s.candidates[0], s.escalations[1]), (0, f32::INFINITY, 4));
        assert_eq!(s.costs[s.candidates.len() - 1], 0.0);
        // Escalating exactly the two highest scores is best.
        let s = select_threshold(&scores, &[1.0, 1.0, 0.0, 0.0], &[0.0, 0.0, 1.0, 1.0], 5).unwrap();
        assert_eq!((s.costs[s.chosen], s.escalations[s.chosen]), (0.0, 2));
    }
}
