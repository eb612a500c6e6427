//! `np.quantile(x, q)` with NumPy's default `method="linear"` (Hyndman–Fan type 7), including
//! its two-sided interpolation formula, so that results match to the last bit.

use crate::error::{InvalidInput, Result};

/// Quantile of already sorted values.
pub fn quantile_sorted(sorted: &[f64], q: f64) -> f64 {
    let n = sorted.len();
    let virtual_index = (n - 1) as f64 * q;
    let floor = virtual_index.floor();
    let (prev, next, prev_f) = if virtual_index >= (n - 1) as f64 {
        (n - 1, n - 1, -1.0)
    } else if virtual_index < 0.0 {
        (0, 0, 0.0)
    } else {
        (floor as usize, floor as usize + 1, floor)
    };
    let gamma = virtual_index - prev_f;
    let (a, b) = (sorted[prev], sorted[next]);
    let diff = b - a;
    if gamma >= 0.5 {
        b - diff * (1.0 - gamma)
    } else {
        a + diff * gamma
    }
}

pub fn check_level(argument: &str, q: f64) -> Result<()> {
    if (0.0..=1.0).contains(&q) {
        Ok(())
    } else {
        Err(InvalidInput::new(argument, format!("quantile level {q} is outside [0, 1]")))
    }
}

/// `np.quantile(values, q)` for each level in `levels`.
pub fn quantiles(values: &[f64], levels: &[f64]) -> Result<Vec<f64>> {
    crate::error::require_nonempty("values", values.len())?;
    crate::error::require_finite("values", values)?;
    for &q in levels {
        check_level("q", q)?;
    }
    let mut sorted = values.to_vec();
    sorted.sort_unstable_by(f64::total_cmp);
    Ok(levels.iter().map(|&q| quantile_sorted(&sorted, q)).collect())
}
