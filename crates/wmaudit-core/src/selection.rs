//! Validation-only threshold selection for a score router.
//!
//! Candidates, in this order: the two constant endpoints (`+inf`: never escalate, `-inf`:
//! always escalate), then the float32-rounded `np.quantile(scores, np.linspace(0, 1, k))` of the
//! validation scores. Each candidate's priced cost is the mean over rows of the escalated cost
//! where `score > threshold` (float32, strict) and the default cost elsewhere; the first
//! candidate with the lowest cost wins (NumPy's `argmin` convention).

use crate::error::{require_finite, require_nonempty, InvalidInput, Result};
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

/// `np.linspace(0, 1, k)`: `i * (1 / (k - 1))` with the last level exactly 1.
fn linspace_levels(k: usize) -> Vec<f64> {
    match k {
        0 => vec![],
        1 => vec![0.0],
        _ => {
            let step = 1.0 / (k - 1) as f64;
            let mut levels: Vec<f64> = (0..k).map(|i| i as f64 * step + 0.0).collect();
            levels[k - 1] = 1.0;
            levels
        }
    }
}

pub fn select_threshold(scores: &[f32], escalated: &[f64], default: &[f64], quantiles: usize) -> Result<Selection> {
    require_nonempty("scores", scores.len())?;
    if let Some(i) = scores.iter().position(|s| !s.is_finite()) {
        return Err(InvalidInput::new("scores", format!("contains a non-finite value ({}) at index {i}", scores[i])));
    }
    for (name, costs) in [("cost_escalated", escalated), ("cost_default", default)] {
        if costs.len() != scores.len() {
            return Err(InvalidInput::new(name, format!("has {} rows but scores has {}", costs.len(), scores.len())));
        }
        require_finite(name, costs)?;
    }
    let mut sorted: Vec<f64> = scores.iter().map(|&s| f64::from(s)).collect();
    sorted.sort_unstable_by(f64::total_cmp);
    let mut candidates = vec![f32::INFINITY, f32::NEG_INFINITY];
    candidates.extend(linspace_levels(quantiles).into_iter().map(|q| quantile_sorted(&sorted, q) as f32));

    let mut mask = vec![0u8; scores.len()];
    let mut costs = Vec::with_capacity(candidates.len());
    let mut escalations = Vec::with_capacity(candidates.len());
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
