//! Float32 threshold replay: thresholds travel as strings and are parsed exactly as
//! `np.float32(s)` parses them (to float64 first, then rounded to float32), and a row
//! escalates when `score > threshold` in float32, strictly.

use crate::error::{InvalidInput, Result};

/// One threshold for every row, or one per row.
#[derive(Debug, Clone, Copy)]
pub enum Thresholds<'a, S: AsRef<str>> {
    Shared(&'a S),
    PerRow(&'a [S]),
}

fn parse_f64(argument: &str, text: &str) -> Result<f64> {
    // Python's float() ignores surrounding white space; Rust's parser does not.
    let trimmed = text.trim();
    let value: f64 =
        trimmed.parse().map_err(|_| InvalidInput::new(argument, format!("cannot parse {text:?} as a number")))?;
    if value.is_nan() {
        return Err(InvalidInput::new(argument, format!("{text:?} is NaN")));
    }
    Ok(value)
}

/// `np.float32(text)`.
pub fn parse_threshold(text: &str) -> Result<f32> {
    Ok(parse_f64("thresholds", text)? as f32)
}

fn check_scores(scores: &[f32]) -> Result<()> {
    match scores.iter().position(|s| !s.is_finite()) {
        None => Ok(()),
        Some(i) => {
            Err(InvalidInput::new("scores", format!("contains a non-finite value ({}) at index {i}", scores[i])))
        }
    }
}

/// Parsed thresholds, one per row, in both precisions.
fn parse_all<S: AsRef<str>>(rows: usize, thresholds: Thresholds<S>) -> Result<Vec<(f32, f64)>> {
    let one = |i: Option<usize>, text: &str| -> Result<(f32, f64)> {
        let argument = i.map_or_else(|| "thresholds".to_string(), |i| format!("thresholds[{i}]"));
        let wide = parse_f64(&argument, text)?;
        Ok((wide as f32, wide))
    };
    match thresholds {
        Thresholds::Shared(text) => Ok(vec![one(None, text.as_ref())?; rows]),
        Thresholds::PerRow(texts) => {
            if texts.len() != rows {
                return Err(InvalidInput::new(
                    "thresholds",
                    format!("has {} entries but scores has {rows}; give one threshold or one per score", texts.len()),
                ));
            }
            texts.iter().enumerate().map(|(i, t)| one(Some(i), t.as_ref())).collect()
        }
    }
}

/// The escalation mask `score > np.float32(threshold)`.
pub fn replay<S: AsRef<str>>(scores: &[f32], thresholds: Thresholds<S>) -> Result<Vec<bool>> {
    check_scores(scores)?;
    Ok(scores.iter().zip(parse_all(scores.len(), thresholds)?).map(|(&s, (t, _))| s > t).collect())
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Divergence {
    pub rows: usize,
    /// Rows whose float32 score equals its float32 threshold exactly.
    pub equalities: usize,
    /// Rows whose decision differs under `float(score) > float(threshold)` in float64.
    pub flips: usize,
    pub escalations_float32: usize,
    pub escalations_float64: usize,
}

pub fn divergence<S: AsRef<str>>(scores: &[f32], thresholds: Thresholds<S>) -> Result<Divergence> {
    check_scores(scores)?;
    let parsed = parse_all(scores.len(), thresholds)?;
    let mut out =
        Divergence { rows: scores.len(), equalities: 0, flips: 0, escalations_float32: 0, escalations_float64: 0 };
    for (&s, (t32, t64)) in scores.iter().zip(parsed) {
        let narrow = s > t32;
        let wide = f64::from(s) > t64;
        out.equalities += usize::from(s == t32);
        out.flips += usize::from(narrow != wide);
        out.escalations_float32 += usize::from(narrow);
        out.escalations_float64 += usize::from(wide);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn double_rounding_matches_numpy() {
        // np.float32("1.0000000596046447753906250001") == 1.0 (float64 first, then float32).
        assert_eq!(parse_threshold("1.0000000596046447753906250001").unwrap(), 1.0);
        assert_eq!(parse_threshold(" 0.5 ").unwrap(), 0.5);
        assert!(parse_threshold("nan").is_err());
        assert!(parse_threshold("abc").is_err());
    }

    #[test]
    fn strict_comparison_and_flip_count() {
        let t = "0.1".to_string();
        let scores = [0.1f32, 0.2, 0.0];
        assert_eq!(replay(&scores, Thresholds::Shared(&t)).unwrap(), vec![false, true, false]);
        // float32(0.1) > 0.1 in float64, so the float64 path escalates the first row.
        let d = divergence(&scores, Thresholds::Shared(&t)).unwrap();
        assert_eq!((d.equalities, d.flips), (1, 1));
    }
}
